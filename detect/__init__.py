"""detect/: AprilTag centres in images become bearing vectors of the control points.

    image --backend--> TagDetection (id, centre, corners, margin, hamming; OpenCV pixels)
          --classify_frame--> FrameDetections (status: missing, unexpected, duplicate, usable)
          --bearings--> (3, 3) unit bearings of P1, P2, P3 in the camera frame, and cosines

Backends: ``"apriltag"`` (upstream libapriltag, the default) and ``"aruco"`` (OpenCV). Pixel
and corner conventions: :mod:`detect.detection`. ``detect`` knows nothing of the renderer: it
reads images and ``camera.json``/``tags.json``/``frames.jsonl``.
"""

from .apriltag_backend import AprilTagBackend
from .aruco_backend import ArucoBackend
from .bearings import (bearings_from_pixels, center_from_corners, control_point_bearings,
                       cosines_from_bearings, distort_normalized, normalized_from_pixels)
from .camera import Camera
from .detection import CORNER_ORDER, TagDetection, homography_center
from .detector import BACKENDS, PRESETS, make_detector, preset_options
from .errors import DetectError
from .frame import FrameDetections, classify_frame
from .image import check_gray_image, read_gray_image
from .sequence import (DETECTIONS_FILE, Dataset, TagSpec, detect_frames, detect_sequence,
                       read_dataset, read_detections, sequence_bearings)

__all__ = [
    "AprilTagBackend", "ArucoBackend", "BACKENDS", "CORNER_ORDER", "Camera", "DETECTIONS_FILE",
    "Dataset", "DetectError", "FrameDetections", "TagDetection", "TagSpec", "bearings_from_pixels",
    "check_gray_image", "classify_frame", "control_point_bearings", "cosines_from_bearings",
    "detect_frames", "detect_sequence", "make_detector", "read_dataset", "read_detections",
    "read_gray_image", "sequence_bearings", "PRESETS", "preset_options", "center_from_corners",
    "distort_normalized", "normalized_from_pixels",
]
