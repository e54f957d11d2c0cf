"""The filter tracker: its measurement model, its update, its branches and its smoother."""

import numpy as np
import pytest

from track import DangerCylinder, TrackError
from track.tracker.basic import basic_iteration
from track.conventions import cosines_from_bearings
from track.tracker.filter import Branches, FilterConfig, FilterTracker, MeasurementModel, Start
from track.tracker.hypotheses import candidates, geometry_candidates, select_hypotheses
from track.tracker.update import (cosine_covariance, cosines_and_jacobian, manoeuvre,
                                  update_moments, weak_posterior)
from track.tracker.motion import ConstantVelocity
from track.tracker.smoother import rts_smooth
from track.testing import bearings, look_at, points_on_circle


def _noisy(rng, B, sigma):
    B = B + rng.normal(scale=sigma, size=B.shape)
    return B / np.linalg.norm(B, axis=-1, keepdims=True)


def _filter(points, sigma, **config):
    return FilterTracker(points, FilterConfig(
        measurement=MeasurementModel(bearing_noise_rad=sigma), **config))


def _path(cyl, can):
    C = cyl.to_world(can)
    return C, bearings(cyl.points_world, C, look_at(C, cyl.points_world.mean(axis=0)))


def test_cosine_covariance_matches_monte_carlo():
    rng = np.random.default_rng(0)
    P = points_on_circle(radius=1.5)
    C = np.array([0.4, -2.1, 3.0])
    B = bearings(P, C, look_at(C, P.mean(axis=0)))
    sigma = 1e-3
    samples = cosines_from_bearings(_noisy(rng, np.broadcast_to(B, (200_000, 3, 3)), sigma))
    empirical = np.cov(samples.T)
    model = cosine_covariance(cosines_from_bearings(B), sigma)
    assert np.abs(empirical - model).max() < 0.03 * np.abs(model).max()


def test_the_jacobian_is_the_derivative_of_the_cosines():
    cyl = DangerCylinder(points_on_circle())
    p = np.array([[0.7, -1.1, 2.2]])
    _, H = cosines_and_jacobian(p, cyl.canonical)
    eps = 1e-6
    num = np.stack([(cosines_and_jacobian(p + eps * e, cyl.canonical)[0]
                     - cosines_and_jacobian(p - eps * e, cyl.canonical)[0])[0] / (2 * eps)
                    for e in np.eye(3)], axis=1)
    assert np.allclose(H[0], num, atol=1e-8)


def test_far_from_the_cylinder_it_agrees_with_basic_iteration_within_the_noise():
    rng = np.random.default_rng(1)
    P = points_on_circle(radius=2.0)
    cyl = DangerCylinder(P)
    sigma = 5e-5
    for trial in range(10):
        phi, h = rng.uniform(-np.pi, np.pi), rng.uniform(1.5, 3.5)
        can = np.array([1.8 * np.cos(phi), 1.8 * np.sin(phi), h])
        C, B = _path(cyl, can[None])
        B = _noisy(rng, B, sigma)[0]
        c = cosines_from_bearings(B)
        x, y, z, *_ = basic_iteration(*can, *c, cyl.canonical, steps=30)  # the frame's P3P
        exact = cyl.to_world(np.array([x, y, z]))
        trk = _filter(P, sigma, start=Start(position_std=0.05))
        trk.reset(C[0])
        est = trk.step(B)
        d = est.C_world - exact
        # the frame's own solution lies well inside the filter's uncertainty, and nearer it
        # than the noise moves the truth
        assert d @ np.linalg.solve(est.covariance, d) < 1.0
        assert np.linalg.norm(d) < 0.2 * np.linalg.norm(exact - C[0]) + 1e-9


def test_smoother_equals_the_batch_least_squares_solution():
    """RTS against the joint Gaussian of all frames solved at once (a linear problem)."""
    rng = np.random.default_rng(2)
    model = ConstantVelocity(0.01)
    F, Q = model.F, model.Q + 1e-4 * np.eye(6)  # full rank, so the joint form below exists
    T, Rm = 12, 0.05 ** 2 * np.eye(3)
    Hm = np.hstack([np.eye(3), np.zeros((3, 3))])
    x0, P0 = np.zeros(6), np.eye(6)
    z = rng.normal(size=(T, 3))
    xf, Pf, xp, Pp = [], [], [], []
    x, P = x0, P0
    for t in range(T):
        if t:
            x, P = F @ x, F @ P @ F.T + Q
        xp.append(x), Pp.append(P)
        K = P @ Hm.T @ np.linalg.inv(Hm @ P @ Hm.T + Rm)
        x, P = x + K @ (z[t] - Hm @ x), (np.eye(6) - K @ Hm) @ P
        xf.append(x), Pf.append(P)
    xs, Ps = rts_smooth(F, np.array(xf), np.array(Pf), np.array(xp), np.array(Pp))
    # the joint information matrix over all T states
    n = 6 * T
    A, b = np.zeros((n, n)), np.zeros(n)
    A[:6, :6] += np.linalg.inv(P0)
    b[:6] += np.linalg.inv(P0) @ x0
    Qi, Ri = np.linalg.inv(Q), np.linalg.inv(Rm)
    for t in range(T):
        s = slice(6 * t, 6 * t + 6)
        A[s, s] += Hm.T @ Ri @ Hm
        b[s] += Hm.T @ Ri @ z[t]
        if t:
            r = slice(6 * t - 6, 6 * t)
            A[r, r] += F.T @ Qi @ F
            A[s, s] += Qi
            A[r, s] -= F.T @ Qi
            A[s, r] -= Qi @ F
    cov = np.linalg.inv(A)
    mean = cov @ b
    assert np.allclose(xs.ravel(), mean, atol=1e-9)
    for t in range(T):
        s = slice(6 * t, 6 * t + 6)
        assert np.allclose(Ps[t], cov[s, s], atol=1e-9)
    # Integer-valued moments are smoothed in floating point, not truncated.
    ints = [np.rint(np.array(a) * 1e6).astype(np.int64) for a in (xf, Pf, xp, Pp)]
    xs_i, Ps_i = rts_smooth(F, *ints)
    xs_f, Ps_f = rts_smooth(F, *[a.astype(float) for a in ints])
    assert np.allclose(xs_i, xs_f, rtol=0, atol=1e-12) and np.allclose(Ps_i, Ps_f, rtol=0, atol=1e-12)
    assert not np.allclose(xs_f, np.rint(xs_f))


def test_a_camera_crossing_at_constant_speed_leaves_the_cylinder_the_way_it_moves():
    P = points_on_circle(radius=1.0)
    cyl = DangerCylinder(P)
    rng = np.random.default_rng(3)
    sigma = 2e-5
    for direction in (+1, -1):
        t = np.arange(120)
        rho = 1.0 - direction * 0.6 + direction * 0.01 * t      # crosses at frame 60
        can = np.stack([rho * np.cos(0.4), rho * np.sin(0.4), 2.0 + 0 * t], axis=1)
        C, B = _path(cyl, can)
        B = _noisy(rng, B, sigma)
        trk = _filter(P, sigma)
        trk.reset(C[0])
        err = np.array([np.linalg.norm(trk.step(b).C_world - c) for b, c in zip(B, C)])
        assert err.max() < 0.05


def test_a_start_on_the_cylinder_given_its_velocity_follows_the_side_the_camera_takes():
    """On the cylinder a frame cannot tell the two sides apart; a start at rest leaves the
    first frames' side to the frames, a start given its velocity knows it. A camera weaving
    out of the cylinder or into it (0.05 R, 50 frames a period): over its first half period
    the velocity halves the worst error (measured: 0.022 R against 0.044 R, mean of 12 runs);
    a reset that ignored it would give the same errors."""
    P = points_on_circle(radius=1.0)
    cyl = DangerCylinder(P)
    sigma = 2e-5
    t = np.arange(25)
    early = {False: [], True: []}
    for direction in (+1, -1):
        rho = 1.0 + direction * 0.05 * np.sin(2 * np.pi * t / 50)
        phi = 1.1 + 0.008 * t
        C, B0 = _path(cyl, np.stack([rho * np.cos(phi), rho * np.sin(phi), 2.2 + 0 * t], axis=1))
        for seed in range(6):
            B = _noisy(np.random.default_rng(seed), B0, sigma)
            for given in (False, True):
                trk = _filter(P, sigma)
                trk.reset(C[0], velocity_world=C[1] - C[0] if given else None)
                est = np.array([trk.step(b).C_world for b in B])
                early[given].append(np.linalg.norm(est - C, axis=1).max() / cyl.radius)
    assert np.mean(early[True]) < 0.7 * np.mean(early[False]), early


def _other_branch(cyl, C, B):
    """The P3P solution nearest the truth's other side at frame 0, followed frame by frame."""
    from track import solve_p3p

    prev, out = C[0], []
    for c, b in zip(C, B):
        sols = np.array([p.C_world for p in solve_p3p(b, cyl.points_world)])
        sols = sols[np.linalg.norm(sols - c, axis=1) > 1e-6]
        prev = sols[np.argmin(np.linalg.norm(sols - prev, axis=1))]
        out.append(prev)
    return np.array(out)


def test_the_speed_prior_prefers_the_slow_branch_of_two_that_explain_every_frame():
    """A camera 0.16-0.2 R outside the cylinder moving at 0.006 R per frame (a stretch of a
    benchmark random walk, layout and path rounded): its other P3P branch, 0.43-0.6 R away inside,
    explains every frame as well and moves at 0.015-0.02 R per frame. Started with both at equal
    weight, each with its own velocity, the filter without a speed prior ends on the other
    branch (the evidence's Occam factor favours it); the speed prior (sigma_s = 0.01 R per
    frame: about 1.3 nats per frame for the camera) settles on the camera."""
    P = np.array([[-1.84, 0.19, 0.0], [1.50, -0.89, 0.0], [-0.92, 1.39, 0.0]])
    cyl = DangerCylinder(P)
    sigma, frames = 1e-5, 21
    can = np.array([-0.12, -1.15, 3.24]) + np.arange(frames)[:, None] * [0.0043, -0.0039, 0.002]
    C, B0 = _path(cyl, can)
    M = _other_branch(cyl, C, B0)
    assert np.all(np.linalg.norm(M - C, axis=1) / cyl.radius > 0.4)
    assert np.all(np.linalg.norm(np.diff(M, axis=0), axis=1) > 2 * np.linalg.norm(C[1] - C[0]))
    for seed in range(3):
        B = _noisy(np.random.default_rng(seed), B0, sigma)
        weight_of_other = {}
        for prior in (None, 0.01):
            trk = _filter(P, sigma, motion=ConstantVelocity(speed_prior=prior))
            trk.reset(C[0], velocity_world=C[1] - C[0])
            st = trk._state  # the second hypothesis: the other branch, at equal weight
            st["mean"][0, 1, :3] = cyl.to_canonical(M[0])
            st["mean"][0, 1, 3:] = cyl.directions_to_canonical(M[1] - M[0]) / cyl.radius
            st["cov"][0, 1] = st["cov"][0, 0]
            st["logw"][0, 1] = 0.0
            for b in B:
                est = trk.step(b)
            near = 0.02 * cyl.radius
            w = sum(w for c, w in est.hypotheses if np.linalg.norm(c - M[-1]) < near)
            if np.linalg.norm(est.C_world - M[-1]) < near:
                w = 1.0 - sum(w for _, w in est.hypotheses)
            weight_of_other[prior] = w
        assert weight_of_other[0.01] < 0.01, (seed, weight_of_other)
        assert weight_of_other[None] > 0.5, (seed, weight_of_other)


def _benchmark_run(motion, sigma, layout, run, frames=200, seed=0):
    """One run of ``python -m eval.bench.motions`` (its default 50 runs over 10 layouts, 5 runs a
    layout): the layout's control points, the true centres (frames, 3) and the noisy bearings
    (frames, 3, 3), drawn by the benchmark's own :func:`eval.bench.motions.layout_runs`."""
    from eval.bench.motions import layout_runs

    P, C, _, B = layout_runs(motion, sigma, layout, 5, frames, seed)
    return P, C[run], B[run]


@pytest.mark.parametrize("quiet_probability, lost", [(0.0, True), (0.5, False)])
def test_a_camera_leaving_the_cylinder_outwards_is_kept_by_the_quiet_model(quiet_probability,
                                                                           lost):
    """The benchmark's rest-then-leave run at 1e-5 rad in layout 7, run 3: the camera rests on
    the cylinder for 100 frames, then leaves it outwards in a straight line. Both P3P branches
    explain every frame and move in nearly straight lines, well inside the process noise;
    under the plain prior each frame's evidence is about the prior's density at the branch
    divided by |det dc/dp|, and the mirror branch, 1.1 R away, where the cosines are less
    sensitive, gains about 0.3 nats a frame until it wins. The quiet model's evidence is the
    cosines' density about each branch's straight-line prediction, which keeps the camera;
    without it the run is lost."""
    sigma = 1e-5
    P, C, B = _benchmark_run("rest-leave", sigma, layout=7, run=3)
    cyl = DangerCylinder(P)
    trk = _filter(P, sigma, motion=ConstantVelocity(quiet_probability=quiet_probability))
    trk.reset(C[0])
    err = np.array([np.linalg.norm(trk.step(b).C_world - c) for b, c in zip(B, C)]) / cyl.radius
    assert err[:100].max() < 0.05                          # the rest is tracked either way
    if lost:
        assert err.max() > 0.5
    else:
        assert err.max() < 0.05


def test_the_speed_prior_is_minus_log_of_one_plus_v_squared_over_sigma_squared():
    m = ConstantVelocity(speed_prior=0.02)
    v = np.array([[0.01, -0.02, 0.005], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(m.log_speed_prior(v),
                               [-np.log(1.0 + (1e-4 + 4e-4 + 2.5e-5) / 4e-4), 0.0], rtol=1e-14)
    # beyond sigma_s the factor between two speeds is their ratio squared
    fast, faster = np.array([0.3, 0.0, 0.0]), np.array([0.0, 0.6, 0.0])
    assert m.log_speed_prior(fast) - m.log_speed_prior(faster) == pytest.approx(np.log(4.0),
                                                                                rel=1e-2)
    assert ConstantVelocity(speed_prior=None).log_speed_prior(v) == 0.0
    with pytest.raises(TrackError, match="speed_prior must be a positive number"):
        ConstantVelocity(speed_prior=0.0)


def test_a_batch_reset_takes_one_velocity_per_track():
    P = points_on_circle(radius=1.0)
    cyl = DangerCylinder(P)
    trk = FilterTracker(P)
    C = cyl.to_world(np.array([[1.0, 0.0, 2.0], [0.0, 1.0, 2.5]]))
    V = np.array([[1e-2, 0.0, 0.0], [0.0, 0.0, -2e-2]])
    trk.reset(C, velocity_world=V)
    mean = trk._state["mean"][:, 0]
    np.testing.assert_allclose(cyl.to_world(mean[:, :3]), C, atol=1e-12)
    np.testing.assert_allclose(cyl.to_world(mean[:, :3] + mean[:, 3:]) - C, V, atol=1e-12)
    sd = np.sqrt(np.diagonal(trk._state["cov"][:, 0], axis1=-2, axis2=-1))
    np.testing.assert_allclose(sd[:, 3:], trk.config.start.known_velocity_std)
    trk.reset(C)
    sd = np.sqrt(np.diagonal(trk._state["cov"][:, 0], axis1=-2, axis2=-1))
    np.testing.assert_allclose(sd[:, 3:], trk.config.start.velocity_std)
    assert np.all(trk._state["mean"][:, 0, 3:] == 0.0)


def test_a_profile_with_two_modes_splits_at_the_dip_between_them():
    from track.tracker.update import modes

    a = np.linspace(-1, 1, 41)
    two = np.exp(-0.5 * ((a - 0.5) / 0.1) ** 2) + 0.6 * np.exp(-0.5 * ((a + 0.4) / 0.1) ** 2)
    one = np.exp(-0.5 * (a / 0.3) ** 2)
    small = np.exp(-0.5 * ((a - 0.5) / 0.1) ** 2) + 0.01 * np.exp(-0.5 * ((a + 0.5) / 0.05) ** 2)
    split = modes(np.stack([two, one, small]))
    assert split[1] == -1 and split[2] == -1       # one mode, or a second one with < 5 % mass
    assert -0.3 < a[split[0]] < 0.4                # the dip between the modes at -0.4 and 0.5
    # The dip itself: the lowest point between the two modes (exactly, on this grid).
    lo, hi = np.argmax(two * (a < 0)), np.argmax(two * (a > 0))
    assert split[0] == lo + np.argmin(two[lo:hi + 1])
    # Modes on the grid's ends count; the two heaviest of three are split, at their dip.
    edge = np.exp(-0.5 * ((a + 1.0) / 0.1) ** 2) + np.exp(-0.5 * ((a - 1.0) / 0.1) ** 2)
    three = edge + 0.3 * np.exp(-0.5 * (a / 0.05) ** 2)
    dip_edge, dip_three = modes(np.stack([edge, three]))
    assert dip_edge != -1 and abs(a[dip_edge]) < 0.1
    assert dip_three != -1 and abs(a[dip_three]) > 0.2   # between an edge mode and the middle one
    assert modes(edge[None, ::-1])[0] == len(a) - 1 - dip_edge
    # A shallow dip (more than half the lower mode's height) is one mode, not two.
    shallow = np.exp(-0.5 * ((a - 0.15) / 0.15) ** 2) + np.exp(-0.5 * ((a + 0.15) / 0.15) ** 2)
    assert modes(shallow[None])[0] == -1
    # The mass condition on either side: a second mode holding 4 % is not split, 10 % is.
    def mixture(w):
        return np.exp(-0.5 * ((a - 0.5) / 0.1) ** 2) + w * np.exp(-0.5 * ((a + 0.5) / 0.1) ** 2)
    assert modes(mixture(0.04)[None])[0] == -1 and modes(mixture(0.1)[None])[0] != -1


def test_a_batch_of_tracks_is_each_track_alone():
    P = points_on_circle(radius=1.0)
    cyl = DangerCylinder(P)
    rng = np.random.default_rng(5)
    t = np.arange(40)
    paths = []
    for rho0, v in ((1.3, -0.01), (1.0, 0.0), (0.8, 0.004)):
        rho = rho0 + v * t
        paths.append(np.stack([rho * np.cos(0.2 * rho0), rho * np.sin(0.2 * rho0),
                               2.0 + 0.01 * t], axis=1))
    CB = [_path(cyl, can) for can in paths]
    Bs = [_noisy(rng, B, 3e-5) for _, B in CB]
    alone = []
    for (C, _), B in zip(CB, Bs):
        trk = _filter(P, 3e-5)
        trk.reset(C[0])
        alone.append([trk.step(b).C_world for b in B])
    trk = _filter(P, 3e-5)
    trk.reset(np.stack([C[0] for C, _ in CB]))
    together = [trk.step(np.stack([B[i] for B in Bs])).C_world for i in range(len(t))]
    assert np.allclose(np.array(together).transpose(1, 0, 2), np.array(alone), atol=1e-12)


def test_covariance_is_in_world_units_and_axes():
    rng = np.random.default_rng(6)
    P = points_on_circle(radius=1.0)
    cyl = DangerCylinder(P)
    can = np.array([[1.5 * np.cos(0.3), 1.5 * np.sin(0.3), 2.0]])
    C, B = _path(cyl, can)
    B = _noisy(rng, B, 3e-5)
    # the same scene rotated about z by 90 degrees and scaled by 3 (bearings unchanged)
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    out = []
    for R, s in ((np.eye(3), 1.0), (Rz, 3.0)):
        trk = _filter(s * P @ R.T, 3e-5)
        trk.reset(s * C[0] @ R.T)
        out.append(trk.step(B[0]).covariance)
    assert np.allclose(out[1], 9.0 * Rz @ out[0] @ Rz.T, rtol=1e-6, atol=1e-18)


def test_smooth_returns_one_estimate_per_frame_and_is_better_near_the_cylinder():
    P = points_on_circle(radius=1.0)
    cyl = DangerCylinder(P)
    rng = np.random.default_rng(7)
    t = np.arange(100)
    rho = 1.5 - 0.01 * t
    can = np.stack([rho * np.cos(2.0), rho * np.sin(2.0), 2.0 + 0 * t], axis=1)
    C, B = _path(cyl, can)
    B = _noisy(rng, B, 5e-5)
    trk = _filter(P, 5e-5)
    trk.reset(C[0])
    filt = np.array([trk.step(b).C_world for b in B])
    sm = trk.smooth()
    assert len(sm) == len(t) and all(e.covariance.shape == (3, 3) for e in sm)
    near = np.abs(rho - 1.0) <= 0.03
    ef = np.linalg.norm(filt - C, axis=1)[near]
    es = np.linalg.norm(np.array([e.C_world for e in sm]) - C, axis=1)[near]
    assert np.median(es) < 0.7 * np.median(ef)


def test_the_smoothed_estimates_are_whole_estimates():
    """Each smoothed frame: the orientation from its bearings at the smoothed centre (NaN on a
    frame with bad bearings), "locked" within CLOSE of the cylinder, event "smooth"; and the
    last frame's best hypothesis is the line followed back."""
    P = points_on_circle(radius=2.0)
    cyl = DangerCylinder(P)
    t = np.arange(40)
    rho = 1.1 - 0.005 * t           # from 0.1 R outside to 0.095 R inside
    can = np.stack([rho * np.cos(1.0), rho * np.sin(1.0), 2.5 + 0.01 * t], axis=1)
    C, B = _path(cyl, can)
    B[17] = np.nan                  # a frame the detector could not use
    trk = _filter(P, 1e-6)
    trk.reset(C[0])
    filt = [trk.step(b) for b in B]
    sm = trk.smooth()
    assert [e.event for e in sm] == ["smooth"] * len(t)
    assert all(e.candidates is None and e.flags == 0 for e in sm)
    d = np.abs(np.array([cyl.signed_distance(e.C_world) for e in sm])) / cyl.radius
    assert [e.state for e in sm] == ["locked" if x <= trk.config.close else "unlocked" for x in d]
    assert {e.state for e in sm} == {"locked", "unlocked"}
    for k, e in enumerate(sm):
        if k == 17:
            assert np.isnan(e.R_world_cam).all() and np.isfinite(e.C_world).all()
            continue
        seen = (P - e.C_world) @ e.R_world_cam       # camera-frame directions to the points
        seen /= np.linalg.norm(seen, axis=1, keepdims=True)
        assert np.allclose(seen, B[k], atol=1e-5), k
        assert np.allclose(e.R_world_cam.T @ e.R_world_cam, np.eye(3), atol=1e-12)
    # exact bearings: smoothed and filtered agree with the truth
    assert np.allclose([e.C_world for e in sm], C, atol=1e-4 * cyl.radius)
    assert np.allclose(sm[-1].C_world, filt[-1].C_world, atol=1e-9)
    unrecorded = FilterTracker(P, record=False)
    unrecorded.reset(C[0])
    unrecorded.step(B[0])
    with pytest.raises(TrackError, match=r"^smooth\(\) needs the frames' moments: construct with "
                                         r"record=True$"):
        unrecorded.smooth()
    with pytest.raises(TrackError, match=r"^call reset\(C_world\) and step\(\) before smooth\(\)$"):
        FilterTracker(P).smooth()


def _independent_map(p0, p_prior, Pinv, c_meas, W, k, iterations=60):
    """The same MAP by Newton's method on the cost itself, with finite-difference derivatives."""
    from track.cosines import cosines, distances

    def cost(q):
        r = c_meas - np.array(cosines(*distances(*q, k), k))
        return r @ W @ r + (q - p_prior) @ Pinv @ (q - p_prior)

    q, h = np.array(p0, float), 1e-5
    for _ in range(iterations):
        E = np.eye(3) * h
        g = np.array([(cost(q + e) - cost(q - e)) / (2 * h) for e in E])
        Hs = np.array([[(cost(q + a + b) - cost(q + a - b) - cost(q - a + b) + cost(q - a - b))
                        / (4 * h * h) for b in E] for a in E])
        step = -np.linalg.solve(Hs, g)
        step *= min(1.0, 0.1 / np.linalg.norm(step))
        q = q + step
    return q, cost(q)


def test_the_map_position_is_the_minimum_of_its_cost():
    """map_position against Newton's method on the same cost (finite differences), from starts
    near and far (beyond its 0.25 R step cap), with weak and strong priors."""
    from track.cosines import cosines, distances
    from track.tracker.update import map_position

    cyl = DangerCylinder(points_on_circle(radius=1.0))
    k = cyl.canonical
    rng = np.random.default_rng(11)
    for truth, prior_sd, start_off in (([1.6, 0.4, 2.0], 0.05, 0.02), ([1.6, 0.4, 2.0], 0.05, 0.6),
                                       ([0.5, -0.9, 1.5], 0.01, 0.3), ([-1.3, 0.2, 2.5], 0.2, 0.1)):
        truth = np.array(truth)
        c_meas = np.array(cosines(*distances(*truth, k), k)) + rng.normal(scale=1e-4, size=3)
        W = np.eye(3) / 1e-4 ** 2
        p_prior = truth + rng.normal(scale=prior_sd, size=3)
        Pinv = np.eye(3) / prior_sd ** 2
        start = truth + start_off * np.array([0.6, -0.8, 0.0])
        p, f = map_position(start[None], p_prior[None], Pinv[None], c_meas[None], W[None], k, 30)
        q, fq = _independent_map(p_prior, p_prior, Pinv, c_meas, W, k)
        assert np.allclose(p[0], q, atol=1e-7), (truth, start_off, p[0], q)
        assert np.isclose(f[0], fq, rtol=1e-6, atol=1e-9)


def test_the_geometry_candidates_hold_the_camera_on_either_side_of_the_plane():
    """Near the cylinder the lock point lies on it, on the camera's side of the control points'
    plane, and one exit candidate is nearer the camera (0.02 R off the cylinder, exact
    bearings) than the lock point: a first guess for the filter's update."""
    P = points_on_circle(radius=2.0)
    cyl = DangerCylinder(P)
    trk = FilterTracker(P)
    k = cyl.canonical
    from track.cosines import cosines, distances
    for sign in (1.0, -1.0):
        cams = np.array([[1.02 * np.cos(a), 1.02 * np.sin(a), sign * h]
                         for a, h in ((0.3, 2.0), (2.0, 1.5), (-1.2, 3.0))])
        c_meas = np.array([cosines(*distances(*X, k), k) for X in cams])
        pb = cams + 0.01
        found = list(geometry_candidates(np.arange(3), pb, c_meas, k, trk.config.branches.gate))
        assert len(found) == 3                           # lock point, plus, minus
        lock_i, lock_p = found[0]
        assert lock_i.tolist() == [0, 1, 2]
        assert np.allclose(np.hypot(lock_p[:, 0], lock_p[:, 1]), 1.0, atol=1e-9)
        assert np.all(np.sign(lock_p[:, 2]) == sign)
        for j, X in enumerate(cams):
            best = min(np.linalg.norm(pts[list(idx).index(j)] - X)
                       for idx, pts in found[1:] if j in idx)
            assert best < 0.5 * np.linalg.norm(lock_p[j] - X), (sign, j, best)
    # a prediction far from every candidate gates them all out
    far = list(geometry_candidates(np.arange(3), cams + 1.0, c_meas, k,
                                   trk.config.branches.gate))
    assert all(idx.size == 0 for idx, _ in far)


def test_one_tracks_geometry_candidates_on_floats_are_the_batchs():
    """For one track the lock point and exit candidates come from the kernels' scalar path on
    Python floats; they agree with the same track's row of a batch (numpy's path) to rounding,
    and where a float overflows (a far exit candidate) the track takes the array path, so the
    gate drops the same candidates."""
    from track.tracker import hypotheses

    P = points_on_circle()
    cyl = DangerCylinder(P)
    k = cyl.canonical
    rng = np.random.default_rng(0)
    compared = fell_back = 0
    for _ in range(200):
        rho, phi = 1.0 + rng.uniform(-0.1, 0.1), rng.uniform(-np.pi, np.pi)
        can = np.array([[rho * np.cos(phi), rho * np.sin(phi),
                         rng.uniform(0.5, 3.5) * rng.choice([-1.0, 1.0])]])
        C, B = _path(cyl, can)
        c = cosines_from_bearings(_noisy(rng, B, 3e-5))
        pb = can + rng.normal(scale=0.02, size=(1, 3))
        try:
            hypotheses._geometry_points(*(float(v) for v in c[0]), k, float(np.sign(pb[0, 2])))
        except OverflowError:
            fell_back += 1
        with np.errstate(all="ignore"):  # as candidates() calls it: far candidates overflow
            one = list(geometry_candidates(np.array([0]), pb, c, k, 0.3))
            two = list(geometry_candidates(np.array([0, 1]), np.repeat(pb, 2, axis=0),
                                           np.repeat(c, 2, axis=0), k, 0.3))
        assert len(one) == len(two) == 3
        for (i1, p1), (i2, p2) in zip(one, two):
            p2 = p2[i2 == 0]
            assert len(p1) == len(p2)
            if len(p1):
                compared += 1
                assert np.allclose(p1, p2, rtol=0, atol=1e-11)
    assert compared > 300 and fell_back > 0


def test_branches_start_near_the_cylinder_and_where_the_filter_is_surprised():
    """Which tracks get candidate branches in a frame: near the cylinder, the lock point, the exit
    candidates and the algebraic solutions within the gate; far from it, none unless the filter
    was surprised (then every algebraic solution); none on a frame in the points' plane."""
    P = points_on_circle(radius=2.0)
    cyl = DangerCylinder(P)
    trk = FilterTracker(P)
    can = np.array([[1.5 * np.cos(0.4), 1.5 * np.sin(0.4), 2.0],     # far
                    [1.02 * np.cos(2.0), 1.02 * np.sin(2.0), 1.5],   # near
                    [1.02 * np.cos(-1.0), 1.02 * np.sin(-1.0), 2.5], # near, frame in the plane
                    [1.6 * np.cos(-2.5), 1.6 * np.sin(-2.5), 3.0]])  # far, surprised
    C, B = _path(cyl, can)
    trk.reset(C)
    st = trk._state
    st["surprised"] = np.array([False, False, False, True])
    in_plane = np.array([False, False, True, False])
    mean_p, cov_p = trk.config.motion.predict(st["mean"], st["cov"])
    active = np.isfinite(st["logw"])
    found = list(candidates(trk.config.branches, trk.cylinder.canonical, trk.cylinder, P, B,
                            st["logw"], st["surprised"], mean_p, active, cosines_from_bearings(B),
                            in_plane))
    tracks = np.concatenate([t for t, _ in found])
    assert set(tracks.tolist()) == {1, 3}
    geometry, algebraic = found[:3], found[3:]
    assert all(set(t.tolist()) == {1} for t, _ in geometry)
    from track.solvers import solve_p3p
    sols = solve_p3p(B, P, method="gao-chen")
    for track in (1, 3):
        got = np.concatenate([p[t == track] for t, p in algebraic])
        every = cyl.to_canonical(sols.C_world[track][sols.valid[track]])
        near = every[np.linalg.norm(every - mean_p[track, 0, :3], axis=1) <= trk.config.branches.gate]
        want = every if track == 3 else near      # surprised: every solution, not only the gated
        assert len(got) == len(want) and len(want) >= 1
        assert np.allclose(np.sort(got, axis=0), np.sort(want, axis=0), atol=1e-12)
        assert np.min(np.linalg.norm(got - can[track], axis=1)) < 1e-8   # the camera is one
    assert len(np.concatenate([p[t == 3] for t, p in algebraic])) > 1


def test_the_profile_along_the_weak_direction_follows_the_valley_of_the_cost():
    """On the grid alpha in [-span, span] along u (the direction Hp maps least), each point moves
    only across u, the cost falls from the straight line to the valley, and the density is
    exp(-(f - min f) / 2) of the cost recomputed at the valley points."""
    from track.cosines import cosines, distances
    from track.tracker.update import profile_along_weak

    cyl = DangerCylinder(points_on_circle(radius=1.0))
    k = cyl.canonical
    p_hat = np.array([[1.01 * np.cos(0.7), 1.01 * np.sin(0.7), 2.0],
                      [0.98 * np.cos(-2.0), 0.98 * np.sin(-2.0), 1.2]])
    c_meas = np.array([cosines(*distances(*p, k), k) for p in p_hat]) + 1e-5
    _, Hp = cosines_and_jacobian(p_hat, k)
    W = np.stack([np.eye(3) / 1e-5 ** 2] * 2)
    Pinv = np.stack([np.eye(3) / 0.05 ** 2] * 2)
    prior = p_hat + [[0.01, 0.0, 0.0], [0.0, -0.02, 0.01]]
    span = np.array([0.05, 0.1])
    u, alpha, q, dens = profile_along_weak(p_hat, Hp, prior, Pinv, c_meas, W, k, span, points=21)
    assert np.allclose(alpha, np.linspace(-1, 1, 21)[None] * span[:, None])
    for m in range(2):
        weak = np.linalg.norm(Hp[m] @ u[m])
        assert np.isclose(np.linalg.norm(u[m]), 1.0)
        assert all(weak <= np.linalg.norm(Hp[m] @ v) + 1e-15 for v in np.eye(3))
        across = q[m] - p_hat[m] - alpha[m][:, None] * u[m]
        assert np.allclose(across @ u[m], 0.0, atol=1e-12)          # moved only across u

        def cost(x):
            r = c_meas[m] - np.array(cosines(*distances(*x, k), k))
            return r @ W[m] @ r + (x - prior[m]) @ Pinv[m] @ (x - prior[m])

        f = np.array([cost(x) for x in q[m]])
        line = np.array([cost(p_hat[m] + a * u[m]) for a in alpha[m]])
        assert np.all(f <= line * (1 + 1e-9))
        assert np.allclose(dens[m], np.exp(-0.5 * (f - f.min())), rtol=1e-6, atol=1e-12)
        assert dens[m].max() == 1.0


def test_the_weak_posterior_splits_a_two_valley_hypothesis_and_keeps_its_weight():
    """Far from the cylinder a hypothesis is left alone. Near it, its position becomes the mean
    of the profile's valley points (one piece per mode of the profile), each piece weighted by its
    share of the profile's mass, so the pieces of one hypothesis keep its total weight."""
    from track.cosines import cosines, distances
    from track.tracker.update import modes, profile_along_weak

    P = points_on_circle(radius=1.0)
    trk = FilterTracker(P)
    k = trk.cylinder.canonical
    cams = np.array([[1.5 * np.cos(0.3), 1.5 * np.sin(0.3), 2.0],      # far
                     [np.cos(0.7), np.sin(0.7), 2.0],                  # on the cylinder
                     [1.03 * np.cos(2.0), 1.03 * np.sin(2.0), 1.5]])   # 0.03 R off: two valleys
    c_meas = np.array([cosines(*distances(*X, k), k) for X in cams])
    mean = np.zeros((3, 6))
    mean[:, :3] = cams
    mean[2, :2] /= 1.03                       # the hypothesis sits on the cylinder (locked)
    mean[:, 3:] = [0.01, -0.02, 0.0]
    _, Hp = cosines_and_jacobian(mean[:, :3], k)
    Pm = np.stack([np.eye(6) * 0.05 ** 2] * 3)
    Pm[:, :3, 3:] = Pm[:, 3:, :3] = np.eye(3) * 0.5 * 0.05 ** 2   # velocity tied to position
    W = np.linalg.inv(cosine_covariance(c_meas, 1e-5))
    Pinv = np.linalg.inv(Pm[:, :3, :3])
    tr, par = np.array([0, 1, 2]), np.array([1, 0, 2])   # track of each row, its parent slot
    logw = np.log([0.5, 0.3, 0.2])
    f = np.array([1.0, 2.0, 3.0])
    out = weak_posterior(trk.config.branches.band, k, tr, par, mean.copy(), Pm.copy(), logw.copy(),
                         f, Hp, mean.copy(), Pm.copy(), Pinv, c_meas, W)
    tr2, par2, m2, P2, lw2, f2, src = out
    assert src.tolist() == [0, 1, 2, 2] and tr2.tolist() == [0, 1, 2, 2]
    assert par2.tolist() == [1, 0, 2, 2] and f2.tolist() == [1.0, 2.0, 3.0, 3.0]
    assert np.array_equal(m2[0], mean[0]) and np.array_equal(P2[0], Pm[0]) and lw2[0] == logw[0]
    for j in (1, 2):
        assert np.isclose(np.exp(lw2[src == j]).sum(), np.exp(logw[j]), rtol=1e-12)
    # the pieces' positions: the valley points' means under the profile, mode by mode
    near = np.array([1, 2])
    u0 = np.linalg.svd(Hp[near])[2][:, 2, :]
    span = np.minimum(4.0 * np.sqrt(np.einsum("mi,mij,mj->m", u0, Pm[near, :3, :3], u0)), 0.3)
    _, _, q, dens = profile_along_weak(mean[near, :3], Hp[near], mean[near, :3], Pinv[near],
                                       c_meas[near], W[near], k, span)
    split = modes(dens)
    assert split[0] == -1 and split[1] > 0
    whole = (dens[0] / dens[0].sum()) @ q[0]
    assert np.allclose(m2[1, :3], whole, atol=1e-12)
    for rows, piece in ((slice(None, split[1]), 2), (slice(split[1], None), 3)):
        w = dens[1, rows] / dens[1, rows].sum()
        assert np.allclose(m2[piece, :3], w @ q[1, rows], atol=1e-12)
        assert np.isclose(np.exp(lw2[piece]) / 0.2, dens[1, rows].sum() / dens[1].sum())
        # the velocity follows the position through their covariance (regression slope 1/2)
        assert np.allclose(m2[piece, 3:] - mean[2, 3:], 0.5 * (m2[piece, :3] - mean[2, :3]),
                           atol=1e-12)
        assert np.all(np.linalg.eigvalsh(P2[piece]) > 0)
    assert np.linalg.norm(m2[2, :3] - m2[3, :3]) > 0.02                  # two distinct branches
    assert min(np.linalg.norm(m2[2:, :3] - cams[2], axis=1)) < 0.01      # one holds the camera


def test_the_evidence_is_the_gaussian_likelihood_of_the_frame_where_the_model_is_nearly_linear():
    """Far from the cylinder, with a tight prior, the update's log evidence is
    log N(c^; c(m), H P H^T + S_c) (without its 1.5 log 2 pi), as for a linear model."""
    from track.cosines import cosines, distances
    from track.tracker.update import map_position

    P = points_on_circle(radius=1.0)
    trk = FilterTracker(P)
    k = trk.cylinder.canonical
    rng = np.random.default_rng(12)
    truth = np.array([[1.6, 0.4, 2.0], [-0.4, 1.5, 1.5], [0.3, -1.7, 3.0]])
    prior_m = np.zeros((3, 6))
    prior_m[:, :3] = truth + rng.normal(scale=2e-4, size=(3, 3))
    prior_P = np.stack([np.eye(6) * s ** 2 for s in (3e-4, 1e-3, 5e-4)])
    c_meas = np.array([cosines(*distances(*X, k), k) for X in truth]) + rng.normal(scale=2e-6,
                                                                                   size=(3, 3))
    S_c = cosine_covariance(c_meas, 1e-5)
    W = np.linalg.inv(S_c)
    Pinv = np.linalg.inv(prior_P[:, :3, :3])
    p_hat, f = map_position(prior_m[:, :3], prior_m[:, :3], Pinv, c_meas, W, k, 10)
    _, _, loglik, _ = update_moments(p_hat, f, prior_m, prior_P, c_meas, S_c, k)
    c0, H0 = cosines_and_jacobian(prior_m[:, :3], k)
    for m in range(3):
        S = H0[m] @ prior_P[m, :3, :3] @ H0[m].T + S_c[m]
        r = c_meas[m] - c0[m]
        expected = -0.5 * r @ np.linalg.solve(S, r) - 0.5 * np.linalg.slogdet(S)[1]
        assert abs(loglik[m] - expected) < 1e-2, (m, loglik[m], expected)


def test_the_manoeuvre_mixture_weighs_both_models_by_their_prior_probability():
    """A row the prior explains keeps its update with weight (1 - pi) L; a surprised row gets
    the mixture (1 - pi) L + pi L_m and the manoeuvre's update where L_m > (1 - pi) L."""
    import math

    from track.cosines import cosines, distances
    from track.tracker.update import MANOEUVRE_TEST, map_position

    P = points_on_circle(radius=1.0)
    pi = 0.02
    trk = FilterTracker(P, FilterConfig(motion=ConstantVelocity(manoeuvre_probability=pi)))
    k = trk.cylinder.canonical
    truth = np.array([[1.6, 0.4, 2.0], [-0.4, 1.5, 1.5]])
    prior_m = np.zeros((2, 6))
    prior_m[:, :3] = truth + [[1e-4, 0.0, 0.0], [0.08, -0.06, 0.0]]   # row 1: a jump of 0.1 R
    prior_P = np.stack([np.eye(6) * 1e-3 ** 2] * 2)
    c_meas = np.array([cosines(*distances(*X, k), k) for X in truth])
    S_c = cosine_covariance(c_meas, 1e-5)
    W = np.linalg.inv(S_c)
    Pinv = np.linalg.inv(prior_P[:, :3, :3])
    tr = np.arange(2)
    p_hat, f = map_position(prior_m[:, :3], prior_m[:, :3], Pinv, c_meas, W, k, 10)
    assert f[0] < MANOEUVRE_TEST < f[1]
    post_m, post_P, loglik, Hp = update_moments(p_hat, f, prior_m, prior_P, c_meas, S_c, k)
    out = manoeuvre(trk.config, k, tr, prior_m, c_meas, S_c, W, p_hat, f, post_m, post_P,
                    loglik.copy(), Hp, prior_P, Pinv)
    p2, f2, m2, P2, ll2 = out[:5]
    assert ll2[0] == pytest.approx(loglik[0] + math.log1p(-pi), abs=1e-12)
    assert np.array_equal(p2[0], p_hat[0]) and np.array_equal(P2[0], post_P[0])
    # the manoeuvre model, computed here from its own prior
    Pm = prior_P[1:] + (trk.config.motion.Q_manoeuvre - trk.config.motion.Q)
    pm, fm = map_position(p_hat[1:], prior_m[1:, :3], np.linalg.inv(Pm[:, :3, :3]), c_meas[1:],
                          W[1:], k, trk.config.iterations)
    _, _, llm, _ = update_moments(pm, fm, prior_m[1:], Pm, c_meas[1:], S_c[1:], k)
    mix = np.logaddexp(loglik[1] + math.log1p(-pi), llm[0] + math.log(pi))
    assert ll2[1] == pytest.approx(mix, abs=1e-9)
    assert llm[0] + math.log(pi) > loglik[1] + math.log1p(-pi)       # the manoeuvre explains it
    assert np.allclose(p2[1], pm[0], atol=1e-12) and f2[1] == pytest.approx(fm[0])
    assert np.linalg.norm(p2[1] - truth[1]) < 1e-3 < np.linalg.norm(p_hat[1] - truth[1])


def test_selection_merges_branches_that_met_prunes_the_unlikely_and_keeps_the_best_h():
    """Per track, most likely first: a row within the merge distance of a kept one joins it (its
    weight added when it came from another parent, dropped when from the same), rows below
    prune x the best are dropped, at most H are kept, and the weights are normalised."""
    import math

    P = points_on_circle(radius=1.0)
    trk = FilterTracker(P, FilterConfig(branches=Branches(max_hypotheses=3)))
    cfg = trk.config.branches
    rows = [  # (track, parent, position x, weight)
        (0, 0, 1.5, 0.4), (0, 1, 1.5 + 1e-4, 0.2),   # another parent, same place: merged, added
        (0, 0, 1.5 + 2e-4, 0.1),                      # same parent, same place: dropped
        (0, 2, 1.8, 0.2), (0, 0, 2.1, 0.05), (0, 1, 2.4, 0.03),   # the fourth apart is one too many
        (0, 2, 2.7, 0.4 * cfg.prune * 0.5),           # below prune x the best
        (1, 0, 1.2, 1.0)]
    tr = np.array([r[0] for r in rows])
    par = np.array([r[1] for r in rows])
    mean = np.zeros((len(rows), 6))
    mean[:, 0] = [r[2] for r in rows]
    mean[:, 2] = 2.0
    cov = np.stack([np.eye(6) * 1e-3 ** 2] * len(rows))
    logw = np.log([r[3] for r in rows])
    f = np.array([1.0] * 7 + [50.0])
    order = np.random.default_rng(13).permutation(len(rows))     # input order must not matter
    out = select_hypotheses(trk.config.branches, tr[order], par[order], mean[order], cov[order],
                            logw[order], f[order], mean[order] * 0.5, cov[order] * 2.0, 3, 3)
    w = np.exp(out["logw"])
    kept = out["mean"][0, :, 0]
    assert np.allclose(kept, [1.5, 1.8, 2.1])
    total = 0.4 + 0.2 + 0.2 + 0.05
    assert np.allclose(w[0], np.array([0.6, 0.2, 0.05]) / total)
    assert out["parent"][0].tolist() == [0, 2, 0]
    assert np.allclose(out["prior_m"][0, :, 0], 0.5 * kept) and np.allclose(out["prior_P"][0],
                                                                           2.0 * cov[:3])
    assert out["mean"][1, 0, 0] == 1.2 and w[1, 0] == pytest.approx(1.0)
    assert out["parent"][1].tolist() == [0, -1, -1] and np.all(np.isinf(out["logw"][1, 1:]))
    assert out["logw"][2].tolist() == [-math.inf] * 3 and out["parent"][2].tolist() == [-1] * 3
    assert cfg.surprise < 50.0 and out["surprised"].tolist() == [False, True, False]


@pytest.mark.parametrize("make, message", [
    (lambda: MeasurementModel(bearing_noise_rad=0.0),
     "MeasurementModel.bearing_noise_rad must be a positive number, got 0.0"),
    (lambda: MeasurementModel(pixel_noise_px=-1.0),
     "MeasurementModel.pixel_noise_px must be a positive number, got -1.0"),
    (lambda: FilterConfig(iterations=0), "FilterConfig.iterations must be an integer >= 1, got 0"),
    (lambda: FilterConfig(iterations=2.5), "FilterConfig.iterations must be an integer >= 1, got 2.5"),
    (lambda: FilterConfig(close=0.0), "FilterConfig.close must be a positive number, got 0.0"),
    (lambda: FilterConfig(branches=Branches(max_hypotheses=0)),
     "Branches.max_hypotheses must be an integer >= 1, got 0"),
    (lambda: FilterConfig(branches=Branches(gate=float("inf"))),
     "Branches.gate must be a positive number, got inf"),
    (lambda: FilterConfig(start=Start(position_std=0.0)),
     "Start.position_std must be a positive number, got 0.0"),
    (lambda: FilterConfig(start=Start(velocity_std=-2.0)),
     "Start.velocity_std must be a positive number, got -2.0"),
    (lambda: FilterTracker(points_on_circle(), config="fast"),
     "config must be a FilterConfig, got str"),
    (lambda: FilterTracker(points_on_circle()).reset([0.0, np.nan, 1.0]),
     "C_world contains NaN or infinite values"),
    (lambda: FilterConfig(start=Start(known_velocity_std=0.0)),
     "Start.known_velocity_std must be a positive number, got 0.0"),
    (lambda: FilterTracker(points_on_circle()).reset([0.5, 0.5, 2.0], velocity_world=[0.0, 1.0]),
     "velocity_world must have the shape of C_world, (3,), got (2,)"),
    (lambda: FilterTracker(points_on_circle()).reset([0.5, 0.5, 2.0],
                                                     velocity_world=[0.0, np.inf, 0.0]),
     "velocity_world contains NaN or infinite values"),
    (lambda: ConstantVelocity(quiet_noise=0.0),
     "ConstantVelocity.quiet_noise must be a positive number (R, per frame), got 0.0"),
    (lambda: ConstantVelocity(quiet_probability=1.0),
     "ConstantVelocity.quiet_probability must be a number in [0, 1), got 1.0"),
    (lambda: ConstantVelocity(quiet_probability=float("nan")),
     "ConstantVelocity.quiet_probability must be a number in [0, 1), got nan"),
])
def test_bad_configuration_is_a_one_line_error_naming_the_field(make, message):
    with pytest.raises(TrackError) as e:
        make()
    assert str(e.value) == message


def test_the_filter_noise_comes_from_the_detector_through_k_unless_given():
    from detect import Camera

    K = np.array([[500.0, 0, 320], [0, 540.0, 240], [0, 0, 1]])
    cam = Camera(640, 480, K)
    m = MeasurementModel(pixel_noise_px=0.26)
    assert m.sigma_rad(cam) == pytest.approx(0.26 / np.sqrt(2) / 520.0)
    assert FilterTracker(points_on_circle(), FilterConfig(measurement=m), camera=cam).sigma_rad \
        == pytest.approx(0.26 / np.sqrt(2) / 520.0)
    assert MeasurementModel(bearing_noise_rad=3e-5).sigma_rad(cam) == 3e-5
    from track.tracker.filter import DEFAULT_BEARING_NOISE_RAD
    assert m.sigma_rad() == DEFAULT_BEARING_NOISE_RAD


def test_each_estimate_field_says_where_the_track_is():
    """Per track of a batch: "locked" within CLOSE, event "lock" within the band, "basic" beyond,
    "coast" on a frame in the points' plane (with the IN_PLANE flag); the covariance is that of
    the significant hypotheses about the best one, in world units."""
    from track.estimate import IN_PLANE
    from track.tracker.update import SIGNIFICANT

    P = points_on_circle(radius=2.0)
    cyl = DangerCylinder(P)
    trk = FilterTracker(P, FilterConfig(measurement=MeasurementModel(bearing_noise_rad=1e-6)))
    can = np.array([[1.6 * np.cos(0.3), 1.6 * np.sin(0.3), 2.0],          # far: basic
                    [1.06 * np.cos(1.5), 1.06 * np.sin(1.5), 2.0],        # in the band: lock
                    [1.001 * np.cos(-2.0), 1.001 * np.sin(-2.0), 1.5],    # within CLOSE: locked
                    [1.5 * np.cos(2.5), 1.5 * np.sin(2.5), 1e-9]])         # in the plane: coast
    C, B = _path(cyl, can)
    trk.reset(C)
    est = trk.step(B)
    assert est.state.tolist() == ["unlocked", "unlocked", "locked", "unlocked"]
    assert est.event.tolist() == ["basic", "lock", "lock", "coast"]
    assert est.flags.tolist() == [0, 0, 0, IN_PLANE]
    st = trk._state
    w = np.exp(st["logw"])
    for t in range(4):
        best = np.argmax(st["logw"][t])
        p = st["mean"][t, best, :3]
        assert np.allclose(est.C_world[t], cyl.to_world(p), atol=1e-12)
        sig = (w[t] >= SIGNIFICANT) | (np.arange(len(w[t])) == best)
        ws = np.where(sig, w[t], 0.0) / np.where(sig, w[t], 0.0).sum()
        d = st["mean"][t, :, :3] - p
        P_can = sum(ws[h] * (st["cov"][t, h, :3, :3] + np.outer(d[h], d[h]))
                    for h in range(len(ws)) if ws[h] > 0)
        Rc = cyl.R_can_world
        assert np.allclose(est.covariance[t], cyl.radius ** 2 * Rc.T @ P_can @ Rc, rtol=1e-9,
                           atol=1e-18)
    assert np.allclose(est.C_world[:3], C[:3], atol=0.01 * cyl.radius)   # one frame, from the truth


def _turning_back(pi, frames=32, turn=20):
    """A camera far from the cylinder (rho ~ 1.8) moving at 0.03 R per frame that reverses at
    frame ``turn``; per frame the truth's squared Mahalanobis distance in the filter's
    covariance and the best hypothesis's velocity error (R per frame)."""
    rng = np.random.default_rng(3)
    P = points_on_circle(radius=1.5)
    cyl = DangerCylinder(P)
    sigma = 1e-5
    v = np.array([0.0, 0.03, 0.01])
    can = np.array([[1.7, -0.6, 2.0] + v * min(i, turn) - v * max(0, i - turn)
                    for i in range(frames)])
    C, B = _path(cyl, can)
    B = _noisy(rng, B, sigma)
    trk = _filter(P, sigma, motion=ConstantVelocity(manoeuvre_probability=pi))
    trk.reset(C[0])
    m2, v_err = [], []
    for i in range(frames):
        est = trk.step(B[i])
        d = est.C_world - C[i]
        m2.append(d @ np.linalg.solve(est.covariance, d))
        st = trk._state
        best = np.argmax(st["logw"][0])
        v_true = can[i] - can[i - 1] if i else v
        v_err.append(np.linalg.norm(st["mean"][0, best, 3:] - v_true))
    return np.array(m2), np.array(v_err)


def test_a_sharp_turn_is_a_manoeuvre_the_filter_follows_at_once():
    # chi-square 99.9 % quantile, 3 dof: the truth stays inside even at the turn
    m2, v_err = _turning_back(pi=0.01)
    assert m2.max() < 16.27
    # the new velocity is found within two frames of the turn and does not ring afterwards
    assert v_err[22:].max() < 0.003
    # without the manoeuvre model the same turn leaves the truth outside and the velocity
    # converges only slowly: the mechanism is what makes the difference
    m2_cv, v_err_cv = _turning_back(pi=0.0)
    assert m2_cv.max() > 16.27
    assert v_err_cv[22] > 0.01


def test_a_manoeuvre_on_the_cylinder_keeps_the_velocity_along_the_weak_direction():
    """A camera on the cylinder moving along its axis reverses at frame 15. The reversal is a
    manoeuvre across u; along u one frame sees nothing, so the velocity there must stay what
    the past says (a velocity free along u lets the camera drift along the cylinder)."""
    rng = np.random.default_rng(4)
    P = points_on_circle(radius=1.5)
    cyl = DangerCylinder(P)
    sigma, turn, v = 1e-5, 15, 0.012
    can = np.array([[np.cos(0.7), np.sin(0.7), 2.0 + v * min(i, turn) - v * max(0, i - turn)]
                    for i in range(20)])
    C, B = _path(cyl, can)
    B = _noisy(rng, B, sigma)
    trk = _filter(P, sigma)
    trk.reset(C[0])
    spread, v_along_axis = [], []
    for i in range(20):
        trk.step(B[i])
        st = trk._state
        best = np.argmax(st["logw"][0])
        spread.append(st["cov"][0, best, 3:, 3:])
        v_along_axis.append(st["mean"][0, best, 5])
    q_m = trk.config.motion.manoeuvre_noise
    _, H = cosines_and_jacobian(can[turn + 1][None], cyl.canonical)
    u = np.linalg.svd(H[0])[2][2]
    Pv = spread[turn + 1]
    # the frame after the turn took the manoeuvre: the velocity is free across u ...
    across = np.linalg.eigvalsh(Pv - (Pv @ u)[:, None] * (Pv @ u)[None, :] / (u @ Pv @ u))
    assert np.sqrt(across[-2:]).min() > 0.5 * q_m
    # ... and still known along it
    assert np.sqrt(u @ Pv @ u) < 0.2 * q_m
    # and the velocity is the new one from the next frame on
    assert np.abs(np.array(v_along_axis[turn + 2:]) + v).max() < 0.002


def test_the_manoeuvre_adds_an_independent_jump_to_position_and_velocity():
    model = ConstantVelocity(process_noise=3e-3, manoeuvre_noise=0.05)
    assert np.allclose(model.Q_manoeuvre - model.Q, 0.05 ** 2 * np.eye(6))
    m, P = np.zeros(6), np.eye(6) * 1e-4
    _, P_m = model.predict(m, P, manoeuvre=True)
    _, P_n = model.predict(m, P)
    assert np.allclose(P_m - P_n, 0.05 ** 2 * np.eye(6))
    with pytest.raises(TrackError, match=r"manoeuvre_probability must be a number in \[0, 1\)"):
        ConstantVelocity(manoeuvre_probability=1.0)
    with pytest.raises(TrackError, match="manoeuvre_noise must be a positive number"):
        ConstantVelocity(manoeuvre_noise=0.0)


def test_the_quiet_prior_is_the_plain_one_with_the_quiet_acceleration_noise():
    model = ConstantVelocity(process_noise=3e-3, quiet_noise=4e-4)
    quiet = ConstantVelocity(process_noise=4e-4)
    assert np.allclose(model.Q + model.Q_quiet_swap, quiet.Q, rtol=1e-12, atol=0)
    _, P_q = model.predict(np.zeros(6), np.eye(6) * 1e-4)
    assert np.allclose(P_q + model.Q_quiet_swap, quiet.predict(np.zeros(6), np.eye(6) * 1e-4)[1],
                       rtol=1e-12, atol=0)


def test_predict_is_F_m_and_F_P_F_T_plus_Q_in_floating_point():
    """The block formulas of predict against the matrix products, for integer-valued input too."""
    model = ConstantVelocity(process_noise=0.1, manoeuvre_noise=0.2)
    F = np.eye(6) + np.eye(6, k=3)
    q2 = 0.1 ** 2
    Q = q2 * np.block([[np.eye(3) / 4, np.eye(3) / 2], [np.eye(3) / 2, np.eye(3)]])
    assert np.allclose(model.F, F) and np.allclose(model.Q, Q)
    m = [[1, 2, 3, 1, 0, -1], [0, 0, 5, 2, 2, 2]]
    A = np.arange(36).reshape(6, 6) % 5
    P = np.stack([A @ A.T + np.eye(6, dtype=int), 2 * np.eye(6, dtype=int)])
    for manoeuvre, noise in ((False, Q), (True, Q + 0.2 ** 2 * np.eye(6))):
        m1, P1 = model.predict(m, P, manoeuvre=manoeuvre)
        assert m1.dtype == np.float64 and P1.dtype == np.float64
        assert np.allclose(m1, np.asarray(m) @ F.T)
        assert np.allclose(P1, F @ P @ F.T + noise)


def test_the_models_matrices_are_read_only():
    """The model is frozen and its matrices are cached: writing into one would change every
    later prediction of the model, so numpy refuses it."""
    model = ConstantVelocity()
    for name in ("F", "Q", "Q_manoeuvre", "Q_manoeuvre_extra", "Q_quiet_swap"):
        M = getattr(model, name)
        with pytest.raises(ValueError, match="read-only"):
            M[0, 0] = 1.0
        assert getattr(model, name) is M


def test_bad_use_gets_a_clear_error():
    P = points_on_circle()
    trk = FilterTracker(P)
    with pytest.raises(TrackError, match="reset"):
        trk.step(np.eye(3))
    with pytest.raises(TrackError, match=r"shape \(3,\) or \(N, 3\)"):
        trk.reset(np.zeros(4))
    with pytest.raises(TrackError, match="process_noise"):
        ConstantVelocity(-1.0)
    with pytest.raises(TrackError, match="bearing_noise_rad"):
        MeasurementModel(bearing_noise_rad=0.0)
    with pytest.raises(TrackError, match="max_hypotheses"):
        FilterConfig(branches=Branches(max_hypotheses=0))
    with pytest.raises(TrackError, match="reset"):
        FilterTracker(P).smooth()
    trk.reset(np.array([[0.5, 0.5, 2.0], [0.4, 0.5, 2.0]]))
    with pytest.raises(TrackError, match="one track"):
        trk.smooth()
