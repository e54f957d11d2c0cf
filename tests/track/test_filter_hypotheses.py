"""The filter's hypotheses (track/tracker/hypotheses.py) on hand-built rows: which candidates
the geometry starts, which parent a candidate gets, and which hypotheses survive a frame
(merged, pruned, at most H per track, weights normalised). Every expectation is worked out
here from the rule the module documents, not read back from it."""

import math

import numpy as np
import pytest

from track import DangerCylinder
from track.testing import points_on_circle
from track.tracker.filter_config import Branches
from track.tracker.hypotheses import geometry_candidates, nearest_parent, select_hypotheses
from track.tracker.update import cosines_at

H = 3


def _rows(rng, m):
    """m rows of random moments: means (m, 6), SPD covariances (m, 6, 6), priors likewise."""
    A = rng.normal(size=(2, m, 6, 6))
    cov = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(6)
    return rng.normal(size=(m, 6)), cov[0], rng.normal(size=(m, 6)), cov[1]


def _assert_empty(out, t, start=0):
    """Track t's slots from ``start`` on hold no hypothesis."""
    assert np.all(out["logw"][t, start:] == -np.inf)
    assert np.all(out["parent"][t, start:] == -1)
    for key in ("mean", "cov", "prior_m", "prior_P"):
        assert not np.any(out[key][t, start:])


@pytest.mark.parametrize("tracks", [[1], [2, 0]])
def test_a_track_with_one_row_keeps_it_with_weight_one(tracks):
    """One row per track (a single row in all, and one row each of several tracks): the row
    fills slot 0 as it is, its weight becomes 1 (log 0), its track is surprised where the
    row's MAP cost exceeds ``surprise`` (strictly), and every other slot and track is empty."""
    rng = np.random.default_rng(3)
    cfg = Branches()
    m = len(tracks)
    tr = np.array(tracks)
    par = np.array([2, 1][:m])
    mean, cov, prior_m, prior_P = _rows(rng, m)
    logw = np.array([-3.7, -0.4][:m])
    f = np.array([cfg.surprise, cfg.surprise + 1e-9][:m])     # exactly the threshold: not
    out = select_hypotheses(cfg, tr, par, mean, cov, logw, f, prior_m, prior_P, 4, H)
    assert set(out) == {"mean", "cov", "logw", "parent", "surprised", "prior_m", "prior_P"}
    for r, t in enumerate(tracks):
        for key, value in (("mean", mean), ("cov", cov), ("prior_m", prior_m),
                           ("prior_P", prior_P)):
            assert np.array_equal(out[key][t, 0], value[r]), key
        assert out["logw"][t, 0] == 0.0 and out["parent"][t, 0] == par[r]
        assert out["surprised"][t] == (f[r] > cfg.surprise)
        _assert_empty(out, t, 1)
    for t in set(range(4)) - set(tracks):
        _assert_empty(out, t)
        assert not out["surprised"][t]
    if m == 2:
        assert out["surprised"].tolist() == [True, False, False, False]


#: Where the rows of :func:`_track_rows` sit, so that no mean is zero.
OFFSET = np.array([0.3, -1.2, 2.0, 0.01, 0.02, -0.03])


def _track_rows(d_means, logw, par, cov_scale):
    """Rows of track 0 whose means are OFFSET + ``d_means`` (m, 6) and covariances
    cov_scale[r] I6."""
    m = len(logw)
    cov = np.asarray(cov_scale, float)[:, None, None] * np.eye(6)
    prior_m = np.arange(m * 6, dtype=float).reshape(m, 6)
    prior_P = cov + np.eye(6)
    return (np.zeros(m, np.int64), np.asarray(par), OFFSET + np.asarray(d_means, float), cov,
            np.asarray(logw, float), np.zeros(m), prior_m, prior_P)


def _normalised(w):
    w = np.asarray(w, float)
    return w - np.logaddexp.reduce(w)


def test_rows_that_met_merge_and_the_h_most_likely_others_are_kept():
    """Merge threshold 1.5 (Mahalanobis distance squared 2.25 in the pair's summed
    covariance): row B (md 2.0 from A, another parent) merges into A and adds its weight; row D
    (md 1 / 1.1 from A, A's parent) merges without adding it; rows C (md 2.6 / 0.9, below
    1.5 * 2) and E are kept apart, E only while a slot is free; row F, below the pruning
    threshold, is dropped. The row that merges after the slots are full (B, after E) still adds
    its weight."""
    cfg = Branches(merge=1.5)
    e = np.eye(6)
    #            A        C                    E           B                   D       F
    means = [0 * e[0], math.sqrt(2.6) * e[1], 10 * e[2], math.sqrt(2.0) * e[0], 1.0 * e[3],
             20 * e[4]]
    logw = [0.0, -1.0, -2.0, -3.0, -4.0, -30.0]
    par = [0, 0, 1, 1, 0, 2]
    # covariances that all differ, so that a merge test on anything but their sum decides
    # otherwise (A's sums with B's and D's are I6 and 1.1 I6, with C's 0.9 I6)
    rows = _track_rows(means, logw, par, [0.3, 0.6, 0.5, 0.7, 0.8, 0.4])
    for h, kept in ((3, ["A", "C", "E"]), (2, ["A", "C"])):
        out = select_hypotheses(cfg, *rows, 1, h)
        index = {"A": 0, "C": 1, "E": 2}
        for slot, name in enumerate(kept):
            r = index[name]
            assert np.array_equal(out["mean"][0, slot], rows[2][r])
            assert np.array_equal(out["prior_m"][0, slot], rows[6][r])
            assert out["parent"][0, slot] == par[r]
        raw = [np.logaddexp(0.0, -3.0), -1.0, -2.0][:len(kept)]
        assert np.allclose(out["logw"][0, :len(kept)], _normalised(raw), rtol=0, atol=1e-12)
        _assert_empty(out, 0, len(kept))


def test_a_singular_pair_the_merge_never_compares_does_not_stop_it():
    """B's covariance (0.2 I6 but for a zero last entry) and C's (zero) share a null direction,
    so their pair's summed covariance is singular; B merges into A first (md 1 / 0.7 in A's and
    B's summed covariance), so the pair (B, C) is never compared, and C (md 2.6, above the
    threshold 1.5^2 but below 1.5 * 2) is kept."""
    cfg = Branches(merge=1.5)
    e = np.eye(6)
    rows = _track_rows([0 * e[0], 1.0 * e[0], math.sqrt(1.3) * e[1]], [0.0, -1.0, -2.0],
                       [0, 1, 0], [0.5, 0.0, 0.0])
    rows[3][1] = 0.2 * np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 0.0])
    out = select_hypotheses(cfg, *rows, 1, H)
    assert np.array_equal(out["mean"][0, :2], rows[2][[0, 2]])
    assert np.allclose(out["logw"][0, :2], _normalised([np.logaddexp(0.0, -1.0), -2.0]),
                       rtol=0, atol=1e-12)
    _assert_empty(out, 0, 2)
    # the pair that is compared decides: with C as close to A as B is, C merges too
    rows = _track_rows([0 * e[0], 1.0 * e[0], 1.0 * e[1]], [0.0, -1.0, -2.0], [0, 1, 2],
                       [0.5, 0.0, 0.0])
    out = select_hypotheses(cfg, *rows, 1, H)
    assert np.isclose(out["logw"][0, 0], 0.0) and np.all(out["logw"][0, 1:] == -np.inf)


def test_the_best_row_decides_whether_a_track_is_surprised():
    cfg = Branches()
    e = np.eye(6)
    rows = list(_track_rows([0 * e[0], 10 * e[0]], [0.0, -1.0], [0, 0], [0.5, 0.5]))
    for f_best, f_other, want in ((cfg.surprise + 1.0, 0.0, True), (cfg.surprise, 99.0, False)):
        rows[5] = np.array([f_best, f_other])
        assert select_hypotheses(cfg, *rows, 1, H)["surprised"][0] == want


def test_a_candidate_gets_the_active_hypothesis_nearest_in_its_covariance():
    """Slot 0 is nearest but not active; slot 2 is nearer than slot 1 in metres but slot 1's
    wide covariance makes it the nearer in Mahalanobis distance."""
    mean_p = np.zeros((2, 3, 6))
    cov_p = np.broadcast_to(np.eye(6), (2, 3, 6, 6)).copy()
    mean_p[0, 0, :3] = [1.0, 1.0, 1.0]
    mean_p[0, 1, :3], cov_p[0, 1, :3, :3] = [1.0, 1.0, 2.0], 100.0 * np.eye(3)
    mean_p[0, 2, :3] = [1.5, 1.0, 1.0]
    mean_p[1, :, :3] = [[0, 0, 5], [0, 0, 3], [0, 0, 9]]
    active = np.array([[False, True, True], [True, True, True]])
    p = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 4.8]])
    assert nearest_parent(np.array([0, 1]), p, mean_p, cov_p, active).tolist() == [1, 0]
    assert nearest_parent(np.zeros(0, np.int64), np.zeros((0, 3)), mean_p, cov_p,
                          active).shape == (0,)


def _camera_cosines(k, p):
    return cosines_at(np.asarray(p, float), k)


def test_the_lock_point_of_a_camera_on_the_cylinder_is_the_camera():
    """Cameras on the cylinder, one 0.5 R above the points' plane and one 0.5 R below it (the
    side comes from the prediction's height): with exact cosines the lock point is the camera.
    A third track whose prediction lies beyond the gate gets no candidate, and a fourth with
    cosines that are not numbers none either; neither stops the others'."""
    k = DangerCylinder(points_on_circle(radius=1.5)).canonical
    truth = np.array([[math.cos(0.7), math.sin(0.7), 0.5], [math.cos(2.0), math.sin(2.0), -0.5],
                      [math.cos(-1.0), math.sin(-1.0), 1.0], [math.cos(1.0), math.sin(1.0), 1.0]])
    c = _camera_cosines(k, truth)
    c[3] = np.nan
    pb = truth + [[0.01, -0.02, 0.01], [0.02, 0.0, -0.01], [0.5, 0.0, 0.0], [0.01, 0.0, 0.0]]
    i = np.arange(4)
    (li, lp), plus, minus = geometry_candidates(i, pb, c, k, gate=0.3)
    assert li.tolist() == [0, 1]
    assert np.allclose(lp, truth[:2], rtol=0, atol=1e-9)
    for ti, tp in (plus, minus):
        assert set(ti.tolist()) <= {0, 1} and np.all(np.isfinite(tp))
        assert np.all(np.linalg.norm(tp - pb[ti], axis=1) <= 0.3)
