"""detect/: AprilTag centres in images become bearing vectors of the control points."""
