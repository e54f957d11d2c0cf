"""Rieck's Theorem 1 and Corollary 3: the danger cylinder in the cosines.

Theorem 1 (section 2.3) expresses a rational combination of the measured sines and cosines as
A(x, y) + B(x, y) W with W = (1 - x^2 - y^2) / z^2, so W = 0 exactly on the danger cylinder.
Section 5.1 combines the three cyclic instances into g and h (Corollary 3), whose values mu and
nu can be computed from the cosines alone; Appendix C's lock-onto-cylinder solves g = mu,
h = nu at W = 0.

Functions take components (floats or arrays) in the canonical frame (see
:class:`track.cylinder.CanonicalPoints`).
"""

from __future__ import annotations

import math

from .cosines import eta_squared


def sigma(omega, x, y):
    """Sigma(omega; x, y) = sin(omega)(y^2 - x^2) + cos(omega)(2 x y)."""
    return math.sin(omega) * (y * y - x * x) + math.cos(omega) * (2.0 * x * y)


def theorem1_AB(phi_a, phi_b, phi_c, x, y):
    """A and B of Theorem 1, equations (4) and (5), for the ordered triple (phi_a, phi_b, phi_c).

    The triple (phi1, phi2, phi3) pairs with the left side (d1^2 s2^2 - d2^2 s1^2) / eta^2;
    cycling the subscripts cycles both sides.
    """
    xa, ya = math.cos(phi_a), math.sin(phi_a)
    xb, yb = math.cos(phi_b), math.sin(phi_b)
    xc, yc = math.cos(phi_c), math.sin(phi_c)
    psi = (phi_a + phi_b + 2.0 * phi_c) / 2.0
    csc = 1.0 / math.sin((phi_a - phi_b) / 2.0)
    da2 = (xb - xc) ** 2 + (yb - yc) ** 2
    db2 = (xc - xa) ** 2 + (yc - ya) ** 2
    A = csc * sigma(psi, x + xc, y + yc)
    B = (da2 - db2) / 4.0 - csc * sigma(psi, x - (xa + xb) / 2.0, y - (ya + yb) / 2.0)
    return A, B


def theorem1_left_sides(c1, c2, c3, k):
    """The three left sides of Theorem 1 from the cosines, in the cyclic order of the f's:

    (D1 S2 - D2 S1) / eta^2, (D2 S3 - D3 S2) / eta^2, (D3 S1 - D1 S3) / eta^2 with S_j = s_j^2.
    """
    e2 = eta_squared(c1, c2, c3)
    S1, S2, S3 = 1.0 - c1 * c1, 1.0 - c2 * c2, 1.0 - c3 * c3
    return ((k.D1 * S2 - k.D2 * S1) / e2,
            (k.D2 * S3 - k.D3 * S2) / e2,
            (k.D3 * S1 - k.D1 * S3) / e2)


def mu_nu(c1, c2, c3, k):
    """mu = g and nu = h of section 5.1 computed from measured cosines (Theorem 1 at the camera).

    f(phi1, phi2, phi3) = (t1 - t2)(1 + t3^2) [A + B W], and Theorem 1 gives A + B W from the
    cosines; g = (f1 + f2 + f3) / 3, h = (t3 f1 + t1 f2 + t2 f3) / t_sigma.
    """
    L1, L2, L3 = theorem1_left_sides(c1, c2, c3, k)
    f1 = (k.t1 - k.t2) * (1.0 + k.t3 * k.t3) * L1
    f2 = (k.t2 - k.t3) * (1.0 + k.t1 * k.t1) * L2
    f3 = (k.t3 - k.t1) * (1.0 + k.t2 * k.t2) * L3
    mu = (f1 + f2 + f3) / 3.0
    nu = (k.t3 * f1 + k.t1 * f2 + k.t2 * f3) / k.t_sigma
    return mu, nu


def mu_appendix_c(c1, c2, c3, k):
    """Appendix C's closed form for mu (an independent route to the same value as :func:`mu_nu`)."""
    e2 = eta_squared(c1, c2, c3)
    S1, S2, S3 = 1.0 - c1 * c1, 1.0 - c2 * c2, 1.0 - c3 * c3
    t1, t2, t3 = k.t1, k.t2, k.t3
    return 4.0 * ((t1 - t2) * (t1 - t3) * (t2 + t3 - 2 * t1) * S1 / (1 + t1 * t1)
                  + (t2 - t3) * (t2 - t1) * (t3 + t1 - 2 * t2) * S2 / (1 + t2 * t2)
                  + (t3 - t1) * (t3 - t2) * (t1 + t2 - 2 * t3) * S3 / (1 + t3 * t3)) / (3.0 * e2)


def corollary3_gh(x, y, W, k):
    """g and h of Corollary 3 as polynomials in x, y and W (valid when t1 + t2 + t3 = 0)."""
    tp, ts = k.t_pi, k.t_sigma
    g = (tp * (1 - W) * (x * x - y * y) + (2 + ts) * (1 - W) * x * y + 2 * tp * (1 - 2 * W) * x
         + (2 * (1 + W) + ts * (1 - W)) * y - 3 * tp * (1 + W))
    h = ((2 + ts) * (1 - W) * (y * y - x * x) / 2 + 2 * tp * (1 - W) * x * y
         + (2 + ts - 4 * W) * x - 2 * tp * (1 + W) * y + (6 - ts) * (1 + W) / 2)
    return g, h
