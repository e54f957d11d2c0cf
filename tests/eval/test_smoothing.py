"""``--smooth``: methods whose tracker has ``smooth()`` also write ``<method>+smooth``, their
smoother's estimates placed segment by segment between re-initialisations."""

import numpy as np
import pytest

from eval import rerun_log
from eval.cli import build_parser, main
from eval.metrics import evaluate, methods_in
from eval.rerun_log import method_path
from eval.tracking import estimate_file, read_estimates, track_sequence
from track import Estimate

from .test_rerun_log import drop_a_tag, entity_paths

UNUSABLE = 10      # detections made unusable: a re-initialisation follows
RAISES_AT = 25     # the tracker's 25th step raises (frame 25): a re-initialisation follows


def smoothed_position(segment: int, step: int) -> np.ndarray:
    """(3,) what the fake smoother returns for a segment's step (both counted from 0)."""
    return np.array([100.0 * segment + step, 42.0, -1.0])


class Smoothing:
    """Reports the true position; ``smooth()`` returns :func:`smoothed_position` of each step
    that returned since the last reset, with a covariance. The 25th step raises."""

    uses_truth = True
    count_the_raising_step = False
    calls = []                     # (segment, steps returned) of every smooth() call

    def __init__(self, points_world):
        self.segment, self.steps, self.total = -1, 0, 0

    def reset(self, C_world):
        self.segment, self.steps = self.segment + 1, 0

    def step(self, bearings_cam, C_true_world=None):
        self.total += 1
        if self.total == RAISES_AT:
            self.steps += self.count_the_raising_step
            raise RuntimeError("cannot handle this frame")
        self.steps += 1
        return Estimate(C_true_world, np.eye(3), "unlocked")

    def smooth(self):
        type(self).calls.append((self.segment, self.steps))
        return [Estimate(smoothed_position(self.segment, i), np.eye(3), "locked", event="lock",
                         covariance=np.eye(3)) for i in range(self.steps)]


class SmoothingCountsTheRaisingStep(Smoothing):
    count_the_raising_step = True
    calls = []


class SmoothRaises(Smoothing):
    calls = []

    def smooth(self):
        raise ValueError("no smoother today")


HERE = __name__
NAME = f"{HERE}:Smoothing"


@pytest.fixture
def with_a_gap(dataset_copy):
    drop_a_tag(dataset_copy, UNUSABLE)
    return dataset_copy


def expected_positions(raw: list[dict]) -> list[np.ndarray | None]:
    """Per frame: :func:`smoothed_position` of its segment and step, None where raw is lost."""
    out, segment, step, lost_before = [], -1, 0, True
    for r in raw:
        if r["C_world"] is None:
            out.append(None)
            lost_before = True
            continue
        if lost_before:
            segment, step, lost_before = segment + 1, 0, False
        out.append(smoothed_position(segment, step))
        step += 1
    return out


@pytest.mark.parametrize("cls", [Smoothing, SmoothingCountsTheRaisingStep])
def test_the_smooth_file_holds_the_smoother_estimates_segment_by_segment(with_a_gap, cls):
    cls.calls.clear()
    name = f"{HERE}:{cls.__name__}"
    written = track_sequence(with_a_gap, ["rieck-basic", name], init="gt", progress=False,
                             smooth=True)
    assert written == ["rieck-basic", name, name + "+smooth"]
    raw = read_estimates(with_a_gap, name)
    # frames 0-9 are steps 1-10, frame k > 10 is step k: the step that raises is frame 25
    assert [k for k, r in enumerate(raw) if r["C_world"] is None] == [UNUSABLE, RAISES_AT]
    segment_1 = RAISES_AT - UNUSABLE - 1 + cls.count_the_raising_step
    assert cls.calls == [(0, UNUSABLE), (1, segment_1), (2, len(raw) - RAISES_AT - 1)]
    smoothed = read_estimates(with_a_gap, name + "+smooth")
    assert [r["index"] for r in smoothed] == [r["index"] for r in raw]
    for r, s, C_world in zip(raw, smoothed, expected_positions(raw)):
        if C_world is None:
            assert s == r                       # lost stays lost, with its reason
        else:
            assert s["C_world"] == C_world.tolist()
            assert s["state"] == "locked" and s["covariance"] == np.eye(3).tolist()
            assert s["timestamp"] == r["timestamp"]
    assert not estimate_file(with_a_gap, "rieck-basic+smooth").exists()  # no smooth()


def test_a_smoother_that_raises_loses_its_segments(dataset_copy):
    track_sequence(dataset_copy, [f"{HERE}:SmoothRaises"], init="gt", progress=False,
                   smooth=True)
    smoothed = read_estimates(dataset_copy, f"{HERE}:SmoothRaises+smooth")
    assert all(r["C_world"] is None and "no smoother today" in r["error"] for r in smoothed)


def test_smoothed_methods_are_evaluated_reported_and_recorded(with_a_gap, tmp_path, capsys):
    assert main(["track", str(with_a_gap), "--methods", "rieck-basic", NAME, "--init", "gt",
                 "--smooth", "--no-progress"]) == 0
    assert NAME + "+smooth" in capsys.readouterr().out
    assert NAME + "+smooth" in methods_in(with_a_gap)
    assert main(["eval", str(with_a_gap)]) == 0
    metrics = evaluate(with_a_gap).metrics["methods"]
    assert metrics[NAME + "+smooth"]["frames_lost"] == 2
    assert metrics[NAME + "+smooth"]["covariance_coverage_95"] == 0.0   # far from the truth
    report = (with_a_gap / "report.md").read_text()
    assert f"| {NAME}+smooth |" in report and "`+smooth`" in report
    paths = entity_paths(rerun_log.log_sequence(with_a_gap, tmp_path / "run.rrd",
                                                progress=False))
    assert {method_path(NAME + "+smooth", "camera"),
            method_path(NAME + "+smooth", "covariance")} <= paths


def test_tracking_again_without_smoothing_removes_the_stale_smooth_file(dataset_copy):
    track_sequence(dataset_copy, [NAME], init="gt", progress=False, smooth=True)
    assert estimate_file(dataset_copy, NAME + "+smooth").is_file()
    assert track_sequence(dataset_copy, [NAME], init="gt", progress=False) == [NAME]
    assert not estimate_file(dataset_copy, NAME + "+smooth").exists()
    assert not estimate_file(dataset_copy, NAME + "+smooth").with_suffix(".txt").exists()


def test_smoothing_is_on_for_p3p_run_and_off_for_p3p_track(capsys):
    parser = build_parser()
    assert parser.parse_args(["run"]).smooth is True
    assert parser.parse_args(["run", "--no-smooth"]).smooth is False
    assert parser.parse_args(["track", "d"]).smooth is False
    assert parser.parse_args(["track", "d", "--smooth"]).smooth is True
    for command in ("run", "track"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        assert "+smooth" in capsys.readouterr().out


def test_p3p_run_evaluates_and_records_the_smoothed_method(tmp_path):
    import scenes
    from eval.pipeline import run

    from .conftest import small_crossing_dict

    res = run(scenes.load(small_crossing_dict()), tmp_path / "run", ["rieck-basic", NAME], frames=8,
              init="gt", progress=False, screenshots=False)
    assert NAME + "+smooth" in res.evaluation.metrics["methods"]
    assert method_path(NAME + "+smooth", "camera") in entity_paths(res.recording)
    res = run(scenes.load(small_crossing_dict()), tmp_path / "run", ["rieck-basic", NAME], frames=8,
              init="gt", progress=False, record=False, smooth=False)
    assert NAME + "+smooth" not in res.evaluation.metrics["methods"]
