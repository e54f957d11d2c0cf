"""The default backend: the upstream AprilTag library (AprilRobotics, PyPI ``apriltag-python``).

libapriltag fits each quad's edges to image gradients at full resolution (``refine_edges``) and
reports the homography centre, a few hundredths of a pixel from the truth on clean frames; the
``subpixel`` option goes further by aligning the decoded tag's whole pattern
(:mod:`detect.align`). libapriltag's pixel centres sit at i + 0.5: :meth:`AprilTagBackend.detect`
subtracts 0.5 so everything it returns is in OpenCV's convention (see :mod:`detect.detection`).
"""

from __future__ import annotations

import apriltag as _apriltag
import numpy as np

from .align import align_tag
from .detection import TagDetection, homography_center
from .errors import DetectError
from .families import APRILTAG_FAMILIES, CELLS_ACROSS, check_family
from .image import check_gray_image
from .refine import refine_quads

#: The upstream library's pixel centres sit at i + 0.5; OpenCV's at i.
LIBAPRILTAG_PIXEL_OFFSET = 0.5

#: What may follow libapriltag (see :class:`AprilTagBackend`).
SUBPIXEL = ("none", "edges", "template")


def check_subpixel(subpixel: str, family: str) -> None:
    """Raise :class:`DetectError` unless ``subpixel`` is known and ``family`` supports it."""
    if subpixel not in SUBPIXEL:
        raise DetectError(f"subpixel must be one of {', '.join(SUBPIXEL)}, got {subpixel!r}")
    if subpixel != "none" and family not in CELLS_ACROSS:
        raise DetectError(f"subpixel={subpixel!r} needs a family whose black border is "
                          f"outermost ({', '.join(CELLS_ACROSS)}), got {family!r}")


class AprilTagBackend:
    """Detect tags of one family with libapriltag.

    Parameters
    ----------
    family : str
        libapriltag family name (``"tag36h11"`` ...).
    decimate : float
        ``quad_decimate``: quads are searched on an image this many times smaller; edges are
        then refined and payloads decoded at full resolution. 2.0 is the binding's default.
    refine_edges : bool
        Snap quad edges to the full-resolution gradients (needed for sub-pixel centres when
        ``decimate > 1``).
    blur : float
        ``quad_sigma``: Gaussian blur (pixels) of the image used to find quads.
    threads : int
        Worker threads inside libapriltag.
    max_hamming : int
        Largest number of corrected payload bits accepted (0 to 3).
    subpixel : str
        What to do after libapriltag: ``"none"`` (its own result), ``"edges"`` (refit the four
        outer edges, :mod:`detect.refine`) or ``"template"`` (align the decoded tag's whole
        pattern, :mod:`detect.align`, the most accurate). The last two need a classic family
        (tag36h11, tag36h10, tag25h9, tag16h5).
    """

    name = "apriltag"

    def __init__(self, family: str = "tag36h11", *, decimate: float = 2.0,
                 refine_edges: bool = True, blur: float = 0.0, threads: int = 1,
                 max_hamming: int = 1, subpixel: str = "none"):
        check_family(family, APRILTAG_FAMILIES, backend=self.name)
        if not (isinstance(decimate, (int, float)) and decimate >= 1.0):
            raise DetectError(f"decimate must be a number >= 1 (1 = full resolution), "
                              f"got {decimate!r}")
        if not (isinstance(blur, (int, float)) and blur >= 0.0):
            raise DetectError(f"blur must be a standard deviation in pixels >= 0, got {blur!r}")
        if not (isinstance(threads, int) and threads >= 1):
            raise DetectError(f"threads must be an integer >= 1, got {threads!r}")
        if max_hamming not in (0, 1, 2, 3):
            raise DetectError(f"max_hamming must be 0, 1, 2 or 3, got {max_hamming!r}")
        check_subpixel(subpixel, family)
        self.family = family
        self.options = dict(decimate=float(decimate), refine_edges=bool(refine_edges),
                            blur=float(blur), threads=int(threads), max_hamming=int(max_hamming),
                            subpixel=subpixel)
        self._detector = _apriltag.apriltag(family, threads=int(threads),
                                            maxhamming=int(max_hamming),
                                            decimate=float(decimate), blur=float(blur),
                                            refine_edges=bool(refine_edges))

    def detect(self, image) -> list[TagDetection]:
        """(H, W) uint8 image -> the tags found, in the order libapriltag reports them."""
        image = check_gray_image(image)
        raw = self._detector.detect(image)
        # libapriltag's order is :data:`detect.detection.CORNER_ORDER`.
        corners = np.array([d["lb-rb-rt-lt"] for d in raw], float).reshape(-1, 4, 2)
        corners -= LIBAPRILTAG_PIXEL_OFFSET
        centers = np.array([d["center"] for d in raw], float).reshape(-1, 2)
        centers -= LIBAPRILTAG_PIXEL_OFFSET
        if self.options["subpixel"] == "edges" and len(raw):
            corners = refine_quads(image, corners, CELLS_ACROSS[self.family])
            centers = np.array([homography_center(c) for c in corners])
        elif self.options["subpixel"] == "template" and len(raw):
            for k, d in enumerate(raw):
                fit = align_tag(image, self.family, int(d["id"]), corners[k])
                if fit is not None:
                    corners[k], centers[k] = fit
        return [TagDetection(tag_id=int(d["id"]), family=self.family, center_px=centers[k],
                             corners_px=corners[k], decision_margin=float(d["margin"]),
                             hamming=int(d["hamming"]))
                for k, d in enumerate(raw)]

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.options.items())
        return f"AprilTagBackend({self.family!r}, {opts})"
