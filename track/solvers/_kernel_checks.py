"""The value checks of :func:`track.solvers.checks.check_problem`, compiled: coincident or
collinear control points and identical bearings, one pass over a batch.

The thresholds are :data:`track.solvers.tolerances.TOLERANCES`' ``coincide`` (shortest side /
longest), ``collinear`` (twice the triangle's area / longest side^2) and ``identical``
(1 - cosine). Compilation is lazy and cached on disk.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .tolerances import TOLERANCES

#: Why a problem's control points fail (the first code of :func:`first_invalid`).
COINCIDE, COLLINEAR = 1, 2

_OPTS = dict(nogil=True, error_model="numpy")


@numba.njit(**_OPTS)
def _side(P, i, j):
    u0, u1, u2 = P[i, 0] - P[j, 0], P[i, 1] - P[j, 1], P[i, 2] - P[j, 2]
    return math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)


@numba.njit(**_OPTS)
def _cosine(B, i, j):
    return B[i, 0] * B[j, 0] + B[i, 1] * B[j, 1] + B[i, 2] * B[j, 2]


@numba.njit(**_OPTS)
def _points_fail(Pn, tol):
    """0, COINCIDE or COLLINEAR for one problem's control points (3, 3)."""
    a, b, c = _side(Pn, 1, 2), _side(Pn, 2, 0), _side(Pn, 0, 1)
    scale = max(a, max(b, c))
    if not (scale > 0 and min(a, min(b, c)) > tol.coincide * scale):
        return COINCIDE
    e0, e1, e2 = Pn[1, 0] - Pn[0, 0], Pn[1, 1] - Pn[0, 1], Pn[1, 2] - Pn[0, 2]
    f0, f1, f2 = Pn[2, 0] - Pn[0, 0], Pn[2, 1] - Pn[0, 1], Pn[2, 2] - Pn[0, 2]
    c0, c1, c2 = e1 * f2 - e2 * f1, e2 * f0 - e0 * f2, e0 * f1 - e1 * f0
    if not math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) > tol.collinear * scale * scale:
        return COLLINEAR
    return 0


@numba.njit(cache=True, **_OPTS)
def _first_invalid(B, P, tol):
    points_row, why, bearings_row = -1, 0, -1
    top = 1.0 - tol.identical
    for n in range(B.shape[0]):
        if points_row < 0:
            why = _points_fail(P[n], tol)
            if why:
                points_row = n
        if bearings_row < 0:
            Bn = B[n]
            if not (_cosine(Bn, 1, 2) < top and _cosine(Bn, 2, 0) < top
                    and _cosine(Bn, 0, 1) < top):
                bearings_row = n
        if points_row >= 0 and bearings_row >= 0:
            break
    return points_row, why, bearings_row


def first_invalid(bearings, points):
    """The first problems that fail a value check.

    Parameters
    ----------
    bearings, points : (N, 3, 3) float arrays (finite; unit bearings already checked).

    Returns
    -------
    (points_row, why, bearings_row): the first row whose control points coincide or are
    collinear (-1 if none) with ``why`` COINCIDE or COLLINEAR (0 if none), and the first row with
    two identical bearings (-1 if none).
    """
    B = np.require(bearings, np.float64, ("C", "W"))  # one compiled signature
    P = np.require(points, np.float64, ("C", "W"))
    return _first_invalid(B, P, TOLERANCES)
