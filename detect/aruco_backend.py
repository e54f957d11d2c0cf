"""The second backend: OpenCV's aruco module with its AprilTag dictionaries.

Same output type as :mod:`detect.apriltag_backend`. Two differences from libapriltag are absorbed
here: OpenCV's AprilTag marker images are rotated 180 degrees from libapriltag's own (ids and
centres agree, corner k does not), and aruco has no decision margin or hamming count, so both
are measured from the payload cells sampled through the detected quad.
"""

from __future__ import annotations

import cv2
import numpy as np

from .detection import TagDetection, homography_center
from .errors import DetectError
from .families import ARUCO_DICTIONARIES, CELLS_ACROSS, check_family
from .image import check_gray_image
from .align import align_tag
from .refine import refine_quads

#: aruco's corners are (top-left, top-right, bottom-right, bottom-left) of its own marker image,
#: which is libapriltag's rotated by 180 degrees, so they are libapriltag's (rb, lb, lt, rt); these
#: rows give :data:`detect.detection.CORNER_ORDER` (lb, rb, rt, lt).
_TO_CORNER_ORDER = [1, 0, 3, 2]

#: Corner refinements: OpenCV's own, or ``"edges"``: aruco's unrefined corners, then the four
#: outer edges refitted by :func:`detect.refine.refine_quad_edges` (the most accurate).
#: ``"template"``: aruco's unrefined corners, then the whole pattern aligned (:mod:`detect.align`);
#: ``"edges"`` is sharp on noise-free frames but can go a pixel or more astray on Monte Carlo
#: noise when it starts from aruco's unrefined corners.
REFINEMENTS = {
    "template": cv2.aruco.CORNER_REFINE_NONE,
    "edges": cv2.aruco.CORNER_REFINE_NONE,
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}

#: Samples per cell side when reading the payload back for hamming and decision margin.
_SAMPLES_PER_CELL = 4


class ArucoBackend:
    """Detect tags of one AprilTag family with ``cv2.aruco.ArucoDetector``.

    Parameters
    ----------
    family : str
        libapriltag family name; only those in :data:`detect.families.ARUCO_DICTIONARIES`.
    refinement : str
        Corner refinement: ``"template"`` (default) or ``"edges"`` (see :data:`REFINEMENTS`), or
        OpenCV's ``"subpix"`` (cornerSubPix), ``"contour"``, ``"apriltag"``, ``"none"``. OpenCV's
        own are 0.1 to 1.4 px off on 640x480 renders; ``"edges"`` is sharp on noise-free frames
        but worse than libapriltag on Monte Carlo noise; ``"template"`` is the most accurate.
    win_size : int
        Half window of the sub-pixel corner search, pixels.
    """

    name = "aruco"

    def __init__(self, family: str = "tag36h11", *, refinement: str = "template",
                 win_size: int = 5):
        check_family(family, tuple(ARUCO_DICTIONARIES), backend=self.name)
        if refinement not in REFINEMENTS:
            raise DetectError(f"aruco refinement {refinement!r} is unknown; expected one of "
                              f"{', '.join(REFINEMENTS)}")
        if not (isinstance(win_size, int) and win_size >= 1):
            raise DetectError(f"win_size must be an integer >= 1, got {win_size!r}")
        self.family = family
        self.options = dict(refinement=refinement, win_size=win_size)
        self._dictionary = cv2.aruco.getPredefinedDictionary(ARUCO_DICTIONARIES[family])
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = REFINEMENTS[refinement]
        params.cornerRefinementWinSize = win_size
        params.relativeCornerRefinmentWinSize = 1.0  # do not shrink the window for small tags
        self._detector = cv2.aruco.ArucoDetector(self._dictionary, params)
        self._n = self._dictionary.markerSize

    def detect(self, image) -> list[TagDetection]:
        """(H, W) uint8 image -> the tags found."""
        image = check_gray_image(image)
        corners, ids, _ = self._detector.detectMarkers(image)
        if ids is None:
            return []
        quads_aruco = np.asarray(corners, float).reshape(-1, 4, 2)
        quads = quads_aruco[:, _TO_CORNER_ORDER]
        if self.options["refinement"] == "edges":
            quads = refine_quads(image, quads, CELLS_ACROSS[self.family], passes=2)
        centers = [homography_center(q) for q in quads]
        if self.options["refinement"] == "template":
            for k, tag_id in enumerate(ids.ravel()):
                fit = align_tag(image, self.family, int(tag_id), quads[k], coarse=True)
                # One raw corner far off (snapped to a shadow or the ground's pattern): start
                # again with it replaced by the parallelogram of the other three.
                for bad in range(4) if fit is None else ():
                    start = quads[k].copy()
                    start[bad] = start[bad - 1] + start[(bad + 1) % 4] - start[(bad + 2) % 4]
                    fit = align_tag(image, self.family, int(tag_id), start, coarse=True)
                    if fit is not None:
                        break
                if fit is not None:
                    quads[k], centers[k] = fit
        found = []
        for quad_aruco, quad, center, tag_id in zip(quads_aruco, quads, centers, ids.ravel()):
            hamming, margin = self._read_payload(image, quad_aruco, int(tag_id))
            found.append(TagDetection(tag_id=int(tag_id), family=self.family,
                                      center_px=center, corners_px=quad,
                                      decision_margin=margin, hamming=hamming))
        return found

    def _read_payload(self, image, quad_aruco, tag_id) -> tuple[int, float]:
        """Sample the cells through the quad: (corrected bits, decision margin).

        The threshold is midway between the black border ring and the white ring outside it;
        the margin is min(mean(white - threshold), mean(threshold - black)) over the payload, in
        intensity levels: libapriltag's idea, not its scale (it reports about twice these values
        for the same tag).
        """
        n, s = self._n, _SAMPLES_PER_CELL
        cells = n + 4  # payload, black border, white ring
        side = cells * s
        # aruco corners are those of the black border square: cells 1 .. n + 3 of the canvas.
        dst = np.array([[s, s], [side - s, s], [side - s, side - s], [s, side - s]], float)
        dst -= 0.5  # pixel centres at integers, square edges on pixel boundaries
        H = cv2.getPerspectiveTransform(quad_aruco.astype(np.float32), dst.astype(np.float32))
        patch = cv2.warpPerspective(image, H, (side, side), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REPLICATE).astype(float)
        inner = patch.reshape(cells, s, cells, s)[:, 1:-1, :, 1:-1].mean(axis=(1, 3))
        ring = np.ones((cells, cells), bool)
        ring[1:-1, 1:-1] = False
        border = np.zeros((cells, cells), bool)
        border[1:-1, 1:-1] = True
        border[2:-2, 2:-2] = False
        threshold = 0.5 * (inner[ring].mean() + inner[border].mean())
        payload = inner[2:-2, 2:-2]
        bits = (payload > threshold).astype(np.uint8)
        hamming = int(self._dictionary.getDistanceToId(bits, tag_id, False))
        white, black = payload[bits == 1], payload[bits == 0]
        margin = min(float(np.mean(white - threshold)) if white.size else 0.0,
                     float(np.mean(threshold - black)) if black.size else 0.0)
        return hamming, margin

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.options.items())
        return f"ArucoBackend({self.family!r}, {opts})"
