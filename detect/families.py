"""Tag families by libapriltag's names, and which backend knows which."""

from __future__ import annotations

import cv2

from .errors import DetectError

#: Families libapriltag (``apriltag-python`` 3.4) can detect.
APRILTAG_FAMILIES = (
    "tag36h11", "tag36h10", "tag25h9", "tag16h5", "tagCircle21h7", "tagCircle49h12",
    "tagStandard41h12", "tagStandard52h13", "tagCustom48h12",
)

#: libapriltag family name -> OpenCV aruco predefined dictionary.
ARUCO_DICTIONARIES = {
    "tag36h11": cv2.aruco.DICT_APRILTAG_36h11,
    "tag36h10": cv2.aruco.DICT_APRILTAG_36h10,
    "tag25h9": cv2.aruco.DICT_APRILTAG_25h9,
    "tag16h5": cv2.aruco.DICT_APRILTAG_16h5,
}


def check_family(family: str, known=APRILTAG_FAMILIES, *, backend: str = "apriltag") -> str:
    """Return ``family`` if ``backend`` knows it, else raise :class:`DetectError` listing those it does."""
    if not isinstance(family, str) or family not in known:
        raise DetectError(f"tag family {family!r} is not known to the {backend} backend; "
                          f"expected one of {', '.join(known)}")
    return family


#: Cells across the black square of the classic families, whose black border is the outermost
#: dark ring with a white quiet zone around it (what :mod:`detect.refine` fits).
CELLS_ACROSS = {"tag36h11": 8, "tag36h10": 8, "tag25h9": 7, "tag16h5": 6}
