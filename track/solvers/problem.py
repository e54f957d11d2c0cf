"""Gao & Chen's parameters of a P3P problem and the three laws of cosines, system (1).

    y^2 + z^2 - 2 y z p = a^2,   z^2 + x^2 - 2 z x q = b^2,   x^2 + y^2 - 2 x y r = c^2,

in Gao & Chen's symbols: x, y, z are the distances from the optical centre to P1, P2, P3;
p = c1 = b2.b3, q = c2 = b3.b1, r = c3 = b1.b2 the cosines of the angles at the camera (Rieck's
naming, :mod:`track.conventions`); a = d1 = |P2 P3|, b = d2 = |P3 P1|, c = d3 = |P1 P2|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Problem:
    """Gao & Chen's parameters of N problems, normalised so that the longest side is 1.

    p, q, r : (N,) cosines; a2, b2, c2 : (N,) squared sides; A, B, C : (N,) Gao & Chen's
    (b^2 + c^2 - a^2)/2, (c^2 + a^2 - b^2)/2, (a^2 + b^2 - c^2)/2; scale : (N,) the longest side
    in world units (distances are returned multiplied by it).
    """

    p: np.ndarray
    q: np.ndarray
    r: np.ndarray
    a2: np.ndarray
    b2: np.ndarray
    c2: np.ndarray
    scale: np.ndarray

    @property
    def A(self):
        return (self.b2 + self.c2 - self.a2) / 2.0

    @property
    def B(self):
        return (self.c2 + self.a2 - self.b2) / 2.0

    @property
    def C(self):
        return (self.a2 + self.b2 - self.c2) / 2.0

    @classmethod
    def from_cosines_and_sides(cls, cosines, sides):
        """cosines (N, 3) = (p, q, r); sides (N, 3) = (a, b, c) in world units."""
        cos = np.asarray(cosines, dtype=float).reshape(-1, 3)
        s = np.asarray(sides, dtype=float).reshape(-1, 3)
        scale = s.max(axis=1)
        sn = s / scale[:, None]
        sq = sn * sn
        return cls(cos[:, 0], cos[:, 1], cos[:, 2], sq[:, 0], sq[:, 1], sq[:, 2], scale)


def sides_of(points_world: np.ndarray) -> np.ndarray:
    """(..., 3, 3) control points -> (..., 3) sides (a, b, c) = (|P2P3|, |P3P1|, |P1P2|)."""
    P = np.asarray(points_world, dtype=float)
    return np.linalg.norm(P[..., [1, 2, 0], :] - P[..., [2, 0, 1], :], axis=-1)


def law_of_cosines(x, y, z, p, q, r, a2, b2, c2):
    """System (1)'s three residuals at distances x, y, z (floats or arrays, broadcast)."""
    return (y * y + z * z - 2 * y * z * p - a2,
            z * z + x * x - 2 * z * x * q - b2,
            x * x + y * y - 2 * x * y * r - c2)


def law_of_cosines_residual(dist, prob: Problem):
    """System (1)'s residuals (N, k, 3) for distances (N, k, 3) (normalised units)."""
    par = (v[:, None] for v in (prob.p, prob.q, prob.r, prob.a2, prob.b2, prob.c2))
    return np.stack(law_of_cosines(dist[..., 0], dist[..., 1], dist[..., 2], *par), axis=-1)
