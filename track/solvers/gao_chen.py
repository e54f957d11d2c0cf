"""Gao & Chen's complete triangular decomposition of the P3P system (section 2).

Symbols are the paper's (Fig. 1): x = |PA|, y = |PB|, z = |PC| are the distances from the
optical centre P to P1 = A, P2 = B, P3 = C; p = cos(alpha) = c1, q = cos(beta) = c2,
r = cos(gamma) = c3; A = (b^2 + c^2 - a^2)/2, B = (c^2 + a^2 - b^2)/2, C = (a^2 + b^2 - c^2)/2
(equation (3)). See :mod:`track.solvers.problem` for the mapping to bearings and control points.

* Main component TS1: f1 (a quartic in w = x^2, coefficients derived by
  ``track/derive/gao_chen_ts1.py``), then y and z from the linear equations
  2 x m_y(w) y + n_y(w) = 0 and 2 x m_z(w) z + n_z(w) = 0. Their initials vanish at a root of f1
  exactly when I2 I3 = 0 (for y) or I2 I4 = 0 (for z).
* Degenerate component I2 = 0: GS21 (as TS2 and its special cases TS3 .. TS7) and GS22 (TS8 and
  its special cases TS9 .. TS12), all as printed in section 2.2.
* I3 = 0 and I4 = 0 "can be treated similarly": I3 is I2 with the roles of A and B swapped
  (x <-> y, p <-> q, A <-> B) and I4 is -I2 with A and C swapped (x <-> z, p <-> r, A <-> C), so
  the I2 component solves them on permuted parameters.

When |I_i| (the parameters are normalised so that the longest side is 1) is below
``TOL.degenerate`` the I_i component runs as well as TS1; every candidate is then refined on
system (1), checked and deduplicated by :func:`track.solvers.finish.finish`, so a component that
does not apply contributes nothing and none that does is lost.

Numerical safeguards (not in the paper), for the few problems per hundred that need them:
a root of f1 whose linear initial is nearly zero, that lies in a cluster of roots, or that
round-off turned into a nearly real complex pair (the danger cylinder makes repeated roots; far
cameras make I1 -> 0 and f1 ill-conditioned) also gets y and z from the quadratics of system
(1); where roots cluster or |I1| < TOL.small_i1 (then every root's real part counts), TS1 is
also solved with P2 and P3 in the role of A (the quartics in y^2 and z^2 are conditioned
differently) and Grunert's quartic adds its candidates. All candidates meet the same
refinement and acceptance test, so the safeguards can add solutions but no false ones.
"""

from __future__ import annotations

import numpy as np

from ._gao_chen_generated import ts1_f1, ts1_y_linear, ts1_z_linear
from .grunert import grunert_distances
from .problem import Problem
from .roots import real_quartic_roots
from .tolerances import TOLERANCES as TOL


def invariants(p, q, r, A, B, C):
    """(I1, I2, I3, I4) of section 2.1 (arrays broadcast)."""
    I1 = p * p + q * q + r * r - 2 * p * q * r - 1
    I2 = C * q * (r * p - q) + B * r * (r - p * q)
    I3 = C * p * (r * q - p) + A * r * (r - p * q)
    I4 = B * p * (r * q - p) + A * q * (q - r * p)
    return I1, I2, I3, I4


def _div(num, den):
    """num / den with NaN where den is zero (a component whose initial vanishes gives nothing)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den != 0, num / np.where(den != 0, den, 1.0), np.nan)


def _sqrt(v):
    """sqrt of v, NaN for clearly negative v (tiny negatives from round-off count as 0)."""
    return np.where(v >= -TOL.negative_slack, np.sqrt(np.maximum(v, 0.0)), np.nan)


def _quadratic_in_X(a2, a1, a0):
    """Both roots X of a2 X^2 + a1 X + a0 = 0 (NaN when complex), stacked on a last axis."""
    disc = a1 * a1 - 4 * a2 * a0
    scale = a1 * a1 + 4 * np.abs(a2 * a0)
    sq = np.where(disc >= -TOL.negative_slack * scale, np.sqrt(np.maximum(disc, 0.0)), np.nan)
    return np.stack([_div(-a1 + sq, 2 * a2), _div(-a1 - sq, 2 * a2)], axis=-1)


def ts1(p, q, r, A, B, C):
    """Main component TS1: (k, 4, 3) candidate distances (x, y, z) and a (k, 4) mask, plus
    ``(rows, candidates, mask, clustered)`` from the quadratics for ill-conditioned roots
    (``clustered``: which of those rows have clustered or nearly real complex roots)."""
    coeffs = np.stack(np.broadcast_arrays(*ts1_f1(p, q, r, A, B, C)), axis=-1)  # f1 in w = x^2
    w, real, imag = real_quartic_roots(coeffs)
    x = np.sqrt(np.where(real & (w > 0), w, np.nan))
    # a nearly real complex pair: roots that cluster where solutions share x (near I2 I3 I4 = 0);
    # with I1 -> 0 (a far camera: the leading coefficient I1^2 vanishes) f1's coefficients lose
    # precision and round-off moves clustered roots much further
    I1 = invariants(p, q, r, A, B, C)[0]
    tol = np.where(np.abs(I1) < TOL.small_i1, TOL.near_real_small_i1, TOL.near_real)[:, None]
    x_near = np.sqrt(np.where(~real & (imag < tol * np.abs(w)) & (w > 0), w, np.nan))
    pq = [v[:, None] for v in (p, q, r, A, B, C)]
    m1y, m0y, n2, n1, n0 = ts1_y_linear(*pq)  # f2: 2 x m_y(w) y + n_y(w) = 0
    y = _div(-((n2 * w + n1) * w + n0), 2 * x * (m1y * w + m0y))
    m1, m0, n2, n1, n0 = ts1_z_linear(*pq)  # f3: 2 x m_z(w) z + n_z(w) = 0
    z = _div(-((n2 * w + n1) * w + n0), 2 * x * (m1 * w + m0))
    d = np.stack([x, y, z], axis=-1)
    ok = np.all(np.isfinite(d), axis=-1)
    # Safeguard near I2 I3 I4 = 0 (two solutions share nearly the same x, the linear initials
    # are nearly zero): also take y and z from the quadratics p3 and p2 of system (1) at such
    # roots; finish() keeps the combinations that satisfy p1.
    with np.errstate(invalid="ignore", divide="ignore"):
        cond = np.minimum(np.abs(m1y * w + m0y) / (np.abs(m1y * w) + np.abs(m0y)),
                          np.abs(m1 * w + m0) / (np.abs(m1 * w) + np.abs(m0)))
    # A cluster of roots of f1 (the danger cylinder makes double roots) is known only to about
    # the square root of the working precision: treat such roots like ill-conditioned ones.
    gap = np.abs(w[..., :, None] - w[..., None, :]) + np.where(np.eye(4, dtype=bool), np.inf, 0)
    gap = np.where(real[..., :, None] & real[..., None, :], gap, np.inf)  # between real roots
    cluster = (gap.min(axis=-1) < TOL.cluster * np.abs(w)) | np.isfinite(x_near) | \
        (np.abs(I1) < TOL.small_i1)[:, None]
    x_any = np.where(np.isfinite(x), x, x_near)
    if np.any(np.abs(I1) < TOL.small_i1):  # every real part of a root there, complex or not
        x_any = np.where(np.isfinite(x_any) | ~(np.abs(I1) < TOL.small_i1)[:, None], x_any,
                         np.sqrt(np.where(w > 0, w, np.nan)))
    weak = (~(cond > TOL.ill_conditioned) | cluster) & np.isfinite(x_any)
    rows = np.nonzero(weak.any(axis=1))[0]
    xs, rr, qq = x_any[rows], r[rows, None], q[rows, None]
    sy = _sqrt((A + B)[rows, None] - xs * xs * (1 - rr * rr))  # p3: y = r x +- sqrt(..)
    sz = _sqrt((A + C)[rows, None] - xs * xs * (1 - qq * qq))  # p2: z = q x +- sqrt(..)
    extra = np.concatenate([np.stack([xs, ys, zs], axis=-1)
                            for ys in (rr * xs + sy, rr * xs - sy)
                            for zs in (qq * xs + sz, qq * xs - sz)], axis=1)
    okx = np.tile(weak[rows], 4) & np.all(np.isfinite(extra), axis=-1)
    clustered = np.isin(rows, np.nonzero((cluster & np.isfinite(w)).any(axis=1))[0])
    return d, ok, (rows, extra, okx, clustered)


def _near(*vals):
    return np.logical_and.reduce([np.abs(v) < TOL.condition for v in vals])


def i2_component(p, q, r, A, B, C):
    """The degenerate component I2 = 0 (section 2.2): TS2 .. TS12.

    Each triangular set runs where its defining conditions hold (within ``TOL.condition``) and
    its initials are nonzero; returns (k, M, 3) candidate distances and a (k, M) mask.
    """
    I1 = p * p + q * q + r * r - 2 * p * q * r - 1
    one = np.ones_like(p)
    out = []

    def add(x, y, z, where):
        arrs = [a if np.ndim(a) == 2 else np.asarray(a)[:, None] for a in (x, y, z, where)]
        x, y, z, where = np.broadcast_arrays(*arrs)
        d = np.stack([x, y, z], axis=-1)
        out.append((d, where & np.all(np.isfinite(d), axis=-1)))

    # TS2 (GS21 with rp - q, r, q nonzero): quadratic in x^2, y linear, q z = r y
    T0 = A * (p * r - q) + B * p * r
    X = _quadratic_in_X((r * p - q) ** 2 * one, -2 * (r * p - q) * (T0 - 2 * q * B * r * r), T0**2)
    x = _sqrt(X)
    y = _div((p * r - q)[:, None] * X - T0[:, None], 2 * r[:, None] * x * (r * p - q)[:, None])
    add(x, y, _div(r[:, None] * y, q[:, None]), np.ones_like(p, bool))

    # TS3: r p - q = 0, B = 0
    T1 = A * (p * p - 1) + C * p * p
    X = _quadratic_in_X((p * p - 1) ** 2, -2 * (p * p - 1) * (T1 - 2 * C * q * q), T1**2)
    x = _sqrt(X)
    y = _div((p * p - 1)[:, None] * X - T1[:, None], 2 * r[:, None] * x * (p * p - 1)[:, None])
    add(x, y, _div(y, p[:, None]), _near(r * p - q, B)[:, None])

    # TS4: p q - r = 0, C = 0
    T2 = A * (p * p - 1) + B * p * p
    X = _quadratic_in_X((p * p - 1) ** 2, -2 * (p * p - 1) * (T2 - 2 * p * p * q * q * B), T2**2)
    x = _sqrt(X)
    y = _div((p * p - 1)[:, None] * X - T2[:, None],
             2 * (q * p * (p * p - 1))[:, None] * x)
    add(x, y, p[:, None] * y, _near(p * q - r, C)[:, None])

    # TS5: q = 0, r = 0
    T3 = p * p * (2 * A + B + C) - 2 * A
    T4 = p * p * (A + C) * (A + B) - A * A
    X = _quadratic_in_X(p * p - 1, -T3, T4)
    x = _sqrt(X)
    y = _sqrt((A + B)[:, None] - X)
    add(x, y, _div(A[:, None] - X, p[:, None] * y), _near(q, r)[:, None])

    # TS6: p = 0, C q^2 - B r^2 = 0
    X = _quadratic_in_X(one, -2 * (2 * B * r * r + A), A * A)
    x = _sqrt(X)
    y = _div(X - A[:, None], 2 * r[:, None] * x)
    add(x, y, _div(r[:, None] * y, q[:, None]), _near(p, C * q * q - B * r * r)[:, None])

    # TS7: p = q = r = 0 (mutually orthogonal bearings)
    add(_sqrt(A), _sqrt(B), _sqrt(C), _near(p, q, r))

    # TS8 = GS22 (initials r I1 (r - pq)(q - pr) nonzero): x^2 linear, y quadratic, z linear
    C0 = C * (p * r - q) * (q**3 - 2 * p * q * q * r + q * r * r - q + r * p) + \
        A * r * (p * q - r) * (r * r + q * q - 2 * p * q * r)
    X = _div(-(C * p * (q - r * p) + A * r * (1 - p * p)), r * I1)
    x = _sqrt(X)
    K = _div(C0, r * I1 * (p * q - r))  # y^2 - 2 r x y - K = 0
    s = _sqrt(r * r * X + K)
    y = np.stack([r * x + s, r * x - s], axis=-1)
    z = _div(-((p * q - r)[:, None] * y + ((r * r + q * q - 2 * p * q * r) * x)[:, None]),
             (r * p - q)[:, None])
    add(x[:, None], y, z, np.ones_like(p, bool))

    # TS9: r = 0, C = 0
    den = p * p - 1 + q * q
    x = _sqrt(_div(p * p * (B + A) - A, den))
    y = _sqrt(_div(q * q * (A + B) - B, den))
    add(x, y, q * x + p * y, _near(r, C))

    # TS10: r - p q = 0, C = 0
    x = _sqrt(_div(-A, q * q - 1))
    s = _sqrt(p * p * q * q * x * x + B + _div(q * q * A, q * q - 1))
    y = np.stack([p * q * x + s, p * q * x - s], axis=-1)
    add(x[:, None], y, (q * x)[:, None], _near(r - p * q, C)[:, None])

    # TS11: q - p r = 0, B = 0
    x = _sqrt(_div(p * p * A, p * p - q * q))
    s = _sqrt(q * q * x * x + C - _div(q * q * A, p * p - q * q))
    z = np.stack([q * x + s, q * x - s], axis=-1)
    add(x[:, None], _div(q * x, p)[:, None], z, _near(q - p * r, B)[:, None])

    # TS12: p = q = 0, B = 0
    x = _sqrt(_div(-A, r * r - 1))
    z = _sqrt(_div(r * r * (A + C) - C, r * r - 1))
    add(x, r * x, z, _near(p, q, B))

    d = np.concatenate([o[0] for o in out], axis=1)
    ok = np.concatenate([o[1] for o in out], axis=1)
    return d, ok


#: Parameter permutations (into the I2 solver) and distance permutations (back) for I3 and I4.
_PERMUTE = {
    "I3": ((1, 0, 2, 4, 3, 5), (1, 0, 2)),  # (q, p, r, B, A, C): x <-> y
    "I4": ((2, 1, 0, 5, 4, 3), (2, 1, 0)),  # (r, q, p, C, B, A): x <-> z
}


def gao_chen_distances(prob: Problem):
    """All candidate distances of N problems: TS1, plus the I2, I3, I4 components where needed.

    Returns (N, 4, 3) normalised TS1 distances, their (N, 4) mask, and ``(rows, dist, mask)``:
    the further candidates of the few rows that need them, for :func:`track.solvers.finish.finish`.
    """
    par = (prob.p, prob.q, prob.r, prob.A, prob.B, prob.C)
    d1, ok1, (rows1, de1, oe1, clustered) = ts1(*par)
    _, I2, I3, I4 = invariants(*par)
    blocks = [(rows1, de1, oe1)]  # (rows, (len(rows), m, 3) candidates, (len(rows), m) mask)
    # Where f1's roots cluster (the quartic in x^2 is ill-conditioned there), also solve TS1
    # with P2 or P3 in the role of A (the decomposition is symmetric in the three points):
    # the quartics in y^2 and z^2 are conditioned differently.
    rows_c = rows1[clustered]
    if len(rows_c):
        for perm, back in _PERMUTE.values():
            dp, op, (rp, dpe, ope, _) = ts1(*(par[k][rows_c] for k in perm))
            blocks.append((rows_c, dp[..., list(back)], op))
            blocks.append((rows_c[rp], dpe[..., list(back)], ope))
        # and Grunert's quartic in s3 / s1, conditioned differently again
        sub = Problem(*(getattr(prob, f)[rows_c] for f in
                        ("p", "q", "r", "a2", "b2", "c2", "scale")))
        dg, og, _ = grunert_distances(sub)
        blocks.append((rows_c, dg, og))
    for name, Ii in (("I2", I2), ("I3", I3), ("I4", I4)):
        rows = np.nonzero(np.abs(Ii) < TOL.degenerate)[0]
        if not len(rows):
            continue
        if name == "I2":
            args, back = tuple(v[rows] for v in par), [0, 1, 2]
        else:
            perm, back = _PERMUTE[name]
            args, back = tuple(par[k][rows] for k in perm), list(back)
        dd, oo = i2_component(*args)
        blocks.append((rows, dd[..., back], oo))
    blocks = [b for b in blocks if len(b[0]) and b[1].shape[1]]
    if not blocks:
        return d1, ok1, (np.zeros(0, int), np.zeros((0, 0, 3)), np.zeros((0, 0), bool))
    rows = np.unique(np.concatenate([b[0] for b in blocks]))
    width = sum(b[1].shape[1] for b in blocks)
    de = np.full((len(rows), width, 3), np.nan)
    oe = np.zeros((len(rows), width), bool)
    col = 0
    for r_, d_, o_ in blocks:  # a few blocks, each written for all its rows at once
        at = np.searchsorted(rows, r_)
        m = d_.shape[1]
        de[at, col:col + m] = d_
        oe[at, col:col + m] = o_
        col += m
    return d1, ok1, (rows, de, oe)


def gao_chen_component_of(p, q, r, A, B, C) -> str:
    """Which component section 2 assigns to the parameters: "TS1" or "I2" / "I3" / "I4"."""
    _, I2, I3, I4 = invariants(p, q, r, A, B, C)
    for name, Ii in (("I2", I2), ("I3", I3), ("I4", I4)):
        if abs(Ii) < TOL.degenerate:
            return name
    return "TS1"
