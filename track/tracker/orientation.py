"""Orientation from position (Rieck, section 2.1): the rotation carrying the measured bearings
onto the world directions from the camera to the control points.

Closed form, symmetric in the three points: both triples of unit vectors (bearings b_j in the
camera frame, u_j = (P_j - C) / |P_j - C| in the world) get the same orthonormal triad, built from
their sum m and the normal n of the triangle through their tips, e1 = m / |m|,
e2 = (n - (n . e1) e1) / |...|, e3 = e1 x e2. Both m and n commute with rotations, so for exact
data R_world_cam = E_world E_cam^T is the exact rotation. With noisy bearings n is the weak part
(it only sets the roll about e1), so the roll is then set by the closed-form 2D Procrustes angle
of all three vectors about that axis, which keeps the result close to the least-squares (Kabsch)
rotation.

Written in components, so one frame runs on plain floats and N frames on (N,) arrays.
"""

from __future__ import annotations

import numpy as np

from .. import _ops


def _triad(a, b, c):
    """Orthonormal triad (e1, e2, e3) of three unit vectors given as component 3-tuples."""
    mx, my, mz = a[0] + b[0] + c[0], a[1] + b[1] + c[1], a[2] + b[2] + c[2]
    s = 1.0 / _ops.sqrt(mx * mx + my * my + mz * mz)
    mx, my, mz = mx * s, my * s, mz * s
    px, py, pz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    qx, qy, qz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    nx, ny, nz = py * qz - pz * qy, pz * qx - px * qz, px * qy - py * qx
    d = nx * mx + ny * my + nz * mz
    nx, ny, nz = nx - d * mx, ny - d * my, nz - d * mz
    # (Degenerate only for a camera absurdly far away; keep it finite rather than raise.)
    s = 1.0 / _ops.sqrt(_ops.maximum(nx * nx + ny * ny + nz * nz, 1e-300))
    nx, ny, nz = nx * s, ny * s, nz * s
    return (mx, my, mz), (nx, ny, nz), (my * nz - mz * ny, mz * nx - mx * nz, mx * ny - my * nx)


def _towards(p, C):
    """The unit vector from C to the point p (component 3-tuples)."""
    ux, uy, uz = p[0] - C[0], p[1] - C[1], p[2] - C[2]
    s = 1.0 / _ops.sqrt(ux * ux + uy * uy + uz * uz)
    return ux * s, uy * s, uz * s


def _roll_terms(b, u, e2, e3, a2, a3):
    """One vector's share of the roll's Procrustes sums: in (e2, e3) coordinates the bearing b
    is (p, q), in (a2, a3) the world direction u is (s, t); returns (p t - q s, p s + q t)."""
    p = b[0] * e2[0] + b[1] * e2[1] + b[2] * e2[2]
    q = b[0] * e3[0] + b[1] * e3[1] + b[2] * e3[2]
    s_ = u[0] * a2[0] + u[1] * a2[1] + u[2] * a2[2]
    t_ = u[0] * a3[0] + u[1] * a3[1] + u[2] * a3[2]
    return p * t_ - q * s_, p * s_ + q * t_


def rotation_components(bearings, C, points):
    """R_world_cam as 3 rows of 3 components.

    bearings: three 3-tuples of components (camera frame); C: 3 components (world);
    points: three 3-tuples of floats (world). Components are floats or (N,) arrays. Written in
    arithmetic and :mod:`track._ops` alone, so the filter's far-step kernel compiles it as it is.
    """
    U = (_towards(points[0], C), _towards(points[1], C), _towards(points[2], C))
    w1, a2, a3 = _triad(U[0], U[1], U[2])
    e1, e2, e3 = _triad(bearings[0], bearings[1], bearings[2])
    # The triads agree on e1 (the mean direction, stable under noise); e2 comes from the normal
    # of the tips' triangle, which is noisy when the points subtend a small angle. So fix the
    # roll about w1 by the 2D Procrustes angle of the bearings' components across w1 and e1:
    # in (e2, e3) coordinates the bearing is (p, q), in (w2, w3) the world direction is (s, t),
    # and the best roll is atan2(sum(p t - q s), sum(p s + q t)).
    s1, c1 = _roll_terms(bearings[0], U[0], e2, e3, a2, a3)
    s2, c2 = _roll_terms(bearings[1], U[1], e2, e3, a2, a3)
    s3, c3 = _roll_terms(bearings[2], U[2], e2, e3, a2, a3)
    sin_sum = ((0.0 + s1) + s2) + s3
    cos_sum = ((0.0 + c1) + c2) + c3
    inv = 1.0 / _ops.sqrt(_ops.maximum(sin_sum * sin_sum + cos_sum * cos_sum, 1e-300))
    sn, cs = sin_sum * inv, cos_sum * inv
    # Rotating by the roll maps e2 -> cs w2 + sn w3 and e3 -> -sn w2 + cs w3; R = sum v_k e_k^T.
    (a2x, a2y, a2z), (a3x, a3y, a3z) = a2, a3
    (e2x, e2y, e2z), (e3x, e3y, e3z) = e2, e3
    v2 = (cs * a2x + sn * a3x, cs * a2y + sn * a3y, cs * a2z + sn * a3z)
    v3 = (cs * a3x - sn * a2x, cs * a3y - sn * a2y, cs * a3z - sn * a2z)
    e1x, e1y, e1z = e1
    return [[w1[i] * e1x + v2[i] * e2x + v3[i] * e3x, w1[i] * e1y + v2[i] * e2y + v3[i] * e3y,
             w1[i] * e1z + v2[i] * e2z + v3[i] * e3z] for i in (0, 1, 2)]


def rotation_from_bearings(bearings_cam, C_world, points_world) -> np.ndarray:
    """R_world_cam (3, 3) or (N, 3, 3) from bearings (.., 3, 3), centres (.., 3), points (3, 3)."""
    B = np.asarray(bearings_cam, dtype=float)
    C = np.asarray(C_world, dtype=float)
    if B.ndim == 2:
        return np.array(rotation_components(B.tolist(), C.tolist(),
                                            np.asarray(points_world, dtype=float).tolist()))
    bear = [tuple(np.ascontiguousarray(B[..., j, i]) for i in range(3)) for j in range(3)]
    cent = tuple(np.ascontiguousarray(C[..., i]) for i in range(3))
    rows = rotation_components(bear, cent, np.asarray(points_world, dtype=float).tolist())
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def rotation_from_bearings_scalar(bearings, C, points):
    """One frame in plain floats: nested 3 x 3 lists in, nested 3 x 3 list (row-major) out."""
    return rotation_components(bearings, C, points)
