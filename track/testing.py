"""Exact synthetic problems for tests and benchmarks: layouts, poses, bearings, crossings.

Nothing here is used by the trackers themselves; it generates inputs with known answers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cylinder import DangerCylinder

#: Rieck section 5.3: t = (4.3, -4.0, -0.3), points on the unit circle with t_j = tan(phi_j / 2).
PAPER_T = (4.3, -4.0, -0.3)


def points_on_circle(t=PAPER_T, radius: float = 1.0, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(3, 3) control points (cos phi_j, sin phi_j, 0) * radius + center with t_j = tan(phi_j/2)."""
    phi = 2.0 * np.arctan(np.asarray(t, dtype=float))
    P = np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], axis=1)
    return P * radius + np.asarray(center, dtype=float)


def look_at(C_world, target_world, up_world=(0.0, 0.0, 1.0)) -> np.ndarray:
    """R_world_cam of an OpenCV camera at C looking at target (x right, y down, z forward).

    Works on (3,) or (N, 3) inputs.
    """
    C = np.asarray(C_world, dtype=float)
    f = np.asarray(target_world, dtype=float) - C
    f = f / np.linalg.norm(f, axis=-1, keepdims=True)
    up = np.broadcast_to(np.asarray(up_world, dtype=float), f.shape)
    x = np.cross(f, up)
    bad = np.linalg.norm(x, axis=-1) < 1e-9
    if np.any(bad):  # looking along up: pick another up
        x = np.where(bad[..., None], np.cross(f, np.broadcast_to([1.0, 0.0, 0.0], f.shape)), x)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(f, x)
    return np.stack([x, y, f], axis=-1)


def bearings(points_world, C_world, R_world_cam) -> np.ndarray:
    """Exact unit bearings (..., 3, 3) of the control points seen from the pose(s)."""
    C = np.asarray(C_world, dtype=float)
    v = np.asarray(points_world, dtype=float) - C[..., None, :]
    v = v @ np.asarray(R_world_cam, dtype=float)  # R^T applied to row vectors
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_rotation(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Uniformly random rotation matrices, (3, 3) or (n, 3, 3)."""
    q = rng.normal(size=(1 if n is None else n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1).reshape(-1, 3, 3)
    return R[0] if n is None else R


@dataclass
class Crossing:
    """A straight camera path through the danger cylinder, with the camera looking at the tags.

    C_world (F, 3), R_world_cam (F, 3, 3); ``crossing_frame`` is the first frame past the
    cylinder; distances in world units.
    """

    C_world: np.ndarray
    R_world_cam: np.ndarray
    crossing_frame: int
    speed: float          # world units per frame
    angle_deg: float      # angle between the path and the cylinder's tangent plane


def straight_crossing(cylinder: DangerCylinder, rng: np.random.Generator, speed_R: float,
                      heights_R=(1.0, 4.0), min_angle_deg: float = 30.0,
                      start_distance_R: float = 0.3, frames_after: int = 20,
                      clearance_R: float = 0.06) -> Crossing:
    """A random straight path crossing the cylinder at height heights_R (in units of R).

    The crossing point is uniform around the cylinder and in height; the direction makes at
    least ``min_angle_deg`` with the cylinder's tangent plane there, goes inwards or outwards
    with equal probability, and may climb or descend (height stays within 0.5 R of the
    crossing's). The path starts ``start_distance_R`` from the cylinder (measured along it) and
    runs ``frames_after`` frames past the crossing; ``speed_R`` is the move per frame in R.
    A path that would come back within ``clearance_R`` of the cylinder (an inward chord reaching
    the far side) is cut before it does, so its last frame is clear of the cylinder.
    """
    R = cylinder.radius
    phi = rng.uniform(-np.pi, np.pi)
    h = rng.uniform(*heights_R)
    radial = np.array([np.cos(phi), np.sin(phi), 0.0])
    X_can = np.array([np.cos(phi), np.sin(phi), h])
    while True:
        d = rng.normal(size=3)
        d[2] *= 0.3
        d /= np.linalg.norm(d)
        angle = np.degrees(np.arcsin(min(1.0, abs(d @ radial))))
        if angle >= min_angle_deg:
            break
    if rng.random() < 0.5:
        d = -d
    step = speed_R
    n_before = int(np.ceil(start_distance_R / step))
    offset = rng.uniform(0.0, step)  # the crossing falls anywhere between two frames
    s = (np.arange(-n_before, frames_after + 1) * step - offset)
    P_can = X_can + s[:, None] * d
    first_past = n_before + 1  # s < 0 up to index n_before, > 0 from here on
    dist = np.abs(np.hypot(P_can[:, 0], P_can[:, 1]) - 1.0)
    turning = np.nonzero(np.diff(dist[first_past:]) < 0)[0]
    if turning.size:  # an inward chord: cut where it comes back near the far side
        i = first_past + turning[0]
        back = np.nonzero(dist[i:] < clearance_R)[0]
        if back.size:
            P_can, s = P_can[:i + back[0]], s[:i + back[0]]
    C = cylinder.to_world(P_can)
    Rw = look_at(C, cylinder.center_world, up_world=cylinder.axis_world)
    return Crossing(C, Rw, first_past, step * R, float(angle))


def crossing_final_error(points_world, seed: int, speed_range_R, config=None,
                         noise_rad: float = 0.0) -> float:
    """Track one random straight crossing (seeded) and return the final position error in R.

    The path is :func:`straight_crossing` at a speed drawn from ``speed_range_R``; bearings are
    exact or perturbed by Gaussian noise of ``noise_rad`` per component (then renormalised). The
    tracker starts at the true first position. Used by tests and benchmarks alike.
    """
    from .rieck import RieckTracker

    cyl = DangerCylinder(points_world)
    rng = np.random.default_rng(seed)
    cr = straight_crossing(cyl, rng, rng.uniform(*speed_range_R))
    B = bearings(points_world, cr.C_world, cr.R_world_cam)
    if noise_rad > 0:
        B = B + rng.normal(scale=noise_rad, size=B.shape)
        B /= np.linalg.norm(B, axis=-1, keepdims=True)
    trk = RieckTracker(points_world, config)
    trk.reset(cr.C_world[0])
    for i in range(1, len(B)):
        est = trk.step(B[i], C_true_world=cr.C_world[i])
    return float(np.linalg.norm(est.C_world - cr.C_world[-1]) / cyl.radius)
