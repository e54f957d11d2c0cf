"""Gao & Chen's P3P compiled with numba: what ``solve_p3p(..., method="gao-chen")`` runs.

One problem at a time (:func:`_solve_row`): the parameters of
:class:`track.solvers.problem.Problem` and the invariants; the candidates of
:mod:`track.solvers.gao_chen` (TS1 and its safeguards; where f1's roots cluster, TS1 with P2 or
P3 as P1 and Grunert's quartic; the I2, I3, I4 = 0 components where |I_i| < ``degenerate``),
the quartics' roots from :mod:`._kernel_roots`; the back end of :mod:`._kernel_finish`. The
tolerances are one argument, :data:`track.solvers.tolerances.TOLERANCES`.

A row whose companion matrix is not finite or whose eigenvalues do not converge (EISPACK's
double-shift QR) is flagged in ``full``; :func:`track.solvers.front._solve` gives such rows to
Grunert's solver (none of 100,000 random problems today).

A large batch runs as tasks on a pool of ``numba.config.NUMBA_NUM_THREADS`` Python threads (the
kernel releases the GIL; ``parallel=True`` would add seconds to the compilation and its OpenMP
layer is not fork-safe). Compilation is lazy and cached on disk (``cache=True``, in
``track/solvers/__pycache__``); numba keys that cache on this file alone, so on import
:func:`drop_stale_cache` deletes it when any of COMPILED_SOURCES changed.
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numba
import numpy as np

from .gao_chen import _CLUSTERED, _PERMUTE, _WEAK, f1, i2_component, invariants, ts1
from .grunert import _grunert_quartic, grunert_candidates
from ._kernel_finish import _finish, _push
from ._kernel_roots import _OPTS, _roots
from .. import _numba_cache
from . import solutions as _sol
from .tolerances import TOLERANCES, Tolerances

#: Source files whose functions the kernel compiles in; numba's disk cache is keyed on this
#: file alone, so :func:`drop_stale_cache` keys it on these too.
COMPILED_SOURCES = ("gao_chen_kernel.py", "gao_chen.py", "_kernel_roots.py", "_kernel_finish.py",
                    "_gao_chen_generated.py", "grunert.py", "precise.py", "problem.py")


def drop_stale_cache(source_dir: Path, cache_dir: Path) -> bool:
    """Drop this module's numba cache in ``cache_dir`` when any of COMPILED_SOURCES under
    ``source_dir`` changed (:func:`track._numba_cache.drop_stale_cache`)."""
    return _numba_cache.drop_stale_cache("gao_chen_kernel", COMPILED_SOURCES, source_dir,
                                         cache_dir)


drop_stale_cache(Path(__file__).parent, Path(__file__).parent / "__pycache__")

#: Candidates of one problem at most: TS1 (4), its quadratics (16), TS1 permuted twice with
#: their quadratics (2 x 20), Grunert (4), three degenerate components (3 x 19).
_MAX_CANDIDATES = 128
#: Problems per task at least (each task has scratch arrays of its own), and tasks per large
#: batch.
_CHUNK = 256
_TASKS = 64


def _permutations():
    """(3, 9) int: rows I2, I3, I4; columns 0-5 the parameters' permutation into the I2
    solver, 6-8 the distances' permutation back (:data:`track.solvers.gao_chen._PERMUTE`)."""
    out = np.zeros((3, 9), np.int64)
    out[0] = (0, 1, 2, 3, 4, 5, 0, 1, 2)
    for row, name in ((1, "I3"), (2, "I4")):
        perm, back = _PERMUTE[name]
        out[row, :6], out[row, 6:] = perm, back
    return out


_PERMUTATIONS = _permutations()


# ---------------------------------------------------------------------------------------------
# One problem, a range of problems, and the drivers
# ---------------------------------------------------------------------------------------------
@numba.njit(inline="always", **_OPTS)
def _solve_row(i, bearings, points, refine, tol, perms, s, R, C, D, V, DR, E):
    """Problem i of bearings and points (N, 3, 3); s: scratch arrays. Returns True where the
    kernel cannot solve it (see the module docstring); otherwise writes row i of the outputs R,
    C, D, V, DR, E (views are taken here, without reference counting)."""
    b, P = bearings[i], points[i]
    oR, oC, oD, oV, oDR, oE = R[i], C[i], D[i], V[i], DR[i], E[i]
    H, ev, w, real, imag, d, ok, e, eok, cand, work, Rb, Cb, order, flags, dd = s
    # Problem.from_cosines_and_sides: p = b2.b3, q = b3.b1, r = b1.b2; sides normalised
    p = b[1, 0] * b[2, 0] + b[1, 1] * b[2, 1] + b[1, 2] * b[2, 2]
    q = b[2, 0] * b[0, 0] + b[2, 1] * b[0, 1] + b[2, 2] * b[0, 2]
    r = b[0, 0] * b[1, 0] + b[0, 1] * b[1, 1] + b[0, 2] * b[1, 2]
    u0, u1, u2 = P[1, 0] - P[2, 0], P[1, 1] - P[2, 1], P[1, 2] - P[2, 2]
    sa = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    u0, u1, u2 = P[2, 0] - P[0, 0], P[2, 1] - P[0, 1], P[2, 2] - P[0, 2]
    sb = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    u0, u1, u2 = P[0, 0] - P[1, 0], P[0, 1] - P[1, 1], P[0, 2] - P[1, 2]
    sc = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    scale = max(sa, max(sb, sc))
    sa, sb, sc = sa / scale, sb / scale, sc / scale
    a2, b2, c2 = sa * sa, sb * sb, sc * sc
    A = (b2 + c2 - a2) / 2.0
    B = (c2 + a2 - b2) / 2.0
    C = (a2 + b2 - c2) / 2.0
    par = (p, q, r, A, B, C)
    prm = (p, q, r, a2, b2, c2, scale)
    if not (math.isfinite(p) and math.isfinite(q) and math.isfinite(r) and math.isfinite(A)
            and math.isfinite(B) and math.isfinite(C) and math.isfinite(scale)):
        return True
    _, I2, I3, I4 = invariants(p, q, r, A, B, C)
    deg = (abs(I2) < tol.degenerate, abs(I3) < tol.degenerate, abs(I4) < tol.degenerate)
    # Candidates: TS1 and its quadratics; where f1's roots cluster,
    # TS1 with P2, then P3, in the role of P1 (each with its quadratics) and Grunert; then the
    # degenerate components.
    n = 0
    weak = clustered = False
    for t in range(4):  # TS1, TS1 with P2 then P3 as P1, Grunert
        if t > 0 and not clustered:
            break
        pp = perms[min(t, 2)]
        args = (par[pp[0]], par[pp[1]], par[pp[2]], par[pp[3]], par[pp[4]], par[pp[5]])
        if t < 3:
            k0, k1, k2, k3, k4 = f1(*args)
        else:
            k0, k1, k2, k3, k4 = _grunert_quartic(p, q, r, a2, b2, c2)
        if not _roots(k0, k1, k2, k3, k4, tol, H, ev, w, real, imag):
            return True
        if t == 3:
            n = grunert_candidates(p, q, r, a2, b2, c2, w, real, d, ok, cand, n, perms[0, 6:])
            break
        st = ts1(*args, tol, w, real, imag, d, ok, e, eok)
        back = pp[6:]
        for j in range(4):
            if ok[j]:
                n = _push(cand, n, d[j, 0], d[j, 1], d[j, 2], back)
        if st & _WEAK:
            for k in range(16):
                if eok[k]:
                    n = _push(cand, n, e[k, 0], e[k, 1], e[k, 2], back)
        if t == 0:
            weak, clustered = (st & _WEAK) != 0, (st & _CLUSTERED) != 0
    for row in range(3):
        if deg[row]:
            pp = perms[row]
            n = i2_component(par[pp[0]], par[pp[1]], par[pp[2]], par[pp[3]], par[pp[4]],
                              par[pp[5]], tol, pp[6:], cand, n)
    wide = weak or deg[0] or deg[1] or deg[2]
    _finish(cand, n, wide, prm, b, P, refine, tol, work, Rb, Cb, order, flags, dd, oR, oC,
            oD, oV, oDR, oE)
    return False


@numba.njit(cache=True, **_OPTS)
def _kernel(lo, hi, B, P, refine, tol, perms, s, R, C, D, V, DR, E, full):
    """Problems lo .. hi - 1 with the scratch arrays s of one task (see _scratch)."""
    for i in range(lo, hi):
        full[i] = _solve_row(i, B, P, refine, tol, perms, s, R, C, D, V, DR, E)


def _scratch():
    """One task's scratch arrays, as _solve_row unpacks them."""
    nc = _MAX_CANDIDATES
    return (np.empty((4, 4)), np.empty((2, 4)), np.empty(4), np.empty(4, np.bool_), np.empty(4),
            np.empty((4, 3)), np.empty(4, np.bool_), np.empty((16, 3)), np.empty(16, np.bool_),
            np.empty((nc, 3)), np.empty((nc, 5)), np.empty((nc, 3, 3)), np.empty((nc, 3)),
            np.empty(nc, np.int64), np.empty(nc, np.int8), np.empty(12))


_pool = None
_pool_lock = threading.Lock()


def _forget_pool():
    global _pool
    _pool = None  # a forked child has none of the parent's threads


os.register_at_fork(after_in_child=_forget_pool)


def _run(n, inputs, outputs):
    """The kernel on problems 0 .. n - 1: in this thread for a small batch, else as tasks of
    _CHUNK or more problems on a pool of NUMBA_NUM_THREADS threads (the kernel releases the
    GIL; many small tasks keep both cores busy when another process takes one)."""
    global _pool
    threads = numba.config.NUMBA_NUM_THREADS
    if n <= 2 * _CHUNK or threads < 2:
        _kernel(0, n, *inputs, _scratch(), *outputs)
        return
    with _pool_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(threads, thread_name_prefix="gao-chen-kernel")
        pool = _pool
    step = max(_CHUNK, -(-n // _TASKS))
    tasks = [pool.submit(_kernel, lo, min(n, lo + step), *inputs, _scratch(), *outputs)
             for lo in range(0, n, step)]
    for t in tasks:
        t.result()


def solve_batch(bearings, points, refine: bool = True, tol: Tolerances = TOLERANCES):
    """Run the kernel on N problems.

    Parameters
    ----------
    bearings : (N, 3, 3) unit bearings (rows towards P1, P2, P3), checked.
    points : (N, 3, 3) control points (rows), checked.
    refine : as :func:`track.solvers.solve_p3p`.
    tol : the tolerances and step counts (:class:`track.solvers.tolerances.Tolerances`).

    Returns
    -------
    solutions : :class:`track.solvers.BatchSolutions` with (N, 4, ...) arrays; rows marked in
        ``full`` hold nothing meaningful.
    full : (N,) bool, rows the kernel cannot solve (see the module docstring).
    """
    # one compiled signature: C-contiguous, writeable float64 (a read-only input, such as the
    # broadcast points of a batch of one, would otherwise compile a second kernel)
    bearings = np.require(bearings, np.float64, ("C", "W"))
    points = np.require(points, np.float64, ("C", "W"))
    n = len(bearings)
    k = _sol.MAX_SOLUTIONS  # read at each call (tests widen it)
    R = np.empty((n, k, 3, 3))
    C = np.empty((n, k, 3))
    D = np.empty((n, k, 3))
    V = np.empty((n, k), bool)
    DR = np.empty((n, k), bool)
    E = np.empty((n, k))
    full = np.empty(n, bool)
    _run(n, (bearings, points, bool(refine), tol, _PERMUTATIONS),
         (R, C, D, V, DR, E, full))
    return _sol.BatchSolutions(R, C, D, V, DR, E), full
