"""Gao & Chen's solution classification (sections 3 and 4): how many solutions P3P has.

Symbols as in :mod:`track.solvers.gao_chen`: p = cos(alpha), q = cos(beta), r = cos(gamma) are the
cosines of the angles at the camera (p = c1 = b2.b3, q = c2 = b3.b1, r = c3 = b1.b2); a, b, c the
sides opposite P1, P2, P3. Every function takes floats or numpy arrays (broadcast) and returns
integer counts (or booleans); values on a region's boundary follow the paper's statements.

* Section 4.1, a = b = c and q = r: :func:`count_equilateral` from components ES1 and ES2.
* Section 4.2, b = c and r = q: :func:`count_isosceles` from ES3 and ES4. Two bounds as printed
  disagree with the solver: ES3's "cos A + q^2/2" (right only at cos A = 1/2) and ES4's
  "(cos A - 1)/(2 q^2)" (which does not even reduce to section 4.1's -1/(2 q^2) at
  cos A = 1/2). Re-deriving them from ES3 and ES4 (ES3's discriminant; ES4's |C3| > C1 > 0)
  gives cos A + q^2 (1 - cos A) and -(1 - cos A)/q^2, which reduce to 4.1's and agree with
  the solver. ``printed=True`` evaluates the bounds as printed, for comparison.
  (ES3's third polynomial must then read (p - 1) z^2 + 1 - cos A: with y = z the first
  equation of PS2 gives 2 (1 - p) z^2 = 2 - 2 cos A.)
* Theorem 4: if alpha, beta, gamma are all obtuse there is at most one solution, and exactly
  one if moreover the triangle's angles satisfy A < alpha, B < beta, C < gamma.
"""

from __future__ import annotations

import numpy as np


def _reality_equilateral(p, q):
    # (2) for a = b = c, q = r: -1 < p < 1, -1 < q < 1, 2 q^2 - 1 < p
    return (-1 < p) & (p < 1) & (-1 < q) & (q < 1) & (2 * q * q - 1 < p)


def count_es1(p, q, cos_A=0.5, printed=False):
    """Positive solutions of ES1 (section 4.1) or ES3 (section 4.2: b = c = 1, cos A given).

    One: p < cos A, or q > 0 with p = cos A or p on the upper bound; two: q > 0 and
    cos A < p < upper bound, upper = cos A + q^2 (1 - cos A) ((1 + q^2)/2 in section 4.1;
    ``printed=True`` uses section 4.2's printed cos A + q^2/2).
    """
    p, q, cA = np.broadcast_arrays(*(np.asarray(v, float) for v in (p, q, cos_A)))
    upper = cA + q * q / 2 if printed else cA + q * q * (1 - cA)
    two = (q > 0) & (cA < p) & (p < upper)
    one = (p < cA) | ((q > 0) & ((p == cA) | (p == upper)))
    return np.where(two, 2, np.where(one, 1, 0))


def count_es2(p, q, cos_A=0.5, printed=False):
    """Positive solutions of ES2 (section 4.1) or ES4 (4.2): two iff
    q > sqrt((1 - cos A)/2) and p > 2 - cos A - (1 - cos A)/q^2 (section 4.1: q > 1/2 and
    p > 3/2 - 1/(2 q^2); ``printed=True`` uses 4.2's printed (cos A - 1)/(2 q^2)), else none."""
    p, q, cA = np.broadcast_arrays(*(np.asarray(v, float) for v in (p, q, cos_A)))
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = 2 - cA + (cA - 1) / (2 * q * q) if printed else 2 - cA - (1 - cA) / (q * q)
        two = (q > np.sqrt((1 - cA) / 2)) & (p > bound)
    return np.where(two, 2, 0)


def count_equilateral(p, q):
    """Section 4.1 (a = b = c, q = r): number of solutions of P3P, 0 outside conditions (2).

    1) four iff 1 > q > 1/2, (1 + q^2)/2 > p > 1/2 and p > 3/2 - 1/(2 q^2); 2) three, 3) two,
    4) one as listed there; this is ES1's count plus ES2's (Table 1).
    """
    p, q = np.broadcast_arrays(np.asarray(p, float), np.asarray(q, float))
    n = count_es1(p, q) + count_es2(p, q)
    return np.where(_reality_equilateral(p, q), n, 0)


def count_equilateral_as_listed(p, q):
    """Section 4.1's four-case list read literally (for testing it against ES1 + ES2)."""
    p, q = np.broadcast_arrays(np.asarray(p, float), np.asarray(q, float))
    s2, s3 = np.sqrt(2) / 2, np.sqrt(3) / 2
    L1, L2 = (1 + q * q) / 2, 2 * q * q - 1
    with np.errstate(divide="ignore", invalid="ignore"):
        L3 = 1.5 - 1 / (2 * q * q)
    four = (0.5 < q) & (q < 1) & (0.5 < p) & (p < L1) & (p > L3)
    three = ((0.5 < q) & (q < s2) & (L3 < p) & (p <= 0.5)) | ((0.5 < q) & (q < 1) & (p == L1))
    two = ((0 < q) & (q <= 0.5) & (0.5 < p) & (p < L1)) | \
        ((0.5 < q) & (q < 1) & (L1 < p) & (p < 1)) | \
        ((s2 < q) & (q < 1) & (0.5 < p) & (p <= L3) & (p > L2))
    one = ((((-s3 < q) & (q < 0.5)) | ((s2 <= q) & (q < s3))) & (L2 < p) & (p < 0.5)) | \
        ((0.5 < q) & (q < s2) & (L2 < p) & (p <= L3)) | \
        ((((0 < q) & (q <= 0.5)) | ((s2 <= q) & (q < s3))) & (p == 0.5)) | \
        ((0 < q) & (q <= 0.5) & (p == L1))
    return np.select([four, three, two, one], [4, 3, 2, 1], 0)


def count_isosceles(p, q, cos_A, printed=False):
    """Section 4.2 (b = c = 1, r = q, a^2 = 2 - 2 cos A): ES3's count plus ES4's.

    Returns 0 outside conditions (2): -1 < p, q < 1, alpha < 2 beta (2 q^2 - 1 < p),
    alpha + 2 beta < 2 pi, and 0 < A < pi.
    """
    p, q, cA = np.broadcast_arrays(*(np.asarray(v, float) for v in (p, q, cos_A)))
    al, be = np.arccos(np.clip(p, -1, 1)), np.arccos(np.clip(q, -1, 1))
    real = (-1 < p) & (p < 1) & (-1 < q) & (q < 1) & (al < 2 * be) & (al + 2 * be < 2 * np.pi) \
        & (-1 < cA) & (cA < 1)
    n = count_es1(p, q, cA, printed) + count_es2(p, q, cA, printed)
    return np.where(real, n, 0)


def theorem4(p, q, r, triangle_angles=None):
    """Theorem 4: (at_most_one, exactly_one) for angles with cosines p, q, r at the camera.

    at_most_one: alpha, beta, gamma all obtuse (p, q, r < 0). exactly_one: moreover
    A < alpha, B < beta, C < gamma for the triangle's angles (A, B, C) in radians, (..., 3).
    """
    p, q, r = np.broadcast_arrays(*(np.asarray(v, float) for v in (p, q, r)))
    obtuse = (p < 0) & (q < 0) & (r < 0)
    if triangle_angles is None:
        return obtuse, np.zeros_like(obtuse)
    T = np.asarray(triangle_angles, float)
    cams = np.stack([np.arccos(p), np.arccos(q), np.arccos(r)], axis=-1)
    return obtuse, obtuse & np.all(T < cams, axis=-1)
