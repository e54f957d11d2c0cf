"""``p3p eval DIR``: per-frame errors, ghost events and summary metrics per method.

Per frame and method: position error (world units), rotation error (degrees), the camera's signed
distance to the danger cylinder, and which of the frame's mathematical solutions the estimate is
nearest to. The solutions come from the algebraic solver (Gao & Chen) on the exact bearings of the
ground-truth pose; the true one is the one nearest the ground truth. A ghost event is a run of
3 frames or more in which the estimate is nearer another solution than the true one, by more
than SAME_SOLUTION_R (0.01 R). Solutions within SAME_SOLUTION_R of the true one count as the
true one: on and next to the cylinder the true solution and its ghost merge into one double
root, and which of two nearly equal points is nearer is then noise, not a jump; the margin
keeps an estimate that lies between the two (a point locked onto the cylinder) from counting.

For methods that give a covariance of the position, ``covariance_coverage_95`` is the share of
the frames they answered with a covariance on which the true position lies inside the 95 %
ellipsoid (e^T Sigma^-1 e <= CHI2_3DOF_95, e the estimate minus the truth in world units): 0.95
for a calibrated covariance, less for an overconfident one. None for methods without one.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import EvalError
from .sequence import read_control_tags, read_groundtruth
from .tracking import ESTIMATES, read_estimates

BANDS = (("within_0.01R", 0.0, 0.01), ("0.01R_to_0.05R", 0.01, 0.05),
         ("beyond_0.05R", 0.05, np.inf))
GHOST_MIN_FRAMES = 3
SAME_SOLUTION_R = 0.01
#: e^T Sigma^-1 e at the 95 % quantile of the chi-square distribution with 3 degrees of freedom:
#: the true position lies inside a correct 95 % ellipsoid 95 % of the time.
CHI2_3DOF_95 = 7.814728


@dataclass
class MethodErrors:
    """Per-frame arrays of one method (NaN where the frame was lost)."""

    name: str
    position: np.ndarray
    rotation_deg: np.ndarray
    locked: np.ndarray
    lost: np.ndarray            # no pose, or the last pose kept ("coast")
    solution: np.ndarray        # index of the nearest mathematical solution, -1 if none/lost
    on_ghost: np.ndarray        # nearer another solution than the true one
    C_world: np.ndarray         # (F, 3), NaN where lost
    mahalanobis_sq: np.ndarray | None = None  # (F,) e^T Sigma^-1 e, NaN: lost or no covariance


def rotation_error_deg(R_a, R_b) -> np.ndarray:
    """Angle of R_a^T R_b in degrees, over a leading axis."""
    M = np.einsum("...ji,...jk->...ik", R_a, R_b)
    tr = np.clip((np.trace(M, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(tr))


def frame_solutions(gt, points_world) -> tuple[list[np.ndarray], np.ndarray]:
    """Per frame: the (S, 3) centres of all solutions from exact bearings, and the true index."""
    from track.solvers import solve_p3p
    from track.testing import bearings

    B = bearings(points_world, gt.C_world, gt.R_world_cam)
    batch = solve_p3p(B, np.broadcast_to(points_world, B.shape), method="gao-chen")
    sols, true_idx = [], np.zeros(len(gt), int)
    for k in range(len(gt)):
        C = batch.C_world[k][batch.valid[k]]
        if C.size == 0:
            C = gt.C_world[k][None]
        sols.append(C)
        true_idx[k] = int(np.argmin(np.linalg.norm(C - gt.C_world[k], axis=1)))
    return sols, true_idx


def mahalanobis_sq(e_world, cov_world) -> float:
    """e^T Sigma^-1 e of a (3,) error in a (3, 3) covariance, both world frame.

    A singular covariance allows no error outside its range: eigenvalues at or below 1e-12 of
    the largest count as zero, and any error along them gives inf. NaN for a covariance that is
    not finite.
    """
    cov_world = np.asarray(cov_world, float)
    if not np.all(np.isfinite(cov_world)):
        return np.nan
    w, V = np.linalg.eigh(0.5 * (cov_world + cov_world.T))
    z = V.T @ np.asarray(e_world, float)
    flat = w <= 1e-12 * max(float(w.max()), 0.0)
    if np.any(flat & (z != 0.0)):
        return np.inf
    return float(np.sum(z[~flat] ** 2 / w[~flat]))


def covariance_coverage(m2: np.ndarray | None, threshold: float = CHI2_3DOF_95) -> float | None:
    """Share of the frames with a value in (F,) ``m2`` (e^T Sigma^-1 e, NaN where none) at or
    below ``threshold``; None when no frame has one."""
    if m2 is None:
        return None
    given = ~np.isnan(m2)
    return float(np.mean(m2[given] <= threshold)) if given.any() else None


def ghost_events(on_ghost: np.ndarray, min_frames: int = GHOST_MIN_FRAMES) -> list[tuple[int, int]]:
    """Runs (start, end exclusive) of at least ``min_frames`` consecutive ghost frames."""
    runs, start = [], None
    for k, g in enumerate(list(on_ghost) + [False]):
        if g and start is None:
            start = k
        elif not g and start is not None:
            if k - start >= min_frames:
                runs.append((start, k))
            start = None
    return runs


def method_errors(name, records, gt, sols, true_idx, radius) -> MethodErrors:
    F = len(gt)
    if len(records) != F:
        raise EvalError(f"estimates of {name} have {len(records)} frames, the ground truth {F}: "
                        "rerun p3p track")
    C = np.full((F, 3), np.nan)
    R = np.full((F, 3, 3), np.nan)
    locked = np.zeros(F, bool)
    coast = np.zeros(F, bool)
    for k, r in enumerate(records):
        if r["C_world"] is not None:
            C[k] = r["C_world"]
            R[k] = r["R_world_cam"]
        locked[k] = r["state"] == "locked"
        coast[k] = r.get("event") == "coast"
    # A frame is lost when the method gave no pose, or only kept its last one ("coast": no
    # solution this frame, as when noise turns a double root complex).
    lost = np.isnan(C[:, 0]) | coast
    m2 = np.full(F, np.nan)
    for k, r in enumerate(records):
        if not lost[k] and r.get("covariance") is not None:
            m2[k] = mahalanobis_sq(C[k] - gt.C_world[k], r["covariance"])
    # Errors of the frames the method answered; lost frames are counted, not averaged in.
    pos = np.where(lost, np.nan, np.linalg.norm(C - gt.C_world, axis=1))
    rot = np.where(lost, np.nan, rotation_error_deg(np.nan_to_num(R), gt.R_world_cam))
    sol = np.full(F, -1)
    for k in np.nonzero(~np.isnan(C[:, 0]))[0]:
        sol[k] = int(np.argmin(np.linalg.norm(sols[k] - C[k], axis=1)))
    # On the ghost: nearer another solution than the true one, that solution apart from the
    # true one, and the estimate nearer it by a margin. Without the margin, an estimate locked
    # onto the cylinder between the two (each about 1.4 |d| away when the camera is |d| off
    # the cylinder) would count as on the ghost whenever noise moves it a little towards it.
    margin = SAME_SOLUTION_R * radius
    on_ghost = np.zeros(F, bool)
    for k in np.nonzero((sol >= 0) & (sol != true_idx))[0]:
        to_true = np.linalg.norm(C[k] - sols[k][true_idx[k]])
        to_other = np.linalg.norm(C[k] - sols[k][sol[k]])
        apart = np.linalg.norm(sols[k][sol[k]] - sols[k][true_idx[k]]) > margin
        on_ghost[k] = apart and to_true - to_other > margin
    return MethodErrors(name, pos, rot, locked, lost, sol, on_ghost, C, m2)


def summarise(e: MethodErrors, distance_R: np.ndarray) -> dict:
    def med(a):
        a = a[~np.isnan(a)]
        return float(np.median(a)) if a.size else None

    def p95(a):
        a = a[~np.isnan(a)]
        return float(np.percentile(a, 95)) if a.size else None

    bands = {}
    for key, lo, hi in BANDS:
        m = (np.abs(distance_R) >= lo) & (np.abs(distance_R) < hi)
        bands[key] = {"frames": int(m.sum()), "position_error_median": med(e.position[m]),
                      "frames_lost": int(e.lost[m].sum())}
    return {
        "position_error_median": med(e.position),
        "position_error_p95": p95(e.position),
        "rotation_error_median_deg": med(e.rotation_deg),
        "rotation_error_p95_deg": p95(e.rotation_deg),
        "ghost_events": len(ghost_events(e.on_ghost)),
        "frames_on_ghost": int(e.on_ghost.sum()),
        "frames_locked": int(e.locked.sum()),
        "frames_lost": int(e.lost.sum()),
        "covariance_coverage_95": covariance_coverage(e.mahalanobis_sq),
        "by_cylinder_distance": bands,
    }


#: The report's weak-direction split looks at frames this near the cylinder (in R).
WEAK_SPLIT_R = 0.05


def weak_direction_split(errors: MethodErrors, gt_C_world, distance_R, cylinder,
                         max_distance_R: float = WEAK_SPLIT_R) -> dict:
    """How a method's error near the cylinder splits along the weak direction.

    For the frames within ``max_distance_R`` of the cylinder that the method answered: the
    median share |e . u| / |e| of the error e along the weak direction u at the true position
    (:func:`track.cosines.weak_direction`: one frame's cosines pin the camera down along u only
    at second order), and the median |e| / |d| over those frames at least 0.001 R from the
    cylinder (a point locked onto the cylinder is off by about |d| / |u . n| along u, n the
    cylinder's normal). Returns {"frames", "along_weak_median", "error_over_distance_median"}
    with None where there are no frames.
    """
    from track.cosines import weak_direction

    d = np.abs(np.asarray(distance_R, float))
    ok = (d < max_distance_R) & ~np.isnan(errors.position)
    out = {"frames": int(ok.sum()), "along_weak_median": None, "error_over_distance_median": None}
    if not ok.any():
        return out
    X = cylinder.to_canonical(np.asarray(gt_C_world, float)[ok])
    e = (cylinder.R_can_world @ (errors.C_world[ok] - np.asarray(gt_C_world, float)[ok]).T).T
    e = e / cylinder.radius
    u = np.stack(weak_direction(X[:, 0], X[:, 1], X[:, 2], cylinder.canonical)[:3], axis=1)
    norm = np.linalg.norm(e, axis=1)
    share = np.abs(np.sum(e * u, axis=1)) / np.where(norm > 0, norm, 1.0)
    out["along_weak_median"] = float(np.median(share))
    off = d[ok] >= 1e-3  # on the cylinder itself the ratio says nothing
    if off.any():
        out["error_over_distance_median"] = float(np.median(norm[off] / d[ok][off]))
    return out


def methods_in(dataset_dir) -> list[str]:
    d = Path(dataset_dir) / ESTIMATES
    if not d.is_dir():
        raise EvalError(f"{d} is missing; run p3p track {dataset_dir} first")
    names = sorted(p.stem.replace("__", ":") for p in d.glob("*.jsonl"))
    if not names:
        raise EvalError(f"{d} holds no estimates; run p3p track {dataset_dir} first")
    return names


@dataclass
class Evaluation:
    gt: object
    radius: float
    distance_R: np.ndarray
    errors: dict
    metrics: dict


def evaluate(dataset_dir, methods=None) -> Evaluation:
    """Errors and metrics of every method with estimates in ``dataset_dir``."""
    root = Path(dataset_dir)
    gt = read_groundtruth(root)
    tags = read_control_tags(root)
    from track import DangerCylinder

    cyl = DangerCylinder(tags.points_world)
    distance_R = cyl.signed_distance(gt.C_world) / cyl.radius
    sols, true_idx = frame_solutions(gt, tags.points_world)
    methods = methods or methods_in(root)
    errors = {m: method_errors(m, read_estimates(root, m), gt, sols, true_idx, cyl.radius)
              for m in methods}
    metrics = {"radius": cyl.radius, "frames": len(gt), "units": "world units (metres)",
               "methods": {m: summarise(e, distance_R) for m, e in errors.items()}}
    return Evaluation(gt, cyl.radius, distance_R, errors, metrics)


def write_metrics(dataset_dir, ev: Evaluation) -> Path:
    from render.files import atomic_write_text

    path = Path(dataset_dir) / "metrics.json"
    atomic_write_text(path, json.dumps(ev.metrics, indent=2) + "\n", fsync=False)
    return path
