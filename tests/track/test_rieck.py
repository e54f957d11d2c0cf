"""RieckTracker: the state machine of Appendix A through the danger cylinder."""

import math

import numpy as np
import pytest

from track import DangerCylinder, RieckTracker, TrackerConfig, TrackError
from track.cosines import cosines, distances
from track.estimate import IN_PLANE
from track.tracker.lock import follow_on_cylinder
from track.testing import (bearings, crossing_final_error, look_at, points_on_circle,
                           random_rotation, straight_crossing)

from .conftest import triangle_with_min_angle

PAPER = points_on_circle(radius=2.0, center=(0.5, -0.3, 0.0))


def success_rate(speed_range, config, n, points=PAPER, noise_rad=0.0, tolerance=1e-3):
    return np.mean([crossing_final_error(points, s, speed_range, config, noise_rad) < tolerance
                    for s in range(n)])


def test_crossing_never_follows_the_ghost_at_1_to_5_percent_per_frame():
    assert success_rate((0.01, 0.05), TrackerConfig(), 1000) >= 0.99


def test_crossing_fast_moves_5_to_10_percent_per_frame():
    # A camera that jumps over the CLOSE band in one frame: the prediction handles it.
    assert success_rate((0.05, 0.10), TrackerConfig(), 1000) >= 0.99


def test_crossing_on_other_layouts():
    rng = np.random.default_rng(7)
    for points in (triangle_with_min_angle(rng, 40), triangle_with_min_angle(rng, 20)):
        assert success_rate((0.01, 0.05), TrackerConfig(), 150, points) >= 0.99


def test_without_prediction_the_fast_crossing_goes_to_the_ghost():
    """The paper's algorithm as printed (no prediction, COSTOL-only exit) loses fast crossings:
    this is what the extensions are for, and the test keeps them honest."""
    paper = TrackerConfig.as_printed()
    assert success_rate((0.05, 0.10), paper, 100) < 0.5


def test_estimate_transforms_with_the_world():
    rng = np.random.default_rng(3)
    cyl = DangerCylinder(PAPER)
    cr = straight_crossing(cyl, rng, 0.03)
    B = bearings(PAPER, cr.C_world, cr.R_world_cam)
    Q = random_rotation(rng)
    s, t = 3.7, np.array([10.0, -4.0, 2.5])
    P2 = s * PAPER @ Q.T + t
    a, b = RieckTracker(PAPER), RieckTracker(P2)
    a.reset(cr.C_world[0])
    b.reset(s * cr.C_world[0] @ Q.T + t)
    for i in range(1, len(B)):
        ea, eb = a.step(B[i]), b.step(B[i])  # bearings are the same in the camera frame
        assert np.allclose(eb.C_world, s * ea.C_world @ Q.T + t, atol=1e-8 * s)
        assert np.allclose(eb.R_world_cam, Q @ ea.R_world_cam, atol=1e-8)
        assert ea.state == eb.state and ea.event == eb.event


def test_one_track_gets_one_tracks_shapes_and_types():
    cyl = DangerCylinder(PAPER)
    cr = straight_crossing(cyl, np.random.default_rng(11), 0.02)
    B = bearings(PAPER, cr.C_world, cr.R_world_cam)
    trk = RieckTracker(PAPER)
    trk.reset(cr.C_world[0])
    assert trk.n_tracks is None
    events = set()
    for b in B[1:]:
        e = trk.step(b)
        assert e.C_world.shape == (3,) and e.R_world_cam.shape == (3, 3)
        assert type(e.state) is str and type(e.event) is str and type(e.flags) is int
        assert (e.candidates is None) == (e.event != "exit")
        events.add(e.event)
    assert {"basic", "lock", "exit"} <= events


def test_exit_reports_both_candidates_and_unlocks():
    cyl = DangerCylinder(PAPER)
    cr = straight_crossing(cyl, np.random.default_rng(11), 0.02)
    B = bearings(PAPER, cr.C_world, cr.R_world_cam)
    trk = RieckTracker(PAPER)
    trk.reset(cr.C_world[0])
    seen = []
    for i in range(1, len(B)):
        e = trk.step(B[i])
        seen.append(e.state)
        if e.event == "exit":
            assert e.state == "unlocked" and e.candidates.shape == (2, 3)
            d = np.linalg.norm(e.candidates - cr.C_world[i], axis=1)
            assert np.isclose(np.linalg.norm(e.C_world - cr.C_world[i]), d.min())
        else:
            assert e.candidates is None
    assert "locked" in seen


def test_oracle_selection_needs_the_truth():
    trk = RieckTracker(PAPER, TrackerConfig(exit_selection="oracle"))
    trk.reset([3.0, 0.0, 4.0])
    C = np.array([3.0, 0.1, 4.0])
    b = bearings(PAPER, C, look_at(C, [0, 0, 0]))
    with pytest.raises(TrackError, match="C_true_world"):
        trk.step(b)
    assert trk.step(b, C_true_world=C).event == "basic"


def _oracle_track(B, C_true, exit_truth=None):
    """An oracle-exit tracker over the frames B, told the truth C_true on each frame but, on
    its first exit, ``exit_truth`` (when given); returns (exit frame, that frame's Estimate)."""
    trk = RieckTracker(PAPER, TrackerConfig(exit_selection="oracle"))
    trk.reset(C_true[0])
    for i in range(1, len(B)):
        e = trk.step(B[i], C_true_world=C_true[i])
        if e.event == "exit":
            if exit_truth is None:
                return i, e
            trk2 = RieckTracker(PAPER, TrackerConfig(exit_selection="oracle"))
            trk2.reset(C_true[0])
            for j in range(1, i):
                trk2.step(B[j], C_true_world=C_true[j])
            return i, trk2.step(B[i], C_true_world=exit_truth)
    raise AssertionError("the crossing never exits")


def test_the_oracle_exit_takes_the_candidate_nearer_the_truth_it_is_told():
    cyl = DangerCylinder(PAPER)
    cr = straight_crossing(cyl, np.random.default_rng(11), 0.02)
    B = bearings(PAPER, cr.C_world, cr.R_world_cam)
    i, e = _oracle_track(B, cr.C_world)
    near = np.argmin(np.linalg.norm(e.candidates - cr.C_world[i], axis=1))
    assert np.allclose(e.C_world, e.candidates[near], atol=1e-12)
    assert np.linalg.norm(e.C_world - cr.C_world[i]) < 1e-6 * cyl.radius
    # told the other candidate is the truth, the oracle takes that one: the choice is the
    # oracle's, not the motion model's (which follows the camera)
    far = e.candidates[1 - near]
    assert np.linalg.norm(far - e.candidates[near]) > 0.01 * cyl.radius
    i2, e2 = _oracle_track(B, cr.C_world, exit_truth=far)
    assert i2 == i and e2.event == "exit"
    assert np.allclose(e2.C_world, far, atol=1e-9)


def test_camera_in_the_plane_is_reported_not_divided_by():
    trk = RieckTracker(PAPER)
    trk.reset([4.0, 0.0, 3.0])
    C = np.array([4.0, 0.0, 0.0])  # in the control points' plane: bearings coplanar, eta = 0
    b = bearings(PAPER, C, look_at(C, [0, 0, 0]))
    e = trk.step(b)
    assert e.flags & IN_PLANE and e.event == "coast"
    assert np.all(np.isfinite(e.C_world))
    with pytest.raises(TrackError, match="plane"):
        trk.reset(C)


def test_bearings_of_the_wrong_shape_get_a_clear_error():
    trk = RieckTracker(PAPER)
    trk.reset([3.0, 0.0, 4.0])
    with pytest.raises(TrackError, match="shape"):
        trk.step(np.zeros((2, 3)))


def test_bad_use_gets_a_clear_error():
    with pytest.raises(TrackError, match="collinear"):
        RieckTracker([[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    trk = RieckTracker(PAPER)
    with pytest.raises(TrackError, match="reset"):
        trk.step(np.eye(3))
    with pytest.raises(TrackError, match="shape"):
        trk.reset([1, 2])
    trk.reset(np.array([[3.0, 0, 4], [3.0, 1, 4]]))
    with pytest.raises(TrackError, match="2 tracks"):
        trk.step(np.stack([np.eye(3)] * 3))
    with pytest.raises(TrackError, match="exit_selection"):
        TrackerConfig(exit_selection="nearest")
    with pytest.raises(TrackError, match="close"):
        TrackerConfig(close=-1)


def test_locks_on_the_cylinder_and_tracks_the_true_point():
    """A camera moving along the cylinder (on it) stays locked with a near-exact estimate."""
    cyl = DangerCylinder(PAPER)
    phis = np.linspace(0.3, 0.8, 30)
    C = cyl.to_world(np.stack([np.cos(phis), np.sin(phis), np.full(30, 2.0)], axis=1))
    R = look_at(C, cyl.center_world)
    B = bearings(PAPER, C, R)
    trk = RieckTracker(PAPER)
    trk.reset(C[0] + 0.001)
    states = []
    for i in range(1, 30):
        e = trk.step(B[i])
        states.append(e.state)
        if e.state == "locked":
            assert np.linalg.norm(e.C_world - C[i]) < 1e-8 * cyl.radius
            assert abs(cyl.signed_distance(e.C_world)) < 1e-9
    assert states.count("locked") >= 25


def test_with_detection_noise_the_full_tracker_beats_the_paper_and_basic_iteration():
    """Bearing noise of 5e-5 rad (about 0.03 px at f = 554 px): near the cylinder every
    estimate is poor, and what matters is leaving on the right side."""
    def noisy(config):
        return success_rate((0.01, 0.05), config, 200, noise_rad=5e-5, tolerance=0.05)
    full = noisy(TrackerConfig())
    paper = noisy(TrackerConfig.as_printed())
    basic = noisy(TrackerConfig(lock=False))
    assert full >= 0.9
    assert full > paper + 0.05 and full > basic + 0.05


def _noisy_static_frames(points, C, n, noise_rad, seed):
    rng = np.random.default_rng(seed)
    R = look_at(C, points.mean(axis=0))
    B = np.broadcast_to(bearings(points, C, R), (n, 3, 3)) + rng.normal(scale=noise_rad,
                                                                        size=(n, 3, 3))
    return B / np.linalg.norm(B, axis=-1, keepdims=True)


def test_the_first_velocity_comes_from_two_consecutive_well_conditioned_estimates():
    cyl = DangerCylinder(PAPER)
    C = cyl.to_world(np.array([1.4, 0.3, 1.5]))  # far from the cylinder
    B = _noisy_static_frames(PAPER, C, 3, 0.0, 0)
    trk = RieckTracker(PAPER)
    trk.reset(C + 1e-7)
    trk.step(B[0])
    assert not trk.motion.have_vel.any()  # one estimate (after a reset, a lock or an exit) is
    trk.step(B[1])                        # not enough
    assert trk.motion.have_vel.all() and np.allclose(trk.motion.vel_can, 0.0, atol=1e-9)
    batch = RieckTracker(PAPER)
    batch.reset(np.stack([C + 1e-7, C - 1e-7]))
    batch.step(np.stack([B[0], B[0]]))
    assert not batch.motion.have_vel.any()
    batch.step(np.stack([B[1], B[1]]))
    assert batch.motion.have_vel.all() and np.allclose(batch.motion.vel_can, 0.0, atol=1e-9)


def _errors_tracking_static(trk, C, B, batched, velocity=None):
    """Errors of the tracker on frames B of a camera resting at C (world), one track or a batch
    of one; ``velocity`` (canonical, R per frame) replaces the motion model's after the reset."""
    trk.reset(C[None] if batched else C)
    if velocity is not None:
        trk.motion.vel_can[:] = velocity
        trk.motion.have_vel[:] = True
    if batched:
        return [np.linalg.norm(trk.step(b[None]).C_world[0] - C) for b in B]
    return [np.linalg.norm(trk.step(b).C_world - C) for b in B]


#: Noise realisations for the resting-camera tests: each seed is one track of a batch (the
#: tracks of a batch are independent; the single-track path is checked against the batch's first
#: column). A claim about "a camera resting here" must hold on every realisation, not on the one
#: seed it was first written for.
SEEDS = tuple(range(1, 13))


def _by_seed(values, digits):
    return ", ".join(f"seed {s}: {v:.{digits}f}" for s, v in zip(SEEDS, values))


def _worst_error_over_seeds(config, C, n, noise_rad, velocity=None, seeds=SEEDS):
    """Largest position error (units of R) of a tracker resting at C over n noisy frames, one
    value per seed (a batch of len(seeds) tracks); the single-track path on seeds[0] must give
    the batch's first column."""
    cyl = DangerCylinder(PAPER)
    B = np.stack([_noisy_static_frames(PAPER, C, n, noise_rad, s) for s in seeds], axis=1)
    trk = RieckTracker(PAPER, config)
    trk.reset(np.repeat(C[None], len(seeds), axis=0))
    if velocity is not None:
        trk.motion.vel_can[:] = velocity
        trk.motion.have_vel[:] = True
    errs = np.array([np.linalg.norm(trk.step(b).C_world - C, axis=1) for b in B])
    single = _errors_tracking_static(RieckTracker(PAPER, config), C, B[:, 0], False, velocity)
    assert np.allclose(single, errs[:, 0], rtol=0, atol=1e-9 * cyl.radius)
    return errs.max(axis=0) / cyl.radius


@pytest.mark.parametrize("batched", [False, True])
def test_a_wrong_velocity_cannot_carry_the_track_away_near_the_cylinder(batched):
    """A camera staying 0.02 R off the cylinder (inside the CLOSE band, so the motion model only
    coasts) with a velocity learned from wrong estimates: the prediction drifts away, and once it
    is more than max_exit_jump from the estimates the model restarts instead of starting
    basic-iteration far away (where it converges to another solution)."""
    cyl = DangerCylinder(PAPER)
    X = np.array([1.02 * np.cos(0.7), 1.02 * np.sin(0.7), 1.2])
    C = cyl.to_world(X)
    B = _noisy_static_frames(PAPER, C, 300, 5e-5, 1)
    errs = _errors_tracking_static(RieckTracker(PAPER), C, B, batched, velocity=(0.2, 0.0, 0.0))
    assert max(errs) / cyl.radius < 0.2  # 0.09 R: the lock near the cylinder, no jump


# Why strict xfail and not a skip: rieck-rules, the rule-based state machine, is kept unchanged
# as the comparison for the filter tracker (method rieck), so this measured limit of it stays;
# the test still runs every time and fails the suite the moment the claim starts to hold, so
# that the mark is removed. README "Known limits" reports the state machine's failures.
@pytest.mark.xfail(strict=True, reason="on 3 of 12 noise realisations (seeds 4, 8, 10) the "
                   "track leaves for the ghost (0.36-0.47 R)")
def test_a_wrong_velocity_cannot_carry_the_track_away_on_any_noise_realisation():
    # Two outcomes, set apart by geometry: the lock near the cylinder (0.02 R off it) is about
    # 0.09 R off the camera; the ghost solution is 0.25 R or more away. 0.2 R tells them apart.
    cyl = DangerCylinder(PAPER)
    C = cyl.to_world(np.array([1.02 * np.cos(0.7), 1.02 * np.sin(0.7), 1.2]))
    worst = _worst_error_over_seeds(TrackerConfig(), C, 300, 5e-5, velocity=(0.2, 0.0, 0.0))
    assert np.all(worst < 0.2), _by_seed(worst, 3)


@pytest.mark.parametrize("batched", [False, True])
def test_a_camera_resting_just_outside_the_cylinder_stays_on_the_true_solution(batched):
    """0.02 R outside the cylinder, 2.5 R above the points' plane, bearing noise 3e-5 rad: the
    track locks, leaves and locks again; estimates just outside the band must not teach the
    motion model a velocity that sends the exit to the ghost."""
    cyl = DangerCylinder(PAPER)
    X = np.array([1.02 * np.cos(0.7), 1.02 * np.sin(0.7), 2.5])
    C = cyl.to_world(X)
    B = _noisy_static_frames(PAPER, C, 300, 3e-5, 1)
    errs = _errors_tracking_static(RieckTracker(PAPER), C, B, batched)
    assert max(errs) / cyl.radius < 0.15  # 0.09 R; a jump to the ghost is 0.25 R or more


# Why strict xfail and not a skip: rieck-rules, the rule-based state machine, is kept unchanged
# as the comparison for the filter tracker (method rieck), so this measured limit of it stays;
# the test still runs every time and fails the suite the moment the claim starts to hold, so
# that the mark is removed. README "Known limits" reports the state machine's failures.
@pytest.mark.xfail(strict=True, reason="on 1 of 12 noise realisations (seed 2) the track "
                   "leaves for the ghost (0.76 R)")
def test_a_camera_resting_just_outside_the_cylinder_stays_on_any_noise_realisation():
    # As above: the locked estimate is within 0.09 R, the ghost 0.25 R or more away.
    cyl = DangerCylinder(PAPER)
    C = cyl.to_world(np.array([1.02 * np.cos(0.7), 1.02 * np.sin(0.7), 2.5]))
    worst = _worst_error_over_seeds(TrackerConfig(), C, 300, 3e-5)
    assert np.all(worst < 0.15), _by_seed(worst, 3)


def _on_cylinder(cyl, phi_deg, z):
    phi = math.radians(phi_deg)
    return cyl.to_world(np.array([math.cos(phi), math.sin(phi), z]))


def test_one_noisy_frame_ends_a_lock_that_does_not_wait():
    """A camera resting on the cylinder 2.6 R above the points' plane, bearing noise 3e-5 rad:
    now and then one frame's exit candidates land past exit_distance. Leaving on such a frame
    puts the estimate 0.1 R off or more (the exit candidates there are 0.1 R from the camera), on
    every noise realisation."""
    C = _on_cylinder(DangerCylinder(PAPER), -80.0, 2.6)
    once = _worst_error_over_seeds(TrackerConfig(exit_frames=1), C, 200, 3e-5)
    assert np.all(once > 0.1), _by_seed(once, 3)


# Why strict xfail and not a skip: rieck-rules, the rule-based state machine, is kept unchanged
# as the comparison for the filter tracker (method rieck), so this measured limit of it stays;
# the test still runs every time and fails the suite the moment the claim starts to hold, so
# that the mark is removed. README "Known limits" reports the state machine's failures.
@pytest.mark.xfail(strict=True, reason="on 1 of 12 noise realisations (seed 9) two frames in a "
                   "row land past exit_distance and the track leaves (0.11 R)")
def test_one_noisy_frame_does_not_end_a_lock():
    """The same camera with the default exit_frames = 2: the lock holds, within 0.01 R (the
    lock's own error here is about 0.004 R; a wrongful exit is 0.1 R off)."""
    C = _on_cylinder(DangerCylinder(PAPER), -80.0, 2.6)
    twice = _worst_error_over_seeds(TrackerConfig(), C, 200, 3e-5)
    assert np.all(twice < 0.01), _by_seed(twice, 4)


def _radial_path(cyl, start_R, frames):
    """A camera moving straight out through the cylinder at 0.01 R per frame, 1.5 R up, looking
    at the points: (C (F, 3), exact bearings (F, 3, 3))."""
    phi = math.radians(30.0)
    X = np.array([[(start_R + 0.01 * i) * math.cos(phi), (start_R + 0.01 * i) * math.sin(phi),
                   1.5] for i in range(frames)])
    C = cyl.to_world(X)
    return C, np.stack([bearings(PAPER, c, look_at(c, PAPER.mean(axis=0))) for c in C])


def _track_path(config, C, B, batched):
    """Events and position errors of a tracker run from C[0] over the frames B."""
    trk = RieckTracker(PAPER, config)
    trk.reset(C[0][None] if batched else C[0])
    events, errs = [], []
    for c, b in zip(C, B):
        e = trk.step(b[None] if batched else b)
        events.append(str(np.ravel(e.event)[0]))
        errs.append(np.linalg.norm(np.reshape(e.C_world, 3) - c))
    return events, errs


@pytest.mark.parametrize("batched", [False, True])
def test_a_real_departure_still_exits(batched):
    """Moving straight out of the cylinder at 0.01 R per frame from on it, exact bearings (no
    velocity learned): the track leaves one frame later than with exit_frames=1 and is on the
    true solution afterwards."""
    cyl = DangerCylinder(PAPER)
    C, B = _radial_path(cyl, 1.0, 30)
    exits = {}
    for ef in (1, 2):
        events, errs = _track_path(TrackerConfig(exit_frames=ef), C, B, batched)
        assert "exit" in events and events[-1] == "basic"
        exits[ef] = events.index("exit")
        assert max(errs[exits[ef] + 1:]) / cyl.radius < 1e-3
    assert exits[2] == exits[1] + 1


def test_a_locked_track_keeps_its_own_place_on_the_cylinder():
    """Near phi = 180 deg in the canonical frame, 2.6 R up, the cosines fit two places on the
    cylinder almost equally (0.33 R or more apart); with noise 1e-5 rad the closed form of
    Appendix C, which knows nothing of the track, takes the other one now and then, on every
    noise realisation. Following the track's point along the cylinder stays on the camera: its
    error is the noise's, about 0.01 R, far below the 0.33 R of the other place."""
    C = _on_cylinder(DangerCylinder(PAPER), 180.0, 2.6)
    closed = _worst_error_over_seeds(TrackerConfig(lock_follow=False), C, 200, 1e-5)
    follow = _worst_error_over_seeds(TrackerConfig(), C, 200, 1e-5)
    assert np.all(closed > 0.2), _by_seed(closed, 3)
    assert np.all(follow < 0.02), _by_seed(follow, 4)


@pytest.mark.parametrize("batched", [False, True])
def test_a_crossing_that_goes_on_exits_without_waiting(batched):
    """A straight radial crossing at 0.01 R per frame, exact bearings: the motion model knows
    the camera is moving off, so the lock does not wait for a second failing frame."""
    C, B = _radial_path(DangerCylinder(PAPER), 0.7, 60)
    exits = {ef: _track_path(TrackerConfig(exit_frames=ef), C, B, batched)[0].index("exit")
             for ef in (1, 2)}
    assert exits[2] == exits[1]


def _layout_on_circle(rng, min_chord=0.25):
    """Three points on a circle of random radius, position and plane, all chords >= min_chord
    circumradii."""
    while True:
        a = np.sort(rng.uniform(-np.pi, np.pi, 3))
        gaps = np.diff(np.r_[a, a[0] + 2 * np.pi])
        if np.min(2 * np.abs(np.sin(gaps / 2))) >= min_chord:
            break
    radius = rng.uniform(0.5, 3.0)
    P = radius * np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1)
    return P @ random_rotation(rng).T + rng.normal(size=3)


def test_the_followed_lock_point_is_exact_on_the_cylinder():
    """Exact bearings of a camera on the cylinder 1.5-3.5 R above the points' plane, the track
    reset 0.02 R away: the locked estimate (Appendix C's lock, followed along the cylinder by
    ``lock_follow``) is the camera to full precision, as the closed form alone is.

    In a few places the cosines along the cylinder are so flat that the least-squares fit has a
    second minimum within a few hundredths of R, with a mismatch far below COSTOL; from some
    start points Gauss-Newton converges there. Those cases (found by 60 Gauss-Newton steps from
    the same start) are counted, not measured: no number of steps leaves that minimum."""
    rng = np.random.default_rng(12)
    worst, elsewhere, n = 0.0, 0, 400
    for _ in range(n):
        P = _layout_on_circle(rng)
        cyl = DangerCylinder(P)
        phi, h = rng.uniform(-np.pi, np.pi), rng.uniform(1.5, 3.5)
        X = np.array([math.cos(phi), math.sin(phi), h])
        C = cyl.to_world(X)
        d = rng.normal(size=3)
        C0 = cyl.to_world(X + 0.02 * d / np.linalg.norm(d))
        trk = RieckTracker(P)
        trk.reset(C0)
        e = trk.step(bearings(P, C, look_at(C, P.mean(axis=0))))
        assert e.state == "locked"
        k = cyl.canonical
        c = cosines(*distances(*X, k), k)
        (x, y, z), *_ = follow_on_cylinder(*cyl.to_canonical(C0), *c, k, steps=60)
        if np.linalg.norm(np.array([x, y, z]) - X) > 1e-6:
            elsewhere += 1
            continue
        worst = max(worst, np.linalg.norm(e.C_world - C) / cyl.radius)
    assert elsewhere <= 0.01 * n  # 1 of 400
    assert worst <= 1e-9  # 5e-11 R; 2.5e-5 R with three steps and no more
