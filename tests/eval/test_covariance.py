"""Trackers that give a covariance and hypotheses: the estimate files keep them, metrics.json
and the report give the 95 % covariance coverage, and the recording draws the 95 % ellipsoid."""

import dataclasses
import json

import numpy as np
import pytest

from eval import rerun_log, rerun_values
from eval.cli import main
from eval.metrics import (CHI2_3DOF_95, covariance_coverage, evaluate, mahalanobis_sq,
                          method_errors, summarise)
from eval.rerun_log import method_path
from eval.sequence import GroundTruth, read_control_tags
from eval.tracking import read_estimates
from track import DangerCylinder, Estimate
from track.estimate import Hypotheses

from .test_rerun_log import entity_paths, read_entity

OFFSET_WORLD = np.array([0.01, 0.0, 0.0])   # every estimate's error, world units
SMALL = 1e-8 * np.eye(3)                    # e^T S^-1 e = 1e4: the truth is outside
LARGE = np.diag([1.0, 4.0, 9.0])            # e^T S^-1 e = 1e-4: the truth is inside


class Uncertain:
    """The true position plus OFFSET_WORLD, with a covariance from :meth:`covariance` and one
    competing hypothesis (the truth minus the offset, weight 0.25)."""

    uses_truth = True

    def __init__(self, points_world):
        self.steps = 0

    def reset(self, C_world):
        pass

    def covariance(self):
        return LARGE

    def step(self, bearings_cam, C_true_world=None):
        self.steps += 1
        C_world = C_true_world + OFFSET_WORLD
        return Estimate(C_world, np.eye(3), "unlocked", covariance=self.covariance(),
                        hypotheses=Hypotheses(np.array([C_true_world - OFFSET_WORLD]),
                                              np.array([0.25])))


class Overconfident(Uncertain):
    def covariance(self):
        return SMALL


class Mixed(Uncertain):
    """Steps 1, 3, 5, ...: no covariance; 2, 6, 10, ...: SMALL; 4, 8, 12, ...: LARGE."""

    def covariance(self):
        if self.steps % 2:
            return None
        return LARGE if self.steps % 4 == 0 else SMALL


HERE = __name__


def rotation_matrix(q_xyzw) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q_xyzw
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
PLUGINS = [f"{HERE}:{c}" for c in ("Uncertain", "Overconfident", "Mixed")]


# -- the metric on hand-made covariances -------------------------------------------------------
def test_mahalanobis_distance_of_known_errors():
    assert mahalanobis_sq([1.0, 2.0, 3.0], np.diag([1.0, 4.0, 9.0])) == pytest.approx(3.0)
    R = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    cov = R @ np.diag([1.0, 4.0, 9.0]) @ R.T
    assert mahalanobis_sq(R @ [1.0, 2.0, 3.0], cov) == pytest.approx(3.0)
    assert mahalanobis_sq([0.0, 0.0, 0.0], np.zeros((3, 3))) == 0.0
    assert mahalanobis_sq([1e-3, 0.0, 0.0], np.diag([0.0, 1.0, 1.0])) == np.inf
    assert mahalanobis_sq([0.0, 1.0, 0.0], np.diag([0.0, 1.0, 1.0])) == pytest.approx(1.0)
    assert np.isnan(mahalanobis_sq([0.0, 1.0, 0.0], np.full((3, 3), np.nan)))
    # scale-free: the error and its covariance in other units (here 1e-7 of them) give the
    # same value; no eigenvalue counts as flat for being small in absolute terms
    s = 1e-7
    assert mahalanobis_sq(s * (R @ [1.0, 2.0, 3.0]), s * s * cov) == pytest.approx(3.0)
    assert mahalanobis_sq([0.0, s, 0.0], s * s * np.diag([0.0, 1.0, 1.0])) == pytest.approx(1.0)


def _ground_truth(n):
    return GroundTruth(np.arange(n), np.arange(n) / 30.0, np.zeros((n, 3)),
                       np.tile(np.eye(3), (n, 1, 1)), np.zeros(n))


def _coverage(covariances, lost=()):
    """covariance_coverage_95 of estimates OFFSET_WORLD from the truth with these covariances
    (None: no covariance), the frames in ``lost`` without a pose."""
    n = len(covariances)
    gt = _ground_truth(n)
    recs = []
    for k, cov in enumerate(covariances):
        r = {"C_world": None if k in lost else OFFSET_WORLD.tolist(), "state": "unlocked",
             "R_world_cam": None if k in lost else np.eye(3).tolist(), "event": "basic"}
        if cov is not None:
            r["covariance"] = np.asarray(cov).tolist()
        recs.append(r)
    sols = [np.zeros((1, 3))] * n
    e = method_errors("m", recs, gt, sols, np.zeros(n, int), 1.0)
    return summarise(e, np.zeros(n))["covariance_coverage_95"]


def test_coverage_is_0_for_a_tiny_covariance_1_for_a_large_one_and_the_share_for_a_mix():
    assert _coverage([SMALL] * 5) == 0.0
    assert _coverage([LARGE] * 5) == 1.0
    assert _coverage([LARGE, SMALL, SMALL, LARGE, LARGE, None, None]) == pytest.approx(3 / 5)
    # the boundary itself is inside: e^T S^-1 e = CHI2_3DOF_95 exactly
    at = np.eye(3) * (OFFSET_WORLD @ OFFSET_WORLD) / CHI2_3DOF_95
    assert _coverage([at * (1 + 1e-9), at * (1 - 1e-6)]) == 0.5


def test_coverage_leaves_out_lost_frames_and_is_none_without_a_covariance():
    assert _coverage([SMALL, LARGE, LARGE], lost={0}) == 1.0
    assert _coverage([None, None]) is None           # estimate files without the key
    assert _coverage([LARGE], lost={0}) is None
    assert covariance_coverage(None) is None


# -- end to end on the rendered crossing --------------------------------------------------------
@pytest.fixture
def uncertain_dataset(dataset_copy):
    assert main(["track", str(dataset_copy), "--methods", "rieck-basic", *PLUGINS, "--init", "gt",
                 "--no-progress"]) == 0
    return dataset_copy


def test_the_estimate_files_keep_covariance_and_hypotheses(uncertain_dataset):
    truth = [r["C_world"] for r in read_estimates(uncertain_dataset, "rieck-basic")]
    rows = read_estimates(uncertain_dataset, PLUGINS[0])
    for r in rows:
        assert np.allclose(r["covariance"], LARGE)
        (h,) = r["hypotheses"]
        assert h["weight"] == 0.25
        C_true = np.subtract(r["C_world"], OFFSET_WORLD)
        assert np.allclose(h["C_world"], C_true - OFFSET_WORLD)
    assert len(rows) == len(truth)
    assert all(r["covariance"] is None and r["hypotheses"] is None
               for r in read_estimates(uncertain_dataset, "rieck-basic"))
    mixed = read_estimates(uncertain_dataset, PLUGINS[2])
    assert [r["covariance"] is None for r in mixed[:4]] == [True, False, True, False]


def test_metrics_and_report_give_the_coverage(uncertain_dataset):
    assert main(["eval", str(uncertain_dataset)]) == 0
    ev = evaluate(uncertain_dataset)
    metrics = ev.metrics["methods"]
    written = json.loads((uncertain_dataset / "metrics.json").read_text())
    assert written == json.loads(json.dumps(ev.metrics))        # what p3p eval wrote
    assert (written["radius"], written["frames"], written["units"]) == (
        pytest.approx(ev.radius), len(ev.gt), "world units (metres)")
    assert all(e.name == m for m, e in ev.errors.items())
    # each frame's distance from the cylinder in R: the canonical frame's radial distance
    X = DangerCylinder(read_control_tags(uncertain_dataset).points_world).to_canonical(
        ev.gt.C_world)
    assert np.allclose(ev.distance_R, np.hypot(X[:, 0], X[:, 1]) - 1.0, atol=1e-12)
    n = len(read_estimates(uncertain_dataset, "rieck-basic"))
    assert metrics[PLUGINS[0]]["covariance_coverage_95"] == 1.0
    assert metrics[PLUGINS[1]]["covariance_coverage_95"] == 0.0
    assert metrics[PLUGINS[2]]["covariance_coverage_95"] == pytest.approx((n // 4) / (n // 2))
    assert metrics["rieck-basic"]["covariance_coverage_95"] is None
    report = (uncertain_dataset / "report.md").read_text()
    assert "95 % covariance coverage |" in report.splitlines()[4]
    rows = {line.split(" | ")[0][2:]: line for line in report.splitlines()
            if line.startswith("| ") and line.count("|") == 10}
    assert rows[PLUGINS[0]].endswith("| 100.0 % |")
    assert rows[PLUGINS[1]].endswith("| 0.0 % |")
    assert rows["rieck-basic"].endswith("| - |")


def test_the_metrics_in_R_do_not_depend_on_the_world_unit(uncertain_dataset, monkeypatch):
    """The same run in a world three times larger (every position and tag times 3, the
    covariances times 9): errors and the radius scale by 3, the distances in R, the bands and
    the coverage stay as they are."""
    import eval.metrics as metrics

    ev = evaluate(uncertain_dataset)
    gt, tags, read = metrics.read_groundtruth, metrics.read_control_tags, metrics.read_estimates

    def scaled_truth(root):
        g = gt(root)
        return GroundTruth(g.index, g.timestamp, 3.0 * g.C_world, g.R_world_cam,
                           3.0 * g.cylinder_distance)

    def scaled_tags(root):
        t = tags(root)
        return dataclasses.replace(t, points_world=3.0 * t.points_world)

    def scaled_estimates(root, method):
        rows = read(root, method)
        for r in rows:
            if r["C_world"] is not None:
                r["C_world"] = (3.0 * np.asarray(r["C_world"])).tolist()
            if r.get("covariance") is not None:
                r["covariance"] = (9.0 * np.asarray(r["covariance"])).tolist()
        return rows

    monkeypatch.setattr(metrics, "read_groundtruth", scaled_truth)
    monkeypatch.setattr(metrics, "read_control_tags", scaled_tags)
    monkeypatch.setattr(metrics, "read_estimates", scaled_estimates)
    big = evaluate(uncertain_dataset)
    assert big.radius == pytest.approx(3.0 * ev.radius)
    assert np.allclose(big.distance_R, ev.distance_R, atol=1e-12)
    for m, small in ev.metrics["methods"].items():
        b = big.metrics["methods"][m]
        assert b["position_error_median"] == pytest.approx(3.0 * small["position_error_median"])
        assert b["covariance_coverage_95"] == small["covariance_coverage_95"]
        for band, row in small["by_cylinder_distance"].items():
            assert b["by_cylinder_distance"][band]["frames"] == row["frames"]


def test_the_recording_draws_the_95_percent_ellipsoid_of_the_covariance(uncertain_dataset,
                                                                        tmp_path):
    rrd = rerun_log.log_sequence(uncertain_dataset, tmp_path / "run.rrd",
                                 methods=["rieck-basic", PLUGINS[0], PLUGINS[2]], progress=False)
    paths = entity_paths(rrd)
    assert method_path("rieck-basic", "covariance") not in paths
    assert method_path("rieck-basic", "camera") in paths
    rows = {r["index"]: r for r in read_estimates(uncertain_dataset, PLUGINS[0])}
    path = method_path(PLUGINS[0], "covariance")
    half = read_entity(rrd, path, "Ellipsoids3D:half_sizes")
    centres = read_entity(rrd, path, "Ellipsoids3D:centers")
    quats = read_entity(rrd, path, "Ellipsoids3D:quaternions")
    assert set(half) == set(rows)
    for i, r in rows.items():
        np.testing.assert_allclose(half[i][0], np.sqrt(CHI2_3DOF_95 * np.array([1.0, 4.0, 9.0])),
                                   rtol=1e-6)
        np.testing.assert_allclose(centres[i][0], r["C_world"], atol=1e-6)
        R = rotation_matrix(quats[i][0])
        np.testing.assert_allclose(np.abs(R), np.eye(3), atol=1e-6)  # the eigenvectors: axes
    # a frame without a covariance shows no ellipsoid (an empty batch at that frame)
    mixed = {r["index"]: r for r in read_estimates(uncertain_dataset, PLUGINS[2])}
    path = method_path(PLUGINS[2], "covariance")
    drawn = read_entity(rrd, path, "Ellipsoids3D:half_sizes")
    assert set(drawn) == set(mixed)
    assert {i for i, v in drawn.items() if v} == {
        i for i, r in mixed.items() if r["covariance"] is not None}
    assert {i for i, v in drawn.items() if v == []} == {
        i for i, r in mixed.items() if r["covariance"] is None}


def test_the_ellipsoid_of_a_rotated_covariance_is_rotated_with_it():
    R_world_ell = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]
    R_world_ell *= np.sign(np.linalg.det(R_world_ell))
    cov_world = R_world_ell @ np.diag([0.04, 0.01, 0.09]) @ R_world_ell.T
    half, q_xyzw = rerun_values.ellipsoid_95(cov_world)
    R = rotation_matrix(q_xyzw)
    np.testing.assert_allclose(half, np.sqrt(CHI2_3DOF_95 * np.array([0.01, 0.04, 0.09])))
    np.testing.assert_allclose(R @ np.diag(half ** 2) @ R.T, CHI2_3DOF_95 * cov_world,
                               atol=1e-12)
