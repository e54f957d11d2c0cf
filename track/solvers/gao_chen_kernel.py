"""Gao & Chen's P3P compiled with numba: what ``solve_p3p(..., method="gao-chen")`` runs.

One problem at a time, the kernel does what the numpy code of :mod:`track.solvers.gao_chen`
and :func:`track.solvers.finish.finish` does for that problem, in the same order, with the same
formulas and the same tolerances (read from those modules at each call, so the compiled code
holds no copy of them):

* the set-up of :class:`track.solvers.problem.Problem` (cosines p, q, r, sides normalised so
  that the longest is 1, A, B, C) and the invariants I1 .. I4;
* TS1: f1 from the generated coefficients of :mod:`track.solvers._gao_chen_generated` (compiled
  as they are), its roots as :func:`track.solvers.roots.real_quartic_roots` finds them (Ferrari,
  or the companion matrix's eigenvalues where Ferrari's residual check fails: about one random
  problem in twenty), y and z from the linear equations;
* the safeguards of :func:`track.solvers.gao_chen.ts1` (y and z from system (1)'s quadratics at
  ill-conditioned, clustered or nearly real roots; where roots cluster or |I1| < SMALL_I1,
  TS1 with P2 and P3 in the role of P1, and Grunert's quartic) and the degenerate components
  I2 = 0, I3 = 0, I4 = 0 (TS2 .. TS12) where |I_i| < DEGENERATE_TOL, as
  :func:`track.solvers.gao_chen.gao_chen_distances` adds them (about one random problem in
  five);
* the back end of :func:`track.solvers.finish.finish`: PREFILTER for the problems with extra
  candidates, Newton refinement (with the SLOW_RESIDUAL steps), the polish of the candidates
  next to a repeated root (:func:`track.solvers.refine.polish_distances`, in double-double with
  the functions of :mod:`track.solvers.precise`, compiled as they are), reality conditions (2),
  poses from the orthonormal frames of the two triangles, bearing errors, acceptance, ordering by
  error, deduplication within DEDUP_TOL (PRECISE_DEDUP_TOL between polished roots) with the
  ``double_root`` flag, the pairwise merge of candidates beyond MAX_SOLUTIONS, padding to
  MAX_SOLUTIONS with NaN.

Which problems take the full (numpy) path: those the kernel flags, where the compiled
eigenvalue solver (EISPACK's double-shift QR, not LAPACK's) does not converge or the companion
matrix is not finite, and those with non-finite parameters; none of 100,000 random problems
today. :func:`track.solvers.front._solve` runs the numpy code on them and on nothing else; with
``compiled=False`` it runs the numpy code on everything, for comparison.

The two paths agree to round-off, not bit for bit (numpy's powers, matrix products and
vectorised transcendental functions round differently, as does LAPACK): the same solutions to
1e-9 on random and degenerate problems, except next to a repeated root, where each path's own
answer changes when the input moves by one unit in the last place (the danger cylinder);
tests/track/test_gao_chen_kernel.py checks both.

Threads: a large batch runs as tasks on a pool of ``numba.config.NUMBA_NUM_THREADS`` Python
threads (the kernel releases the GIL); numba's ``parallel=True`` would add seconds to the
compilation and its OpenMP layer is not fork-safe.

Compilation is lazy (importing this module compiles nothing) and cached on disk
(``cache=True``, in ``track/solvers/__pycache__``): the first call on a machine compiles for about
ten seconds, later processes load the cache in a fraction of a second. Numba keys that cache
on this file alone; the kernel also compiles the generated coefficients,
:func:`track.solvers.grunert.grunert_quartic` and :mod:`track.solvers.precise`, so on import
:func:`drop_stale_cache` deletes the cache when any of those sources changed.
"""

from __future__ import annotations

import hashlib
import math
import os
import threading
import types
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numba
import numpy as np

from . import finish as _fin
from . import gao_chen as _gc
from . import precise as _pc
from . import refine as _rf
from . import roots as _rt
from . import solutions as _sol
from ._gao_chen_generated import ts1_f1, ts1_y_linear, ts1_z_linear
from .grunert import grunert_quartic

# IEEE semantics (x / 0 gives inf or NaN, no exceptions). The compiled code allocates nothing
# (its scratch arrays come from Python, see _scratch) and every array it is given outlives it,
# so it is compiled without numba's reference counting (``_nrt=False``): otherwise each call
# increments and decrements the counts of its array arguments, atomically, on counters the
# threads share, which took a third of the time.
_OPTS = dict(nogil=True, error_model="numpy", _nrt=False)

#: Source files whose functions the kernel compiles in; numba's disk cache is keyed on this
#: file alone, so :func:`drop_stale_cache` keys it on these too.
COMPILED_SOURCES = ("gao_chen_kernel.py", "_gao_chen_generated.py", "grunert.py", "precise.py")


def drop_stale_cache(source_dir: Path, cache_dir: Path) -> bool:
    """Delete this module's numba cache files in ``cache_dir`` when any of COMPILED_SOURCES in
    ``source_dir`` changed since they were written (a fingerprint of the sources is kept beside
    them). Returns whether it deleted anything. A cache folder that cannot be written is left
    alone (numba then compiles in memory)."""
    try:
        digest = hashlib.sha256(b"".join((source_dir / f).read_bytes()
                                         for f in COMPILED_SOURCES)).hexdigest()
        stamp = cache_dir / "gao_chen_kernel.sources"
        if stamp.is_file() and stamp.read_text() == digest:
            return False
        stale = list(cache_dir.glob("gao_chen_kernel.*.nb[ci]"))
        for f in stale:
            f.unlink()
        cache_dir.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
        return bool(stale)
    except OSError:
        return False


drop_stale_cache(Path(__file__).parent, Path(__file__).parent / "__pycache__")

_f1 = numba.njit(**_OPTS)(ts1_f1)
_y_linear = numba.njit(**_OPTS)(ts1_y_linear)
_z_linear = numba.njit(**_OPTS)(ts1_z_linear)
_grunert_quartic = numba.njit(**_OPTS)(grunert_quartic)


def _jit_module(module, names):
    """numba versions of a module's plain-arithmetic functions, each calling the numba versions
    of the others (they share a copy of the module's globals in which the names are replaced)."""
    glb = dict(vars(module))
    for name in names:
        fn = getattr(module, name)
        glb[name] = numba.njit(**_OPTS)(types.FunctionType(fn.__code__, glb, name,
                                                           fn.__defaults__))
    return glb


# track.solvers.precise, compiled: the same formulas (and bits) as the numpy path's
_PRECISE = _jit_module(_pc, (
    "two_sum", "fast_two_sum", "split", "two_prod", "dd_add", "dd_mul", "dd_div", "dd_sqrt",
    "dd_dot", "dd_cosine", "_dd_add_square", "dd_squared_distance", "_law", "dd_residual",
    "half_jacobian", "newton_correction", "singularity"))
_dd_cosine = _PRECISE["dd_cosine"]
_dd_squared_distance = _PRECISE["dd_squared_distance"]
_dd_residual = _PRECISE["dd_residual"]
_half_jacobian = _PRECISE["half_jacobian"]
_newton_correction = _PRECISE["newton_correction"]
_singularity = _PRECISE["singularity"]

# Positions in the tolerance vector of :func:`_tolerances`.
(_ACCEPT, _DEDUP, _SLOW_LO, _SLOW_HI, _PREFILTER, _FERRARI, _ROUNDOFF, _QUAD, _COMPANION_REAL,
 _TINY, _DEGENERATE, _ILL, _NEAR_REAL, _NEAR_REAL_SMALL, _SMALL_I1, _CLUSTER, _CONDITION,
 _SLACK, _NEAR_SINGULAR, _POLISH_TOL, _PRECISE_DEDUP) = range(21)

#: Candidates of one problem at most: TS1 (4), its quadratics (16), TS1 permuted twice with
#: their quadratics (2 x 20), Grunert (4), three degenerate components (3 x 19).
_MAX_CANDIDATES = 128
#: Problems per task at least (each task has scratch arrays of its own), and tasks per large
#: batch.
_CHUNK = 256
_TASKS = 64

# Status bits of _ts1.
_WEAK, _CLUSTERED = 1, 2


def _tolerances():
    """The tolerances of :mod:`track.solvers.roots`, :mod:`track.solvers.refine`,
    :mod:`track.solvers.finish` and :mod:`track.solvers.gao_chen`, in the kernel's order."""
    return np.array([
        _fin.ACCEPT_TOL, _fin.DEDUP_TOL, _fin.SLOW_RESIDUAL[0], _fin.SLOW_RESIDUAL[1],
        _fin.PREFILTER, _rt.FERRARI_CHECK, _rf.ROUNDOFF, _rt.QUAD_TOL, _rt.COMPANION_REAL,
        _rt.TINY,
        _gc.DEGENERATE_TOL, _gc.ILL_CONDITIONED,
        _gc.NEAR_REAL, _gc.NEAR_REAL_SMALL_I1, _gc.SMALL_I1, _gc.CLUSTER, _gc.CONDITION_TOL,
        _gc.NEGATIVE_SLACK, _rf.NEAR_SINGULAR, _rf.POLISH_TOL, _fin.PRECISE_DEDUP_TOL],
        dtype=np.float64)


def _permutations():
    """(3, 9) int: rows I2, I3, I4; columns 0-5 the parameters' permutation into the I2
    solver, 6-8 the distances' permutation back (:data:`track.solvers.gao_chen._PERMUTE`)."""
    out = np.zeros((3, 9), np.int64)
    out[0] = (0, 1, 2, 3, 4, 5, 0, 1, 2)
    for row, name in ((1, "I3"), (2, "I4")):
        perm, back = _gc._PERMUTE[name]
        out[row, :6], out[row, 6:] = perm, back
    return out


# ---------------------------------------------------------------------------------------------
# Scalar helpers with numpy's semantics (NaN propagates through maximum / minimum)
# ---------------------------------------------------------------------------------------------
@numba.njit(**_OPTS)
def _nanmax(u, v):
    if u != u or v != v:
        return math.nan
    return u if u >= v else v


@numba.njit(**_OPTS)
def _nanmin(u, v):
    if u != u or v != v:
        return math.nan
    return u if u <= v else v


@numba.njit(**_OPTS)
def _absmax3(u, v, w):
    return _nanmax(_nanmax(abs(u), abs(v)), abs(w))


@numba.njit(**_OPTS)
def _finite3(x, y, z):
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)


@numba.njit(**_OPTS)
def _div(num, den):
    """:func:`track.solvers.gao_chen._div`: NaN where den is zero."""
    return num / den if den != 0 else math.nan


@numba.njit(**_OPTS)
def _gsqrt(v, slack):
    """:func:`track.solvers.gao_chen._sqrt`: NaN for clearly negative v, tiny negatives count
    as 0."""
    return math.sqrt(_nanmax(v, 0.0)) if v >= -slack else math.nan


@numba.njit(**_OPTS)
def _quadratic_in_X(a2, a1, a0, slack):
    """:func:`track.solvers.gao_chen._quadratic_in_X`: both roots (NaN when complex)."""
    disc = a1 * a1 - 4 * a2 * a0
    scale = a1 * a1 + 4 * abs(a2 * a0)
    sq = math.sqrt(_nanmax(disc, 0.0)) if disc >= -slack * scale else math.nan
    return _div(-a1 + sq, 2 * a2), _div(-a1 - sq, 2 * a2)


# ---------------------------------------------------------------------------------------------
# Quartic roots: track.solvers.roots.real_quartic_roots for one polynomial
# ---------------------------------------------------------------------------------------------
@numba.njit(**_OPTS)
def _cubic_largest_real_root(a, b, c):
    """:func:`track.solvers.roots._cubic_largest_real_root` (only the branch it keeps is
    evaluated)."""
    p = b - a * a / 3.0
    q = 2.0 * a ** 3 / 27.0 - a * b / 3.0 + c
    D = (q / 2.0) ** 2 + (p / 3.0) ** 3
    if D > 0:
        sq = math.sqrt(_nanmax(D, 0.0))
        u = np.cbrt(-q / 2.0 - (sq if q >= 0 else -sq))
        s = u - p / (3.0 * u) if u != 0.0 else 0.0
    else:
        rad = math.sqrt(-_nanmin(p, 0.0) / 3.0)
        arg = -q / (2.0 * rad ** 3) if rad > 0 else 0.0
        arg = _nanmin(_nanmax(arg, -1.0), 1.0)
        s = 2.0 * rad * math.cos(math.acos(arg) / 3.0)
    s = s - a / 3.0
    for _ in range(2):  # Newton polish, as the numpy function
        f = ((s + a) * s + b) * s + c
        df = (3.0 * s + 2.0 * a) * s + b
        step = f / df if abs(df) > 0 else 0.0
        if not (math.isfinite(step) and step != 0.0):
            break  # s stays: so would the next step
        s = s - step
    return s


@numba.njit(**_OPTS)
def _quadratic_roots(beta, gamma, quad_tol):
    """:func:`track.solvers.roots._quadratic_roots`: (t1, t2, real, imag)."""
    disc = beta * beta - 4.0 * gamma
    scale = beta * beta + 4.0 * abs(gamma)
    real = disc >= -quad_tol * scale
    imag = 0.5 * math.sqrt(_nanmax(-disc, 0.0))
    if not real:
        return -0.5 * beta, -0.5 * beta, False, imag
    sq = math.sqrt(_nanmax(disc, 0.0))
    qq = -0.5 * (beta + (sq if beta >= 0 else -sq))
    return qq, (gamma / qq if qq != 0 else 0.0), True, imag


@numba.njit(**_OPTS)
def _poly(k0, k1, k2, k3, k4, w):
    return (((k0 * w + k1) * w + k2) * w + k3) * w + k4


@numba.njit(**_OPTS)
def _ferrari(k0, k1, k2, k3, k4, tol, w, real, imag):
    """Ferrari's roots of k0 w^4 + ... + k4 into w, real, imag (4,) as
    :func:`track.solvers.roots.real_quartic_roots` finds them; True where its residual check sends
    the polynomial to the companion matrix."""
    if abs(k0) < abs(k4):  # solve in u = 1 / w
        c0, c1, c2, c3, c4 = k4, k3, k2, k1, k0
        rev = True
    else:
        c0, c1, c2, c3, c4 = k0, k1, k2, k3, k4
        rev = False
    b, c, d, e = c1 / c0, c2 / c0, c3 / c0, c4 / c0
    b2 = b * b
    P = c - 3.0 * b2 / 8.0
    Q = d - b * c / 2.0 + b2 * b / 8.0
    R = e - b * d / 4.0 + b2 * c / 16.0 - 3.0 * b2 * b2 / 256.0
    m = _cubic_largest_real_root(-P / 2.0, -R, P * R / 2.0 - Q * Q / 8.0)
    s2 = _nanmax(2.0 * m - P, 0.0)
    k2_ = _nanmax(m * m - R, 0.0)
    if s2 >= k2_:
        sigma = math.sqrt(s2)
        kappa = Q / (2.0 * sigma) if sigma > 0 else 0.0
    else:
        kappa = (1.0 if Q >= 0 else -1.0) * math.sqrt(k2_)
        sigma = Q / (2.0 * kappa) if kappa != 0 else 0.0
    t1, t2, r1, i1 = _quadratic_roots(-sigma, m + kappa, tol[_QUAD])
    t3, t4, r2, i2 = _quadratic_roots(sigma, m - kappa, tol[_QUAD])
    shift = b / 4.0
    w[0], w[1], w[2], w[3] = t1 - shift, t2 - shift, t3 - shift, t4 - shift
    real[0], real[1], real[2], real[3] = r1, r1, r2, r2
    imag[0], imag[1], imag[2], imag[3] = i1, i1, i2, i2
    bad = False
    for j in range(4):
        x = w[j]
        if rev:
            mod2 = x * x + imag[j] * imag[j]
            imag[j] = imag[j] / mod2
            x = x / mod2
        if real[j]:
            # two Newton steps on the quartic as given, each kept where |f| drops (a step not
            # kept would be repeated unchanged: stop); f stays the value at x
            f = _poly(k0, k1, k2, k3, k4, x)
            for _ in range(2):
                df = ((4.0 * k0 * x + 3.0 * k1) * x + 2.0 * k2) * x + k3
                new = x - f / df
                fn = _poly(k0, k1, k2, k3, k4, new)
                if not (math.isfinite(fn) and abs(fn) < abs(f)):
                    break
                x, f = new, fn
            real[j] = math.isfinite(x)
        w[j] = x
        if real[j]:
            ax = abs(x)
            size = (((abs(k0) * ax + abs(k1)) * ax + abs(k2)) * ax + abs(k3)) * ax + abs(k4)
            if not (abs(f) <= tol[_FERRARI] * size):
                bad = True
        elif imag[j] == 0:
            bad = True
    return bad


@numba.njit(**_OPTS)
def _balance(H):
    """Balance the (4, 4) matrix H in place by powers of 2 (EISPACK's BALANC, scaling only)."""
    done = False
    while not done:
        done = True
        for i in range(4):
            c = 0.0
            r = 0.0
            for j in range(4):
                if j != i:
                    c += abs(H[j, i])
                    r += abs(H[i, j])
            if c == 0.0 or r == 0.0:
                continue
            g = r / 2.0
            f = 1.0
            s = c + r
            while c < g:
                f *= 2.0
                c *= 4.0
            g = r * 2.0
            while c >= g:
                f /= 2.0
                c /= 4.0
            if (c + r) / f < 0.95 * s:
                done = False
                for j in range(4):
                    H[i, j] /= f
                    H[j, i] *= f


@numba.njit(**_OPTS)
def _hessenberg_eigenvalues(H, wr, wi):
    """Eigenvalues (wr + i wi) of the (4, 4) upper Hessenberg matrix H (destroyed) by Francis'
    double-shift QR (EISPACK's HQR); False where it does not converge."""
    nn = 4
    n = nn - 1
    eps = 2.0 ** -52
    exshift = 0.0
    norm = 0.0
    for i in range(nn):
        for j in range(max(i - 1, 0), nn):
            norm += abs(H[i, j])
    it = 0
    total = 0
    while n >= 0:
        l = n  # noqa: E741 - EISPACK's name
        while l > 0:
            s = abs(H[l - 1, l - 1]) + abs(H[l, l])
            if s == 0.0:
                s = norm
            if abs(H[l, l - 1]) < eps * s:
                break
            l -= 1
        if l == n:  # one root
            wr[n] = H[n, n] + exshift
            wi[n] = 0.0
            n -= 1
            it = 0
        elif l == n - 1:  # two roots
            w = H[n, n - 1] * H[n - 1, n]
            p = (H[n - 1, n - 1] - H[n, n]) / 2.0
            q = p * p + w
            z = math.sqrt(abs(q))
            x = H[n, n] + exshift
            if q >= 0:
                z = p + z if p >= 0 else p - z
                wr[n - 1] = x + z
                wr[n] = x - w / z if z != 0.0 else x + z
                wi[n - 1] = 0.0
                wi[n] = 0.0
            else:
                wr[n - 1] = x + p
                wr[n] = x + p
                wi[n - 1] = z
                wi[n] = -z
            n -= 2
            it = 0
        else:
            x = H[n, n]
            y = H[n - 1, n - 1]
            w = H[n, n - 1] * H[n - 1, n]
            if it == 10:  # exceptional shifts
                exshift += x
                for i in range(n + 1):
                    H[i, i] -= x
                s = abs(H[n, n - 1]) + abs(H[n - 1, n - 2])
                x = y = 0.75 * s
                w = -0.4375 * s * s
            if it == 30:
                s = (y - x) / 2.0
                s = s * s + w
                if s > 0:
                    s = math.sqrt(s)
                    if y < x:
                        s = -s
                    s = x - w / ((y - x) / 2.0 + s)
                    for i in range(n + 1):
                        H[i, i] -= s
                    exshift += s
                    x = y = w = 0.964
            it += 1
            total += 1
            if total > 30 * max(10, nn):  # LAPACK's limit
                return False
            # two consecutive small subdiagonal elements
            m = n - 2
            while True:
                z = H[m, m]
                r = x - z
                s = y - z
                p = (r * s - w) / H[m + 1, m] + H[m, m + 1]
                q = H[m + 1, m + 1] - z - r - s
                r = H[m + 2, m + 1]
                s = abs(p) + abs(q) + abs(r)
                p /= s
                q /= s
                r /= s
                if m == l:
                    break
                if abs(H[m, m - 1]) * (abs(q) + abs(r)) < \
                        eps * (abs(p) * (abs(H[m - 1, m - 1]) + abs(z) + abs(H[m + 1, m + 1]))):
                    break
                m -= 1
            for i in range(m + 2, n + 1):
                H[i, i - 2] = 0.0
                if i > m + 2:
                    H[i, i - 3] = 0.0
            # double QR step on rows l..n, columns m..n
            for k in range(m, n):
                notlast = k != n - 1
                if k != m:
                    p = H[k, k - 1]
                    q = H[k + 1, k - 1]
                    r = H[k + 2, k - 1] if notlast else 0.0
                    x = abs(p) + abs(q) + abs(r)
                    if x == 0.0:
                        continue
                    p /= x
                    q /= x
                    r /= x
                s = math.sqrt(p * p + q * q + r * r)
                if p < 0:
                    s = -s
                if s == 0:
                    continue
                if k != m:
                    H[k, k - 1] = -s * x
                elif l != m:
                    H[k, k - 1] = -H[k, k - 1]
                p = p + s
                x = p / s
                y = q / s
                z = r / s
                q = q / p
                r = r / p
                for j in range(k, n + 1):
                    p = H[k, j] + q * H[k + 1, j]
                    if notlast:
                        p = p + r * H[k + 2, j]
                        H[k + 2, j] -= p * z
                    H[k, j] -= p * x
                    H[k + 1, j] -= p * y
                for i in range(l, min(n, k + 3) + 1):
                    p = x * H[i, k] + y * H[i, k + 1]
                    if notlast:
                        p = p + z * H[i, k + 2]
                        H[i, k + 2] -= p * r
                    H[i, k] -= p
                    H[i, k + 1] -= p * q
    return True


@numba.njit(**_OPTS)
def _companion(k0, k1, k2, k3, k4, tol, H, ev, w, real, imag):
    """:func:`track.solvers.roots._companion_roots` for one quartic (the eigenvalues by
    :func:`_hessenberg_eigenvalues` instead of LAPACK's; H (4, 4) and ev (2, 4) are scratch);
    False where they fail."""
    lead = k0 if k0 != 0 else tol[_TINY]
    H[:, :] = 0.0
    H[0, 0], H[0, 1], H[0, 2], H[0, 3] = -k1 / lead, -k2 / lead, -k3 / lead, -k4 / lead
    H[1, 0] = H[2, 1] = H[3, 2] = 1.0
    for j in range(4):
        if not math.isfinite(H[0, j]):
            return False
    _balance(H)
    wr, wi = ev[0], ev[1]
    if not _hessenberg_eigenvalues(H, wr, wi):
        return False
    # order by |imaginary part| (stable), as numpy sorts LAPACK's eigenvalues
    for j in range(4):
        w[j], imag[j] = wr[j], wi[j]
        i = j
        while i > 0 and abs(imag[i - 1]) > abs(wi[j]):
            w[i], imag[i] = w[i - 1], imag[i - 1]
            i -= 1
        w[i], imag[i] = wr[j], wi[j]
    for j in range(4):
        real[j] = abs(imag[j]) <= tol[_COMPANION_REAL] * _nanmax(math.hypot(w[j], imag[j]),
                                                                 tol[_TINY])
        imag[j] = 0.0 if real[j] else abs(imag[j])
        x = w[j]
        for _ in range(2):
            f = _poly(k0, k1, k2, k3, k4, x)
            df = ((4 * k0 * x + 3 * k1) * x + 2 * k2) * x + k3
            new = x - f / df
            fn = _poly(k0, k1, k2, k3, k4, new)
            if real[j] and math.isfinite(fn) and abs(fn) < abs(f):
                x = new
        w[j] = x
    return True


@numba.njit(**_OPTS)
def _roots(k0, k1, k2, k3, k4, tol, H, ev, w, real, imag):
    """:func:`track.solvers.roots.real_quartic_roots` for one quartic: Ferrari, or the companion
    matrix where Ferrari's residual check fails. False where the latter fails too (the row then
    takes the numpy path, which raises or decides)."""
    if _ferrari(k0, k1, k2, k3, k4, tol, w, real, imag):
        return _companion(k0, k1, k2, k3, k4, tol, H, ev, w, real, imag)
    return True


# ---------------------------------------------------------------------------------------------
# Candidates: track.solvers.gao_chen.ts1, i2_component and Grunert's quartic for one problem
# ---------------------------------------------------------------------------------------------
@numba.njit(**_OPTS)
def _ts1(p, q, r, A, B, C, tol, w, real, imag, d, ok, e, eok):
    """TS1 (:func:`track.solvers.gao_chen.ts1`) from the roots w, real, imag (4,) of its f1:
    candidates d (4, 3) with mask ok (4,), and where a root is weak the quadratics' candidates
    e (16, 3) with mask eok (16,) (column 4 * combination + root, as numpy concatenates them).
    Returns status bits: _WEAK (e is used), _CLUSTERED (the row's roots cluster: the permuted
    TS1 and Grunert join)."""
    I1 = p * p + q * q + r * r - 2 * p * q * r - 1
    small = abs(I1) < tol[_SMALL_I1]
    near_tol = tol[_NEAR_REAL_SMALL] if small else tol[_NEAR_REAL]
    m1y, m0y, n2y, n1y, n0y = _y_linear(p, q, r, A, B, C)
    m1z, m0z, n2z, n1z, n0z = _z_linear(p, q, r, A, B, C)
    status = 0
    for j in range(4):
        wj = w[j]
        x = math.sqrt(wj) if (real[j] and wj > 0) else math.nan
        x_near = math.sqrt(wj) if ((not real[j]) and imag[j] < near_tol * abs(wj) and wj > 0) \
            else math.nan
        y = _div(-((n2y * wj + n1y) * wj + n0y), 2 * x * (m1y * wj + m0y))
        z = _div(-((n2z * wj + n1z) * wj + n0z), 2 * x * (m1z * wj + m0z))
        d[j, 0], d[j, 1], d[j, 2] = x, y, z
        ok[j] = _finite3(x, y, z)
        cond = _nanmin(abs(m1y * wj + m0y) / (abs(m1y * wj) + abs(m0y)),
                       abs(m1z * wj + m0z) / (abs(m1z * wj) + abs(m0z)))
        gap = False
        if real[j]:
            for i in range(4):
                if i != j and real[i] and abs(wj - w[i]) < tol[_CLUSTER] * abs(wj):
                    gap = True
        cluster = gap or math.isfinite(x_near) or small
        if cluster and math.isfinite(wj):
            status |= _CLUSTERED
        xs = x if math.isfinite(x) else x_near
        if small and not math.isfinite(xs):  # every real part of a root there
            xs = math.sqrt(wj) if wj > 0 else math.nan
        weak = ((not (cond > tol[_ILL])) or cluster) and math.isfinite(xs)
        if weak:
            status |= _WEAK
        # y and z from the quadratics p3 and p2 of system (1)
        sy = _gsqrt((A + B) - xs * xs * (1 - r * r), tol[_SLACK])
        sz = _gsqrt((A + C) - xs * xs * (1 - q * q), tol[_SLACK])
        for k in range(4):
            ys = r * xs + sy if k < 2 else r * xs - sy
            zs = q * xs + sz if k % 2 == 0 else q * xs - sz
            col = 4 * k + j
            e[col, 0], e[col, 1], e[col, 2] = xs, ys, zs
            eok[col] = weak and _finite3(xs, ys, zs)
    if not status & _WEAK:
        status = 0  # `clustered` counts only among the rows with weak roots
    return status


@numba.njit(**_OPTS)
def _push(cand, n, x, y, z, back):
    """Append (x, y, z) permuted back (new[i] = old[back[i]]) if finite; returns the count."""
    if not _finite3(x, y, z):
        return n
    for i in range(3):
        k = back[i]
        cand[n, i] = x if k == 0 else (y if k == 1 else z)
    return n + 1


@numba.njit(**_OPTS)
def _near(tol, *vals):
    for v in vals:
        if not abs(v) < tol:
            return False
    return True


@numba.njit(**_OPTS)
def _i2_component(p, q, r, A, B, C, tol, back, cand, n):
    """:func:`track.solvers.gao_chen.i2_component` (TS2 .. TS12): appends its finite candidates
    where their conditions hold, permuted back, to cand; returns the count."""
    s_ = tol[_SLACK]
    ct = tol[_CONDITION]
    I1 = p * p + q * q + r * r - 2 * p * q * r - 1
    # TS2
    T0 = A * (p * r - q) + B * p * r
    Xs = _quadratic_in_X((r * p - q) ** 2 * 1.0, -2 * (r * p - q) * (T0 - 2 * q * B * r * r),
                         T0 ** 2, s_)
    for X in Xs:
        x = _gsqrt(X, s_)
        y = _div((p * r - q) * X - T0, 2 * r * x * (r * p - q))
        n = _push(cand, n, x, y, _div(r * y, q), back)
    # TS3: r p - q = 0, B = 0
    if _near(ct, r * p - q, B):
        T1 = A * (p * p - 1) + C * p * p
        Xs = _quadratic_in_X((p * p - 1) ** 2, -2 * (p * p - 1) * (T1 - 2 * C * q * q), T1 ** 2,
                             s_)
        for X in Xs:
            x = _gsqrt(X, s_)
            y = _div((p * p - 1) * X - T1, 2 * r * x * (p * p - 1))
            n = _push(cand, n, x, y, _div(y, p), back)
    # TS4: p q - r = 0, C = 0
    if _near(ct, p * q - r, C):
        T2 = A * (p * p - 1) + B * p * p
        Xs = _quadratic_in_X((p * p - 1) ** 2, -2 * (p * p - 1) * (T2 - 2 * p * p * q * q * B),
                             T2 ** 2, s_)
        for X in Xs:
            x = _gsqrt(X, s_)
            y = _div((p * p - 1) * X - T2, 2 * (q * p * (p * p - 1)) * x)
            n = _push(cand, n, x, y, p * y, back)
    # TS5: q = 0, r = 0
    if _near(ct, q, r):
        T3 = p * p * (2 * A + B + C) - 2 * A
        T4 = p * p * (A + C) * (A + B) - A * A
        for X in _quadratic_in_X(p * p - 1, -T3, T4, s_):
            x = _gsqrt(X, s_)
            y = _gsqrt((A + B) - X, s_)
            n = _push(cand, n, x, y, _div(A - X, p * y), back)
    # TS6: p = 0, C q^2 - B r^2 = 0
    if _near(ct, p, C * q * q - B * r * r):
        for X in _quadratic_in_X(1.0, -2 * (2 * B * r * r + A), A * A, s_):
            x = _gsqrt(X, s_)
            y = _div(X - A, 2 * r * x)
            n = _push(cand, n, x, y, _div(r * y, q), back)
    # TS7: p = q = r = 0
    if _near(ct, p, q, r):
        n = _push(cand, n, _gsqrt(A, s_), _gsqrt(B, s_), _gsqrt(C, s_), back)
    # TS8 = GS22
    C0 = C * (p * r - q) * (q ** 3 - 2 * p * q * q * r + q * r * r - q + r * p) + \
        A * r * (p * q - r) * (r * r + q * q - 2 * p * q * r)
    X = _div(-(C * p * (q - r * p) + A * r * (1 - p * p)), r * I1)
    x = _gsqrt(X, s_)
    K = _div(C0, r * I1 * (p * q - r))
    s = _gsqrt(r * r * X + K, s_)
    for y in (r * x + s, r * x - s):
        z = _div(-((p * q - r) * y + (r * r + q * q - 2 * p * q * r) * x), r * p - q)
        n = _push(cand, n, x, y, z, back)
    # TS9: r = 0, C = 0
    if _near(ct, r, C):
        den = p * p - 1 + q * q
        x = _gsqrt(_div(p * p * (B + A) - A, den), s_)
        y = _gsqrt(_div(q * q * (A + B) - B, den), s_)
        n = _push(cand, n, x, y, q * x + p * y, back)
    # TS10: r - p q = 0, C = 0
    if _near(ct, r - p * q, C):
        x = _gsqrt(_div(-A, q * q - 1), s_)
        s = _gsqrt(p * p * q * q * x * x + B + _div(q * q * A, q * q - 1), s_)
        for y in (p * q * x + s, p * q * x - s):
            n = _push(cand, n, x, y, q * x, back)
    # TS11: q - p r = 0, B = 0
    if _near(ct, q - p * r, B):
        x = _gsqrt(_div(p * p * A, p * p - q * q), s_)
        s = _gsqrt(q * q * x * x + C - _div(q * q * A, p * p - q * q), s_)
        for z in (q * x + s, q * x - s):
            n = _push(cand, n, x, _div(q * x, p), z, back)
    # TS12: p = q = 0, B = 0
    if _near(ct, p, q, B):
        x = _gsqrt(_div(-A, r * r - 1), s_)
        z = _gsqrt(_div(r * r * (A + C) - C, r * r - 1), s_)
        n = _push(cand, n, x, r * x, z, back)
    return n


@numba.njit(**_OPTS)
def _grunert(p, q, r, a2, b2, c2, w, real, cand, n, back):
    """:func:`track.solvers.grunert.grunert_distances` for one problem from the roots w, real (4,)
    of Grunert's quartic: appends its candidates; returns the count."""
    k1 = (a2 - c2) / b2
    for j in range(4):
        v = w[j]
        if not (real[j] and v > 0):
            continue
        u = ((-1 + k1) * v * v - 2 * k1 * q * v + 1 + k1) / (2 * (r - v * p))
        s1 = math.sqrt(b2 / (1 + v * v - 2 * v * q))
        n = _push(cand, n, s1, u * s1, v * s1, back)
    return n


# ---------------------------------------------------------------------------------------------
# The back end: track.solvers.finish.finish for one problem
# ---------------------------------------------------------------------------------------------
@numba.njit(**_OPTS)
def _residual(x, y, z, p, q, r, a2, b2, c2):
    """System (1)'s residuals, as :func:`track.solvers.problem.law_of_cosines_residual`."""
    return (y * y + z * z - 2 * y * z * p - a2,
            z * z + x * x - 2 * z * x * q - b2,
            x * x + y * y - 2 * x * y * r - c2)


@numba.njit(**_OPTS)
def _refine(x, y, z, p, q, r, a2, b2, c2, steps, roundoff, backtrack):
    """:func:`track.solvers.refine.refine_distances` for one candidate."""
    F0_, F1_, F2_ = _residual(x, y, z, p, q, r, a2, b2, c2)
    for _ in range(steps):
        F0 = _absmax3(F0_, F1_, F2_)
        if not F0 > roundoff * (x ** 2 + y ** 2 + z ** 2):
            break
        j01, j02 = y - z * p, z - y * p
        j10, j12 = x - z * q, z - x * q
        j20, j21 = x - y * r, y - x * r
        det = j01 * j12 * j20 + j02 * j10 * j21
        f0, f1, f2 = 0.5 * F0_, 0.5 * F1_, 0.5 * F2_
        dx = (-f0 * j12 * j21 + j01 * j12 * f2 + j02 * f1 * j21) / det
        dy = (f0 * j12 * j20 + j02 * (j10 * f2 - f1 * j20)) / det
        dz = (-j01 * (j10 * f2 - f1 * j20) + f0 * j10 * j21) / det
        taken = False
        for alpha in backtrack:
            nx, ny, nz = x - alpha * dx, y - alpha * dy, z - alpha * dz
            G0, G1, G2 = _residual(nx, ny, nz, p, q, r, a2, b2, c2)
            if _absmax3(G0, G1, G2) < F0:
                x, y, z, F0_, F1_, F2_ = nx, ny, nz, G0, G1, G2
                taken = True
                break
        if not taken:  # the next step would start from the same point and fail the same way
            break
    return x, y, z


@numba.njit(**_OPTS)
def _precise_parameters(b, P, scale, pp):
    """:func:`track.solvers.refine.precise_parameters` for one problem, into pp (12,)."""
    k = 0
    for i, j in ((1, 2), (2, 0), (0, 1)):
        pp[k], pp[k + 1] = _dd_cosine(b[i, 0], b[i, 1], b[i, 2], b[j, 0], b[j, 1], b[j, 2])
        k += 2
    for i, j in ((1, 2), (2, 0), (0, 1)):
        pp[k], pp[k + 1] = _dd_squared_distance(P[i, 0], P[i, 1], P[i, 2], P[j, 0], P[j, 1],
                                                P[j, 2], scale)
        k += 2


@numba.njit(**_OPTS)
def _polish(x, y, z, pp, steps, tol, backtrack):
    """:func:`track.solvers.refine.polish_distances` for one candidate: (x, y, z, converged)."""
    F0, F1, F2 = _dd_residual(x, y, z, pp[0], pp[1], pp[2], pp[3], pp[4], pp[5], pp[6], pp[7],
                              pp[8], pp[9], pp[10], pp[11])
    for _ in range(steps):
        j01, j02, j10, j12, j20, j21, det = _half_jacobian(x, y, z, pp[0], pp[2], pp[4])
        dx, dy, dz = _newton_correction(j01, j02, j10, j12, j20, j21, det, F0, F1, F2)
        ns = _absmax3(dx, dy, dz)
        if ns <= tol * _absmax3(x, y, z):
            return x, y, z, True
        taken = False
        for alpha in backtrack:
            nx, ny, nz = x - alpha * dx, y - alpha * dy, z - alpha * dz
            G0, G1, G2 = _dd_residual(nx, ny, nz, pp[0], pp[1], pp[2], pp[3], pp[4], pp[5],
                                      pp[6], pp[7], pp[8], pp[9], pp[10], pp[11])
            ex, ey, ez = _newton_correction(j01, j02, j10, j12, j20, j21, det, G0, G1, G2)
            if _absmax3(ex, ey, ez) <= (1 - alpha / 4) * ns:
                x, y, z, F0, F1, F2 = nx, ny, nz, G0, G1, G2
                taken = True
                break
        if not taken:
            break
    return x, y, z, False


@numba.njit(**_OPTS)
def _unit(u0, u1, u2):
    n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    return u0 / n, u1 / n, u2 / n


@numba.njit(**_OPTS)
def _cross(u0, u1, u2, v0, v1, v2):
    return u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0


@numba.njit(**_OPTS)
def _frame(X, Y, Z):
    """Orthonormal frame of a triangle (rows X, Y, Z of 3 values each): columns e1, e2, e3 as
    in :func:`track.solvers.solutions.poses_from_distances`; returns them as 9 values."""
    e10, e11, e12 = _unit(Y[0] - X[0], Y[1] - X[1], Y[2] - X[2])
    c0, c1, c2 = _cross(e10, e11, e12, Z[0] - X[0], Z[1] - X[1], Z[2] - X[2])
    e30, e31, e32 = _unit(c0, c1, c2)
    e20, e21, e22 = _cross(e30, e31, e32, e10, e11, e12)
    return e10, e11, e12, e20, e21, e22, e30, e31, e32


@numba.njit(**_OPTS)
def _pose_error(d0, d1, d2, b, P, Fw, R, C):
    """Pose (R (3, 3), C (3,) written) from world-unit distances along the bearings b (3, 3),
    control points P (3, 3) with frame Fw; returns the largest bearing error (radians), as
    :func:`track.solvers.solutions.poses_from_distances` and
    :func:`track.solvers.solutions.bearing_errors`."""
    X0 = (d0 * b[0, 0], d0 * b[0, 1], d0 * b[0, 2])
    X1 = (d1 * b[1, 0], d1 * b[1, 1], d1 * b[1, 2])
    X2 = (d2 * b[2, 0], d2 * b[2, 1], d2 * b[2, 2])
    Fc = _frame(X0, X1, X2)
    for i in range(3):
        for j in range(3):  # R = Fw Fc^T
            R[i, j] = Fw[i] * Fc[j] + Fw[3 + i] * Fc[3 + j] + Fw[6 + i] * Fc[6 + j]
    for i in range(3):
        C[i] = P[0, i] - (R[i, 0] * X0[0] + R[i, 1] * X0[1] + R[i, 2] * X0[2])
    err = -math.inf
    for m in range(3):
        g0, g1, g2 = P[m, 0] - C[0], P[m, 1] - C[1], P[m, 2] - C[2]
        v0, v1, v2 = _unit(R[0, 0] * g0 + R[1, 0] * g1 + R[2, 0] * g2,
                           R[0, 1] * g0 + R[1, 1] * g1 + R[2, 1] * g2,
                           R[0, 2] * g0 + R[1, 2] * g1 + R[2, 2] * g2)
        c0, c1, c2 = _cross(v0, v1, v2, b[m, 0], b[m, 1], b[m, 2])
        sin = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        cos = v0 * b[m, 0] + v1 * b[m, 1] + v2 * b[m, 2]
        # atan2(sin, cos); below 1e-8 rad it is sin / cos to within an ulp or two (the next
        # term is 3e-17 of it), and costs a division instead of a libm call
        ang = sin / cos if (cos > 0 and sin < 1e-8 * cos) else math.atan2(sin, cos)
        err = _nanmax(err, ang)
    return err


@numba.njit(**_OPTS)
def _finish(cand, n, wide, prm, b, P, refine, tol, steps, backtrack, work, Rb, Cb, order,
            flags, pp, oR, oC, oD, oV, oDR, oE):
    """:func:`track.solvers.finish.finish` for one problem's n finite candidates cand (n, 3)
    (normalised units, numpy's column order); ``wide``: numpy finishes the row with more than
    MAX_SOLUTIONS columns (then PREFILTER applies). Writes the padded outputs."""
    p, q, r, a2, b2, c2, scale = prm
    Fw = _frame(P[0], P[1], P[2])
    have_pp = False
    m = 0
    for k in range(n):
        x, y, z = cand[k, 0], cand[k, 1], cand[k, 2]
        if wide:
            F0, F1, F2 = _residual(x, y, z, p, q, r, a2, b2, c2)
            if not _absmax3(F0, F1, F2) < tol[_PREFILTER] * (x * x + y * y + z * z):
                continue
        precise = False
        if refine:
            x, y, z = _refine(x, y, z, p, q, r, a2, b2, c2, steps[0], tol[_ROUNDOFF],
                              backtrack)
            F0, F1, F2 = _residual(x, y, z, p, q, r, a2, b2, c2)
            F = _absmax3(F0, F1, F2)
            if F > tol[_SLOW_LO] and F < tol[_SLOW_HI]:
                x, y, z = _refine(x, y, z, p, q, r, a2, b2, c2, steps[1], tol[_ROUNDOFF],
                                  backtrack)
                F0, F1, F2 = _residual(x, y, z, p, q, r, a2, b2, c2)
                F = _absmax3(F0, F1, F2)
            if F < tol[_SLOW_HI] and _singularity(x, y, z, p, q, r) <= tol[_NEAR_SINGULAR]:
                if not have_pp:
                    _precise_parameters(b, P, scale, pp)
                    have_pp = True
                x, y, z, precise = _polish(x, y, z, pp, steps[2], tol[_POLISH_TOL], backtrack)
        if not (_finite3(x, y, z) and x > 0 and y > 0 and z > 0):  # reality conditions (2)
            continue
        err = _pose_error(x * scale, y * scale, z * scale, b, P, Fw, Rb[m], Cb[m])
        if not (math.isfinite(err) and err <= tol[_ACCEPT]):
            continue
        work[m, 0], work[m, 1], work[m, 2], work[m, 3] = x, y, z, err
        work[m, 4] = 1.0 if precise else 0.0
        # stable insertion by error
        i = m
        while i > 0 and work[order[i - 1], 3] > err:
            order[i] = order[i - 1]
            i -= 1
        order[i] = m
        m += 1
    # deduplicate in order of error: flags bit 1 = repeats a better one, bit 2 = double root
    # (track.solvers.finish._copies)
    live = 0
    for jj in range(m):
        j = order[jj]
        flags[j] = 0
        for ii in range(jj):
            i = order[ii]
            if flags[i] & 1:
                continue
            diff = _absmax3(work[i, 0] - work[j, 0], work[i, 1] - work[j, 1],
                            work[i, 2] - work[j, 2])
            if diff <= tol[_DEDUP]:
                size = _nanmax(_absmax3(work[i, 0], work[i, 1], work[i, 2]),
                               _absmax3(work[j, 0], work[j, 1], work[j, 2]))
                if not (work[i, 4] != 0 and work[j, 4] != 0) or \
                        diff <= tol[_PRECISE_DEDUP] * size:
                    flags[j] |= 1
                else:
                    flags[j] |= 2
                flags[i] |= 2
        if not flags[j] & 1:
            live += 1
    # more than MAX_SOLUTIONS left: merge pairs as track.solvers.finish.finish (_closest_pair)
    while live > oV.shape[0]:
        stalled = False
        for ii in range(m):
            i = order[ii]
            if not flags[i] & 1 and work[i, 4] == 0:
                stalled = True
        best = math.inf
        a = bb = -1
        for ii in range(m):
            i = order[ii]
            if flags[i] & 1:
                continue
            for kk in range(ii + 1, m):
                k = order[kk]
                if flags[k] & 1 or (stalled and work[i, 4] != 0 and work[k, 4] != 0):
                    continue
                d = _absmax3(work[i, 0] - work[k, 0], work[i, 1] - work[k, 1],
                             work[i, 2] - work[k, 2])
                if d < best or a < 0:
                    best, a, bb = d, i, k
        if work[bb, 4] != 0 and work[a, 4] == 0:
            a, bb = bb, a
        flags[bb] |= 1
        flags[a] |= 2
        live -= 1
    slot = 0
    for jj in range(m):
        j = order[jj]
        if flags[j] & 1 or slot >= oV.shape[0]:
            continue
        for i in range(3):
            for k in range(3):
                oR[slot, i, k] = Rb[j, i, k]
            oC[slot, i] = Cb[j, i]
            oD[slot, i] = work[j, i] * scale
        oV[slot] = True
        oDR[slot] = (flags[j] & 2) != 0
        oE[slot] = work[j, 3]
        slot += 1
    for s in range(slot, oV.shape[0]):
        for i in range(3):
            for k in range(3):
                oR[s, i, k] = math.nan
            oC[s, i] = math.nan
            oD[s, i] = math.nan
        oV[s] = False
        oDR[s] = False
        oE[s] = math.nan


# ---------------------------------------------------------------------------------------------
# One problem, a range of problems, and the drivers
# ---------------------------------------------------------------------------------------------
@numba.njit(inline="always", **_OPTS)
def _solve_row(i, bearings, points, refine, tol, perms, steps, backtrack, s, R, C, D, V, DR,
               E):
    """Problem i of bearings and points (N, 3, 3); s: scratch arrays. Returns True where the
    problem needs the full (numpy) path; otherwise writes row i of the outputs R, C, D, V, DR,
    E (views are taken here, without reference counting)."""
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
    I2 = C * q * (r * p - q) + B * r * (r - p * q)
    I3 = C * p * (r * q - p) + A * r * (r - p * q)
    I4 = B * p * (r * q - p) + A * q * (q - r * p)
    deg = (abs(I2) < tol[_DEGENERATE], abs(I3) < tol[_DEGENERATE], abs(I4) < tol[_DEGENERATE])
    # Candidates in numpy's column order: TS1 and its quadratics; where f1's roots cluster,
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
            k0, k1, k2, k3, k4 = _f1(*args)
        else:
            k0, k1, k2, k3, k4 = _grunert_quartic(p, q, r, a2, b2, c2)
        if not _roots(k0, k1, k2, k3, k4, tol, H, ev, w, real, imag):
            return True
        if t == 3:
            n = _grunert(p, q, r, a2, b2, c2, w, real, cand, n, perms[0, 6:])
            break
        st = _ts1(*args, tol, w, real, imag, d, ok, e, eok)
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
            n = _i2_component(par[pp[0]], par[pp[1]], par[pp[2]], par[pp[3]], par[pp[4]],
                              par[pp[5]], tol, pp[6:], cand, n)
    wide = weak or deg[0] or deg[1] or deg[2]
    _finish(cand, n, wide, prm, b, P, refine, tol, steps, backtrack, work, Rb, Cb, order,
            flags, dd, oR, oC, oD, oV, oDR, oE)
    return False


@numba.njit(cache=True, **_OPTS)
def _kernel(lo, hi, B, P, refine, tol, perms, steps, backtrack, s, R, C, D, V, DR, E, full):
    """Problems lo .. hi - 1 with the scratch arrays s of one task (see _scratch)."""
    for i in range(lo, hi):
        full[i] = _solve_row(i, B, P, refine, tol, perms, steps, backtrack, s, R, C, D, V, DR, E)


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


def solve_batch(bearings, points, refine: bool = True):
    """Run the kernel on N problems.

    Parameters
    ----------
    bearings : (N, 3, 3) unit bearings (rows towards P1, P2, P3), checked.
    points : (N, 3, 3) control points (rows), checked.
    refine : as :func:`track.solvers.solve_p3p`.

    Returns
    -------
    solutions : :class:`track.solvers.BatchSolutions` with (N, 4, ...) arrays; rows marked in
        ``full`` hold nothing meaningful.
    full : (N,) bool, rows the kernel leaves to the numpy path (see the module docstring).
    """
    # one compiled signature: C-contiguous, writeable float64 (a read-only input, such as the
    # broadcast points of a batch of one, would otherwise compile a second kernel)
    bearings = np.require(bearings, np.float64, ("C", "W"))
    points = np.require(points, np.float64, ("C", "W"))
    n = len(bearings)
    k = _sol.MAX_SOLUTIONS
    R = np.empty((n, k, 3, 3))
    C = np.empty((n, k, 3))
    D = np.empty((n, k, 3))
    V = np.empty((n, k), bool)
    DR = np.empty((n, k), bool)
    E = np.empty((n, k))
    full = np.empty(n, bool)
    _run(n, (bearings, points, bool(refine), _tolerances(), _permutations(),
             np.array([_rf.REFINE_STEPS, _rf.SLOW_STEPS, _rf.POLISH_STEPS], np.int64),
             np.array(_rf.BACKTRACK, np.float64)), (R, C, D, V, DR, E, full))
    return _sol.BatchSolutions(R, C, D, V, DR, E), full
