"""A compiled screen for the value checks of :func:`track.solvers.checks.check_problem` on batches.

The numpy checks of control points (coincident, collinear) and bearings (two identical) take
about 0.3 us per problem on large batches, half as long as the compiled Gao & Chen solver
(:mod:`track.solvers.gao_chen_kernel`). :func:`certainly_valid` runs
the same tests in one compiled pass with a margin of ``MARGIN`` on each threshold: where it
says True, the numpy checks would pass every row; otherwise check_problem runs them, so errors
(and borderline rows) are decided and reported exactly as before. Compilation is lazy and
cached on disk.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Safety factor on each threshold: rows nearer a threshold than this are left to numpy.
MARGIN = 4.0

_OPTS = dict(nogil=True, error_model="numpy")


@numba.njit(**_OPTS)
def _side(P, i, j):
    u0, u1, u2 = P[i, 0] - P[j, 0], P[i, 1] - P[j, 1], P[i, 2] - P[j, 2]
    return math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)


@numba.njit(**_OPTS)
def _cosine(B, i, j):
    return B[i, 0] * B[j, 0] + B[i, 1] * B[j, 1] + B[i, 2] * B[j, 2]


@numba.njit(cache=True, **_OPTS)
def _screen(B, P, coincide, collinear, identical):
    for n in range(B.shape[0]):
        Pn, Bn = P[n], B[n]
        a, b, c = _side(Pn, 1, 2), _side(Pn, 2, 0), _side(Pn, 0, 1)
        scale = max(a, max(b, c))
        if not (scale > 0 and min(a, min(b, c)) > coincide * scale):
            return False
        e0, e1, e2 = Pn[1, 0] - Pn[0, 0], Pn[1, 1] - Pn[0, 1], Pn[1, 2] - Pn[0, 2]
        f0, f1, f2 = Pn[2, 0] - Pn[0, 0], Pn[2, 1] - Pn[0, 1], Pn[2, 2] - Pn[0, 2]
        c0, c1, c2 = e1 * f2 - e2 * f1, e2 * f0 - e0 * f2, e0 * f1 - e1 * f0
        if not math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) > collinear * scale * scale:
            return False
        top = 1.0 - identical
        if not (_cosine(Bn, 1, 2) < top and _cosine(Bn, 2, 0) < top and _cosine(Bn, 0, 1) < top):
            return False
    return True


def certainly_valid(bearings, points, coincide, collinear, identical) -> bool:
    """True where every problem passes check_problem's value tests with room to spare.

    Parameters
    ----------
    bearings, points : (N, 3, 3) float arrays (finite, unit bearings already checked).
    coincide, collinear, identical : check_problem's thresholds (shortest side / longest,
        twice the area / longest^2, 1 - cosine); each is tightened by ``MARGIN``.
    """
    B = np.require(bearings, np.float64, ("C", "W"))  # one compiled signature
    P = np.require(points, np.float64, ("C", "W"))
    return bool(_screen(B, P, MARGIN * coincide, MARGIN * collinear, MARGIN * identical))
