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
intersections of adjacent lines. Each pass re-centres the profiles on the previous lines.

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
                      passes: int = 2) -> np.ndarray:
    """(4, 2) quad corners (cyclic, OpenCV pixels) -> refined (4, 2) corners.

    ``image``: the (H, W) uint8 image the quad was found in. ``cells_per_side``: cells across
    the black square (8 for tag36h11). Returns the input unchanged when an edge cannot be fitted
    (too short, too little contrast) or the fit moves a corner by more than 3 pixels.
    """
    c0 = np.asarray(corners_px, float)
    h, w = image.shape
    lo = np.maximum(np.floor(c0.min(axis=0) - MAX_REACH_PX - 4).astype(int), 0)
    hi = np.minimum(np.ceil(c0.max(axis=0) + MAX_REACH_PX + 5).astype(int), [w, h])
    if np.any(hi - lo < 8):
        return c0.copy()
    roi = image[lo[1]:hi[1], lo[0]:hi[0]].astype(np.float32)
    c = c0 - lo
    for _ in range(passes):
        c = _refine_once(roi, c, cells_per_side)
        if c is None or np.abs(c - (c0 - lo)).max() > 3.0:
            return c0.copy()
    return c + lo


def _refine_once(roi, c, m):
    """One pass: fit the four edges of quad c (ROI pixels) and intersect them; None on failure."""
    sides = np.roll(c, -1, axis=0) - c  # side k runs from corner k to corner k + 1
    lengths = np.hypot(sides[:, 0], sides[:, 1])
    if lengths.min() < 8.0:
        return None
    # Under perspective a cell is as deep across an edge as the shortest side makes it.
    cell = lengths.min() / m
    r = float(np.clip(DEPTH_CELLS * cell, min(MIN_REACH_PX, 0.8 * cell), MAX_REACH_PX))
    half = int(np.ceil(r / STEP_PX))
    s = np.linspace(-r, r, 2 * half + 1)  # ends exactly at -r and r, as the area formula needs
    step = r / half
    d = sides / lengths[:, None]
    n = np.column_stack([d[:, 1], -d[:, 0]])
    mid = c + 0.5 * sides
    n *= np.sign(np.einsum("ki,ki->k", n, mid - c.mean(axis=0)))[:, None]  # outward
    count = max(int(0.7 * lengths.min() - 2 * r), 4)
    margin = 0.15 * lengths + r  # clear of the adjacent edges, even at acute corners
    u = np.linspace(0.0, 1.0, count)
    t = margin[:, None] + u[None, :] * (lengths - 2 * margin)[:, None]  # (4, count)
    pts = c[:, None, :] + t[..., None] * d[:, None, :]  # (4, count, 2)
    grid = pts[:, :, None, :] + s[None, None, :, None] * n[:, None, None, :]
    grid = grid.reshape(1, -1, 2).astype(np.float32)
    prof = cv2.remap(roi, grid[..., 0], grid[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).reshape(4, count, len(s)).astype(float)
    lo = prof[..., :2].mean(axis=2)
    contrast = prof[..., -2:].mean(axis=2) - lo
    typical = np.median(np.abs(contrast), axis=1, keepdims=True)
    ok = contrast > np.maximum(10.0, 0.25 * typical)
    frac = (prof - lo[..., None]) / np.where(ok, contrast, 1.0)[..., None]
    area = step * (frac.sum(axis=2) - 0.5 * (frac[..., 0] + frac[..., -1]))  # trapezoid rule
    shift = r - area
    wgt = np.where(ok & (np.abs(shift) < r - 0.5), contrast, 0.0)
    if np.any((wgt > 0).sum(axis=1) < 4):
        return None
    p = pts + shift[..., None] * n[:, None, :]
    for _ in range(2):
        mu, normal = _weighted_lines(p, wgt)
        dist = np.einsum("kci,ki->kc", p - mu[:, None, :], normal)
        spread = np.sqrt((wgt * dist**2).sum(axis=1) / wgt.sum(axis=1))
        wgt = np.where(np.abs(dist) <= np.maximum(3.0 * spread, 0.05)[:, None], wgt, 0.0)
        if np.any((wgt > 0).sum(axis=1) < 4):
            return None
    mu, normal = _weighted_lines(p, wgt)
    # Corner k = intersection of line k - 1 and line k: normal . x = normal . mu for both.
    A = np.stack([np.roll(normal, 1, axis=0), normal], axis=1)  # (4, 2, 2)
    b = np.stack([np.roll(np.einsum("ki,ki->k", normal, mu), 1),
                  np.einsum("ki,ki->k", normal, mu)], axis=1)
    det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    if np.any(np.abs(det) < 1e-6):
        return None
    x = (b[:, 0] * A[:, 1, 1] - A[:, 0, 1] * b[:, 1]) / det
    y = (A[:, 0, 0] * b[:, 1] - b[:, 0] * A[:, 1, 0]) / det
    return np.column_stack([x, y])


def _weighted_lines(p, wgt):
    """Weighted total-least-squares lines through (4, N, 2) points: (centroids, unit normals)."""
    wsum = wgt.sum(axis=1)
    mu = (wgt[..., None] * p).sum(axis=1) / wsum[:, None]
    q = p - mu[:, None, :]
    sxx = (wgt * q[..., 0] ** 2).sum(axis=1)
    syy = (wgt * q[..., 1] ** 2).sum(axis=1)
    sxy = (wgt * q[..., 0] * q[..., 1]).sum(axis=1)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # direction of largest spread
    return mu, np.column_stack([-np.sin(theta), np.cos(theta)])
