"""Grunert's 1841 solution of P3P: the classical quartic in v = s3 / s1.

Notation of Grunert as restated by Haralick et al. (1994), which Rieck's section 5.4 uses as a
baseline: s1, s2, s3 are the distances to P1, P2, P3 (Gao & Chen's x, y, z); a = |P2 P3|,
b = |P1 P3|, c = |P1 P2|; alpha, beta, gamma the angles at the camera opposite a, b, c, so
cos(alpha) = c1 = p, cos(beta) = c2 = q, cos(gamma) = c3 = r. With s2 = u s1 and s3 = v s1,

    s1^2 = a^2 / (u^2 + v^2 - 2 u v cos(alpha)) = b^2 / (1 + v^2 - 2 v cos(beta))
         = c^2 / (1 + u^2 - 2 u cos(gamma)),

two equations in u and v; eliminating u gives A4 v^4 + A3 v^3 + A2 v^2 + A1 v + A0 = 0, each
real positive root v gives u linearly, then s1, s2, s3. The selection of section 5.4 (the
solution nearest the previous estimate) and the locking variant live in :mod:`track.baselines`.
"""

from __future__ import annotations

import numpy as np

from .problem import Problem
from .roots import real_quartic_roots


def grunert_quartic(p, q, r, a2, b2, c2):
    """(A4, A3, A2, A1, A0) of Grunert's quartic in v (Haralick et al. 1994, eq. for A0..A4).

    p, q, r = cos(alpha), cos(beta), cos(gamma); a2, b2, c2 the squared sides (arrays).
    """
    k1 = (a2 - c2) / b2  # (a^2 - c^2) / b^2
    k2 = (a2 + c2) / b2  # (a^2 + c^2) / b^2
    A4 = (k1 - 1) ** 2 - 4 * c2 / b2 * p * p
    A3 = 4 * (k1 * (1 - k1) * q - (1 - k2) * p * r + 2 * c2 / b2 * p * p * q)
    A2 = 2 * (k1 * k1 - 1 + 2 * k1 * k1 * q * q + 2 * (b2 - c2) / b2 * p * p
              - 4 * k2 * p * q * r + 2 * (b2 - a2) / b2 * r * r)
    A1 = 4 * (-k1 * (1 + k1) * q + 2 * a2 / b2 * r * r * q - (1 - k2) * p * r)
    A0 = (1 + k1) ** 2 - 4 * a2 / b2 * r * r
    return A4, A3, A2, A1, A0


def distances_from_ratio(v, p, q, r, k1, b2):
    """(s1, s2, s3) for a root v = s3 / s1 of Grunert's quartic, k1 = (a^2 - c^2) / b^2: u = s2 / s1
    from the two conics with u^2 eliminated, then s1 from the second (Haralick et al. 1994).
    Floats or arrays (broadcast); the compiled Gao & Chen calls it too."""
    u = ((-1 + k1) * v * v - 2 * k1 * q * v + 1 + k1) / (2 * (r - v * p))
    s1 = np.sqrt(b2 / (1 + v * v - 2 * v * q))
    return s1, u * s1, v * s1


def grunert_distances(prob: Problem):
    """Candidate distances (N, 4, 3) and mask (N, 4) from Grunert's quartic.

    Returns also an empty ``extra`` triple, for the interface of
    :func:`track.solvers.finish.finish`.
    """
    p, q, r, a2, b2, c2 = prob.p, prob.q, prob.r, prob.a2, prob.b2, prob.c2
    coeffs = np.stack(np.broadcast_arrays(*grunert_quartic(p, q, r, a2, b2, c2)), axis=-1)
    v, real, _ = real_quartic_roots(coeffs)
    P, Q, R = p[:, None], q[:, None], r[:, None]
    k1 = ((a2 - c2) / b2)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.stack(distances_from_ratio(v, P, Q, R, k1, b2[:, None]), axis=-1)
    ok = real & (v > 0) & np.all(np.isfinite(d), axis=-1)
    return d, ok, (np.zeros(0, int), np.zeros((0, 0, 3)), np.zeros((0, 0), bool))
