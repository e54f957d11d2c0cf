"""Orientation from position (Rieck, section 2.1): the rotation carrying the measured bearings
onto the world directions from the camera to the control points.

Closed form, symmetric in the three points: both triples of unit vectors (bearings b_j in the
camera frame, u_j = (P_j - C) / |P_j - C| in the world) get the same orthonormal triad, built from
their sum m and the normal n of the triangle through their tips, e1 = m / |m|,
e2 = (n - (n . e1) e1) / |...|, e3 = e1 x e2. Both m and n commute with rotations, so for exact
data R_world_cam = E_world E_cam^T is the exact rotation; for noisy bearings it is a symmetric
estimate close to the least-squares (Kabsch) rotation.

Written in components, so one frame runs on plain floats and N frames on (N,) arrays.
"""

from __future__ import annotations

import numpy as np

from . import _ops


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
    s = 1.0 / _ops.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx * s, ny * s, nz * s
    return (mx, my, mz), (nx, ny, nz), (my * nz - mz * ny, mz * nx - mx * nz, mx * ny - my * nx)


def rotation_components(bearings, C, points):
    """R_world_cam as 3 rows of 3 components.

    bearings: three 3-tuples of components (camera frame); C: 3 components (world);
    points: three 3-tuples of floats (world). Components are floats or (N,) arrays.
    """
    U = []
    for px, py, pz in points:
        ux, uy, uz = px - C[0], py - C[1], pz - C[2]
        s = 1.0 / _ops.sqrt(ux * ux + uy * uy + uz * uz)
        U.append((ux * s, uy * s, uz * s))
    w1, w2, w3 = _triad(*U)
    b1, b2, b3 = _triad(*bearings)
    # R = E_w E_b^T = sum_k w_k b_k^T.
    return [[w1[i] * b1[j] + w2[i] * b2[j] + w3[i] * b3[j] for j in range(3)] for i in range(3)]


def rotation_from_bearings(bearings_cam, C_world, points_world) -> np.ndarray:
    """R_world_cam (3, 3) or (N, 3, 3) from bearings (.., 3, 3), centres (.., 3), points (3, 3)."""
    B = np.asarray(bearings_cam, dtype=float)
    C = np.asarray(C_world, dtype=float)
    bear = [tuple(np.ascontiguousarray(B[..., j, i]) for i in range(3)) for j in range(3)]
    cent = tuple(np.ascontiguousarray(C[..., i]) for i in range(3))
    rows = rotation_components(bear, cent, np.asarray(points_world, dtype=float).tolist())
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def rotation_from_bearings_scalar(bearings, C, points):
    """One frame in plain floats: nested 3 x 3 lists in, nested 3 x 3 list (row-major) out."""
    return rotation_components(bearings, C, points)
