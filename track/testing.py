"""Synthetic problems with known answers, for tests and benchmarks.

- layouts, poses, exact bearings and straight crossings of the danger cylinder;
- batches of P3P problems with ground truth (:class:`Problems`, (N, 3, 3) bearings and points):
  ``poselib_problems`` follows PoseLib's ``benchmark/problem_generator.cc`` (image points uniform
  in a 75 degree field of view, depths uniform in [0.1, 10], a uniformly random rotation, t
  uniform in [-1, 1]^3, x_cam = R X + t); the degenerate families put Gao & Chen's special
  conditions (section 2.2) into the bearings and distances exactly (up to rounding).

Nothing here is used by the trackers or solvers themselves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cylinder import DangerCylinder
from .pose import look_at  # noqa: F401  (the synthetic cameras look with it)
from .tracker.rieck import RieckTracker

#: Rieck section 5.3: t = (4.3, -4.0, -0.3), points on the unit circle with t_j = tan(phi_j / 2).
PAPER_T = (4.3, -4.0, -0.3)


def points_on_circle(t=PAPER_T, radius: float = 1.0, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(3, 3) control points (cos phi_j, sin phi_j, 0) * radius + center with t_j = tan(phi_j/2)."""
    phi = 2.0 * np.arctan(np.asarray(t, dtype=float))
    P = np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], axis=1)
    return P * radius + np.asarray(center, dtype=float)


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


# ---------------------------------------------------------------------------------------------
# P3P problems with ground truth
# ---------------------------------------------------------------------------------------------
@dataclass
class Problems:
    """N problems: bearings (N, 3, 3), points_world (N, 3, 3), ground truth world-to-camera
    R_cam_world (N, 3, 3) and t_cam (N, 3) (x_cam = R X + t)."""

    bearings: np.ndarray
    points_world: np.ndarray
    R_cam_world: np.ndarray
    t_cam: np.ndarray

    def __len__(self):
        return len(self.bearings)

    @property
    def C_world(self):
        return -np.einsum("nji,nj->ni", self.R_cam_world, self.t_cam)


def from_camera_points(Xc, rng):
    """Problems from camera-frame points (n, 3, 3) with a random pose of the world."""
    n = len(Xc)
    b = Xc / np.linalg.norm(Xc, axis=-1, keepdims=True)
    R = random_rotation(rng, n)
    t = rng.uniform(-1, 1, size=(n, 3))
    X = np.einsum("nji,nkj->nki", R, Xc - t[:, None])  # X = R^T (x_cam - t)
    return Problems(b, X, R, t)


def poselib_problems(n, seed=0, fov_deg=75.0):
    """PoseLib's benchmark generator (see the module docstring)."""
    rng = np.random.default_rng(seed)
    f = np.tan(np.radians(fov_deg) / 2)
    xy = rng.uniform(-f, f, size=(n, 3, 2))
    b = np.concatenate([xy, np.ones((n, 3, 1))], -1)
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    depth = rng.uniform(0.1, 10, size=(n, 3))
    return from_camera_points(b * depth[..., None], rng)


def bearings_with_cosines(p, q, r, rng):
    """(n, 3, 3) unit bearings with b2.b3 = p, b3.b1 = q, b1.b2 = r (random orientation)."""
    p, q, r = np.broadcast_arrays(p, q, r)
    G = np.stack([np.stack([np.ones_like(p), r, q], -1), np.stack([r, np.ones_like(p), p], -1),
                  np.stack([q, p, np.ones_like(p)], -1)], -2)
    L = np.linalg.cholesky(G)  # rows have the Gram matrix G
    return np.einsum("nij,nkj->nik", L, random_rotation(rng, len(p)))


def _cosines(rng, n, zero=(), tie=None):
    """Random cosines of a valid trihedron, some set to zero; tie = 'q=rp' etc. enforced."""
    out = []
    while len(out) < n:
        p, q, r = rng.uniform(-0.8, 0.8, size=3)
        if "p" in zero:
            p = 0.0
        if "q" in zero:
            q = 0.0
        if "r" in zero:
            r = 0.0
        if tie == "q=rp":
            q = r * p
        elif tie == "r=pq":
            r = p * q
        G = np.array([[1, r, q], [r, 1, p], [q, p, 1]])
        if np.linalg.eigvalsh(G).min() > 0.05:
            out.append((p, q, r))
    return np.array(out).T


def _abc(x, y, z, p, q, r):
    """Gao & Chen's A, B, C from distances and cosines (equation (3))."""
    A = x * x + y * z * p - z * x * q - x * y * r
    B = y * y + z * x * q - y * z * p - x * y * r
    C = z * z + x * y * r - y * z * p - z * x * q
    return A, B, C


def _rotation_to_z(v):
    """A rotation taking direction v to +z."""
    v = v / np.linalg.norm(v)
    k = np.cross(v, [0.0, 0.0, 1.0])
    s, c = np.linalg.norm(k), v[2]
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k /= s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def degenerate_problems(family: str, n: int, seed: int = 0) -> Problems:
    """Problems with one of Gao & Chen's special conditions holding exactly.

    Families: ``"orthogonal"`` (p = q = r = 0, TS7), ``"q=r=0"`` (TS5), ``"I2=0"``,
    ``"I3=0"``, ``"I4=0"`` (a root of I_i as a quadratic in z), ``"p=0,I2=0"`` (TS6),
    ``"rp=q,B=0"`` (TS3 and TS11), ``"pq=r,C=0"`` (TS4 and TS10), ``"r=0,C=0"`` (TS9),
    ``"p=q=0,B=0"`` (TS12). Cameras are turned so that the bearings' mean direction is the
    optical axis (OpenCV's solvers need image points in front of the camera).
    """
    rng = np.random.default_rng(seed)
    zero, tie, cond = {
        "orthogonal": ("pqr", None, None), "q=r=0": ("qr", None, None),
        "I2=0": ((), None, "I2"), "I3=0": ((), None, "I3"), "I4=0": ((), None, "I4"),
        "p=0,I2=0": ("p", None, "I2"), "rp=q,B=0": ((), "q=rp", "B"),
        "pq=r,C=0": ((), "r=pq", "C"), "r=0,C=0": ("r", None, "C"),
        "p=q=0,B=0": ("pq", None, "B"),
    }[family]
    rows = []
    while len(rows) < n:
        p, q, r = _cosines(rng, 1, zero, tie)[:, 0]
        x, y = rng.uniform(0.5, 5, size=2)
        if cond is None:
            z = rng.uniform(0.5, 5)
        elif cond in ("B", "C"):
            # B = y^2 - x y r - y z p + z x q and C = z^2 + x y r - y z p - z x q, solved for z
            if cond == "B":
                den = x * q - y * p
                if zero == "pq":  # B = y (y - x r): take y = x r
                    y, z = x * r, rng.uniform(0.5, 5)
                else:
                    z = (x * y * r - y * y) / den if den != 0 else -1.0
            else:
                zs = np.roots([1.0, -(y * p + x * q), x * y * r])
                zs = zs[np.isreal(zs)].real
                z = rng.choice(zs) if len(zs) else -1.0
        else:
            # I_i as a polynomial in z: sample three z and fit the quadratic exactly
            def Ii(zv):
                A, B, C = _abc(x, y, zv, p, q, r)
                return {"I2": C * q * (r * p - q) + B * r * (r - p * q),
                        "I3": C * p * (r * q - p) + A * r * (r - p * q),
                        "I4": B * p * (r * q - p) + A * q * (q - r * p)}[cond]
            zz = np.array([0.0, 1.0, 2.0])
            coef = np.polyfit(zz, [Ii(v) for v in zz], 2)
            zs = np.roots(coef)
            zs = zs[np.isreal(zs)].real
            zs = zs[zs > 0]
            z = rng.choice(zs) if len(zs) else -1.0
        if z <= 0.05 or z > 50 or y <= 0.05:
            continue
        b = bearings_with_cosines(np.array([p]), np.array([q]), np.array([r]), rng)[0]
        b = b @ _rotation_to_z(b.sum(0)).T
        if np.any(b[:, 2] <= 0.05):
            continue
        Xc = b * np.array([x, y, z])[:, None]
        rows.append(Xc)
    Xc = np.array(rows)
    return from_camera_points(Xc, rng)


DEGENERATE_FAMILIES = ("orthogonal", "q=r=0", "I2=0", "I3=0", "I4=0", "p=0,I2=0", "rp=q,B=0",
                       "pq=r,C=0", "r=0,C=0", "p=q=0,B=0")


def danger_cylinder_problems(n: int, seed: int = 0, offset: float = 0.0) -> Problems:
    """Cameras at distance ``offset`` (in circumradii) outside the danger cylinder of a random
    triangle on the unit circle, heights 1 to 4, looking at the points' centroid."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        phi = np.sort(rng.uniform(-np.pi, np.pi, 3))
        P = np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], 1)
        a = rng.uniform(-np.pi, np.pi)
        C = np.array([(1 + offset) * np.cos(a), (1 + offset) * np.sin(a), rng.uniform(1, 4)])
        fwd = P.mean(0) - C
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, [0, 0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        R_wc = np.stack([right, down, fwd], 1)
        out.append((P, R_wc, C))
    P = np.array([o[0] for o in out])
    R_wc = np.array([o[1] for o in out])
    C = np.array([o[2] for o in out])
    v = np.einsum("nji,nkj->nki", R_wc, P - C[:, None])
    b = v / np.linalg.norm(v, axis=-1, keepdims=True)
    R = np.swapaxes(R_wc, 1, 2)
    return Problems(b, P, R, -np.einsum("nij,nj->ni", R, C))


def ground_truth_found(sol, prob: Problems, tol: float = 1e-6):
    """(N,) bool: some valid solution has ||R - Rgt||_F + ||t - tgt|| < tol (PoseLib's test)."""
    Rcw = np.swapaxes(sol.R_world_cam, -1, -2)
    t = -np.einsum("nkij,nkj->nki", Rcw, sol.C_world)
    err = np.linalg.norm(Rcw - prob.R_cam_world[:, None], axis=(-1, -2)) + \
        np.linalg.norm(t - prob.t_cam[:, None], axis=-1)
    err = np.where(sol.valid, err, np.inf)
    return err.min(axis=1) < tol
