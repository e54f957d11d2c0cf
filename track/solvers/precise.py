"""Double-double arithmetic for system (1) next to a repeated root, shared by both paths.

Next to the danger cylinder two solutions of P3P merge: the Jacobian of system (1) is nearly
singular there, and a solution moves by about (u / c)^(1/2) when the parameters move by u
(c the curvature along the weak direction), or by u / sigma_min when they are a little further
apart. The solver's parameters p, q, r (dot products of the bearings) and a^2, b^2, c^2
(squared, normalised sides) are rounded to double precision, a relative perturbation of a few
units in the last place: at 1e-6 circumradii from the cylinder that alone moves the solution
by 1e-7 .. 1e-5, the exact solution of the rounded parameters is then no closer to the truth
than that, and no refinement in double precision can do better. The problem the inputs define
(the angles between the given bearings, the distances between the given points) is known far
better than its rounded parameters: these functions compute the parameters and the residuals
of system (1) to about 32 digits (pairs hi + lo of doubles, Dekker's and Knuth's error-free
transformations), so that Newton steps converge to the solution of the inputs as given.

Every function here is plain arithmetic on its arguments (+, -, *, /, sqrt, no branches),
registered with numba by :mod:`track.solvers._kernel_finish`: called from Python it runs
elementwise on numpy arrays, called from the kernel numba compiles it for scalars, so both
compute the same bits. Neither may contract a * b + c into a fused multiply-add (numpy does not;
numba does not without ``fastmath``).
"""

from __future__ import annotations

import numpy as np

#: 2^27 + 1: Dekker's splitting constant for doubles.
_SPLITTER = 134217729.0


def two_sum(a, b):
    """s + e == a + b exactly, s = fl(a + b) (Knuth)."""
    s = a + b
    v = s - a
    return s, (a - (s - v)) + (b - v)


def fast_two_sum(a, b):
    """s + e == a + b exactly for |a| >= |b| (Dekker)."""
    s = a + b
    return s, b - (s - a)


def split(a):
    """hi + lo == a with 26-bit halves (Dekker)."""
    c = _SPLITTER * a
    hi = c - (c - a)
    return hi, a - hi


def two_prod(a, b):
    """p + e == a * b exactly, p = fl(a * b) (Dekker, without a fused multiply-add)."""
    p = a * b
    ah, al = split(a)
    bh, bl = split(b)
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def dd_add(ah, al, bh, bl):
    """(ah + al) + (bh + bl) as a normalised pair."""
    s, e = two_sum(ah, bh)
    t, f = two_sum(al, bl)
    s, e = fast_two_sum(s, e + t)
    return fast_two_sum(s, e + f)


def dd_mul(ah, al, bh, bl):
    """(ah + al) * (bh + bl) as a normalised pair."""
    p, e = two_prod(ah, bh)
    return fast_two_sum(p, e + (ah * bl + al * bh))


def dd_div(ah, al, bh, bl):
    """(ah + al) / (bh + bl): two correction steps on the double quotient."""
    q1 = ah / bh
    ph, pl = dd_mul(q1, 0.0 * q1, bh, bl)
    rh, rl = dd_add(ah, al, -ph, -pl)
    q2 = rh / bh
    ph, pl = dd_mul(q2, 0.0 * q2, bh, bl)
    rh, rl = dd_add(rh, rl, -ph, -pl)
    q1, q2 = fast_two_sum(q1, q2)
    return dd_add(q1, q2, rh / bh, 0.0 * q1)


def dd_sqrt(ah, al):
    """sqrt(ah + al) for ah > 0: one Newton correction on the double square root."""
    s = np.sqrt(ah)
    ph, pl = two_prod(s, s)
    rh, rl = dd_add(ah, al, -ph, -pl)
    return fast_two_sum(s, rh / (2.0 * s))


def dd_dot(u0, u1, u2, v0, v1, v2):
    """u . v of double vectors as a pair."""
    h, l = two_prod(u0, v0)
    ph, pl = two_prod(u1, v1)
    h, l = dd_add(h, l, ph, pl)
    ph, pl = two_prod(u2, v2)
    return dd_add(h, l, ph, pl)


def dd_cosine(u0, u1, u2, v0, v1, v2):
    """Cosine of the angle between the double vectors u and v (any lengths) as a pair."""
    dh, dl = dd_dot(u0, u1, u2, v0, v1, v2)
    uh, ul = dd_dot(u0, u1, u2, u0, u1, u2)
    vh, vl = dd_dot(v0, v1, v2, v0, v1, v2)
    nh, nl = dd_mul(uh, ul, vh, vl)
    nh, nl = dd_sqrt(nh, nl)
    return dd_div(dh, dl, nh, nl)


def _dd_add_square(h, l, a, b):
    """(h + l) + (a - b)^2: the difference is exact as a pair, and so is its square up to
    the last (tiny) terms."""
    dh, dl = two_sum(a, -b)
    sh, sl = two_prod(dh, dh)
    return dd_add(h, l, sh, sl + (2.0 * dh * dl + dl * dl))


def dd_squared_distance(u0, u1, u2, v0, v1, v2, scale):
    """|u - v|^2 / scale^2 for double points u, v and a double scale, as a pair."""
    h, l = two_prod(u0 - u0, u0 - u0)  # zeros shaped as the input
    h, l = _dd_add_square(h, l, u0, v0)
    h, l = _dd_add_square(h, l, u1, v1)
    h, l = _dd_add_square(h, l, u2, v2)
    sh, sl = two_prod(scale, scale)
    return dd_div(h, l, sh, sl)


def _law(u, v, ch, cl, sh, sl):
    """u^2 + v^2 - 2 u v (ch + cl) - (sh + sl), rounded to a double at the end."""
    h, l = two_prod(u, u)
    th, tl = two_prod(v, v)
    h, l = dd_add(h, l, th, tl)
    th, tl = two_prod(u, v)
    th, tl = dd_mul(th, tl, ch, cl)
    h, l = dd_add(h, l, -2.0 * th, -2.0 * tl)
    h, l = dd_add(h, l, -sh, -sl)
    return h + l


def dd_residual(x, y, z, ph, pl, qh, ql, rh, rl, a2h, a2l, b2h, b2l, c2h, c2l):
    """System (1)'s residuals at double distances x, y, z for parameters given as pairs
    (accurate to about 1e-32 of the terms, then rounded to doubles)."""
    return (_law(y, z, ph, pl, a2h, a2l), _law(z, x, qh, ql, b2h, b2l),
            _law(x, y, rh, rl, c2h, c2l))


def half_jacobian(x, y, z, p, q, r):
    """The Jacobian of system (1) over 2, [[0, j01, j02], [j10, 0, j12], [j20, j21, 0]], and its
    determinant: (j01, j02, j10, j12, j20, j21, det)."""
    j01, j02 = y - z * p, z - y * p
    j10, j12 = x - z * q, z - x * q
    j20, j21 = x - y * r, y - x * r
    return j01, j02, j10, j12, j20, j21, j01 * j12 * j20 + j02 * j10 * j21


def newton_correction(j01, j02, j10, j12, j20, j21, det, F0, F1, F2):
    """The Newton correction (J^-1 F) for residuals F and :func:`half_jacobian`'s terms
    (Cramer's rule written out: the Jacobian has a zero diagonal)."""
    f0, f1, f2 = 0.5 * F0, 0.5 * F1, 0.5 * F2
    dx = (-f0 * j12 * j21 + j01 * j12 * f2 + j02 * f1 * j21) / det
    dy = (f0 * j12 * j20 + j02 * (j10 * f2 - f1 * j20)) / det
    dz = (-j01 * (j10 * f2 - f1 * j20) + f0 * j10 * j21) / det
    return dx, dy, dz


def singularity(x, y, z, p, q, r):
    """sigma_min(J) / |(x, y, z)| for system (1)'s Jacobian J at x, y, z, estimated as
    |det J| / (||adj J||_F |(x, y, z)|) (sigma_min within a factor sqrt(3)); small next to a
    repeated root."""
    a, b, c, d, e, f, det = half_jacobian(x, y, z, p, q, r)
    adj = (d * d * (e * e + f * f) + c * c * (f * f + a * a) + b * b * (e * e + f * f + c * c)
           + a * a * (e * e + d * d))
    return abs(det) / np.sqrt(adj * (x * x + y * y + z * z))
