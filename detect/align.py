"""Sub-pixel tag pose in the image by aligning the tag's own pattern (ECC, full homography).

Once a tag is decoded its whole pattern is known, not only its outer edges: every edge between
black and white cells constrains where the tag lies. An ideal, area-sampled image of the tag
(the template, in cell coordinates scaled to about the tag's size in the image) is aligned to the
image by OpenCV's enhanced-correlation-coefficient maximisation (``cv2.findTransformECC``, Evangelidis
and Psarakis 2008) over the 8 parameters of a homography, starting from the detector's quad. ECC
is invariant to gain and offset of the intensities, so shading and exposure do not matter. The
tag's centre and corners are then the images of the cell-space centre and corners through the
aligned homography: exact projections for a planar tag under a pinhole camera.

The template covers the black square and half of the white quiet zone, so what lies beyond the
tag never enters the fit.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from .families import CELLS_ACROSS

#: Template pixels per cell: about the tag's own scale in the image, within these bounds.
MIN_PX_PER_CELL, MAX_PX_PER_CELL = 3, 8
#: Part of the quiet zone (in cells) the template reaches into.
QUIET_CELLS = 0.5
#: ECC settings: Gaussian pre-filter size (1 = none; 3 helps on Monte Carlo noise), iterations
#: and convergence threshold.
GAUSS_SIZE, ITERATIONS, EPSILON = 3, 15, 1e-4
#: A fit that moves a corner further than this (pixels) from the detector's is rejected, and so
#: is one whose correlation with the template stays below MIN_CORRELATION (0.99 is typical on
#: 16-spp renders).
MAX_MOVE_PX = 2.0
MIN_CORRELATION = 0.8


@functools.lru_cache(maxsize=256)
def _template(family: str, tag_id: int, px_per_cell: int):
    """(template image float32, A: template pixels -> cell coordinates)."""
    from .synthetic import render_tags, tag_cells

    cells = tag_cells(family, tag_id)
    m = cells.shape[0]
    lo, s = -QUIET_CELLS, float(px_per_cell)
    n = int(round((m + 2 * QUIET_CELLS) * s))
    # Template pixel (x, y) is centred on cell coordinates (lo + (x + 0.5) / s, ...).
    A = np.array([[1 / s, 0, lo + 0.5 / s], [0, 1 / s, lo + 0.5 / s], [0, 0, 1.0]])
    image = render_tags((n, n), [(cells, np.linalg.inv(A))], supersample=8, background=255.0,
                        black=0.0, white=255.0, seed=tag_id)
    image = image.astype(np.float32)
    image.setflags(write=False)
    return image, A


def align_tag(image: np.ndarray, family: str, tag_id: int, corners_px):
    """Align one decoded tag; ``(corners_px (4, 2), center_px (2,))``, or None when ECC fails.

    ``image``: the (H, W) frame, uint8 or float32. ``corners_px``: the detector's quad in
    :data:`detect.detection.CORNER_ORDER`.
    """
    m = CELLS_ACROSS[family]
    corners = np.asarray(corners_px, float)
    cells = np.array([[0, m], [m, m], [m, 0], [0, 0]], np.float32)  # CORNER_ORDER in cells
    H = cv2.getPerspectiveTransform(cells, corners.astype(np.float32))
    side = float(np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1).mean())
    s = int(np.clip(round(side / m), MIN_PX_PER_CELL, MAX_PX_PER_CELL))
    template, A = _template(family, int(tag_id), s)
    # Work on a crop around the tag: ECC filters and differentiates its whole input image.
    h, w = image.shape
    reach = np.column_stack([cells.astype(float), np.ones(4)]) @ H.T
    reach = reach[:, :2] / reach[:, 2:]
    x0, y0 = np.maximum(np.floor(reach.min(axis=0)).astype(int) - 2 * side / m - 4, 0).astype(int)
    x1, y1 = np.minimum(np.ceil(reach.max(axis=0)).astype(int) + 2 * side / m + 5,
                        [w, h]).astype(int)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    crop = image[y0:y1, x0:x1].astype(np.float32)
    shift = np.array([[1.0, 0, -x0], [0, 1.0, -y0], [0, 0, 1.0]])
    W = (shift @ H @ A).astype(np.float32)
    W /= W[2, 2]
    try:
        cc, W = cv2.findTransformECC(template, crop, W, cv2.MOTION_HOMOGRAPHY,
                                    (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                                     ITERATIONS, EPSILON), None, GAUSS_SIZE)
    except cv2.error:
        return None
    if cc < MIN_CORRELATION:  # not the tag we think (covered in part, or a poor start)
        return None
    W = np.linalg.inv(shift) @ W.astype(float)
    H_fit = W.astype(float) @ np.linalg.inv(A)
    pts = np.column_stack([np.vstack([cells, [[m / 2, m / 2]]]), np.ones(5)]) @ H_fit.T
    if np.any(pts[:, 2] <= 0):
        return None
    pts = pts[:, :2] / pts[:, 2:]
    if not np.all(np.isfinite(pts)) or np.abs(pts[:4] - corners).max() > MAX_MOVE_PX:
        return None
    return pts[:4], pts[4]
