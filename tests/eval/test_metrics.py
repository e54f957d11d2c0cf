"""eval.metrics: the weak-direction split of errors near the danger cylinder."""

import numpy as np

from eval.metrics import MethodErrors, weak_direction_split
from track import DangerCylinder
from track.cosines import weak_direction
from track.synthetic import points_on_circle


def _errors(C_est, C_gt):
    n = len(C_gt)
    pos = np.linalg.norm(C_est - C_gt, axis=1)
    z = np.zeros(n, bool)
    return MethodErrors("m", pos, np.zeros(n), z, z, np.zeros(n, int), z, C_est)


def _near_cylinder(cyl, n, seed):
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0, 2 * np.pi, n)
    rho = 1.0 + rng.uniform(-0.04, 0.04, n)
    X = np.stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(0.5, 3.0, n)], axis=1)
    return X, rho - 1.0


def test_an_error_along_the_weak_direction_is_reported_as_such():
    cyl = DangerCylinder(points_on_circle(radius=2.0))
    X, d = _near_cylinder(cyl, 50, 0)
    u = np.stack(weak_direction(X[:, 0], X[:, 1], X[:, 2], cyl.canonical)[:3], axis=1)
    gt = cyl.to_world(X)
    along = cyl.to_world(X + 0.003 * u)
    split = weak_direction_split(_errors(along, gt), gt, d, cyl)
    assert split["frames"] == 50
    assert split["along_weak_median"] > 0.999
    keep = np.abs(d) >= 1e-3
    assert np.isclose(split["error_over_distance_median"], np.median(0.003 / np.abs(d[keep])),
                      rtol=1e-6)
    # the same size of error across u
    w = np.cross(u, [0.0, 0.0, 1.0])
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    across = cyl.to_world(X + 0.003 * w)
    assert weak_direction_split(_errors(across, gt), gt, d, cyl)["along_weak_median"] < 0.01


def test_the_split_ignores_far_and_lost_frames():
    cyl = DangerCylinder(points_on_circle(radius=2.0))
    X, d = _near_cylinder(cyl, 10, 1)
    d = d.copy()
    d[:4] = 0.2  # beyond the 0.05 R the split looks at
    gt = cyl.to_world(X)
    e = _errors(gt + 0.001, gt)
    e.position[4] = np.nan  # lost
    assert weak_direction_split(e, gt, d, cyl)["frames"] == 5
    d[:] = 0.3
    split = weak_direction_split(e, gt, d, cyl)
    assert split == {"frames": 0, "along_weak_median": None, "error_over_distance_median": None}


def test_an_estimate_between_the_true_solution_and_its_ghost_is_not_on_the_ghost():
    from eval.metrics import method_errors
    from eval.sequence import GroundTruth

    radius, n = 2.0, 6
    true = np.zeros((n, 3))
    ghost = np.tile([0.03 * radius, 0.0, 0.0], (n, 1))  # 0.03 R apart: distinct solutions
    gt = GroundTruth(np.arange(n), np.arange(n) / 30.0, true, np.tile(np.eye(3), (n, 1, 1)),
                     np.zeros(n))
    sols = [np.stack([t, g]) for t, g in zip(true, ghost)]

    def errors(C):
        recs = [{"C_world": c.tolist(), "R_world_cam": np.eye(3).tolist(), "state": "locked",
                 "event": "lock"} for c in C]
        return method_errors("m", recs, gt, sols, np.zeros(n, int), radius)

    # slightly nearer the ghost, but between the two (a point locked onto the cylinder)
    assert not errors(0.55 * ghost).on_ghost.any()
    # on the ghost
    assert errors(ghost + 0.001).on_ghost.all()
    # two solutions closer than 0.01 R are one
    near = [np.stack([t, t + [0.005 * radius, 0, 0]]) for t in true]
    recs = [{"C_world": [0.005 * radius, 0, 0], "R_world_cam": np.eye(3).tolist(),
             "state": "unlocked", "event": "basic"}] * n
    assert not method_errors("m", recs, gt, near, np.zeros(n, int), radius).on_ghost.any()
