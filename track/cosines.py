"""Systems (1) and (2) of Rieck section 2.2, their Jacobian, and eta.

All functions take components (floats or equally shaped arrays) in the canonical frame, where the
control points (x_j, y_j, 0) lie on the unit circle (see :class:`track.cylinder.CanonicalPoints`).
"""

from __future__ import annotations

from . import _ops


def distances(x, y, z, k):
    """System (2) forwards: r_j = |P - P_j| for P = (x, y, z); returns (r1, r2, r3)."""
    zz = z * z
    r1 = _ops.sqrt((x - k.x1) ** 2 + (y - k.y1) ** 2 + zz)
    r2 = _ops.sqrt((x - k.x2) ** 2 + (y - k.y2) ** 2 + zz)
    r3 = _ops.sqrt((x - k.x3) ** 2 + (y - k.y3) ** 2 + zz)
    return r1, r2, r3


def cosines(r1, r2, r3, k):
    """System (1) / Lemma 1 (g): c_j = (r_k^2 + r_l^2 - d_j^2) / (2 r_k r_l)."""
    R1, R2, R3 = r1 * r1, r2 * r2, r3 * r3
    c1 = (R2 + R3 - k.D1) / (2.0 * r2 * r3)
    c2 = (R3 + R1 - k.D2) / (2.0 * r3 * r1)
    c3 = (R1 + R2 - k.D3) / (2.0 * r1 * r2)
    return c1, c2, c3


def jacobian(r1, r2, r3, k):
    """The off-diagonal entries of J = d(c1, c2, c3)/d(r1, r2, r3) (its diagonal is zero).

    Returns (a12, a13, a21, a23, a31, a32) with a_ij = dc_i / dr_j.
    """
    R1, R2, R3 = r1 * r1, r2 * r2, r3 * r3
    a12 = (R2 - R3 + k.D1) / (2.0 * R2 * r3)
    a13 = (R3 - R2 + k.D1) / (2.0 * r2 * R3)
    a23 = (R3 - R1 + k.D2) / (2.0 * R3 * r1)
    a21 = (R1 - R3 + k.D2) / (2.0 * r3 * R1)
    a31 = (R1 - R2 + k.D3) / (2.0 * R1 * r2)
    a32 = (R2 - R1 + k.D3) / (2.0 * r1 * R2)
    return a12, a13, a21, a23, a31, a32


def jacobian_scalar(r1, r2, r3, k):
    """Appendix B's J, which is det(dc/dr) * 4 r1^3 r2^3 r3^3 (derived; the print lost signs).

    J = D1 D2 D3 - D1 R1^2 - D2 R2^2 - D3 R3^2 + (D1 + D2 - D3) R1 R2 + (D2 + D3 - D1) R2 R3
        + (D3 + D1 - D2) R3 R1, with R_j = r_j^2. It vanishes exactly on the danger cylinder.
    """
    R1, R2, R3 = r1 * r1, r2 * r2, r3 * r3
    D1, D2, D3 = k.D1, k.D2, k.D3
    return (D1 * D2 * D3 - D1 * R1 * R1 - D2 * R2 * R2 - D3 * R3 * R3
            + (D1 + D2 - D3) * R1 * R2 + (D2 + D3 - D1) * R2 * R3 + (D3 + D1 - D2) * R3 * R1)


def eta_squared(c1, c2, c3):
    """eta^2 = 1 - c1^2 - c2^2 - c3^2 + 2 c1 c2 c3, the Gram determinant of the bearings."""
    return 1.0 - c1 * c1 - c2 * c2 - c3 * c3 + 2.0 * c1 * c2 * c3


def position_from_distances(R1, R2, R3, k):
    """System (2) backwards for squared distances R_j = r_j^2: returns (x, y, Z) with Z = z^2.

    Subtracting the third equation from the first two gives two linear equations in x, y
    (solved by Cramer's rule with iota = (x1 - x3)(y2 - y3) - (x2 - x3)(y1 - y3)); averaging
    the three gives Z (Appendix B's x', y', Z'). Z < 0 means the distances are inconsistent.
    """
    k1 = 0.5 * (R3 - R1)
    k2 = 0.5 * (R3 - R2)
    x = (k1 * (k.y2 - k.y3) - k2 * (k.y1 - k.y3)) / k.iota
    y = (k2 * (k.x1 - k.x3) - k1 * (k.x2 - k.x3)) / k.iota
    Z = ((R1 + R2 + R3) / 3.0 - 1.0 - x * x - y * y
         + (2.0 / 3.0) * (x * (k.x1 + k.x2 + k.x3) + y * (k.y1 + k.y2 + k.y3)))
    return x, y, Z


def weak_direction(x, y, z, k):
    """The unit direction in which the cosines change least at the point (x, y, z).

    The position Jacobian is J_X = J G, with J = dc/dr (zero diagonal, :func:`jacobian`) and G
    the rows g_j = (P - P_j) / r_j of dr/dP. On the danger cylinder J_X is singular and this is
    its null vector: moving along it changes the cosines only at second order, so one frame
    pins the camera down along it only to about the square root of the cosine noise. Near the
    cylinder it is the direction of J_X's smallest singular value, read off the adjugate
    (adj(J_X) = det(J_X) J_X^-1, whose largest column points there). The sign is arbitrary.

    Returns (ux, uy, uz, sigma) with sigma = |J_X u|, the rate of change of the cosines along u
    (0 on the cylinder).
    """
    r1, r2, r3 = distances(x, y, z, k)
    a12, a13, a21, a23, a31, a32 = jacobian(r1, r2, r3, k)
    g = [((x - px) / r, (y - py) / r, z / r)
         for px, py, r in ((k.x1, k.y1, r1), (k.x2, k.y2, r2), (k.x3, k.y3, r3))]
    rows = ((0.0, a12, a13), (a21, 0.0, a23), (a31, a32, 0.0))
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = [  # J_X = J G, row by row
        tuple(j0 * g[0][c] + j1 * g[1][c] + j2 * g[2][c] for c in range(3)) for j0, j1, j2 in rows]
    # the columns of adj(J_X) (adj[i][j] = cofactor[j][i])
    cols = ((m11 * m22 - m12 * m21, m12 * m20 - m10 * m22, m10 * m21 - m11 * m20),
            (m02 * m21 - m01 * m22, m00 * m22 - m02 * m20, m01 * m20 - m00 * m21),
            (m01 * m12 - m02 * m11, m02 * m10 - m00 * m12, m00 * m11 - m01 * m10))
    ux, uy, uz = _ops.largest_unit(*cols)
    e0 = m00 * ux + m01 * uy + m02 * uz
    e1 = m10 * ux + m11 * uy + m12 * uz
    e2 = m20 * ux + m21 * uy + m22 * uz
    return ux, uy, uz, _ops.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
