"""The input checks of :func:`track.solve_p3p`: shapes, finite values, coincident or collinear
control points, identical bearings; each failure raises :class:`track.TrackError` naming the row.
"""

from __future__ import annotations

import numpy as np

from ..conventions import check_bearings, check_control_points
from ..errors import TrackError


def check_problem(bearings_cam, points_world):
    """Validate inputs; return (bearings (N, 3, 3), points (N, 3, 3), batched), C-contiguous.

    Shapes and finite values are checked here, the values' geometry by the compiled pass of
    :func:`track.solvers._kernel_checks.first_invalid`. Coplanar bearings (I1 = 0: the camera in
    the control points' plane) are allowed (the solvers then return what the limit allows).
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
    else:
        P = check_control_points(P)[None]  # shape and finite values, named without a row
        B = B[None]
    B, P = np.ascontiguousarray(B), np.ascontiguousarray(P)
    # numba loads here, on the first check: importing track compiles nothing
    from ._kernel_checks import COINCIDE, first_invalid

    i, why, j = first_invalid(B, P)
    if i >= 0:
        name = f"points_world[{i}]" if batched else "points_world"
        check_control_points(P[i], name=name)  # raises with the reason and the side lengths
        raise TrackError(f"{name}: the control points are "
                         f"{'coincident' if why == COINCIDE else 'collinear'}; P3P needs three "
                         "distinct points that span a triangle")
    if j >= 0:
        raise TrackError(f"bearings_cam{'[%d]' % j if batched else ''}: two bearings are "
                         "identical; each control point needs its own direction")
    return B, P, batched
