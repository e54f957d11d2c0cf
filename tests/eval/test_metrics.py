"""eval.metrics: the weak-direction split of errors near the danger cylinder."""

import json

import numpy as np
import pytest

from eval.errors import EvalError
from eval.metrics import MethodErrors, weak_direction_split
from track import DangerCylinder
from track.conventions import cosines_from_bearings
from track.cosines import weak_direction
from track.testing import bearings, points_on_circle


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
    assert split["along_weak_median"] <= 1.0 + 1e-9   # a share of each frame's own error
    # the same size of error across u
    w = np.cross(u, [0.0, 0.0, 1.0])
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    across = cyl.to_world(X + 0.003 * w)
    assert weak_direction_split(_errors(across, gt), gt, d, cyl)["along_weak_median"] < 0.01
    # half-way between: cos 45 deg in every frame
    halfway = cyl.to_world(X + 0.003 * (u + w) / np.sqrt(2.0))
    assert weak_direction_split(_errors(halfway, gt), gt, d, cyl)["along_weak_median"] == \
        pytest.approx(np.sqrt(0.5), abs=1e-6)
    # an exact estimate has no share along u (0, not 0 / 0): 21 exact frames of 50
    mixed = along.copy()
    mixed[:21] = gt[:21]
    shares = np.r_[np.zeros(21), np.ones(29)]
    assert weak_direction_split(_errors(mixed, gt), gt, d, cyl)["along_weak_median"] == \
        pytest.approx(np.median(shares), abs=1e-6)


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
    true = np.tile([3.0, -2.0, 4.0], (n, 1))  # away from the origin: differences matter
    ghost = true + [0.03 * radius, 0.0, 0.0]   # 0.03 R apart: distinct solutions
    gt = GroundTruth(np.arange(n), np.arange(n) / 30.0, true, np.tile(np.eye(3), (n, 1, 1)),
                     np.zeros(n))
    sols = [np.stack([t, g]) for t, g in zip(true, ghost)]

    def errors(C):
        recs = [{"C_world": c.tolist(), "R_world_cam": np.eye(3).tolist(), "state": "locked",
                 "event": "lock"} for c in C]
        return method_errors("m", recs, gt, sols, np.zeros(n, int), radius)

    # slightly nearer the ghost, but between the two (a point locked onto the cylinder)
    assert not errors(true + 0.55 * (ghost - true)).on_ghost.any()
    # on the ghost
    assert errors(ghost + 0.001).on_ghost.all()
    # also where the two solutions lie either side of the world's origin
    a = np.array([0.05 * radius, 0.0, 0.0])
    mirrored = [np.stack([-a, a])] * n
    recs = [{"C_world": (a + 0.001).tolist(), "R_world_cam": np.eye(3).tolist(),
             "state": "unlocked", "event": "basic"}] * n
    assert method_errors("m", recs, gt, mirrored, np.zeros(n, int), radius).on_ghost.all()
    # two solutions closer than 0.01 R are one
    near = [np.stack([t, t + [0.005 * radius, 0, 0]]) for t in true]
    recs = [{"C_world": (true[0] + [0.005 * radius, 0, 0]).tolist(),
             "R_world_cam": np.eye(3).tolist(), "state": "unlocked", "event": "basic"}] * n
    assert not method_errors("m", recs, gt, near, np.zeros(n, int), radius).on_ghost.any()


# -- the per-frame errors and the summary, on hand-made records ---------------------------------
def _rotation(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def test_rotation_error_is_the_angle_between_the_rotations():
    from eval.metrics import rotation_error_deg

    rng = np.random.default_rng(0)
    R0 = _rotation(rng.normal(size=3), 1.0)
    angles = np.array([0.0, 1e-3, 0.5, 2.0, np.pi])
    R1 = np.stack([R0 @ _rotation(rng.normal(size=3), a) for a in angles])
    got = rotation_error_deg(np.broadcast_to(R0, R1.shape), R1)
    assert np.allclose(got, np.degrees(angles), atol=1e-6)
    assert np.isclose(rotation_error_deg(R1[2], R0), np.degrees(0.5))   # symmetric, unbatched
    # Equal and opposite rotations: round-off takes (trace - 1) / 2 past +-1, which must not
    # give NaN.
    Rs = np.stack([_rotation(rng.normal(size=3), rng.uniform(0, np.pi)) for _ in range(200)])
    same = rotation_error_deg(Rs, Rs)
    assert np.all(np.isfinite(same)) and np.all(same < 1e-5)
    flips = np.stack([R @ _rotation(rng.normal(size=3), np.pi) for R in Rs])
    opposite = rotation_error_deg(Rs, flips)
    assert np.all(np.isfinite(opposite)) and np.allclose(opposite, 180.0, atol=1e-5)


def test_ghost_events_are_runs_of_at_least_three_frames():
    from eval.metrics import ghost_events

    g = np.array([1, 1, 0, 1, 1, 1, 0, 0, 1, 1, 1, 1], bool)
    assert ghost_events(g) == [(3, 6), (8, 12)]            # a run at the end counts
    assert ghost_events(g, min_frames=2) == [(0, 2), (3, 6), (8, 12)]
    assert ghost_events(g, min_frames=4) == [(8, 12)]
    assert ghost_events(np.zeros(5, bool)) == []


def _records(C, state="unlocked", event="basic"):
    return [{"C_world": None if c is None else list(c), "R_world_cam": None if c is None else
             np.eye(3).tolist(), "state": state, "event": event} for c in C]


def test_method_errors_counts_lost_and_coasting_frames_and_measures_the_rest():
    from eval.metrics import method_errors, summarise
    from eval.sequence import GroundTruth

    n, radius = 9, 2.0
    truth = np.stack([np.arange(n) * 1.0, np.zeros(n), np.full(n, 3.0)], axis=1)
    gt = GroundTruth(np.arange(n), np.arange(n) / 30.0, truth,
                     np.tile(_rotation([0, 0, 1], 0.3), (n, 1, 1)), np.zeros(n))
    sols = [t[None] for t in truth]
    C = [t + [0.0, 0.01 * (k + 1), 0.0] for k, t in enumerate(truth)]
    C[2] = None
    recs = _records(C, state="locked")
    recs[5]["event"] = "coast"          # kept the last pose: a lost frame
    recs[6]["state"] = "unlocked"
    for r in recs:
        r["covariance"] = (np.eye(3) * 1e-4).tolist()
    e = method_errors("m", recs, gt, sols, np.zeros(n, int), radius)
    assert e.name == "m"
    # boolean masks, which index the frames (a float array of 0 and 1 would not)
    assert e.lost.dtype == e.locked.dtype == e.on_ghost.dtype == bool
    assert e.lost.tolist() == [k in (2, 5) for k in range(n)]
    assert e.locked.tolist() == [k != 6 for k in range(n)]
    # e^T Sigma^-1 e of the error itself (0.01 (k + 1) along y), not of the position
    m2 = np.array([(0.01 * (k + 1)) ** 2 / 1e-4 for k in range(n)])
    assert np.allclose(e.mahalanobis_sq[~e.lost], m2[~e.lost]) and np.isnan(e.mahalanobis_sq[2])
    want = np.array([0.01 * (k + 1) for k in range(n)])
    assert np.allclose(e.position[~e.lost], want[~e.lost]) and np.isnan(e.position[e.lost]).all()
    assert np.allclose(e.rotation_deg[~e.lost], np.degrees(0.3)) and np.isnan(e.rotation_deg[2])
    assert e.solution.tolist() == [-1 if k == 2 else 0 for k in range(n)]
    assert not e.on_ghost.any()

    d = np.array([0.0, 0.005, 0.02, 0.03, 0.04, 0.1, -0.2, 0.009, 0.01])   # 0.01: the next band
    s = summarise(e, d)
    kept = want[~e.lost]
    assert s["position_error_median"] == pytest.approx(np.median(kept))
    assert s["position_error_p95"] == pytest.approx(np.percentile(kept, 95))
    assert s["rotation_error_median_deg"] == pytest.approx(np.degrees(0.3))
    assert s["rotation_error_p95_deg"] == pytest.approx(np.degrees(0.3))
    assert (s["frames_lost"], s["frames_locked"], s["ghost_events"], s["frames_on_ghost"]) == (2, 8, 0, 0)
    assert s["covariance_coverage_95"] == pytest.approx(np.mean(m2[~e.lost] <= 7.814728))
    bands = s["by_cylinder_distance"]
    assert [bands[k]["frames"] for k in ("within_0.01R", "0.01R_to_0.05R", "beyond_0.05R")] == [3, 4, 2]
    assert bands["within_0.01R"]["position_error_median"] == pytest.approx(np.median(want[[0, 1, 7]]))
    assert bands["0.01R_to_0.05R"]["frames_lost"] == 1 and bands["beyond_0.05R"]["frames_lost"] == 1
    assert bands["0.01R_to_0.05R"]["position_error_median"] == pytest.approx(np.median(want[[3, 4, 8]]))
    none = summarise(method_errors("m", _records([None] * n), gt, sols, np.zeros(n, int), radius), d)
    assert none["position_error_median"] is None and none["position_error_p95"] is None
    assert none["by_cylinder_distance"]["within_0.01R"]["position_error_median"] is None

    with pytest.raises(EvalError, match=r"^estimates of m have 7 frames, the ground truth 9: "
                                        r"rerun p3p track$"):
        method_errors("m", recs[:7], gt, sols, np.zeros(n, int), radius)


def test_a_run_on_the_ghost_is_one_event():
    from eval.metrics import method_errors, summarise
    from eval.sequence import GroundTruth

    n, radius = 10, 1.0
    truth = np.tile([3.0, -2.0, 4.0], (n, 1))       # away from the origin: differences matter
    ghost = truth + [0.5, 0.0, 0.0]
    gt = GroundTruth(np.arange(n), np.arange(n) / 30.0, truth, np.tile(np.eye(3), (n, 1, 1)),
                     np.zeros(n))
    sols = [np.stack([g, t]) for t, g in zip(truth, ghost)]   # the true one second: index 1
    C = [g if 2 <= k < 6 else t for k, (t, g) in enumerate(zip(truth, ghost))]
    e = method_errors("m", _records(C), gt, sols, np.ones(n, int), radius)
    assert e.on_ghost.tolist() == [2 <= k < 6 for k in range(n)]
    assert e.solution.tolist() == [0 if 2 <= k < 6 else 1 for k in range(n)]
    s = summarise(e, np.zeros(n))
    assert (s["ghost_events"], s["frames_on_ghost"]) == (1, 4)


def test_the_frames_solutions_hold_the_true_pose():
    from eval.metrics import frame_solutions
    from eval.sequence import GroundTruth
    from track.testing import look_at

    P = points_on_circle(radius=2.0)
    cyl = DangerCylinder(P)
    C = cyl.to_world(np.array([[1.6, 0.3, 2.0], [0.2, -0.5, 1.5], [-1.2, 0.9, 3.0]]))
    R = np.stack([look_at(c, cyl.center_world) for c in C])
    gt = GroundTruth(np.arange(3), np.arange(3) / 30.0, C, R, cyl.signed_distance(C))
    sols, true_idx = frame_solutions(gt, P)
    for k in range(3):
        # these cameras have more than one solution; each sees the points at the angles the
        # true camera sees them at
        assert 2 <= len(sols[k]) <= 4 and sols[k].shape[1] == 3
        assert np.linalg.norm(sols[k][true_idx[k]] - C[k]) < 1e-8
        others = np.delete(sols[k], true_idx[k], axis=0)
        assert np.all(np.linalg.norm(others - C[k], axis=1) > 1e-6)
        for S in sols[k]:
            assert np.allclose(_angles(P, S), _angles(P, C[k]), atol=1e-8)


def _angles(P, C):
    """The cosines of the angles between the directions from C to the three points (the
    camera's orientation does not change them)."""
    return cosines_from_bearings(bearings(P, C, np.eye(3)))


def test_a_frame_without_solutions_keeps_the_truth_as_its_only_one(monkeypatch):
    """Where the solver finds nothing for a frame's exact bearings (round-off on a
    degenerate frame), the true pose stands in as the frame's only solution."""
    import track.solvers
    from eval.metrics import frame_solutions
    from eval.sequence import GroundTruth
    from track.testing import look_at

    P = points_on_circle(radius=2.0)
    cyl = DangerCylinder(P)
    C = cyl.to_world(np.array([[1.6, 0.3, 2.0], [0.2, -0.5, 1.5]]))
    R = np.stack([look_at(c, cyl.center_world) for c in C])
    gt = GroundTruth(np.arange(2), np.arange(2) / 30.0, C, R, cyl.signed_distance(C))
    solve = track.solvers.solve_p3p

    def none_for_the_second(B, points, **kw):
        out = solve(B, points, **kw)
        out.valid[1] = False
        return out

    monkeypatch.setattr(track.solvers, "solve_p3p", none_for_the_second)
    sols, true_idx = frame_solutions(gt, P)
    assert len(sols[0]) >= 2 and np.linalg.norm(sols[0][true_idx[0]] - C[0]) < 1e-8
    assert sols[1].shape == (1, 3) and np.array_equal(sols[1][0], C[1]) and true_idx[1] == 0


def test_methods_in_names_the_estimates_and_says_what_to_run(tmp_path):
    from eval.metrics import Evaluation, methods_in, write_metrics

    with pytest.raises(EvalError, match=r"estimates is missing; run p3p track .* first$"):
        methods_in(tmp_path)
    (tmp_path / "estimates").mkdir()
    with pytest.raises(EvalError, match=r"estimates holds no estimates; run p3p track .* first$"):
        methods_in(tmp_path)
    for name in ("rieck", "my_pkg.mod__Tracker", "gao-chen+cv"):
        (tmp_path / "estimates" / f"{name}.jsonl").write_text("")
    (tmp_path / "estimates" / "notes.txt").write_text("")
    assert methods_in(tmp_path) == ["gao-chen+cv", "my_pkg.mod:Tracker", "rieck"]
    ev = Evaluation(None, 1.0, np.zeros(0), {}, {"radius": 1.0, "methods": {"a": {"x": None}}})
    path = write_metrics(tmp_path, ev)
    assert path == tmp_path / "metrics.json"
    text = path.read_text()
    assert text.endswith("}\n") and json.loads(text) == ev.metrics
