"""Orientation from position (Rieck, section 2.1): the rotation carrying the measured bearings
onto the world directions from the camera to the control points.

Closed form, symmetric in the three points: both triples of unit vectors (bearings b_j in the
camera frame, u_j = (P_j - C) / |P_j - C| in the world) get the same orthonormal triad, built from
their sum m and the normal n of the triangle through their tips, e1 = m / |m|,
e2 = (n - (n . e1) e1) / |...|, e3 = e1 x e2. Both m and n commute with rotations, so for exact
data R_world_cam = E_world E_cam^T is the exact rotation; for noisy bearings it is a symmetric
estimate close to the least-squares (Kabsch) rotation.
"""

from __future__ import annotations

import math

import numpy as np


def _triad_np(V: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rows = three unit vectors -> (..., 3, 3) triad with columns e1, e2, e3."""
    m = V.sum(axis=-2)
    n = np.cross(V[..., 1, :] - V[..., 0, :], V[..., 2, :] - V[..., 0, :])
    e1 = m / np.linalg.norm(m, axis=-1, keepdims=True)
    n = n - np.sum(n * e1, axis=-1, keepdims=True) * e1
    e2 = n / np.linalg.norm(n, axis=-1, keepdims=True)
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


def rotation_from_bearings(bearings_cam: np.ndarray, C_world: np.ndarray,
                           points_world: np.ndarray) -> np.ndarray:
    """R_world_cam (..., 3, 3) from bearings (..., 3, 3) and the centre C_world (..., 3)."""
    U = points_world - np.asarray(C_world)[..., None, :]
    U = U / np.linalg.norm(U, axis=-1, keepdims=True)
    return _triad_np(U) @ np.swapaxes(_triad_np(np.asarray(bearings_cam)), -1, -2)


def _triad(b):
    """The same triad for one frame, in plain floats: b is ((x, y, z),) * 3."""
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = b
    mx, my, mz = ax + bx + cx, ay + by + cy, az + bz + cz
    s = 1.0 / math.sqrt(mx * mx + my * my + mz * mz)
    mx, my, mz = mx * s, my * s, mz * s
    px, py, pz = bx - ax, by - ay, bz - az
    qx, qy, qz = cx - ax, cy - ay, cz - az
    nx, ny, nz = py * qz - pz * qy, pz * qx - px * qz, px * qy - py * qx
    d = nx * mx + ny * my + nz * mz
    nx, ny, nz = nx - d * mx, ny - d * my, nz - d * mz
    s = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx * s, ny * s, nz * s
    return (mx, my, mz), (nx, ny, nz), (my * nz - mz * ny, mz * nx - mx * nz, mx * ny - my * nx)


def rotation_from_bearings_scalar(bearings, C, points):
    """One frame in plain floats: bearings and points as 3 x 3 nested lists/tuples, C a 3-tuple.

    Returns R_world_cam as a nested 3 x 3 list (row-major).
    """
    cx, cy, cz = C
    U = []
    for px, py, pz in points:
        ux, uy, uz = px - cx, py - cy, pz - cz
        s = 1.0 / math.sqrt(ux * ux + uy * uy + uz * uz)
        U.append((ux * s, uy * s, uz * s))
    w1, w2, w3 = _triad(U)
    b1, b2, b3 = _triad(bearings)
    # R = E_w E_b^T = sum_k w_k b_k^T.
    return [[w1[i] * b1[j] + w2[i] * b2[j] + w3[i] * b3[j] for j in range(3)] for i in range(3)]
