"""The input checks of :func:`track.solve_p3p`: shapes, finite values, coincident or collinear
control points, identical bearings; each failure raises :class:`track.TrackError` naming the row.
"""

from __future__ import annotations

import numpy as np

from ..conventions import check_bearings, check_control_points, cosines_from_bearings
from ..errors import TrackError
from .problem import sides_of

#: check_problem's thresholds: shortest side / longest side (coincident points), twice the
#: triangle's area / longest side^2 (collinear points), 1 - cosine (identical bearings).
_COINCIDE, _COLLINEAR, _IDENTICAL = 1e-12, 1e-9, 1e-15
#: Batches from this size on are screened by compiled code before the numpy checks.
_SCREEN_FROM = 256


def check_problem(bearings_cam, points_world):
    """Validate inputs; return (bearings (N, 3, 3), points (N, 3, 3), batched), C-contiguous.

    Large batches first go through a compiled screen (:mod:`track.solvers._fast_checks`); the numpy
    checks below run where it cannot vouch for every row, and raise the errors.
    """
    B = check_bearings(bearings_cam)
    batched = B.ndim == 3
    P = np.asarray(points_world, dtype=float)
    if batched:
        if P.shape == (3, 3):
            P = np.broadcast_to(P, B.shape)
        if P.shape != B.shape:
            raise TrackError(f"points_world must have shape (3, 3) or {B.shape} to match "
                             f"bearings_cam {B.shape}, got {P.shape}")
        if not np.all(np.isfinite(P)):
            i = int(np.argwhere(~np.isfinite(P))[0, 0])
            raise TrackError(f"points_world[{i}] contains NaN or infinite values")
        B, P = np.ascontiguousarray(B), np.ascontiguousarray(P)
        if len(B) >= _SCREEN_FROM:
            from ._fast_checks import certainly_valid

            if certainly_valid(B, P, _COINCIDE, _COLLINEAR, _IDENTICAL):
                return B, P, batched
        sides = sides_of(P)
        scale = sides.max(axis=1)
        area2 = np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
        bad = (scale == 0) | (sides.min(axis=1) <= _COINCIDE * scale) | \
            (area2 <= _COLLINEAR * scale**2)
        if np.any(bad):
            i = int(np.argmax(bad))
            check_control_points(P[i], name=f"points_world[{i}]")  # raises with the reason
    else:
        P = check_control_points(P)[None]
        B = B[None]
    # Coplanar bearings (I1 = 0: the camera in the control points' plane) are allowed (the
    # solvers then return what the limit allows); identical bearings are not.
    cos = cosines_from_bearings(B)
    if np.any(cos >= 1.0 - _IDENTICAL):
        i = int(np.argwhere(cos >= 1.0 - _IDENTICAL)[0, 0])
        raise TrackError(f"bearings_cam{'[%d]' % i if batched else ''}: two bearings are "
                         "identical; each control point needs its own direction")
    return np.ascontiguousarray(B), np.ascontiguousarray(P), batched
