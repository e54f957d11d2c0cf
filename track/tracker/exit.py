"""exit-cylinder (Rieck, section 5.2): two candidate points off the cylinder when a locked track
no longer matches the measured cosines.

The paper only outlines the method; this is its derivation. Let r be the distances of the point
on the cylinder and Delta c = c^ - c(r) the cosine mismatch. On the cylinder J = dc/dr is
singular: J v = 0 and l^T J = 0 for unit right and left null vectors v, l (read off the adjugate
adj(J) = (scalar) v l^T, since J has rank 2). Write Delta r = alpha v + w with w orthogonal to v.
To second order

    Delta c = J w + (alpha^2 / 2) h_vv + O(|Delta c|^(3/2)),   h_vv,i = v^T (d^2 c_i / dr^2) v,

because alpha is of order |Delta c|^(1/2) while w is of order |Delta c|. Projecting on l removes
J w and leaves the paper's "linear combination of the Delta r_j whose square is kappa":

    (v . Delta r)^2 = alpha^2 = kappa = 2 (l . Delta c) / (l . h_vv).

The rest of Delta c gives the two rows of J: J w = Delta c - (kappa / 2) h_vv, solved as
w = (J^T J + v v^T)^-1 J^T (Delta c - (kappa / 2) h_vv), which is the minimum-norm solution
orthogonal to v. The two candidates are r + w +- sqrt(kappa) v; kappa < 0 (the cosines moved to
where the two nearby solutions are complex) gives kappa = 0, a single double candidate. Each
candidate is then polished by ``refine_steps`` basic-iteration steps with the measured cosines,
which converge to the two distinct nearby solutions once they are apart.
"""

from __future__ import annotations

from .. import _ops
from ..cosines import cosines, distances, jacobian, position_from_distances
from .basic import basic_iteration


def _second_derivatives(r1, r2, r3, k):
    """d^2 c_i / dr^2 of c1(r2, r3), c2(r3, r1), c3(r1, r2): ((c1_22, c1_33, c1_23), ...).

    For c = (a^2 + b^2 - D) / (2 a b): c_aa = (b^2 - D)/(a^3 b), c_bb = (a^2 - D)/(a b^3),
    c_ab = -(a^2 + b^2 + D)/(2 a^2 b^2).
    """
    def block(a, b, D):
        return ((b * b - D) / (a ** 3 * b), (a * a - D) / (a * b ** 3),
                -(a * a + b * b + D) / (2.0 * a * a * b * b))
    return block(r2, r3, k.D1), block(r3, r1, k.D2), block(r1, r2, k.D3)


def exit_candidates(r1, r2, r3, c1h, c2h, c3h, k):
    """The two first-guess candidates around a point on the cylinder (see the module docstring).

    Returns ((r1+, r2+, r3+), (r1-, r2-, r3-), kappa).
    """
    c1, c2, c3 = cosines(r1, r2, r3, k)
    e = (c1h - c1, c2h - c2, c3h - c3)
    a12, a13, a21, a23, a31, a32 = jacobian(r1, r2, r3, k)
    # Cofactors of J (zero diagonal): adj(J)[i][j] = cof[j][i] = s v_i l_j.
    cof = ((-a23 * a32, a23 * a31, a21 * a32),
           (a13 * a32, -a13 * a31, a12 * a31),
           (a12 * a23, a13 * a21, -a12 * a21))
    v = _ops.largest_unit(*cof)        # rows of cof = columns of adj, multiples of v
    l = _ops.largest_unit(*zip(*cof))  # columns of cof = rows of adj, multiples of l
    H = _second_derivatives(r1, r2, r3, k)
    pinv = _PseudoInverse(a12, a13, a21, a23, a31, a32, v)
    w = pinv(e)                                           # first order: J w = Delta c
    hvv = _dot(l, _quadratic(H, v, v))
    hvw = _dot(l, _quadratic(H, v, w))
    hww = _dot(l, _quadratic(H, w, w))
    le = _dot(l, e)
    hvv = _ops.where(hvv == 0.0, 1e-300, hvv)
    # l . Delta c = (1/2) l . Q(alpha v + w): a quadratic in alpha, i.e.
    # (alpha + hvw / hvv)^2 = kappa, the linear combination of Delta r whose square is kappa.
    shift = hvw / hvv
    kappa = shift * shift - (hww - 2.0 * le) / hvv
    kappa = _ops.where(_ops.is_negative(kappa), 0.0, kappa)
    s = _ops.sqrt0(kappa)
    out = []
    for alpha in (-shift + s, -shift - s):
        dr = tuple(alpha * vi + wi for vi, wi in zip(v, w))
        # Second order in the range of J: J w' = Delta c - (1/2) Q(dr), with w' orthogonal to v.
        q = _quadratic(H, dr, dr)
        w2 = pinv(tuple(ei - 0.5 * qi for ei, qi in zip(e, q)))
        out.append((r1 + alpha * v[0] + w2[0], r2 + alpha * v[1] + w2[1],
                    r3 + alpha * v[2] + w2[2]))
    return out[0], out[1], kappa


def exit_points(x, y, z, c1h, c2h, c3h, k):
    """The two candidate positions (unpolished) around the point (x, y, z) on the cylinder.

    Returns (x+, y+, z+), (x-, y-, z-), kappa in the canonical frame; z keeps the sign of z.
    """
    side = _ops.side(z)
    r1, r2, r3 = distances(x, y, z, k)
    plus, minus, kappa = exit_candidates(r1, r2, r3, c1h, c2h, c3h, k)
    out = []
    for rr in (plus, minus):
        xc, yc, Zc = position_from_distances(rr[0] ** 2, rr[1] ** 2, rr[2] ** 2, k)
        out.append((xc, yc, side * _ops.sqrt0(Zc)))
    return out[0], out[1], kappa


def polish(point, c1h, c2h, c3h, k, jclip=1e-50, steps=1, max_step=None):
    """``steps`` basic-iteration steps from a candidate with the measured cosines."""
    if not steps:
        return point
    x, y, z, *_ = basic_iteration(*point, c1h, c2h, c3h, k, jclip, steps, max_step)
    return x, y, z


def exit_cylinder(x, y, z, c1h, c2h, c3h, k, jclip=1e-50, refine_steps=1):
    """exit-cylinder from the point (x, y, z) on the cylinder: two positions off it, polished.

    Returns (x+, y+, z+), (x-, y-, z-), kappa in the canonical frame; z keeps the sign of z.
    """
    plus, minus, kappa = exit_points(x, y, z, c1h, c2h, c3h, k)
    return (polish(plus, c1h, c2h, c3h, k, jclip, refine_steps),
            polish(minus, c1h, c2h, c3h, k, jclip, refine_steps), kappa)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _quadratic(H, u, w):
    """(u^T H_i w)_i for the Hessians of c1(r2, r3), c2(r3, r1), c3(r1, r2)."""
    (h1_22, h1_33, h1_23), (h2_33, h2_11, h2_31), (h3_11, h3_22, h3_12) = H
    return (h1_22 * u[1] * w[1] + h1_33 * u[2] * w[2] + h1_23 * (u[1] * w[2] + u[2] * w[1]),
            h2_33 * u[2] * w[2] + h2_11 * u[0] * w[0] + h2_31 * (u[2] * w[0] + u[0] * w[2]),
            h3_11 * u[0] * w[0] + h3_22 * u[1] * w[1] + h3_12 * (u[0] * w[1] + u[1] * w[0]))


class _PseudoInverse:
    """b -> (J^T J + v v^T)^-1 J^T b: the solution of J w = b (b in J's range) orthogonal to v."""

    def __init__(self, a12, a13, a21, a23, a31, a32, v):
        self.a = (a12, a13, a21, a23, a31, a32)
        v1, v2, v3 = v
        self.m = (a21 * a21 + a31 * a31 + v1 * v1, a12 * a12 + a32 * a32 + v2 * v2,
                  a13 * a13 + a23 * a23 + v3 * v3, a31 * a32 + v1 * v2,
                  a21 * a23 + v1 * v3, a12 * a13 + v2 * v3)

    def __call__(self, b):
        a12, a13, a21, a23, a31, a32 = self.a
        b1, b2, b3 = b
        # J^T b with J's rows (0, a12, a13), (a21, 0, a23), (a31, a32, 0).
        g = (a21 * b2 + a31 * b3, a12 * b1 + a32 * b3, a13 * b1 + a23 * b2)
        return _solve_sym3(*self.m, *g)


def _solve_sym3(m11, m22, m33, m12, m13, m23, g1, g2, g3):
    """Solve the symmetric 3x3 system M w = g by the adjugate."""
    c11 = m22 * m33 - m23 * m23
    c12 = m13 * m23 - m12 * m33
    c13 = m12 * m23 - m13 * m22
    c22 = m11 * m33 - m13 * m13
    c23 = m12 * m13 - m11 * m23
    c33 = m11 * m22 - m12 * m12
    det = m11 * c11 + m12 * c12 + m13 * c13
    return ((c11 * g1 + c12 * g2 + c13 * g3) / det,
            (c12 * g1 + c22 * g2 + c23 * g3) / det,
            (c13 * g1 + c23 * g2 + c33 * g3) / det)
