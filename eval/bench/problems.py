"""Random and degenerate P3P problems with ground truth, shared by the solver tests and benchmark.

``poselib_problems`` follows PoseLib's ``benchmark/problem_generator.cc``: image points uniform
in a 75 degree field of view, depths uniform in [0.1, 10], a uniformly random rotation and
t uniform in [-1, 1]^3, with x_cam = R X + t. The degenerate families put Gao & Chen's
special conditions (section 2.2) into the bearings and distances exactly (up to rounding).
Every generator returns a :class:`Problems` with (N, 3, 3) bearings and points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from track.synthetic import random_rotation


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
