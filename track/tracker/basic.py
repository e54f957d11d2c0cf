"""Rieck's basic-iteration method (Appendix B): one Newton-Raphson step on system (1).

From the previous distances (r1, r2, r3) and the measured cosines c^_j, the step is
Delta r = J^-1 (c^ - c(r)) with J = d c / d r, followed by system (2) for (x, y, z).

The printed Delta_0 r_j lost its signs, so the step is written from its derivation: J's diagonal
is zero, J^-1 = adj(J) / det(J), and det(J) = J_B / (4 r1^3 r2^3 r3^3) where J_B is Appendix B's
scalar J (see :func:`track.cosines.jacobian_scalar`). JCLIP bounds |J_B| away from zero as the
paper prescribes, which keeps the step finite on the danger cylinder (where J_B = 0).
"""

from __future__ import annotations

from .. import _ops
from ..cosines import cosines, distances, jacobian, jacobian_scalar, position_from_distances


def newton_delta(r1, r2, r3, c1h, c2h, c3h, k, jclip):
    """Delta r = J^-1 (c^ - c(r)) with Appendix B's JCLIP on J_B; returns (dr1, dr2, dr3)."""
    c1, c2, c3 = cosines(r1, r2, r3, k)
    e1, e2, e3 = c1h - c1, c2h - c2, c3h - c3
    a12, a13, a21, a23, a31, a32 = jacobian(r1, r2, r3, k)
    JB = _ops.clip_away_from_zero(jacobian_scalar(r1, r2, r3, k), jclip)
    scale = 4.0 * (r1 * r2 * r3) ** 3 / JB  # = 1 / det(J), clipped
    dr1 = (-a23 * a32 * e1 + a13 * a32 * e2 + a12 * a23 * e3) * scale
    dr2 = (a23 * a31 * e1 - a13 * a31 * e2 + a13 * a21 * e3) * scale
    dr3 = (a21 * a32 * e1 + a12 * a31 * e2 - a12 * a21 * e3) * scale
    return dr1, dr2, dr3


def basic_iteration(x, y, z, c1h, c2h, c3h, k, jclip=1e-50, steps=1, max_step=None, full=True):
    """Appendix B from the position (x, y, z); returns (x', y', z', r', c', Z').

    ``steps`` Newton steps are taken with the same measured cosines (the paper takes one per
    frame). ``max_step`` (None: unlimited, as in the paper) caps max_j |Delta r_j| by scaling the
    step down: near the danger cylinder J is nearly singular and an unbounded step can throw the
    estimate arbitrarily far. ``full=False`` skips the final distances and cosines (returned as
    None) for callers that only want the position. z' keeps the sign of z (the camera's side of the control points' plane); Z' < 0 (the
    new distances admit no real point) is clamped to z' = 0 and returned so callers can flag it.
    """
    side = _ops.side(z)
    r1, r2, r3 = distances(x, y, z, k)
    for n in range(steps):
        dr1, dr2, dr3 = newton_delta(r1, r2, r3, c1h, c2h, c3h, k, jclip)
        if max_step is not None:
            big = _ops.maximum(_ops.maximum(abs(dr1), abs(dr2)), abs(dr3))
            shrink = _ops.where(big > max_step, max_step / _ops.where(big > 0.0, big, 1.0), 1.0)
            dr1, dr2, dr3 = dr1 * shrink, dr2 * shrink, dr3 * shrink
        r1, r2, r3 = r1 + dr1, r2 + dr2, r3 + dr3
        x, y, Z = position_from_distances(r1 * r1, r2 * r2, r3 * r3, k)
        z = side * _ops.sqrt0(Z)
        if full or n + 1 < steps:
            # Recompute distances from the point so (r, c) describe a real position.
            r1, r2, r3 = distances(x, y, z, k)
    if not full:
        return x, y, z, None, None, Z
    c1, c2, c3 = cosines(r1, r2, r3, k)
    return x, y, z, (r1, r2, r3), (c1, c2, c3), Z
