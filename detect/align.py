"""Sub-pixel tag pose in the image by aligning the tag's own pattern (ECC, full homography).

Once a tag is decoded its whole pattern is known, not only its outer edges: every edge between
black and white cells constrains where the tag lies. An ideal, area-sampled image of the tag
(the template, in cell coordinates scaled to about the tag's size in the image) is aligned to the
image by OpenCV's enhanced-correlation-coefficient maximisation (``cv2.findTransformECC``, Evangelidis
and Psarakis 2008) over the 8 parameters of a homography, starting from the detector's quad. ECC
is invariant to gain and offset of the intensities, so shading and exposure do not matter. The
tag's centre and corners are then the images of the cell-space centre and corners through the
aligned homography: exact projections for a planar tag under a pinhole camera.

The template covers the black square and half of its white quiet zone (libapriltag's own tag
images have one cell), so what lies beyond the tag does not enter the fit. Its pixel edges fall
on cell edges, so it is sharp; the image is sampled at the template's pixels by bilinear
interpolation. On 640x480 frames rendered with 16 Monte Carlo samples per pixel the centres then
come out about 0.029 px RMS from the truth, close to what the pixel noise allows (the same
scenes at 64 samples per pixel: about 0.02 px).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from .families import CELLS_ACROSS

#: Template pixels per cell: OVERSAMPLE times the tag's own scale in the image, within bounds
#: (oversampling by 2 gains about 0.001 px for four times the work).
MIN_PX_PER_CELL, MAX_PX_PER_CELL = 3, 8
OVERSAMPLE = 1.0
#: How far (cells) the template reaches into the white quiet zone. Half of libapriltag's one-cell
#: border: on Mitsuba renders 0.015/0.017 px RMS (clean) and 0.029 px (shaded, 16 spp); all of
#: it gives 0.017/0.020 and 0.027 px.
QUIET_CELLS = 0.5
#: ECC settings: Gaussian pre-filter size (1 = none: the template and the image are on different
#: pixel grids, so the same kernel blurs them differently; 3 is 0.003 px worse on 16-spp renders
#: and 0.002 px better on clean ones), iterations and convergence threshold.
GAUSS_SIZE, ITERATIONS, EPSILON = 1, 15, 1e-4
#: On clean frames (pixel noise below NOISY_LEVELS intensity levels) a 3-pixel pre-filter is
#: better: 0.013 against 0.015 px RMS on clean Mitsuba renders.
CLEAN_GAUSS_SIZE, NOISY_LEVELS = 3, 2.0
#: Pre-filter of the first, coarse alignment (``align_tag(..., coarse=True)``).
COARSE_GAUSS_SIZE = 7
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


def _prefilter(crop: np.ndarray) -> int:
    """ECC pre-filter for this crop: GAUSS_SIZE on noisy pixels, CLEAN_GAUSS_SIZE on clean ones.

    The noise is the robust spread of the crop around its 3x3 median (intensity levels).
    """
    u8 = np.clip(crop, 0, 255).astype(np.uint8)
    noise = 1.4826 * float(np.median(np.abs(crop - cv2.medianBlur(u8, 3).astype(np.float32))))
    return CLEAN_GAUSS_SIZE if noise < NOISY_LEVELS else GAUSS_SIZE


def align_tag(image: np.ndarray, family: str, tag_id: int, corners_px, *,
              coarse: bool = False):
    """Align one decoded tag; ``(corners_px (4, 2), center_px (2,))``, or None when ECC fails.

    ``image``: the (H, W) frame, uint8 or float32. ``corners_px``: the detector's quad in
    :data:`detect.detection.CORNER_ORDER`. ``coarse``: the quad may be a pixel or two off (as
    OpenCV's unrefined aruco corners are on noisy frames): align a blurred copy first, whose
    wider basin of convergence brings the fine alignment within reach.
    """
    m = CELLS_ACROSS[family]
    corners = np.asarray(corners_px, float)
    cells = np.array([[0, m], [m, m], [m, 0], [0, 0]], np.float32)  # CORNER_ORDER in cells
    H = cv2.getPerspectiveTransform(cells, corners.astype(np.float32))
    side = float(np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1).mean())
    s = int(np.clip(round(OVERSAMPLE * side / m), MIN_PX_PER_CELL, MAX_PX_PER_CELL))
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
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, ITERATIONS, EPSILON)
    try:
        if coarse:
            _, W = cv2.findTransformECC(template, crop, W, cv2.MOTION_HOMOGRAPHY, criteria, None,
                                        COARSE_GAUSS_SIZE)
        cc, W = cv2.findTransformECC(template, crop, W, cv2.MOTION_HOMOGRAPHY, criteria, None,
                                     _prefilter(crop))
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
    if not np.all(np.isfinite(pts)) or np.abs(pts[:4] - corners).max() > MAX_MOVE_PX * (
            3 if coarse else 1):
        return None
    return pts[:4], pts[4]
