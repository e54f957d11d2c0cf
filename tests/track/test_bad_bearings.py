"""Every tracker loses a frame whose bearings are not finite or not unit length, flags it, keeps
its pose, and goes on; only a wrong shape is an error."""

import numpy as np
import pytest

from track import DangerCylinder, FilterTracker, RieckTracker, TrackError
from track.estimate import BAD_BEARINGS, describe_flags
from track.baselines import SolverTracker
from track.testing import bearings, look_at, points_on_circle

PAPER = points_on_circle(radius=1.0)
BAD = [np.full((3, 3), np.nan), np.eye(3) * 2, np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1.1]]),
       np.array([[np.inf, 0, 0], [0, 1, 0], [0, 0, 1.0]])]
TRACKERS = [lambda P: RieckTracker(P), lambda P: FilterTracker(P),
            lambda P: SolverTracker(P, "gao-chen", "constant-velocity")]


def _path():
    cyl = DangerCylinder(PAPER)
    t = np.arange(12)
    rho = 1.6 - 0.01 * t
    can = np.stack([rho * np.cos(0.3), rho * np.sin(0.3), 2.0 + 0 * t], axis=1)
    C = cyl.to_world(can)
    return C, bearings(PAPER, C, look_at(C, PAPER.mean(axis=0)))


@pytest.mark.parametrize("make", TRACKERS)
@pytest.mark.parametrize("bad", BAD, ids=["nan", "long", "one-long", "inf"])
def test_a_bad_frame_is_lost_flagged_and_the_track_goes_on(make, bad):
    C, B = _path()
    trk = make(PAPER)
    trk.reset(C[0])
    for b in B[:5]:
        before = trk.step(b)
    e = trk.step(bad)
    assert e.event == "coast" and e.flags & BAD_BEARINGS
    assert "bad-bearings" in describe_flags(e.flags)
    assert np.all(np.isnan(e.R_world_cam)) and np.all(np.isfinite(e.C_world))
    assert np.linalg.norm(e.C_world - before.C_world) < 0.05
    after = [trk.step(b) for b in B[6:]]
    assert all(not (a.flags & BAD_BEARINGS) for a in after)
    assert np.linalg.norm(after[-1].C_world - C[-1]) < 1e-2


@pytest.mark.parametrize("make", TRACKERS)
def test_in_a_batch_only_the_bad_track_loses_its_frame(make):
    C, B = _path()
    trk = make(PAPER)
    trk.reset(np.stack([C[0], C[0]]))
    for b in B[:5]:
        trk.step(np.stack([b, b]))
    e = trk.step(np.stack([B[5], BAD[0]]))
    assert list(e.flags & BAD_BEARINGS > 0) == [False, True]
    assert e.event[1] == "coast" and e.event[0] != "coast"
    assert np.all(np.isfinite(e.R_world_cam[0]))


@pytest.mark.parametrize("make", TRACKERS)
def test_a_wrong_shape_is_still_an_error(make):
    trk = make(PAPER)
    trk.reset(np.array([1.5, 0.2, 2.0]))
    with pytest.raises(TrackError, match="shape"):
        trk.step(np.zeros((2, 3)))
