"""What the filter (track/tracker/filter.py) reports per frame, read against the definitions the
Estimate documents: the state (locked within CLOSE of the cylinder), the event (coast on a frame
it cannot use, lock within the band, basic outside), the flags, the orientation (the bearings
turned onto the directions to the control points), the covariance and the other hypotheses;
for one track on either path and for a batch. And what a reset sets: the velocity it is given
and the start covariance, seen through a frame that only predicts."""

import math

import numpy as np
import pytest

from track import DangerCylinder, TrackError
from track.estimate import BAD_BEARINGS, IN_PLANE, LOCKED, UNLOCKED
from track.testing import bearings, look_at, points_on_circle
from track.tracker.filter import FilterConfig, FilterTracker, MeasurementModel
from track.tracker.update import SIGNIFICANT

P = points_on_circle(radius=1.5)
CYL = DangerCylinder(P)
FLAT = np.stack([np.cos(np.radians([0.0, 20.0, 50.0])), np.sin(np.radians([0.0, 20.0, 50.0])),
                 np.zeros(3)], axis=1)          # three bearings in one plane (eta = 0)


def _paths(frames=24):
    """Canonical paths: far outside, within the band, within CLOSE, crossing; noisy bearings;
    frame 5 in the points' plane, frame 9 with a NaN bearing."""
    t = np.arange(frames)
    rows = []
    for rho0, v in ((1.6, 0.0), (1.06, 0.0), (1.01, 0.0), (1.12, -0.01)):
        phi = 0.5 + 0.004 * t
        rho = rho0 + v * t
        rows.append(np.stack([rho * np.cos(phi), rho * np.sin(phi), 2.0 + 0 * t], axis=1))
    C = CYL.to_world(np.stack(rows))
    B = bearings(P, C, look_at(C, P.mean(axis=0), CYL.axis_world))
    B = B + np.random.default_rng(0).normal(scale=2e-5, size=B.shape)
    B /= np.linalg.norm(B, axis=-1, keepdims=True)
    B[:, 5] = FLAT
    B[:, 9, 0] = np.nan
    return C, B


def _tracker(compiled=True):
    trk = FilterTracker(P, FilterConfig(measurement=MeasurementModel(bearing_noise_rad=2e-5)))
    trk.compiled_far_step = compiled
    return trk


def _check(est, B, frame, cfg, bad=None, plane=None):
    """One frame's estimate against the definitions (frame 9 has a bad bearing, frame 5 lies in
    the points' plane, unless said otherwise)."""
    can = CYL.to_canonical(np.asarray(est.C_world))
    d = abs(math.hypot(can[0], can[1]) - 1.0)
    bad = frame == 9 if bad is None else bad
    plane = frame == 5 if plane is None else plane
    assert est.state == (LOCKED if d <= cfg.close else UNLOCKED)
    assert est.event == ("coast" if bad or plane else "lock" if d <= cfg.branches.band
                         else "basic")
    assert est.flags == (BAD_BEARINGS if bad else IN_PLANE if plane else 0)
    R = np.asarray(est.R_world_cam)
    if bad:
        assert np.all(np.isnan(R))
    elif not plane:
        # the bearings turned into the world point from the estimate to the control points
        towards = P - np.asarray(est.C_world)
        towards /= np.linalg.norm(towards, axis=1, keepdims=True)
        assert np.allclose(B @ R.T, towards, rtol=0, atol=1e-3)
        assert np.allclose(R @ R.T, np.eye(3), rtol=0, atol=1e-12)
    S = np.asarray(est.covariance)
    assert S.shape == (3, 3) and np.allclose(S, S.T, rtol=1e-12, atol=0)
    assert np.all(np.linalg.eigvalsh(S) > 0)
    hyp = est.hypotheses
    w = np.asarray(hyp.weight)
    assert np.asarray(hyp.C_world).shape == (len(w), 3)
    assert np.all(w > 0) and np.all(np.diff(w) <= 0) and w.sum() < 1
    assert np.all(np.isfinite(hyp.C_world))
    return len(w)


def _mixture_covariance(state, n=0):
    """World covariance of track n's significant hypotheses (weight >= SIGNIFICANT, and the
    best) about the best one, their weights renormalised: sum w (P + d d^T)."""
    w = np.exp(state["logw"][n])
    best = int(np.argmax(w))
    sig = (w >= SIGNIFICANT) | (np.arange(len(w)) == best)
    w = np.where(sig, w, 0.0) / w[sig].sum()
    mean, cov = state["mean"][n, :, :3], state["cov"][n, :, :3, :3]
    d = mean - mean[best]
    P_can = sum(w[h] * (cov[h] + np.outer(d[h], d[h])) for h in range(len(w)) if sig[h])
    Rc = CYL.R_can_world
    return CYL.radius ** 2 * Rc.T @ P_can @ Rc


@pytest.mark.parametrize("compiled", [True, False])
def test_one_tracks_estimates_follow_their_definitions(compiled):
    C, B = _paths()
    others = 0
    events = set()
    for n in range(len(C)):
        trk = _tracker(compiled)
        trk.reset(C[n, 0])
        for f in range(B.shape[1]):
            est = trk.step(B[n, f])
            others += _check(est, B[n, f], f, trk.config)
            events.add(est.event)
            if f not in (5, 9):
                assert np.allclose(est.covariance, _mixture_covariance(trk._state),
                                   rtol=1e-10, atol=0)
    assert events == {"coast", "lock", "basic"} and others > 0


def _slow_crossing(frames, rho0, rate, seed):
    """A camera crossing the cylinder inwards from rho0 at ``rate`` R per frame, with 5e-5 rad
    of bearing noise: a filter reset at its first position, and the bearings."""
    t = np.arange(frames)
    phi, rho = 0.5 + 0.004 * t, rho0 - rate * t
    C = CYL.to_world(np.stack([rho * np.cos(phi), rho * np.sin(phi), 2.0 + 0 * t], axis=1))
    B = bearings(P, C, look_at(C, P.mean(axis=0), CYL.axis_world))
    B = B + np.random.default_rng(seed).normal(scale=5e-5, size=B.shape)
    B /= np.linalg.norm(B, axis=-1, keepdims=True)
    trk = FilterTracker(P, FilterConfig(measurement=MeasurementModel(bearing_noise_rad=5e-5)))
    trk.reset(C[0])
    return trk, B


def test_a_track_holding_several_hypotheses_reports_them_and_their_spread():
    """A camera crossing the cylinder slowly, with noisy bearings, holds several hypotheses of
    weight: the covariance is their mixture about the best, and a frame in the plane or with a
    bad bearing then reports as such, the hypotheses kept."""
    trk, B = _slow_crossing(frames=40, rho0=1.02, rate=0.002, seed=1)
    spread = 0
    for f in range(len(B)):
        est = trk.step(B[f])
        _check(est, B[f], f, trk.config, bad=False, plane=False)
        assert np.allclose(est.covariance, _mixture_covariance(trk._state), rtol=1e-10, atol=0)
        spread += bool(np.any(np.asarray(est.hypotheses.weight) >= SIGNIFICANT))
    assert spread >= 5 and len(est.hypotheses.weight) >= 1
    est = trk.step(FLAT)
    assert _check(est, FLAT, -1, trk.config, bad=False, plane=True) >= 1
    bad = B[-1].copy()
    bad[1] = np.nan
    est = trk.step(bad)
    assert _check(est, bad, -1, trk.config, bad=True, plane=False) >= 1


def test_several_hypotheses_within_close_and_beyond_the_band():
    """A slower crossing that holds other hypotheses while the best one lies within CLOSE, and
    later while it lies beyond the band: locked and "lock", then unlocked and "basic"."""
    trk, B = _slow_crossing(frames=60, rho0=1.03, rate=0.003, seed=3)
    seen = set()
    for f in range(len(B)):
        est = trk.step(B[f])
        if _check(est, B[f], f, trk.config, bad=False, plane=False):
            seen.add((est.state, est.event))
    assert {(LOCKED, "lock"), (UNLOCKED, "basic")} <= seen


def test_a_batchs_estimates_follow_their_definitions():
    C, B = _paths()
    trk = _tracker()
    two = _tracker()                                     # and a batch of two
    two.reset(C[[0, 3], 0])
    for f in range(B.shape[1]):
        est = two.step(B[[0, 3], f])
        assert np.asarray(est.R_world_cam).shape == (2, 3, 3)
        for n in range(2):
            if f != 5 and f != 9:
                towards = P - np.asarray(est.C_world[n])
                towards /= np.linalg.norm(towards, axis=1, keepdims=True)
                assert np.allclose(B[[0, 3][n], f] @ est.R_world_cam[n].T, towards, atol=1e-3)
    trk.reset(C[:, 0])
    others = 0
    for f in range(B.shape[1]):
        est = trk.step(B[:, f])
        assert np.asarray(est.state).shape == (len(C),) and np.asarray(est.flags).dtype == np.int64
        for n in range(len(C)):
            hyp = est.hypotheses
            w = np.asarray(hyp.weight)[n]
            keep = w > 0
            # empty slots: weight 0, position NaN
            assert np.all(np.isnan(np.asarray(hyp.C_world)[n][~keep]))
            one = type("One", (), dict(
                C_world=est.C_world[n], R_world_cam=est.R_world_cam[n], state=est.state[n],
                event=est.event[n], flags=int(est.flags[n]), covariance=est.covariance[n],
                hypotheses=type("H", (), dict(C_world=np.asarray(hyp.C_world)[n][keep],
                                              weight=w[keep]))))
            others += _check(one, B[n, f], f, trk.config)
    assert others > 0


def test_a_frame_no_motion_explains_leaves_the_track_surprised(monkeypatch):
    """A camera far from the cylinder that jumps 0.6 R: the frame's MAP cost exceeds
    ``surprise``, so the filter is surprised, and its next frame tries every algebraic solution
    (it calls the solver); that frame is explained again and the surprise ends."""
    from track.tracker import hypotheses

    can = np.array([[1.6, 0.3, 2.0]] * 4 + [[1.6, 0.3, 2.6]] * 4)
    C = CYL.to_world(can)
    B = bearings(P, C, look_at(C, P.mean(axis=0), CYL.axis_world))
    B[5] = FLAT                    # a frame that only predicts keeps the surprise for the next
    trk = _tracker()
    trk.reset(C[0])
    calls = []
    solve = hypotheses.solve_p3p
    monkeypatch.setattr(hypotheses, "solve_p3p", lambda *a, **k: calls.append(1) or solve(*a, **k))
    surprised = []
    for b in B:
        n = len(calls)
        trk.step(b)
        surprised.append((bool(trk._state["surprised"][0]), len(calls) > n))
    # (surprised after the frame, the frame called the solver)
    assert surprised == [(False, False)] * 4 + [(True, False), (True, False), (False, True),
                                                (False, False)]


def test_a_coasting_frame_moves_by_the_reset_velocity_with_the_start_covariance():
    """A frame in the points' plane only predicts: the estimate is the reset position moved by
    the velocity given (world units per frame), its covariance the start covariance predicted one
    frame (Start.position_std and known_velocity_std, in R, plus the process noise)."""
    trk = _tracker()
    cfg = trk.config
    C0 = CYL.to_world(np.array([1.6, 0.3, 2.0]))
    V = np.array([0.02, -0.01, 0.005])
    trk.reset(C0, velocity_world=V)
    est = trk.step(FLAT)
    assert est.event == "coast"
    assert np.allclose(est.C_world, C0 + V, rtol=0, atol=1e-12)
    q2 = cfg.motion.process_noise ** 2
    var = cfg.start.position_std ** 2 + cfg.start.known_velocity_std ** 2 + q2 / 4
    assert np.allclose(est.covariance, CYL.radius ** 2 * var * np.eye(3), rtol=1e-12, atol=0)
    trk.reset(C0)                                        # no velocity: at rest, velocity_std
    est = trk.step(FLAT)
    assert np.allclose(est.C_world, C0, rtol=0, atol=1e-12)
    var = cfg.start.position_std ** 2 + cfg.start.velocity_std ** 2 + q2 / 4
    assert np.allclose(est.covariance, CYL.radius ** 2 * var * np.eye(3), rtol=1e-12, atol=0)


def test_misuse_gets_an_error_that_says_what_is_wrong():
    trk = _tracker()
    with pytest.raises(TrackError, match=r"^call reset\(C_world\) before step\(\)$"):
        trk.step(FLAT)
    with pytest.raises(TrackError, match=r"^call reset\(C_world\) before step\(\)$"):
        trk.n_tracks
    on_plane = CYL.to_world(np.array([1.5, 0.2, 0.0]))
    with pytest.raises(TrackError, match=r"^C_world lies in the control points' plane \(eta = "
                                         r"0\): P3P has no unique answer there; start from a "
                                         r"camera above or below it$"):
        trk.reset(on_plane)
    trk.reset(CYL.to_world(np.array([[1.5, 0.2, 2.0], [1.4, 0.2, 2.0]])))
    with pytest.raises(TrackError, match=r"^bearings_cam has 3 frames but the tracker was reset "
                                         r"with 2 tracks$"):
        trk.step(np.stack([FLAT] * 3))
    with pytest.raises(TrackError, match=r"^smooth\(\) works on one track; reset with a \(3,\) "
                                         r"position$"):
        trk.smooth()
