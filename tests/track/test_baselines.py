"""Solver-based trackers (section 5.4): selection by the previous estimate or by constant
velocity, and Grunert with locking onto the danger cylinder."""

import numpy as np
import pytest

from track import DangerCylinder, TrackError
from track.estimate import describe_flags
from track.baselines import SolverTracker, select_nearest
from track.testing import bearings, points_on_circle, straight_crossing


def crossing_errors(tracker_factory, n, speed=0.05, seed=0, batch=False):
    P = points_on_circle() * 2.0 + [0.5, -1.0, 0.0]
    cyl = DangerCylinder(P)
    rng = np.random.default_rng(seed)
    errs = []
    for _ in range(n):
        cr = straight_crossing(cyl, rng, speed)
        B = bearings(P, cr.C_world, cr.R_world_cam)
        trk = tracker_factory(P)
        trk.reset(cr.C_world[0])
        for i in range(1, len(B)):
            est = trk.step(B[i])
        errs.append(np.linalg.norm(est.C_world - cr.C_world[-1]) / cyl.radius)
    return np.array(errs)


def test_select_nearest_picks_the_closest_valid_solution():
    C = np.array([[[0, 0, 0], [1, 0, 0], [5, 5, 5], [9, 9, 9]]], float)
    valid = np.array([[False, True, True, False]])
    assert select_nearest(C, valid, np.array([[0.1, 0, 0]]))[0] == 1
    assert select_nearest(C, np.zeros_like(valid), np.zeros((1, 3)))[0] == -1


def test_constant_velocity_never_follows_the_ghost_on_straight_crossings():
    err = crossing_errors(lambda P: SolverTracker(P, "grunert", "constant-velocity"), 40)
    assert np.all(err < 1e-6)


def test_nearest_previous_sometimes_ends_on_the_ghost():
    # the paper's simple criterion: right most of the time, but a crossing can hand it over
    err = crossing_errors(lambda P: SolverTracker(P, "grunert"), 40)
    assert 0.5 < np.mean(err < 1e-6) < 1.0


def test_gao_chen_tracker_matches_grunert_tracker():
    a = crossing_errors(lambda P: SolverTracker(P, "gao-chen", "constant-velocity"), 10, seed=3)
    b = crossing_errors(lambda P: SolverTracker(P, "grunert", "constant-velocity"), 10, seed=3)
    assert np.all(a < 1e-6) and np.all(b < 1e-6)


def test_grunert_lock_locks_near_the_cylinder_and_stays_exact_on_it():
    P = points_on_circle() * 2.0
    cyl = DangerCylinder(P)
    rng = np.random.default_rng(5)
    locked_frames = 0
    for _ in range(10):
        cr = straight_crossing(cyl, rng, 0.01)
        B = bearings(P, cr.C_world, cr.R_world_cam)
        trk = SolverTracker(P, "grunert", lock=True)
        trk.reset(cr.C_world[0])
        for i in range(1, len(B)):
            est = trk.step(B[i])
            if est.state == "locked":
                locked_frames += 1
                assert est.event == "lock"
                # a locked estimate is on the cylinder, near the true camera
                assert abs(cyl.signed_distance(est.C_world)) < 1e-9 * cyl.radius
                assert abs(cyl.signed_distance(cr.C_world[i])) < 0.05 * cyl.radius
                assert np.linalg.norm(est.C_world - cr.C_world[i]) < 0.1 * cyl.radius
                assert np.allclose(est.R_world_cam @ est.R_world_cam.T, np.eye(3), atol=1e-9)
        # and after the crossing it has left the cylinder for the true solution
        assert est.state == "unlocked"
    assert locked_frames > 0


def test_paper_lock_without_exit_distance_holds_on_longer():
    P = points_on_circle() * 2.0
    cyl = DangerCylinder(P)
    rng = np.random.default_rng(5)
    far = []
    for _ in range(10):
        cr = straight_crossing(cyl, rng, 0.01)
        B = bearings(P, cr.C_world, cr.R_world_cam)
        trk = SolverTracker(P, "grunert", lock=True, exit_distance=None)
        trk.reset(cr.C_world[0])
        for i in range(1, len(B)):
            if trk.step(B[i]).state == "locked":
                far.append(abs(cyl.signed_distance(cr.C_world[i])) / cyl.radius)
    assert max(far) > 0.05  # COSTOL alone: locked while the camera is well off the cylinder


def test_batch_step_gives_the_single_track_answers():
    P = points_on_circle() * 2.0
    cyl = DangerCylinder(P)
    rng = np.random.default_rng(7)
    paths = [straight_crossing(cyl, rng, 0.05) for _ in range(4)]
    F = min(len(c.C_world) for c in paths)
    B = np.stack([bearings(P, c.C_world[:F], c.R_world_cam[:F]) for c in paths], 1)  # (F, N)
    for lock in (False, True):
        batch = SolverTracker(P, "grunert", "constant-velocity", lock=lock)
        batch.reset(np.array([c.C_world[0] for c in paths]))
        singles = [SolverTracker(P, "grunert", "constant-velocity", lock=lock) for _ in paths]
        for s, c in zip(singles, paths):
            s.reset(c.C_world[0])
        for f in range(1, F):
            eb = batch.step(B[f])
            for n, s in enumerate(singles):
                e = s.step(B[f, n])
                assert np.allclose(e.C_world, eb.C_world[n], atol=1e-12)
                assert e.state == eb.state[n] and e.event == eb.event[n]


def test_factories_and_bad_arguments():
    P = points_on_circle()
    for kw in ({}, {"selection": "constant-velocity"}, {"lock": True}, {"max_jump": 0.25}):
        trk = SolverTracker(P, **kw)
        with pytest.raises(TrackError, match="reset"):
            trk.step(np.eye(3))
    with pytest.raises(TrackError, match=r"^selection must be one of nearest-previous, "
                       r"constant-velocity; got 'closest'$"):
        SolverTracker(P, selection="closest")
    with pytest.raises(TrackError, match=r"^method must be one of gao-chen, grunert, .*; "
                       r"got 'nope'$"):
        SolverTracker(P, method="nope")
    trk = SolverTracker(P)
    with pytest.raises(TrackError, match=r"C_world must have shape \(3,\) or \(N, 3\), "
                       r"got \(2,\)"):
        trk.reset(np.zeros(2))
    trk.reset(np.array([0.0, 0.0, 2.0]))
    with pytest.raises(TrackError, match=r"must have shape \(3, 3\)"):
        trk.step(np.zeros((2, 3)))
    e = trk.step(np.zeros((3, 3)))          # not unit: the frame is lost, not an error
    assert e.event == "coast" and "bad-bearings" in describe_flags(e.flags)


def test_a_frame_without_a_nearby_solution_coasts_instead_of_jumping():
    """The true solution missing from a frame (as noise near the cylinder makes it): the
    tracker keeps its position rather than jump to a far branch and follow it."""
    import numpy as np

    from track.baselines import SolverTracker
    from track.testing import bearings, look_at, points_on_circle

    P = points_on_circle(radius=1.0)
    C = np.array([0.3, 1.8, 2.5])
    b = bearings(P, C, look_at(C, [0, 0, 0]))
    far_start = C + np.array([0.0, 0.0, 1.0])   # 1 R from every solution near the truth
    for max_jump, expected in ((0.25, "coast"), (None, "solve")):
        trk = SolverTracker(P, "gao-chen", max_jump=max_jump)
        trk.reset(far_start)
        est = trk.step(b)
        assert est.event == expected
        if expected == "coast":
            assert np.allclose(est.C_world, far_start)
