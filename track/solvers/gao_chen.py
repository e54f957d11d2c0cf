"""Gao & Chen's complete triangular decomposition of the P3P system (section 2), compiled.

Symbols are the paper's (Fig. 1): x, y, z the distances from the optical centre to P1 = A,
P2 = B, P3 = C; p = cos(alpha) = c1, q = cos(beta) = c2, r = cos(gamma) = c3; A, B, C of equation
(3) (:mod:`track.solvers.problem`), the sides normalised so that the longest is 1.

* TS1 (:func:`ts1`): f1, a quartic in w = x^2 (:func:`f1`, derived by
  ``track/derive/gao_chen_ts1.py``), then y and z from 2 x m(w) y + n(w) = 0 and its z twin.
* I2 = 0 (:func:`i2_component`): GS21 (TS2 .. TS7) and GS22 (TS8 .. TS12) as printed in
  section 2.2; I3 = 0 and I4 = 0 are I2 on permuted parameters (:data:`_PERMUTE`). Each runs
  where |I_i| < ``degenerate`` (:data:`track.solvers.tolerances.TOLERANCES`), beside TS1.
* Safeguards (not in the paper): at a root whose linear initial is nearly zero, that clusters or
  that round-off made a nearly real complex pair, y and z also come from system (1)'s quadratics;
  where roots cluster or |I1| < ``small_i1``, TS1 with P2 or P3 as P1 and Grunert's quartic
  (:func:`track.solvers.grunert.grunert_candidates`) add candidates. Every candidate meets the same refinement and
  acceptance test (:mod:`track.solvers._kernel_finish`), so they add solutions, no false ones.

One problem at a time, scalars and scratch arrays; :mod:`track.solvers.gao_chen_kernel` runs it.
"""

from __future__ import annotations

import math

import numba
from numba.extending import register_jitable

from ._gao_chen_generated import ts1_f1, ts1_y_linear, ts1_z_linear
from ._kernel_finish import _push
from ._kernel_roots import _OPTS, _finite3, _nanmax, _nanmin

#: Parameter permutations (into the I2 component) and distance permutations (back) for I3, I4.
_PERMUTE = {
    "I3": ((1, 0, 2, 4, 3, 5), (1, 0, 2)),  # (q, p, r, B, A, C): x <-> y
    "I4": ((2, 1, 0, 5, 4, 3), (2, 1, 0)),  # (r, q, p, C, B, A): x <-> z
}


def invariants(p, q, r, A, B, C):
    """(I1, I2, I3, I4) of section 2.1 (floats or arrays, broadcast)."""
    I1 = p * p + q * q + r * r - 2 * p * q * r - 1
    I2 = C * q * (r * p - q) + B * r * (r - p * q)
    I3 = C * p * (r * q - p) + A * r * (r - p * q)
    I4 = B * p * (r * q - p) + A * q * (q - r * p)
    return I1, I2, I3, I4


# the plain functions above, compiled where the kernel calls them
register_jitable(error_model="numpy")(invariants)
f1 = numba.njit(**_OPTS)(ts1_f1)
_y_linear = numba.njit(**_OPTS)(ts1_y_linear)
_z_linear = numba.njit(**_OPTS)(ts1_z_linear)

# Status bits of ts1.
_WEAK, _CLUSTERED = 1, 2


@numba.njit(**_OPTS)
def _div(num, den):
    """num / den, NaN where den is zero (a component whose initial vanishes gives nothing)."""
    return num / den if den != 0 else math.nan


@numba.njit(**_OPTS)
def _gsqrt(v, slack):
    """sqrt(v), NaN for clearly negative v (above -slack it is round-off and counts as 0)."""
    return math.sqrt(_nanmax(v, 0.0)) if v >= -slack else math.nan


@numba.njit(**_OPTS)
def _quadratic_in_X(a2, a1, a0, slack):
    """Both roots X of a2 X^2 + a1 X + a0 = 0, NaN when complex (a discriminant above
    -slack times its terms counts as 0)."""
    disc = a1 * a1 - 4 * a2 * a0
    scale = a1 * a1 + 4 * abs(a2 * a0)
    sq = math.sqrt(_nanmax(disc, 0.0)) if disc >= -slack * scale else math.nan
    return _div(-a1 + sq, 2 * a2), _div(-a1 - sq, 2 * a2)


@numba.njit(**_OPTS)
def ts1(p, q, r, A, B, C, tol, w, real, imag, d, ok, e, eok):
    """Main component TS1 from the roots w, real, imag (4,) of its f1 (:func:`f1`): candidates
    d (4, 3) (x, y, z from the linear equations) with mask ok (4,), and where a root is weak
    (ill-conditioned, clustered or nearly real) y and z from system (1)'s quadratics, e (16, 3)
    with mask eok (16,) (column 4 * combination + root). Returns status bits: _WEAK (e is
    used), _CLUSTERED (the roots cluster: TS1 with P2 or P3 as P1, and Grunert, join)."""
    I1 = invariants(p, q, r, A, B, C)[0]
    small = abs(I1) < tol.small_i1
    near_tol = tol.near_real_small_i1 if small else tol.near_real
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
                if i != j and real[i] and abs(wj - w[i]) < tol.cluster * abs(wj):
                    gap = True
        cluster = gap or math.isfinite(x_near) or small
        if cluster and math.isfinite(wj):
            status |= _CLUSTERED
        xs = x if math.isfinite(x) else x_near
        if small and not math.isfinite(xs):  # every real part of a root there
            xs = math.sqrt(wj) if wj > 0 else math.nan
        weak = ((not (cond > tol.ill_conditioned)) or cluster) and math.isfinite(xs)
        if weak:
            status |= _WEAK
        # y and z from the quadratics p3 and p2 of system (1)
        sy = _gsqrt((A + B) - xs * xs * (1 - r * r), tol.negative_slack)
        sz = _gsqrt((A + C) - xs * xs * (1 - q * q), tol.negative_slack)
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
def _near(tol, *vals):
    for v in vals:
        if not abs(v) < tol:
            return False
    return True


@numba.njit(**_OPTS)
def i2_component(p, q, r, A, B, C, tol, back, cand, n):
    """The degenerate component I2 = 0 (section 2.2, TS2 .. TS12): appends to cand the finite
    candidates of each triangular set whose defining conditions hold (within ``condition``),
    permuted back (new[i] = old[back[i]]); returns the count."""
    s_ = tol.negative_slack
    ct = tol.condition
    I1 = invariants(p, q, r, A, B, C)[0]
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
