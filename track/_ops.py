"""Elementwise helpers that work on Python floats (fast scalar path) and numpy arrays (batches).

The kernels of ``track/`` are written once, in components (x, y, z, r1, r2, r3, ...), with only
arithmetic and these helpers, so the same code serves one track (floats, no numpy overhead) and
N tracks (arrays of shape (N,)).
"""

from __future__ import annotations

import math

import numpy as np


def sqrt(v):
    return math.sqrt(v) if type(v) is float else np.sqrt(v)


def sqrt0(v):
    """sqrt(max(v, 0))."""
    if type(v) is float:
        return math.sqrt(v) if v > 0.0 else 0.0
    return np.sqrt(np.maximum(v, 0.0))


def where(cond, a, b):
    if type(cond) is bool:
        return a if cond else b
    return np.where(cond, a, b)


def clip_away_from_zero(v, limit):
    """v, or sign(v) * limit when |v| < limit (Appendix B's JCLIP); sign(0) counts as +."""
    if type(v) is float:
        if abs(v) < limit:
            return limit if v >= 0.0 else -limit
        return v
    return np.where(np.abs(v) < limit, np.where(v >= 0.0, limit, -limit), v)


def is_negative(v):
    return v < 0.0 if type(v) is float else np.asarray(v) < 0.0


def side(z):
    """-1.0 below the control points' plane, +1.0 above: the sign of z, with -0.0 counted below
    (a point clamped onto the plane from below keeps its side)."""
    return math.copysign(1.0, z) if type(z) is float else np.copysign(1.0, z)


def cos(v):
    return math.cos(v) if type(v) is float else np.cos(v)


def sin(v):
    return math.sin(v) if type(v) is float else np.sin(v)


def maximum(a, b):
    if type(a) is float and type(b) is float:
        return a if a >= b else b
    return np.maximum(a, b)


def largest_unit(*vectors):
    """The 3-vector of largest norm among the given ones, normalised (elementwise for arrays);
    a zero vector stays zero."""
    best = vectors[0]
    bn = best[0] ** 2 + best[1] ** 2 + best[2] ** 2
    for vec in vectors[1:]:
        n = vec[0] ** 2 + vec[1] ** 2 + vec[2] ** 2
        take = n > bn
        best = tuple(where(take, a, b) for a, b in zip(vec, best))
        bn = where(take, n, bn)
    s = sqrt(bn)
    s = where(s == 0.0, 1.0, s)
    return best[0] / s, best[1] / s, best[2] / s
