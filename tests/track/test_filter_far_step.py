"""The filter's compiled far step (track/tracker/_far_step.py) against its general path.

A track that holds one hypothesis far from the cylinder steps through one compiled kernel; the
general path (numpy around the same row kernels) is the reference. Every figure a frame gives
(position, orientation, covariance, state, event, flags, hypotheses) and the smoother's output
must be the same bits on both, on paths that leave the band and enter it, with a bad frame and
a frame in the control points' plane among them, for one track and for a batch.
"""

import numba
import numpy as np
import pytest

from track import DangerCylinder
from track.testing import bearings, look_at, points_on_circle
from track.tracker import _far_step
from track.tracker.filter import FilterConfig, FilterTracker, MeasurementModel


#: Frames per path; fewer when the kernels run as plain Python (``./dev.sh mutate``).
FRAMES = 12 if numba.config.DISABLE_JIT else 80


def _scene(seed, frames=FRAMES):
    """A layout and six noisy paths in canonical units: three cross the cylinder or enter its
    band (one within the first 12 frames), one stays far outside, one far inside, and one far
    outside jumps by 0.1 R half way (a manoeuvre); frame 30 of path 0 (or its last) has a NaN
    bearing."""
    rng = np.random.default_rng(seed)
    # three points on a circle of radius 1-2 at random angles at least 15 deg apart
    while True:
        phi = np.sort(rng.uniform(-np.pi, np.pi, 3))
        if np.min(np.diff(np.r_[phi, phi[0] + 2 * np.pi])) > np.radians(15):
            break
    P = points_on_circle(np.tan(phi / 2), radius=rng.uniform(1.0, 2.0))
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


def _tracker(P, compiled, record=None):
    trk = FilterTracker(P, FilterConfig(measurement=MeasurementModel(bearing_noise_rad=3e-5)),
                        record=record)
    trk.compiled_far_step = compiled
    return trk


def _fields(est):
    hyp = est.hypotheses
    return (est.C_world, est.R_world_cam, est.covariance, np.asarray(est.state),
            np.asarray(est.event), np.asarray(est.flags),
            np.zeros(0) if hyp is None else hyp.C_world, np.zeros(0) if hyp is None else hyp.weight)


def _same(a, b):
    for x, y in zip(_fields(a), _fields(b)):
        x, y = np.asarray(x), np.asarray(y)
        if x.dtype.kind in "fc":
            assert np.array_equal(x, y, equal_nan=True)
        else:
            assert np.array_equal(x, y)


@pytest.fixture
def kernel_rows(monkeypatch):
    """Counts the rows the compiled far step stepped (ok)."""
    taken = []
    inner = _far_step.far_rows

    def counting(*args):
        inner(*args)
        taken.append(int(args[-1].sum()))
    monkeypatch.setattr(_far_step, "far_rows", counting)
    return taken


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("record", [True, False])
def test_one_track_steps_the_same_bits_on_the_compiled_path(seed, record, kernel_rows):
    P, C, B = _scene(seed)
    for n in range(len(C)):
        fast, slow = _tracker(P, True, record), _tracker(P, False, record)
        fast.reset(C[n, 0])
        slow.reset(C[n, 0])
        kept = []
        for f in range(B.shape[1]):
            a, b = fast.step(B[n, f]), slow.step(B[n, f])
            _same(a, b)
            kept.append((a, tuple(np.copy(x) for x in _fields(a))))
        # the estimates of earlier frames are not written over by later ones
        for est, copies in kept:
            for x, y in zip(_fields(est), copies):
                assert np.array_equal(np.asarray(x), y, equal_nan=np.asarray(y).dtype.kind == "f")
        if record:
            for a, b in zip(fast.smooth(), slow.smooth()):
                _same(a, b)
    # the compiled path did step most frames, and not the ones near the cylinder or the NaN
    stepped = sum(kernel_rows)
    assert 0.5 * B.shape[0] * B.shape[1] < stepped < B.shape[0] * B.shape[1]


def test_a_batch_steps_the_same_bits_on_the_compiled_path(kernel_rows):
    P, C, B = _scene(2)
    fast, slow = _tracker(P, True), _tracker(P, False)
    fast.reset(C[:, 0])
    slow.reset(C[:, 0])
    for f in range(B.shape[1]):
        _same(fast.step(B[:, f]), slow.step(B[:, f]))
    assert 0 < sum(kernel_rows) < B.shape[0] * B.shape[1]


def test_a_frame_in_the_points_plane_or_with_bad_bearings_takes_the_general_path(kernel_rows):
    P, C, B = _scene(3, frames=5)
    trk = _tracker(P, True)
    trk.reset(C[2, 0])
    trk.step(B[2, 0])
    assert kernel_rows == [1]
    bad = B[2, 1].copy()
    bad[0] = [0.0, 0.0, 2.0]                       # not of unit length
    est = trk.step(bad)
    assert kernel_rows[-1] == 0 and est.flags != 0
    flat = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.5 ** 0.5, 0.5 ** 0.5, 0.0]])
    est = trk.step(flat)                             # three bearings in a plane: eta = 0
    assert kernel_rows[-1] == 0 and est.event == "coast"
