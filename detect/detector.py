"""Choosing a backend by name, with named option presets."""

from __future__ import annotations

from .apriltag_backend import AprilTagBackend
from .aruco_backend import ArucoBackend
from .errors import DetectError

BACKENDS = {"apriltag": AprilTagBackend, "aruco": ArucoBackend}

#: Named option sets per backend. ``"library"``: the library's own defaults (libapriltag through
#: apriltag-python: quad_decimate 2, refine_edges on, no blur; OpenCV: cornerSubPix).
#: ``"tuned"`` (the default of :func:`detect.detect_sequence` and ``p3p detect``): what the
#: detection benchmark (``python -m eval.bench.detect``) and the tests found fastest at the best
#: accuracy on noisy 640x480 frames: quads searched at 1/1.5 resolution on a slightly blurred copy
#: (quad_sigma 0.6 stops pixel noise from seeding thousands of tiny segments: about four times
#: faster than the library's default on noisy frames, and it finds small tags more often), then
#: the decoded tag's whole pattern aligned (:mod:`detect.align`), which cuts the centre error
#: three- to five-fold.
PRESETS = {
    "apriltag": {"library": {},
                 "tuned": {"decimate": 1.5, "blur": 0.6, "refine_edges": True,
                           "subpixel": "template"}},
    "aruco": {"library": {"refinement": "subpix"},
              "tuned": {"refinement": "template"}},
}


def preset_options(backend: str, preset: str = "tuned") -> dict:
    """The options of a named preset (see :data:`PRESETS`)."""
    if backend not in PRESETS:
        raise DetectError(f"detection backend {backend!r} is unknown; expected one of "
                          f"{', '.join(BACKENDS)}")
    if preset not in PRESETS[backend]:
        raise DetectError(f"preset {preset!r} is unknown; expected one of "
                          f"{', '.join(PRESETS[backend])}")
    return dict(PRESETS[backend][preset])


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
