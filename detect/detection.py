"""What a backend returns for one tag seen in one image.

Pixel convention
----------------
OpenCV's throughout ``detect/``: the centre of pixel (row i, column j) is at (u, v) = (j, i), so
the image spans [-0.5, W - 0.5] x [-0.5, H - 0.5]. (libapriltag puts pixel centres at i + 0.5; its
backend subtracts 0.5 before anything leaves it.)

Corner order
------------
libapriltag's own, which the dataset's ground truth (``tags.json``, ``frames.jsonl``) uses too:
``corners_px`` row k is the image of corner k of the tag's black square as the tag is drawn
upright in libapriltag's tag images (apriltag-imgs, ``tag36_11_00000.png`` ...): bottom-left,
bottom-right, top-right, top-left ("lb-rb-rt-lt"). Seen from the front, with the image's y down,
this runs counter-clockwise on the tag. In a tag frame with x right and y up on the tag and the
centre at the origin, the corners are (-1, -1), (1, -1), (1, 1), (-1, 1) times half the size.

Centre
------
``center_px`` is the image of the tag's centre under the fitted homography: the intersection of
the quad's diagonals, which is the exact projection of the centre for a planar square under a
pinhole camera (no lens distortion; with distortion it is the centre of the distorted quad).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Names of the four corners, in the order of ``TagDetection.corners_px``.
CORNER_ORDER = ("bottom-left", "bottom-right", "top-right", "top-left")


@dataclass(frozen=True, eq=False)
class TagDetection:
    """One tag found in one image.

    Attributes
    ----------
    tag_id : int
        The decoded id within ``family``.
    family : str
        libapriltag's family name, e.g. ``"tag36h11"``.
    center_px : (2,) float array
        Centre (u, v) in OpenCV's pixel convention.
    corners_px : (4, 2) float array
        Corners in :data:`CORNER_ORDER`, OpenCV's pixel convention.
    decision_margin : float
        How far the payload bits sat from the decision threshold (libapriltag's measure; the
        aruco backend computes the analogous quantity from its own bit samples, about half
        libapriltag's value for the same tag). Higher is better.
    hamming : int
        Number of payload bits that had to be corrected.
    """

    tag_id: int
    family: str
    center_px: np.ndarray
    corners_px: np.ndarray
    decision_margin: float
    hamming: int

    def to_json(self) -> dict:
        """The per-tag object of ``detections.jsonl``."""
        return {
            "center_px": [float(x) for x in self.center_px],
            "corners_px": [[float(x) for x in c] for c in self.corners_px],
            "decision_margin": float(self.decision_margin),
            "hamming": int(self.hamming),
        }


def homography_center(corners_px) -> np.ndarray:
    """(4, 2) quad corners in cyclic order -> (2,) intersection of its diagonals.

    For the image of a square under a homography this is the exact image of the square's
    centre, the point libapriltag reports as ``center`` (H applied to (0, 0)).
    """
    c = np.asarray(corners_px, float)
    h = np.column_stack([c, np.ones(4)])
    x = np.cross(np.cross(h[0], h[2]), np.cross(h[1], h[3]))
    return x[:2] / x[2]
