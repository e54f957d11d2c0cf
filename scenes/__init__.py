"""scenes/: control-point layouts (three AprilTags), camera intrinsics and trajectories."""
