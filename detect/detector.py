"""Choosing a backend by name, with named option presets."""

from __future__ import annotations

from .apriltag_backend import AprilTagBackend
from .aruco_backend import ArucoBackend
from .errors import DetectError

BACKENDS = {"apriltag": AprilTagBackend, "aruco": ArucoBackend}


def make_detector(backend: str = "apriltag", family: str = "tag36h11", **options):
    """A detector object with ``.detect(image) -> list[TagDetection]``.

    ``backend``: ``"apriltag"`` (upstream libapriltag, the default) or ``"aruco"`` (OpenCV).
    ``options`` go to the backend's constructor (see :class:`AprilTagBackend`,
    :class:`ArucoBackend`).
    """
    if backend not in BACKENDS:
        raise DetectError(f"detection backend {backend!r} is unknown; expected one of "
                          f"{', '.join(BACKENDS)}")
    try:
        return BACKENDS[backend](family, **options)
    except TypeError as exc:
        raise DetectError(f"bad option for the {backend} backend: {exc}") from None
