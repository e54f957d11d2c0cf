"""Grunert's 1841 solution of P3P: the classical quartic in v = s3 / s1.

Notation of Grunert as restated by Haralick et al. (1994), which Rieck's section 5.4 uses as a
baseline: s1, s2, s3 are the distances to P1, P2, P3 (Gao & Chen's x, y, z); a = |P2 P3|,
b = |P1 P3|, c = |P1 P2|; alpha, beta, gamma the angles at the camera opposite a, b, c, so
cos(alpha) = c1 = p, cos(beta) = c2 = q, cos(gamma) = c3 = r. With s2 = u s1 and s3 = v s1,

    s1^2 = a^2 / (u^2 + v^2 - 2 u v cos(alpha)) = b^2 / (1 + v^2 - 2 v cos(beta))
         = c^2 / (1 + u^2 - 2 u cos(gamma)),

two equations in u and v; eliminating u gives A4 v^4 + A3 v^3 + A2 v^2 + A1 v + A0 = 0, each
real positive root v gives u linearly, then s1, s2, s3. The selection of section 5.4 (the
solution nearest the previous estimate) and the locking variant live in :mod:`track.baselines`.

Compiled, one problem at a time, in the parameters of :class:`track.solvers.problem.Problem`
(normalised units), on the Gao & Chen kernel's functions: the quartic's roots
(:func:`track.solvers._kernel_roots._roots`), the candidates' Newton refinement
(:func:`track.solvers._kernel_finish._refine_candidate`) and the back end
(:func:`track.solvers._kernel_finish._finish`: poses, acceptance, deduplication, padding), the
latter without the polish next to a repeated root. A problem whose quartic's companion matrix
fails yields nothing. Compilation is lazy and cached on disk (``cache=True``); on import
:func:`drop_stale_cache` deletes the cache when any of COMPILED_SOURCES changed.
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
from numba.extending import register_jitable

from .. import _numba_cache
from . import solutions as _sol
from ._kernel_finish import _finish, _push, _refine_candidate
from ._kernel_roots import _OPTS, _finite3, _roots
from .problem import Problem
from .tolerances import TOLERANCES, Tolerances

#: Source files whose functions this module's compiled code takes in.
COMPILED_SOURCES = ("grunert.py", "_kernel_roots.py", "_kernel_finish.py", "precise.py",
                    "problem.py")


def drop_stale_cache(source_dir: Path, cache_dir: Path) -> bool:
    """Drop this module's numba cache in ``cache_dir`` when any of COMPILED_SOURCES under
    ``source_dir`` changed (:func:`track._numba_cache.drop_stale_cache`)."""
    return _numba_cache.drop_stale_cache("grunert", COMPILED_SOURCES, source_dir, cache_dir)


drop_stale_cache(Path(__file__).parent, Path(__file__).parent / "__pycache__")


def grunert_quartic(p, q, r, a2, b2, c2):
    """(A4, A3, A2, A1, A0) of Grunert's quartic in v (Haralick et al. 1994, eq. for A0..A4).

    p, q, r = cos(alpha), cos(beta), cos(gamma); a2, b2, c2 the squared sides (floats or arrays).
    """
    k1 = (a2 - c2) / b2  # (a^2 - c^2) / b^2
    k2 = (a2 + c2) / b2  # (a^2 + c^2) / b^2
    A4 = (k1 - 1) ** 2 - 4 * c2 / b2 * p * p
    A3 = 4 * (k1 * (1 - k1) * q - (1 - k2) * p * r + 2 * c2 / b2 * p * p * q)
    A2 = 2 * (k1 * k1 - 1 + 2 * k1 * k1 * q * q + 2 * (b2 - c2) / b2 * p * p
              - 4 * k2 * p * q * r + 2 * (b2 - a2) / b2 * r * r)
    A1 = 4 * (-k1 * (1 + k1) * q + 2 * a2 / b2 * r * r * q - (1 - k2) * p * r)
    A0 = (1 + k1) ** 2 - 4 * a2 / b2 * r * r
    return A4, A3, A2, A1, A0


def distances_from_ratio(v, p, q, r, k1, b2):
    """(s1, s2, s3) for a root v = s3 / s1 of Grunert's quartic, k1 = (a^2 - c^2) / b^2: u = s2 / s1
    from the two conics with u^2 eliminated, then s1 from the second (Haralick et al. 1994)."""
    u = ((-1 + k1) * v * v - 2 * k1 * q * v + 1 + k1) / (2 * (r - v * p))
    s1 = np.sqrt(b2 / (1 + v * v - 2 * v * q))
    return s1, u * s1, v * s1


register_jitable(error_model="numpy")(distances_from_ratio)
_grunert_quartic = numba.njit(**_OPTS)(grunert_quartic)


@numba.njit(**_OPTS)
def _ratio_distances(p, q, r, a2, b2, c2, w, real, d, ok):
    """(s1, s2, s3) into d (4, 3) for each root w (4,) of the quartic (real parts); ok (4,):
    the root is real and positive and the distances finite."""
    k1 = (a2 - c2) / b2
    for j in range(4):
        v = w[j]
        s1, s2, s3 = distances_from_ratio(v, p, q, r, k1, b2)
        d[j, 0], d[j, 1], d[j, 2] = s1, s2, s3
        ok[j] = real[j] and v > 0 and _finite3(s1, s2, s3)


@numba.njit(**_OPTS)
def grunert_candidates(p, q, r, a2, b2, c2, w, real, d, ok, cand, n, back):
    """Grunert's candidates from the roots w, real (4,) of his quartic (d (4, 3), ok (4,) are
    scratch): appends them to cand permuted back (``back``); returns the count. The Gao & Chen
    kernel calls it too."""
    _ratio_distances(p, q, r, a2, b2, c2, w, real, d, ok)
    for j in range(4):
        if ok[j]:
            n = _push(cand, n, d[j, 0], d[j, 1], d[j, 2], back)
    return n


@numba.njit(**_OPTS)
def _quartic_roots(p, q, r, a2, b2, c2, tol, H, ev, w, real, imag):
    """The roots of Grunert's quartic into w, real, imag (4,); False where they fail."""
    k0, k1, k2, k3, k4 = _grunert_quartic(p, q, r, a2, b2, c2)
    return _roots(k0, k1, k2, k3, k4, tol, H, ev, w, real, imag)


@numba.njit(cache=True, **_OPTS)
def _candidates_kernel(prm, tol, H, ev, w, real, imag, D, OK):
    """Candidate distances D (N, 4, 3), one per root, and mask OK (N, 4) for the parameters
    prm (N, 6), unrefined."""
    for i in range(prm.shape[0]):
        p, q, r, a2, b2, c2 = prm[i, 0], prm[i, 1], prm[i, 2], prm[i, 3], prm[i, 4], prm[i, 5]
        d, ok = D[i], OK[i]
        if not _quartic_roots(p, q, r, a2, b2, c2, tol, H, ev, w, real, imag):
            d[:, :] = np.nan
            ok[:] = False
            continue
        _ratio_distances(p, q, r, a2, b2, c2, w, real, d, ok)


def grunert_distances(prob: Problem, tol: Tolerances = TOLERANCES):
    """Candidate distances (N, 4, 3) (normalised units, one per root of the quartic) and mask
    (N, 4) from Grunert's quartic, unrefined.

    Returns also an empty ``extra`` triple (callers unpack three values).
    """
    prm = np.stack([prob.p, prob.q, prob.r, prob.a2, prob.b2, prob.c2],
                   axis=1).astype(np.float64, copy=False)  # one compiled signature
    n = len(prm)
    D, OK = np.empty((n, 4, 3)), np.empty((n, 4), bool)
    _candidates_kernel(prm, tol, np.empty((4, 4)), np.empty((2, 4)), np.empty(4),
                       np.empty(4, np.bool_), np.empty(4), D, OK)
    return D, OK, (np.zeros(0, int), np.zeros((0, 0, 3)), np.zeros((0, 0), bool))


@numba.njit(cache=True, **_OPTS)
def _solve_kernel(prm, B, P, refine, tol, s, R, C, D, V, DR, E):
    """Grunert's solutions of the problems prm (N, 7: p, q, r, a^2, b^2, c^2, scale), bearings B
    and points P (N, 3, 3): the candidates, refined where ``refine``
    (:func:`track.solvers._kernel_finish._refine_candidate`), meet
    :func:`track.solvers._kernel_finish._finish`, which writes row i of R, C, D, V, DR, E;
    s: scratch arrays (see _scratch)."""
    H, ev, w, real, imag, d, ok, cand, work, Rb, Cb, order, flags, pp = s
    for i in range(prm.shape[0]):
        p, q, r, a2, b2, c2 = prm[i, 0], prm[i, 1], prm[i, 2], prm[i, 3], prm[i, 4], prm[i, 5]
        n = 0
        if _quartic_roots(p, q, r, a2, b2, c2, tol, H, ev, w, real, imag):
            _ratio_distances(p, q, r, a2, b2, c2, w, real, d, ok)
            for j in range(4):
                if not ok[j]:
                    continue
                x, y, z = d[j, 0], d[j, 1], d[j, 2]
                if refine:
                    x, y, z, _ = _refine_candidate(x, y, z, p, q, r, a2, b2, c2, tol)
                cand[n, 0], cand[n, 1], cand[n, 2] = x, y, z
                n += 1
        _finish(cand, n, False, (p, q, r, a2, b2, c2, prm[i, 6]), B[i], P[i], False, tol, work,
                Rb, Cb, order, flags, pp, R[i], C[i], D[i], V[i], DR[i], E[i])


def _scratch():
    """The scratch arrays of _solve_kernel, as it unpacks them."""
    return (np.empty((4, 4)), np.empty((2, 4)), np.empty(4), np.empty(4, np.bool_), np.empty(4),
            np.empty((4, 3)), np.empty(4, np.bool_), np.empty((4, 3)), np.empty((4, 5)),
            np.empty((4, 3, 3)), np.empty((4, 3)), np.empty(4, np.int64), np.empty(4, np.int8),
            np.empty(12))


def solve_batch(prob: Problem, bearings, points, refine: bool = True,
                tol: Tolerances = TOLERANCES) -> _sol.BatchSolutions:
    """Grunert's solutions of N problems (:func:`_solve_kernel`).

    Parameters
    ----------
    prob : the problems' parameters (:meth:`Problem.from_cosines_and_sides` of the inputs).
    bearings, points : (N, 3, 3) checked unit bearings and control points (rows).
    refine : as :func:`track.solvers.solve_p3p`.
    tol : the tolerances and step counts of the candidates' refinement and the back end.
    """
    # one compiled signature: C-contiguous, writeable float64
    prm = np.stack([prob.p, prob.q, prob.r, prob.a2, prob.b2, prob.c2, prob.scale],
                   axis=1).astype(np.float64, copy=False)
    bearings = np.require(bearings, np.float64, ("C", "W"))
    points = np.require(points, np.float64, ("C", "W"))
    n = len(prm)
    k = _sol.MAX_SOLUTIONS  # read at each call (tests widen it)
    out = (np.empty((n, k, 3, 3)), np.empty((n, k, 3)), np.empty((n, k, 3)),
           np.empty((n, k), bool), np.empty((n, k), bool), np.empty((n, k)))
    _solve_kernel(prm, bearings, points, bool(refine), tol, _scratch(), *out)
    return _sol.BatchSolutions(*out)
