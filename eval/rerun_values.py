"""The per-frame values the rerun recording shows, from the estimate records and the truth.

Records are the rows of ``estimates/<method>.jsonl`` on the sequence's frames (None: no row).
Positions are in world units, errors in R or degrees, pixels in rerun's convention.
"""

from __future__ import annotations

import numpy as np

from .metrics import CHI2_3DOF_95

OPENCV_TO_RERUN_PX = 0.5     # rerun's pixel (0, 0) spans [0, 1]; OpenCV's is centred on 0
#: The lock-state plot: method k of n sits on lane n - 1 - k, raised by LANE["locked"] while
#: locked and lowered by LANE["lost"] where it has no pose.
LANE = {"unlocked": 0.0, "locked": 0.6, "lost": -0.3}

def _rows(records: list[dict | None], key: str, shape: tuple) -> np.ndarray:
    """(F, *shape) of each record's ``key``; NaN where a record, or its value, is missing, of
    the wrong shape or not finite."""
    out = np.full((len(records), *shape), np.nan)
    for k, r in enumerate(records):
        v = None if r is None else r.get(key)
        if v is not None:
            try:
                a = np.asarray(v, float)
            except (TypeError, ValueError):
                continue
            if a.shape == shape:
                out[k] = a
    out[~np.isfinite(out).reshape(len(records), -1).all(axis=1)] = np.nan
    return out


def positions(records: list[dict | None]) -> np.ndarray:
    """(F, 3) estimated optical centres; NaN rows where there is no (finite) position."""
    return _rows(records, "C_world", (3,))


def position_errors(records: list[dict | None], C_world_true: np.ndarray) -> np.ndarray:
    """(F,) distance between estimated and true optical centres; NaN where there is no pose."""
    return np.linalg.norm(positions(records) - np.asarray(C_world_true, float), axis=1)


def rotation_errors_deg(records: list[dict | None], R_world_cam_true: np.ndarray) -> np.ndarray:
    """(F,) angle of R_est^T R_true in degrees; NaN where there is no pose."""
    R = _rows(records, "R_world_cam", (3, 3))
    trace = np.einsum("kji,kji->k", R, np.asarray(R_world_cam_true, float))  # tr(R^T R_true)
    return np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))


def log10_floored(values, floor: float) -> np.ndarray:
    """log10 of ``values``, at least log10(``floor``) (an exact answer stays on the plot)."""
    return np.log10(np.maximum(np.asarray(values, float), floor))


def lock_states(records: list[dict | None]) -> list[str]:
    """Per frame: ``"locked"``, ``"unlocked"`` or ``"lost"`` (no record or no position)."""
    lost = np.isnan(positions(records)[:, 0])
    return ["lost" if lost[k] else "locked" if r.get("state") == "locked" else "unlocked"
            for k, r in enumerate(records)]


def lock_lane(states: list[str], lane: int) -> np.ndarray:
    """(F,) the lock-state plot's values on ``lane``: lane + LANE[state]."""
    return np.array([lane + LANE[s] for s in states])


def quaternion_xyzw(R) -> np.ndarray:
    """(4,) unit quaternion (x, y, z, w) of a (3, 3) rotation matrix (Bar-Itzhack: the
    eigenvector of the largest eigenvalue of a symmetric 4 x 4 matrix built from R)."""
    R = np.asarray(R, float)
    K = np.array([
        [R[0, 0] - R[1, 1] - R[2, 2], R[1, 0] + R[0, 1], R[2, 0] + R[0, 2], R[2, 1] - R[1, 2]],
        [R[1, 0] + R[0, 1], R[1, 1] - R[0, 0] - R[2, 2], R[2, 1] + R[1, 2], R[0, 2] - R[2, 0]],
        [R[2, 0] + R[0, 2], R[2, 1] + R[1, 2], R[2, 2] - R[0, 0] - R[1, 1], R[1, 0] - R[0, 1]],
        [R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], R[0, 0] + R[1, 1] + R[2, 2]],
    ]) / 3.0
    q = np.linalg.eigh(K)[1][:, -1]
    return q if q[3] >= 0 else -q


def ellipsoid_95(cov_world) -> tuple[np.ndarray, np.ndarray]:
    """The 95 % ellipsoid of a (3, 3) world-frame position covariance (or a batch (N, 3, 3)):
    (3,) half sizes sqrt(CHI2_3DOF_95 * eigenvalues) along the eigenvectors, and the (4,)
    quaternion (x, y, z, w) that turns the world axes onto those eigenvectors (a right-handed
    frame); (N, 3) and (N, 4) for a batch."""
    cov_world = np.asarray(cov_world, float)
    w, V_world_ell = np.linalg.eigh(0.5 * (cov_world + np.swapaxes(cov_world, -1, -2)))
    flip = np.linalg.det(V_world_ell) < 0
    V_world_ell[..., :, 2] *= np.where(flip, -1.0, 1.0)[..., None]
    half = np.sqrt(CHI2_3DOF_95 * np.maximum(w, 0.0))
    if V_world_ell.ndim == 2:
        return half, quaternion_xyzw(V_world_ell)
    return half, np.array([quaternion_xyzw(V) for V in V_world_ell]).reshape(-1, 4)


def weak_directions_world(C_world: np.ndarray, points_world) -> np.ndarray:
    """(F, 3) unit weak direction u (:func:`track.cosines.weak_direction`) at each camera centre,
    in world coordinates (its sign is arbitrary)."""
    from track import DangerCylinder
    from track.cosines import weak_direction

    cyl = DangerCylinder(points_world)
    X = cyl.to_canonical(np.asarray(C_world, float))
    u_can = np.stack(weak_direction(X[:, 0], X[:, 1], X[:, 2], cyl.canonical)[:3], axis=1)
    return u_can @ cyl.R_can_world      # rows: R_can_world^T u_can


def path_segments(C_world: np.ndarray) -> list[np.ndarray | None]:
    """Per frame k, the (2, 3) segment from frame k-1's position to frame k's, or None where
    either is missing (NaN): drawn up to the cursor, they are the path so far, broken where
    the method lost the frame."""
    C = np.asarray(C_world, float)
    ok = ~np.isnan(C[:, 0])
    return [None] + [np.stack([C[k - 1], C[k]]) if ok[k - 1] and ok[k] else None
                     for k in range(1, len(C))]


def _to_rerun_px(points_px) -> np.ndarray:
    return np.asarray(points_px, float) + OPENCV_TO_RERUN_PX
