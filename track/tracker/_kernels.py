"""The filter's measurement compiled with numba: the cosines c(p), their Jacobian's factors and
the MAP cost, row by row, for :mod:`track.tracker.update`.

There is one source of the formulas: :func:`track.cosines.distances`, :func:`track.cosines.cosines`
and :func:`track.cosines.jacobian` are compiled here as they are written (their ``_ops`` helpers
get compiled overloads), so a row computes the same IEEE operations, in the same order, as the
numpy expressions over a batch did, and gives the same bits. The control-point constants travel
as :data:`Constants`, a named tuple of :class:`track.cylinder.CanonicalPoints`'s fields.

Compilation is lazy and cached on disk (``cache=True``, in ``track/tracker/__pycache__``); numba
keys that cache on this file alone, so on import :func:`drop_stale_cache` deletes it when any of
:data:`COMPILED_SOURCES` changed.
"""

from __future__ import annotations

import dataclasses
import math
from collections import namedtuple
from pathlib import Path

import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic, overload

from .. import _numba_cache, _ops
from .. import cosines as _cos
from ..cylinder import CanonicalPoints

#: Source files whose functions the kernels compile in, relative to track/.
COMPILED_SOURCES = ("tracker/_kernels.py", "cosines.py", "_ops.py")


def drop_stale_cache(source_dir: Path, cache_dir: Path) -> bool:
    """Drop this module's numba cache in ``cache_dir`` when any of COMPILED_SOURCES under
    ``source_dir`` changed (:func:`track._numba_cache.drop_stale_cache`)."""
    return _numba_cache.drop_stale_cache("_kernels", COMPILED_SOURCES, source_dir, cache_dir)


drop_stale_cache(Path(__file__).parent.parent, Path(__file__).parent / "__pycache__")

_OPTS = dict(cache=True, nogil=True, error_model="numpy")

#: :class:`track.cylinder.CanonicalPoints`'s fields as a named tuple numba can read.
Constants = namedtuple("Constants", [f.name for f in dataclasses.fields(CanonicalPoints)])


def constants(k: CanonicalPoints) -> Constants:
    """The kernels' form of the canonical constants ``k``."""
    return Constants(*(float(getattr(k, f)) for f in Constants._fields))


@overload(_ops.sqrt, jit_options=dict(error_model="numpy"))
def _sqrt(v):
    return lambda v: math.sqrt(v)


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (llvm.fma.f64)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        f64 = ir.DoubleType()
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(f64, [f64] * 3),
                                            "llvm.fma.f64")
        return builder.call(fn, args)
    return sig, codegen


_distances = numba.njit(inline="always", error_model="numpy")(_cos.distances)
_cosines = numba.njit(inline="always", error_model="numpy")(_cos.cosines)
_jacobian = numba.njit(inline="always", error_model="numpy")(_cos.jacobian)


@numba.njit(**_OPTS)
def cosines_rows(p, k, c):
    """c(p) into c (M, 3) for canonical positions p (M, 3)."""
    for m in range(p.shape[0]):
        r1, r2, r3 = _distances(p[m, 0], p[m, 1], p[m, 2], k)
        c[m, 0], c[m, 1], c[m, 2] = _cosines(r1, r2, r3, k)


def as_rows(p):
    """p (..., 3) as a C-contiguous float (M, 3) array."""
    return np.ascontiguousarray(p, dtype=float).reshape(-1, 3)


@numba.njit(inline="always", error_model="numpy")
def _cost_row(q0, q1, q2, k, c_meas, W, p_prior, Pinv, m):
    """Row m's MAP cost at (q0, q1, q2): each quadratic form summed over (i, j) in row-major
    order, as numpy's einsum does."""
    r1, r2, r3 = _distances(q0, q1, q2, k)
    c1, c2, c3 = _cosines(r1, r2, r3, k)
    e = (c_meas[m, 0] - c1, c_meas[m, 1] - c2, c_meas[m, 2] - c3)
    d = (q0 - p_prior[m, 0], q1 - p_prior[m, 1], q2 - p_prior[m, 2])
    a = 0.0
    b = 0.0
    for i in range(3):
        for j in range(3):
            a += e[i] * W[m, i, j] * e[j]
    for i in range(3):
        for j in range(3):
            b += d[i] * Pinv[m, i, j] * d[j]
    return a + b


@numba.njit(**_OPTS)
def map_cost_rows(q, k, c_meas, W, p_prior, Pinv, f):
    """The MAP cost |c^ - c(q)|^2_W + |q - p^-|^2_Pinv into f (M,), for canonical positions q,
    measured cosines c^ and prior positions p^- (M, 3), weights W and Pinv (M, 3, 3)."""
    for m in range(q.shape[0]):
        f[m] = _cost_row(q[m, 0], q[m, 1], q[m, 2], k, c_meas, W, p_prior, Pinv, m)


@numba.njit(inline="always", error_model="numpy")
def _matmul3(A, B, out):
    """out = A B for 3 x 3 arrays, each entry fma(a2, b2, fma(a1, b1, a0 b0)): the order of
    OpenBLAS's small dgemm, which numpy's matmul calls."""
    for i in range(3):
        for j in range(3):
            out[i, j] = _fma(A[i, 2], B[2, j], _fma(A[i, 1], B[1, j], A[i, 0] * B[0, j]))


@numba.njit(inline="always", error_model="numpy")
def _matmul3_at(A, B, out):
    """out = A^T B for 3 x 3 arrays, in :func:`_matmul3`'s order."""
    for i in range(3):
        for j in range(3):
            out[i, j] = _fma(A[2, i], B[2, j], _fma(A[1, i], B[1, j], A[0, i] * B[0, j]))


@numba.njit(inline="always", error_model="numpy")
def _matvec3(A, x0, x1, x2, i):
    """(A x)_i summed as numpy's einsum does for three terms: (a0 x0 + a2 x2) + a1 x1."""
    return (A[i, 0] * x0 + A[i, 2] * x2) + A[i, 1] * x1


@numba.njit(inline="always", error_model="numpy")
def _np_maximum(a, b):
    return a if (a >= b or a != a) else b


@numba.njit(inline="always", error_model="numpy")
def _np_minimum(a, b):
    return a if (a <= b or a != a) else b


#: LAPACK's safe minimum (dlamch('S')): a pivot below it is divided by, not inverted.
_SFMIN = np.finfo(np.float64).tiny


@numba.njit(inline="always", error_model="numpy")
def _solve2(A, b0, b1):
    """A x = b for a 2 x 2 A: LU with partial pivoting in the operations and order of
    OpenBLAS's dgesv, which numpy's solve calls (scaled by the pivot's reciprocal, the update
    and substitutions unfused). Returns (x0, x1); a pivot that is zero or below LAPACK's safe
    minimum goes to LAPACK itself."""
    a00, a01, a10, a11, c0, c1 = A[0, 0], A[0, 1], A[1, 0], A[1, 1], b0, b1
    if abs(a10) > abs(a00):
        a00, a01, a10, a11, c0, c1 = a10, a11, a00, a01, b1, b0
    l10 = a10 * (1.0 / a00)
    u11 = a11 - l10 * a01
    if not (abs(a00) >= _SFMIN and abs(u11) >= _SFMIN):
        x = np.linalg.solve(A, np.array([b0, b1]))
        return x[0], x[1]
    x1 = (c1 - l10 * c0) / u11
    return (c0 - a01 * x1) / a00, x1


@numba.njit(inline="always", error_model="numpy")
def _lu3(A):
    """LU with partial pivoting of a 3 x 3 A in the order of OpenBLAS's dgetrf (see
    :func:`_solve3`): ((u00, u01, u02, u11, u12, u22, l10, l20, l21), (p0, p1, p2), swaps),
    row p_i of A being row i of P A, and swaps the number of row exchanges."""
    a00, a01, a02 = A[0, 0], A[0, 1], A[0, 2]
    a10, a11, a12 = A[1, 0], A[1, 1], A[1, 2]
    a20, a21, a22 = A[2, 0], A[2, 1], A[2, 2]
    p0, p1, p2, swaps = 0, 1, 2, 0
    if abs(a10) > abs(a00) and abs(a10) >= abs(a20):
        a00, a01, a02, a10, a11, a12 = a10, a11, a12, a00, a01, a02
        p0, p1, swaps = 1, 0, 1
    elif abs(a20) > abs(a00) and abs(a20) > abs(a10):
        a00, a01, a02, a20, a21, a22 = a20, a21, a22, a00, a01, a02
        p0, p2, swaps = 2, 0, 1
    r = 1.0 / a00
    l10, l20 = a10 * r, a20 * r
    a11 = a11 - l10 * a01
    a21 = a21 - l20 * a01
    if abs(a21) > abs(a11):
        l10, a11, a12, l20, a21, a22 = l20, a21, a22, l10, a11, a12
        p1, p2, swaps = p2, p1, swaps + 1
    u12 = a12 - l10 * a02
    l21 = a21 * (1.0 / a11)
    u22 = a22 - (l20 * a02 + l21 * u12)
    return (a00, a01, a02, a11, u12, u22, l10, l20, l21), (p0, p1, p2), swaps


@numba.njit(inline="always", error_model="numpy")
def _solve3(A, b, x):
    """A x = b for a 3 x 3 A into x (3,), as numpy's solve computes it (OpenBLAS's dgesv with
    one right-hand side: :func:`_lu3`, then the substitutions unfused, dividing by the
    pivots); a pivot that is zero or below LAPACK's safe minimum goes to LAPACK."""
    (u00, u01, u02, u11, u12, u22, l10, l20, l21), (p0, p1, p2), _ = _lu3(A)
    if not (abs(u00) >= _SFMIN and abs(u11) >= _SFMIN and abs(u22) >= _SFMIN):
        x[:] = np.linalg.solve(A, b)
        return
    b0, b1, b2 = b[p0], b[p1], b[p2]
    y1 = b1 - l10 * b0
    y2 = (b2 - l20 * b0) - l21 * y1
    x2 = y2 / u22
    x1 = (y1 - u12 * x2) / u11
    x[0], x[1], x[2] = ((b0 - u02 * x2) - u01 * x1) / u00, x1, x2


@numba.njit(inline="always", error_model="numpy")
def _measurement_row(x, y, z, k, c, J, G, H):
    """c(p) into c (3,), J = dc/dr into J (3, 3; zero diagonal), the rows g_j = (p - P_j) / r_j
    into G (3, 3) and H = J G into H (3, 3), at the canonical position (x, y, z)."""
    r1, r2, r3 = _distances(x, y, z, k)
    c[0], c[1], c[2] = _cosines(r1, r2, r3, k)
    a12, a13, a21, a23, a31, a32 = _jacobian(r1, r2, r3, k)
    J[0, 0], J[0, 1], J[0, 2] = 0.0, a12, a13
    J[1, 0], J[1, 1], J[1, 2] = a21, 0.0, a23
    J[2, 0], J[2, 1], J[2, 2] = a31, a32, 0.0
    G[0, 0], G[0, 1], G[0, 2] = (x - k.x1) / r1, (y - k.y1) / r1, z / r1
    G[1, 0], G[1, 1], G[1, 2] = (x - k.x2) / r2, (y - k.y2) / r2, z / r2
    G[2, 0], G[2, 1], G[2, 2] = (x - k.x3) / r3, (y - k.y3) / r3, z / r3
    _matmul3(J, G, H)


@numba.njit(**_OPTS)
def cosines_jacobian_rows(p, k, c, H):
    """c(p) into c (M, 3) and H = dc/dp into H (M, 3, 3) at canonical positions p (M, 3)."""
    J, G = np.empty((3, 3)), np.empty((3, 3))
    for m in range(p.shape[0]):
        _measurement_row(p[m, 0], p[m, 1], p[m, 2], k, c[m], J, G, H[m])


@numba.njit(**_OPTS)
def map_position_rows(p, p_prior, Pinv, c_meas, W, k, iterations, f):
    """Gauss-Newton with step halving for min_p |c^ - c(p)|^2_W + |p - p^-|^2_Pinv
    (:func:`track.tracker.update.map_position`), in place: p (M, 3) from the start positions to
    the MAP positions, f (M,) their cost. Each step is at most 0.25 R and halved up to four
    times until the cost does not rise; the iterations stop when every row's step is below
    1e-12."""
    M = p.shape[0]
    for m in range(M):
        f[m] = _cost_row(p[m, 0], p[m, 1], p[m, 2], k, c_meas, W, p_prior, Pinv, m)
    c, J, G, H = np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    HtW, A, HtWH, g = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    step = np.empty(3)
    for _ in range(iterations):
        converged = True
        for m in range(M):
            x, y, z = p[m, 0], p[m, 1], p[m, 2]
            _measurement_row(x, y, z, k, c, J, G, H)
            r0, r1, r2 = c_meas[m, 0] - c[0], c_meas[m, 1] - c[1], c_meas[m, 2] - c[2]
            _matmul3_at(H, W[m], HtW)
            _matmul3(HtW, H, HtWH)
            for i in range(3):
                for j in range(3):
                    A[i, j] = HtWH[i, j] + Pinv[m, i, j]
            d0, d1, d2 = x - p_prior[m, 0], y - p_prior[m, 1], z - p_prior[m, 2]
            for i in range(3):
                g[i] = _matvec3(HtW, r0, r1, r2, i) - _matvec3(Pinv[m], d0, d1, d2, i)
            _solve3(A, g, step)
            n = math.sqrt((step[0] * step[0] + step[1] * step[1]) + step[2] * step[2])
            scale = _np_minimum(1.0, 0.25 / _np_maximum(n, 1e-300))   # at most 0.25 R
            s0, s1, s2 = step[0] * scale, step[1] * scale, step[2] * scale
            t = 1.0
            for _halve in range(4):
                q0, q1, q2 = x + t * s0, y + t * s1, z + t * s2
                fq = _cost_row(q0, q1, q2, k, c_meas, W, p_prior, Pinv, m)
                if fq <= f[m]:
                    break
                t = 0.5 * t
            if fq <= f[m]:
                p[m, 0], p[m, 1], p[m, 2] = q0, q1, q2
                f[m] = fq
            if not n < 1e-12:
                converged = False
        if converged:
            break


@numba.njit(**_OPTS)
def profile_rows(p_hat, u, E, alpha, p_prior, Pinv, c_meas, W, k, sweeps, q, f):
    """The cost along the weak direction (:func:`track.tracker.update.profile_along_weak`):
    for each row m and offset alpha (M, G) the point q = p_hat + alpha u (M, G, 3) moved by
    ``sweeps`` Gauss-Newton steps within the plane of E's rows (M, 2, 3), then its MAP cost
    into f (M, G). p_hat, u, p_prior, c_meas (M, 3); Pinv, W (M, 3, 3)."""
    c, J, G, H = np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    HtW, HtWH, A = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    EA, A2, g, g2 = np.empty((2, 3)), np.empty((2, 2)), np.empty(3), np.empty(2)
    for m in range(p_hat.shape[0]):
        Wm, Pm, Em = W[m], Pinv[m], E[m]
        for gi in range(alpha.shape[1]):
            a = alpha[m, gi]
            x = p_hat[m, 0] + a * u[m, 0]
            y = p_hat[m, 1] + a * u[m, 1]
            z = p_hat[m, 2] + a * u[m, 2]
            for _ in range(sweeps):
                _measurement_row(x, y, z, k, c, J, G, H)
                r0, r1, r2 = c_meas[m, 0] - c[0], c_meas[m, 1] - c[1], c_meas[m, 2] - c[2]
                _matmul3_at(H, Wm, HtW)
                _matmul3(HtW, H, HtWH)
                for i in range(3):
                    for j in range(3):
                        A[i, j] = HtWH[i, j] + Pm[i, j]
                d0, d1, d2 = x - p_prior[m, 0], y - p_prior[m, 1], z - p_prior[m, 2]
                for i in range(3):
                    g[i] = _matvec3(HtW, r0, r1, r2, i) - _matvec3(Pm, d0, d1, d2, i)
                for i in range(2):  # E A E^T and E g
                    for j in range(3):
                        EA[i, j] = _fma(Em[i, 2], A[2, j], _fma(Em[i, 1], A[1, j],
                                                                Em[i, 0] * A[0, j]))
                for i in range(2):
                    for j in range(2):
                        A2[i, j] = _fma(EA[i, 2], Em[j, 2], _fma(EA[i, 1], Em[j, 1],
                                                                 EA[i, 0] * Em[j, 0]))
                    g2[i] = _matvec3(Em, g[0], g[1], g[2], i)
                beta0, beta1 = _solve2(A2, g2[0], g2[1])
                x = x + (Em[0, 0] * beta0 + Em[1, 0] * beta1)
                y = y + (Em[0, 1] * beta0 + Em[1, 1] * beta1)
                z = z + (Em[0, 2] * beta0 + Em[1, 2] * beta1)
            q[m, gi, 0], q[m, gi, 1], q[m, gi, 2] = x, y, z
            f[m, gi] = _cost_row(x, y, z, k, c_meas, W, p_prior, Pinv, m)


@numba.njit(error_model="numpy")
def _inv3(A, out):
    """out = A^-1 for a 3 x 3 A as numpy's inv computes it (dgesv with the identity: the
    forward substitution fused, the back substitution by the pivots' reciprocals); returns
    U's diagonal. A pivot that is zero or below LAPACK's safe minimum goes to LAPACK itself
    (the diagonal then comes back as NaN)."""
    (u00, u01, u02, u11, u12, u22, l10, l20, l21), (p0, p1, p2), _ = _lu3(A)
    if not (abs(u00) >= _SFMIN and abs(u11) >= _SFMIN and abs(u22) >= _SFMIN):
        out[:, :] = np.linalg.solve(A, np.eye(3))   # numpy's inv is dgesv with the identity
        return math.nan, math.nan, math.nan
    i00, i11, i22 = 1.0 / u00, 1.0 / u11, 1.0 / u22
    for j in range(3):
        b0 = 1.0 if p0 == j else 0.0
        b1 = 1.0 if p1 == j else 0.0
        b2 = 1.0 if p2 == j else 0.0
        y1 = _fma(-l10, b0, b1)
        y2 = _fma(-l21, y1, _fma(-l20, b0, b2))
        x2 = y2 * i22
        x1 = (y1 - u12 * x2) * i11
        out[0, j], out[1, j], out[2, j] = ((b0 - u02 * x2) - u01 * x1) * i00, x1, x2
    return u00, u11, u22


@numba.njit(error_model="numpy")
def _inv3_slogdet(A, out):
    """out = A^-1 (:func:`_inv3`), and log |det A| summed as numpy's slogdet sums it."""
    u00, u11, u22 = _inv3(A, out)
    if u00 != u00:
        return np.linalg.slogdet(A)[1]
    logdet = 0.0
    logdet += math.log(abs(u00))
    logdet += math.log(abs(u11))
    logdet += math.log(abs(u22))
    return logdet


@numba.njit(**_OPTS)
def inv_rows(A, out):
    """out = A^-1 for each of the (M, 3, 3) matrices A, as numpy's inv computes it."""
    for m in range(A.shape[0]):
        _inv3(A[m], out[m])


@numba.njit(inline="always", error_model="numpy")
def _matmul(A, B, out):
    """out = A B, each entry the fma chain over k in order (OpenBLAS's small dgemm)."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s = A[i, 0] * B[0, j]
            for k in range(1, A.shape[1]):
                s = _fma(A[i, k], B[k, j], s)
            out[i, j] = s


@numba.njit(**_OPTS)
def update_rows(p_hat, f, prior_m, prior_P, c_meas, S_c, k, mean, P, loglik, Hp):
    """The Kalman update linearised at the MAP positions
    (:func:`track.tracker.update.update_moments`): for each row the posterior mean (M, 6)
    with the MAP p_hat (M, 3) as its position, the covariance (M, 6, 6) in Joseph form, the
    log evidence -f/2 - log det S / 2 (M,) and H = dc/dp (M, 3, 3) at p_hat."""
    c, J, G = np.empty(3), np.empty((3, 3)), np.empty((3, 3))
    He, HeT, HpT = np.zeros((3, 6)), np.zeros((6, 3)), np.empty((3, 3))
    T1, S, Sinv = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    T2, K, KT, T5 = np.empty((6, 3)), np.empty((6, 3)), np.empty((3, 6)), np.empty((6, 3))
    IKH, IKHT, T3 = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
    T4, T6, Q = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
    for m in range(p_hat.shape[0]):
        H = Hp[m]
        _measurement_row(p_hat[m, 0], p_hat[m, 1], p_hat[m, 2], k, c, J, G, H)
        Pm = prior_P[m]
        for i in range(3):
            for j in range(3):
                He[i, j] = H[i, j]
                HeT[j, i] = H[i, j]
                HpT[j, i] = H[i, j]
        _matmul(H, Pm[:3, :3], T1)
        _matmul(T1, HpT, S)
        for i in range(3):
            for j in range(3):
                S[i, j] = S[i, j] + S_c[m, i, j]
        logdet = _inv3_slogdet(S, Sinv)
        _matmul(Pm, HeT, T2)
        _matmul(T2, Sinv, K)
        d0, d1, d2 = (p_hat[m, 0] - prior_m[m, 0], p_hat[m, 1] - prior_m[m, 1],
                      p_hat[m, 2] - prior_m[m, 2])
        e0 = (c_meas[m, 0] - c[0]) + _matvec3(H, d0, d1, d2, 0)
        e1 = (c_meas[m, 1] - c[1]) + _matvec3(H, d0, d1, d2, 1)
        e2 = (c_meas[m, 2] - c[2]) + _matvec3(H, d0, d1, d2, 2)
        for i in range(6):
            mean[m, i] = prior_m[m, i] + _matvec3(K, e0, e1, e2, i)
        mean[m, 0], mean[m, 1], mean[m, 2] = p_hat[m, 0], p_hat[m, 1], p_hat[m, 2]
        _matmul(K, He, T3)
        for i in range(6):
            for j in range(6):
                IKH[i, j] = (1.0 if i == j else 0.0) - T3[i, j]
        for i in range(6):
            for j in range(6):
                IKHT[j, i] = IKH[i, j]
        for i in range(6):
            for j in range(3):
                KT[j, i] = K[i, j]
        _matmul(IKH, Pm, T3)
        _matmul(T3, IKHT, T4)
        _matmul(K, S_c[m], T5)
        _matmul(T5, KT, T6)
        for i in range(6):
            for j in range(6):
                Q[i, j] = T4[i, j] + T6[i, j]
        for i in range(6):
            for j in range(6):
                P[m, i, j] = 0.5 * (Q[i, j] + Q[j, i])
        loglik[m] = -0.5 * f[m] - 0.5 * logdet
