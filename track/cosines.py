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
