"""The filter's compiled far step (track/tracker/_far_step.py) against its general path.

A track that holds one hypothesis far from the cylinder steps through one compiled kernel; the
general path (numpy around the same row kernels) is the reference. For one track, every figure a
frame gives (position, orientation, covariance, state, event, flags, hypotheses), the filter's
state after it, and the smoother's output must be the same bits on both, on paths that leave the
band and enter it, with a manoeuvre, a bad frame and a frame in the control points' plane among
them; a batch must agree to its last bits. And the kernel must take exactly the frames it is
for: a frame it turned down would still come out right (the general path steps it), only
slower.
"""

import numba
import numpy as np
import pytest

from track import DangerCylinder
from track.conventions import UNIT_TOLERANCE
from track.testing import bearings, look_at, points_on_circle, random_rotation
from track.tracker import _far_step
from track.tracker import update
from track.tracker.filter import FilterConfig, FilterTracker, MeasurementModel
from track.tracker.motion import ConstantVelocity

#: Frames per path; fewer when the kernels run as plain Python (``./dev.sh mutate``).
FRAMES = 12 if numba.config.DISABLE_JIT else 80


def _scene(seed, frames=FRAMES):
    """A layout anywhere in the world and six noisy paths, built in canonical units: three
    cross the cylinder or enter its band (one within the first 12 frames), one stays far outside,
    one far inside, and one far outside jumps by 0.1 R half way (a manoeuvre); frame 30 of path
    0 (or its last) has a NaN bearing."""
    rng = np.random.default_rng(seed)
    # three points on a circle of radius 1-2 at random angles at least 15 deg apart, then
    # rotated and moved, so no coordinate of theirs is special
    while True:
        phi = np.sort(rng.uniform(-np.pi, np.pi, 3))
        if np.min(np.diff(np.r_[phi, phi[0] + 2 * np.pi])) > np.radians(15):
            break
    P = points_on_circle(np.tan(phi / 2), radius=rng.uniform(1.0, 2.0))
    P = P @ random_rotation(rng).T + rng.normal(scale=2.0, size=3)
    cyl = DangerCylinder(P)
    t = np.arange(frames)
    paths = []
    for rho0, v, phi0 in ((1.4, -0.01, 0.3), (0.6, 0.008, 2.0), (1.7, 0.0, -1.0),
                          (0.5, 0.001, 1.0), (1.13, -0.004, 0.8)):
        rho = rho0 + v * t
        phi = phi0 + 0.004 * t
        paths.append(np.stack([rho * np.cos(phi), rho * np.sin(phi), 2.0 + 0.005 * t], axis=1))
    rho = 1.8 + 0.1 * (t >= frames // 2)
    paths.append(np.stack([rho * np.cos(-2.0 + 0 * t), rho * np.sin(-2.0 + 0 * t), 2.5 + 0 * t],
                          axis=1))
    C = cyl.to_world(np.stack(paths))
    B = bearings(P, C, look_at(C, P.mean(axis=0), cyl.axis_world))
    B = B + rng.normal(scale=3e-5, size=B.shape)
    B /= np.linalg.norm(B, axis=-1, keepdims=True)
    B[0, min(30, frames - 1), 1] = np.nan
    return P, C, B


def _tracker(P, compiled, record=None, close=None):
    extra = {} if close is None else {"close": close}
    trk = FilterTracker(P, FilterConfig(measurement=MeasurementModel(bearing_noise_rad=3e-5),
                                        **extra), record=record)
    trk.compiled_far_step = compiled
    return trk


def _fields(est):
    hyp = est.hypotheses
    return (est.C_world, est.R_world_cam, est.covariance, np.asarray(est.state),
            np.asarray(est.event), np.asarray(est.flags),
            np.zeros(0) if hyp is None else hyp.C_world, np.zeros(0) if hyp is None else hyp.weight)


def _equal(x, y):
    x, y = np.asarray(x), np.asarray(y)
    return np.array_equal(x, y, equal_nan=x.dtype.kind in "fc")


def _same(a, b):
    for x, y in zip(_fields(a), _fields(b)):
        assert _equal(x, y)


def _same_state(fast, slow):
    for key in ("mean", "cov", "logw", "surprised"):
        assert _equal(fast._state[key], slow._state[key]), key


def _off_band(p, band=0.1):
    return abs(np.hypot(p[..., 0], p[..., 1]) - 1.0) > band


def _kernel_frame(state_before, state_after, B):
    """Whether the far step is for this frame, from the general path's states before and after
    it: one hypothesis, not surprised, good bearings off the points' plane, and its prediction
    and posterior outside the band."""
    logw = state_before["logw"]
    if state_before["surprised"] or not np.isfinite(logw[0]) or np.isfinite(logw[1:]).any():
        return None                                  # the kernel is not called
    good = np.all(np.isfinite(B)) and np.all(np.abs(np.linalg.norm(B, axis=1) - 1) <= UNIT_TOLERANCE)
    c = np.array([B[1] @ B[2], B[2] @ B[0], B[0] @ B[1]])
    eta2 = 1 - c @ c + 2 * np.prod(c)
    m = state_before["mean"][0]
    return bool(good and eta2 >= 1e-12 and _off_band(m[:3] + m[3:])
                and _off_band(state_after["mean"][0, :3]))


@pytest.fixture
def kernel_calls(monkeypatch):
    """The ok flags of every call of the compiled far step."""
    calls = []
    inner = _far_step.far_rows

    def recording(*args):
        inner(*args)
        calls.append(args[-1].copy())
    monkeypatch.setattr(_far_step, "far_rows", recording)
    return calls


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("record, close", [(True, None), (False, None), (True, 0.5)])
def test_one_track_steps_the_same_bits_on_the_compiled_path(seed, record, close, kernel_calls):
    P, C, B = _scene(seed)
    taken = 0
    for n in range(len(C)):
        fast, slow = _tracker(P, True, record, close), _tracker(P, False, record, close)
        fast.reset(C[n, 0])
        slow.reset(C[n, 0])
        kept = []
        for f in range(B.shape[1]):
            before = {k: np.array(v[0]) for k, v in slow._state.items() if k != "batch"}
            calls = len(kernel_calls)
            a, b = fast.step(B[n, f]), slow.step(B[n, f])
            _same(a, b)
            _same_state(fast, slow)
            want = _kernel_frame(before, {"mean": slow._state["mean"][0]}, B[n, f])
            got = None if len(kernel_calls) == calls else bool(kernel_calls[-1][0])
            assert got == want, (n, f)
            taken += bool(got)
            kept.append((a, tuple(np.copy(x) for x in _fields(a))))
        # the estimates of earlier frames are not written over by later ones
        for est, copies in kept:
            for x, y in zip(_fields(est), copies):
                assert _equal(x, y)
        if record:
            # every array a frame keeps for the smoother, the empty slots' parents included
            for h_fast, h_slow in zip(fast._history, slow._history):
                for key in h_slow:
                    assert _equal(h_fast[key], h_slow[key]), key
            for a, b in zip(fast.smooth(), slow.smooth()):
                _same(a, b)
    assert taken > 0.5 * B.shape[0] * B.shape[1]


def test_a_batch_steps_as_on_the_general_path(kernel_calls):
    """In a batch the far rows share one Gauss-Newton loop among themselves, on the general path
    with the near rows too; a row's loop runs until every row of its call has converged (steps
    below 1e-12), so the last bits can differ, and the filter carries that on: 5e-8 here after
    80 frames, on positions of metres."""
    P, C, B = _scene(2)
    fast, slow = _tracker(P, True), _tracker(P, False)
    fast.reset(C[:, 0])
    slow.reset(C[:, 0])
    for f in range(B.shape[1]):
        a, b = fast.step(B[:, f]), slow.step(B[:, f])
        assert np.allclose(a.C_world, b.C_world, rtol=0, atol=1e-6)
        scale = np.abs(b.covariance).max(axis=(1, 2), keepdims=True)
        assert np.all(np.abs(a.covariance - b.covariance) <= 1e-6 * scale)
        assert np.array_equal(a.event, b.event) and np.array_equal(a.flags, b.flags)
    taken = sum(int(ok.sum()) for ok in kernel_calls)
    assert 0.5 * B.shape[0] * B.shape[1] < taken < B.shape[0] * B.shape[1]


def test_the_far_step_turns_down_bad_bearings_and_the_points_plane(kernel_calls):
    P, C, B = _scene(3, frames=5)
    trk = _tracker(P, True)
    trk.reset(C[2, 0])
    trk.step(B[2, 0])
    assert [bool(ok[0]) for ok in kernel_calls] == [True]
    bad = B[2, 1].copy()
    bad[0] *= 1.0 + 10 * UNIT_TOLERANCE              # not quite of unit length
    est = trk.step(bad)
    assert not kernel_calls[-1][0] and est.flags != 0
    # three distinct bearings in one plane (eta = 0), their cosines all positive, as a
    # camera's are (a check that only rises with the cosines' product must still see it)
    a = np.radians([0.0, 20.0, 50.0])
    flat = np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1)
    est = trk.step(flat)
    assert not kernel_calls[-1][0] and est.event == "coast"


def test_the_far_step_turns_down_a_prediction_within_the_band(kernel_calls):
    """A camera just outside the band, predicted into it by its velocity: the general path
    starts the lock point and exit candidates there, so the kernel must not take the frame,
    though its posterior lies outside the band."""
    P = points_on_circle(radius=1.5)
    cyl = DangerCylinder(P)
    can = np.array([[1.13, 0.2, 2.0], [1.13, 0.2, 2.0]])
    C = cyl.to_world(can)
    Bs = bearings(P, C, look_at(C, P.mean(axis=0), cyl.axis_world))
    trk = _tracker(P, True)
    inward = cyl.to_world(can[0] + [-0.05, 0.0, 0.0]) - C[0]     # 0.05 R per frame inwards
    trk.reset(C[0], velocity_world=inward)
    est = trk.step(Bs[1])
    assert not kernel_calls[-1][0]
    assert _off_band(cyl.to_canonical(est.C_world))


def _jump_track(delta, compiled, pi):
    """A camera at rest far outside the cylinder for six frames that jumps by ``delta`` (R)
    in the seventh. Returns the tracker after the jump and its last estimate."""
    P = points_on_circle(radius=1.5)
    cyl = DangerCylinder(P)
    direction = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    can = np.array([[1.6, 0.3, 2.0]] * 6 + [[1.6, 0.3, 2.0] + delta * direction])
    C = cyl.to_world(can)
    Bs = bearings(P, C, look_at(C, P.mean(axis=0), cyl.axis_world))
    cfg = FilterConfig(measurement=MeasurementModel(bearing_noise_rad=3e-5),
                       motion=ConstantVelocity(manoeuvre_probability=pi))
    trk = FilterTracker(P, cfg, record=True)
    trk.compiled_far_step = compiled
    trk.reset(C[0])
    for b in Bs:
        est = trk.step(b)
    return trk, est


def _manoeuvred(trk):
    """Whether the last frame's hypothesis was updated under the manoeuvre's process noise
    (its prior's covariance is not the plain prediction's)."""
    last, before = trk._history[-1], trk._history[-2]
    _, P_pred = trk.config.motion.predict(before["mean"][0, 0], before["cov"][0, 0])
    return not np.array_equal(last["prior_P"][0, 0], P_pred)


@pytest.mark.parametrize("pi", [1e-3, 1e-2])
def test_the_far_step_takes_the_manoeuvre_where_the_general_path_does(pi):
    """At the jump where the manoeuvre's evidence first wins (found by bisection on the general
    path, to the last bit of the jump), the kernel must decide as the general path does on
    both sides. A decision moved by any margin (the log of pi or of 1 - pi with the wrong sign,
    another cost threshold for trying the manoeuvre) flips one side."""
    lo, hi = 0.0, 0.02
    assert not _manoeuvred(_jump_track(lo, False, pi)[0])
    assert _manoeuvred(_jump_track(hi, False, pi)[0])
    while True:
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if _manoeuvred(_jump_track(mid, False, pi)[0]):
            hi = mid
        else:
            lo = mid
    for delta, manoeuvred in ((lo, False), (hi, True)):
        fast, a = _jump_track(delta, True, pi)
        slow, b = _jump_track(delta, False, pi)
        assert _manoeuvred(slow) == manoeuvred and _manoeuvred(fast) == manoeuvred
        _same(a, b)
        _same_state(fast, slow)
    if pi == 1e-2:
        # the jump's cost without a manoeuvre lies between the two thresholds (above the
        # manoeuvre's, or it would not have been tried; not surprising), so a kernel that tried
        # the manoeuvre only on surprising frames would miss it
        still, _ = _jump_track(hi, False, 0.0)
        assert not still._state["surprised"][0]


def test_the_manoeuvre_kernel_flags_a_map_within_the_band():
    """The general path's manoeuvre keeps what the past says along u where the MAP lies within
    the band, which the kernel leaves to it: rows whose MAP lies there are flagged, the others
    get the general path's numbers."""
    P = points_on_circle(radius=1.5)
    trk = _tracker(P, False)
    k, cfg = trk._k, trk.config
    # canonical MAP positions: within the band (x, y chosen so that neither swapped nor mixed-up
    # coordinates would put them inside it too), and outside
    p = np.array([[0.96, 0.2, 2.0], [0.2, 0.99, 1.5], [1.5, 0.3, 2.0], [0.3, 0.6, 2.5]])
    within = np.array([True, True, False, False])
    C = trk.cylinder.to_world(p + [0.02, -0.01, 0.01])      # the frames' cameras, off the MAP
    Bs = bearings(P, C, look_at(C, P.mean(axis=0), trk.cylinder.axis_world))
    c_meas = np.stack([np.einsum("mi,mi->m", Bs[:, 1], Bs[:, 2]),
                       np.einsum("mi,mi->m", Bs[:, 2], Bs[:, 0]),
                       np.einsum("mi,mi->m", Bs[:, 0], Bs[:, 1])], axis=1)
    S_c = update.cosine_covariance(c_meas, trk.sigma_rad)
    W = update.inv3(S_c)
    prior_m = np.concatenate([p - [0.01, 0.0, 0.0], np.full((4, 3), 0.001)], axis=1)
    prior_P = np.broadcast_to(cfg.motion.Q + 1e-4 * np.eye(6), (4, 6, 6)).copy()
    Pinv = update.inv3(prior_P[:, :3, :3])
    f = np.full(4, 50.0)                                    # above the manoeuvre's test
    post_m, post_P, loglik, Hp = update.update_moments(p, f, prior_m, prior_P, c_meas, S_c, k)
    want = update.manoeuvre(cfg, k, np.arange(4), prior_m, c_meas, S_c, W, p, f, post_m,
                            post_P, loglik, Hp, prior_P, Pinv)
    got = [a.copy() for a in (p, f, prior_m, prior_P, post_m, post_P, loglik)]
    ok = np.ones(4, bool)
    _far_step._manoeuvre(got[0], got[1], got[2], got[3], c_meas, S_c, W, update._constants(k),
                         cfg.iterations,
                         cfg.branches.band, cfg.motion.Q_manoeuvre_extra,
                         cfg.motion.manoeuvre_probability, update.MANOEUVRE_TEST, got[4], got[5],
                         got[6], ok)
    assert np.array_equal(ok, ~within)
    out = np.nonzero(~within)[0]
    p_w, f_w, m_w, P_w, ll_w, _, prior_P_w, _ = want
    for x, y in ((got[0], p_w), (got[1], f_w), (got[4], m_w), (got[5], P_w), (got[6], ll_w),
                 (got[3], prior_P_w)):
        assert _equal(x[out], y[out])
    # within the band the general path's numbers differ from the plain manoeuvre's, which is
    # why the kernel must not give them
    assert not _equal(prior_P_w[within], got[3][within])


# Skipped only where the JIT is off, which is the mutation run of the compiled kernels
# (tests/mutation.py sets NUMBA_DISABLE_JIT=1 there): nothing is compiled, so there is nothing for
# warm_up() to leave behind. The default suite runs it.
@pytest.mark.skipif(numba.config.DISABLE_JIT,
                    reason="NUMBA_DISABLE_JIT is set (the compiled kernels' mutation run): "
                           "warm_up() has nothing to compile")
def test_warm_up_compiles_every_kernel_a_frame_needs():
    """Set-up's warm_up() leaves a fresh process with the far step, the row kernels, the
    profile along u (near the cylinder only) and the smoother's inputs compiled or loaded."""
    import subprocess
    import sys

    from track.tracker.filter import warm_up

    warm_up()                       # here too, so that it runs (and raises) in this process
    code = ("from track.tracker.filter import warm_up\n"
            "warm_up()\n"
            "from track.tracker import _far_step, _kernels\n"
            "print(*(len(k.signatures) for k in (_far_step.far_rows, _kernels.map_position_rows,"
            " _kernels.update_rows, _kernels.profile_rows, _kernels.inv_rows)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert all(int(n) >= 1 for n in out.stdout.split()), out.stdout
