"""Sub-pixel refinement of a tag's quad by fitting its four outer edges.

Each outer edge of the black square runs between the black border cell and the white quiet zone,
so across it the image is a blurred step. For samples spread along each edge, the intensity
profile across the edge is read by bilinear interpolation; the edge's position on the profile is
found from the area under it,

    s* = r - integral_{-r}^{r} (I(s) - I_in) / (I_out - I_in) ds,

which is exact for a step blurred by any symmetric kernel narrower than the window (the box
filter of pixel area, a renderer's reconstruction filter, defocus) and averages noise over the
whole window rather than trusting the few samples nearest the edge. A line is fitted to each
edge's points (weighted total least squares, outliers dropped) and the corners are the
intersections of adjacent lines. A second pass, re-centred on the first pass's lines, helps only when the quad
it starts from is rough (OpenCV's unrefined corners); after libapriltag's own ``refine_edges``
one pass is as accurate.

The profiles reach ``depth`` cells either side of the edge, so they stay inside the black
border cell and the white quiet zone (one cell each) and never see the payload or what lies
beyond the tag.
"""

from __future__ import annotations

import cv2
import numpy as np

#: Spacing of the samples along each profile, pixels.
STEP_PX = 0.25
#: How far each profile reaches either side of the edge, in cells, and its bounds in pixels.
DEPTH_CELLS = 0.4
MIN_REACH_PX, MAX_REACH_PX = 1.5, 4.0


def refine_quad_edges(image: np.ndarray, corners_px, cells_per_side: int, *,
                      passes: int = 1) -> np.ndarray:
    """(4, 2) quad corners (cyclic, OpenCV pixels) -> refined (4, 2) corners.

    ``image``: the (H, W) uint8 image the quad was found in. ``cells_per_side``: cells across
    the black square (8 for tag36h11). Returns the input unchanged when an edge cannot be fitted
    (too short, too little contrast) or the fit moves a corner by more than 3 pixels.
    """
    return refine_quads(image, np.asarray(corners_px, float)[None], cells_per_side,
                        passes=passes)[0]


def refine_quads(image: np.ndarray, quads_px, cells_per_side: int, *,
                 passes: int = 1) -> np.ndarray:
    """(T, 4, 2) quads -> refined (T, 4, 2): :func:`refine_quad_edges` for all tags at once."""
    q0 = np.asarray(quads_px, float).reshape(-1, 4, 2)
    if len(q0) == 0:
        return q0.copy()
    img = image.astype(np.float32)
    q = q0.copy()
    good = np.ones(len(q), bool)
    for _ in range(passes):
        new, ok = _refine_once(img, q, cells_per_side)
        ok &= np.abs(new - q0).reshape(len(q), -1).max(axis=1) <= 3.0
        good &= ok
        q = np.where(good[:, None, None], new, q0)
    return np.where(good[:, None, None], q, q0)


def _refine_once(img, c, m):
    """One pass over (T, 4, 2) quads: ((T, 4, 2) corners from the fitted lines, (T,) success)."""
    T = len(c)
    sides = np.roll(c, -1, axis=1) - c  # side k runs from corner k to corner k + 1
    lengths = np.hypot(sides[..., 0], sides[..., 1])  # (T, 4)
    ok = lengths.min(axis=1) >= 8.0
    lengths = np.maximum(lengths, 1e-9)
    # Under perspective a cell is as deep across an edge as the shortest side makes it.
    cell = lengths.min(axis=1) / m
    r = np.clip(DEPTH_CELLS * cell, np.minimum(MIN_REACH_PX, 0.8 * cell), MAX_REACH_PX)  # (T,)
    half = int(np.ceil(r.max() / STEP_PX))
    unit = np.linspace(-1.0, 1.0, 2 * half + 1)
    s = r[:, None] * unit  # (T, S): ends exactly at -r and r, as the area formula needs
    step = r / half
    d = sides / lengths[..., None]
    n = np.stack([d[..., 1], -d[..., 0]], axis=-1)
    mid = c + 0.5 * sides
    outward = np.einsum("tki,tki->tk", n, mid - c.mean(axis=1, keepdims=True))
    n *= np.where(outward < 0, -1.0, 1.0)[..., None]  # towards the white quiet zone
    count = int(np.clip(0.7 * lengths.max() - 2 * r.max(), 8, 64))
    margin = 0.15 * lengths + r[:, None]  # clear of the adjacent edges, even at acute corners
    u = np.linspace(0.0, 1.0, count)
    t = margin[..., None] + u * np.maximum(lengths - 2 * margin, 0.0)[..., None]  # (T, 4, N)
    pts = c[:, :, None, :] + t[..., None] * d[:, :, None, :]  # (T, 4, N, 2)
    grid = pts[:, :, :, None, :] + s[:, None, None, :, None] * n[:, :, None, None, :]
    grid = grid.reshape(1, -1, 2).astype(np.float32)
    prof = cv2.remap(img, grid[..., 0], grid[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).reshape(T, 4, count, -1).astype(float)
    lo = prof[..., :2].mean(axis=-1)
    contrast = prof[..., -2:].mean(axis=-1) - lo  # (T, 4, N)
    typical = np.median(np.abs(contrast), axis=-1, keepdims=True)
    valid = contrast > np.maximum(10.0, 0.25 * typical)
    frac = (prof - lo[..., None]) / np.where(valid, contrast, 1.0)[..., None]
    area = step[:, None, None] * (frac.sum(axis=-1) - 0.5 * (frac[..., 0] + frac[..., -1]))
    shift = r[:, None, None] - area  # trapezoid rule
    wgt = np.where(valid & (np.abs(shift) < r[:, None, None] - 0.5), contrast, 0.0)
    p = pts + shift[..., None] * n[:, :, None, :]
    for _ in range(2):
        ok &= ((wgt > 0).sum(axis=-1) >= 4).all(axis=1)
        wgt = np.where(ok[:, None, None], wgt, 1.0)  # keep failed quads finite; dropped later
        mu, normal = _weighted_lines(p, wgt)
        dist = np.einsum("tkni,tki->tkn", p - mu[:, :, None, :], normal)
        spread = np.sqrt((wgt * dist ** 2).sum(axis=-1) / wgt.sum(axis=-1))
        wgt = np.where(np.abs(dist) <= np.maximum(3.0 * spread, 0.05)[..., None], wgt, 0.0)
    ok &= ((wgt > 0).sum(axis=-1) >= 4).all(axis=1)
    wgt = np.where(ok[:, None, None], wgt, 1.0)
    mu, normal = _weighted_lines(p, wgt)
    # Corner k = intersection of line k - 1 and line k: normal . x = normal . mu on both.
    rho = np.einsum("tki,tki->tk", normal, mu)
    n1, n2 = np.roll(normal, 1, axis=1), normal
    r1, r2 = np.roll(rho, 1, axis=1), rho
    det = n1[..., 0] * n2[..., 1] - n1[..., 1] * n2[..., 0]
    ok &= (np.abs(det) > 1e-6).all(axis=1)
    det = np.where(np.abs(det) > 1e-6, det, 1.0)
    x = (r1 * n2[..., 1] - n1[..., 1] * r2) / det
    y = (n1[..., 0] * r2 - r1 * n2[..., 0]) / det
    corners = np.stack([x, y], axis=-1)
    ok &= np.isfinite(corners).all(axis=(1, 2))
    return np.where(ok[:, None, None], corners, c), ok


def _weighted_lines(p, wgt):
    """Weighted total-least-squares lines through (..., N, 2) points: (centroids, unit normals)."""
    wsum = wgt.sum(axis=-1)
    mu = (wgt[..., None] * p).sum(axis=-2) / wsum[..., None]
    q = p - mu[..., None, :]
    sxx = (wgt * q[..., 0] ** 2).sum(axis=-1)
    syy = (wgt * q[..., 1] ** 2).sum(axis=-1)
    sxy = (wgt * q[..., 0] * q[..., 1]).sum(axis=-1)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # direction of largest spread
    return mu, np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
