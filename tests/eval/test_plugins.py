"""A user's own tracker, given as module:Class, runs beside the built-in ones."""

import json

import numpy as np
import pytest

from eval.cli import main
from eval.errors import EvalError
from eval.methods import check_methods
from eval.metrics import evaluate
from eval.tracking import read_estimates, track_sequence
from track import Estimate, RieckTracker, TrackerConfig


class DampedTracker:
    """A user's tracker, delegating to the full Rieck tracker: its estimates must then be the
    built-in ``rieck-rules``'s, frame for frame, which checks that the plugin path loses nothing."""

    def __init__(self, points_world):
        self._inner = RieckTracker(points_world, TrackerConfig())

    def reset(self, C_world):
        self._inner.reset(C_world)

    def step(self, bearings_cam, C_true_world=None) -> Estimate:
        return self._inner.step(bearings_cam)


class WantsTheCamera(DampedTracker):
    seen = []

    def __init__(self, points_world, camera=None):
        super().__init__(points_world)
        WantsTheCamera.seen.append(camera)


class FailsOnFifthFrame(DampedTracker):
    def __init__(self, points_world):
        super().__init__(points_world)
        self.calls = 0

    def step(self, bearings_cam, C_true_world=None):
        self.calls += 1
        if self.calls == 5:
            raise RuntimeError("cannot handle this frame")
        return super().step(bearings_cam)


class NoStep:
    def __init__(self, points_world):
        pass

    def reset(self, C_world):
        pass


class WrongSignature(DampedTracker):
    def step(self):
        pass


HERE = __name__


def test_a_plugin_runs_beside_a_builtin_and_is_evaluated(dataset_copy, capsys):
    assert main(["track", str(dataset_copy), "--methods", "rieck-rules", f"{HERE}:DampedTracker",
                 "--init", "gt", "--no-progress"]) == 0
    rows = read_estimates(dataset_copy, f"{HERE}:DampedTracker")
    assert all(r["C_world"] is not None for r in rows)
    assert main(["eval", str(dataset_copy)]) == 0
    ev = evaluate(dataset_copy)
    assert f"{HERE}:DampedTracker" in ev.metrics["methods"]
    assert f"| {HERE}:DampedTracker |" in (dataset_copy / "report.md").read_text()
    mine, builtin = ev.errors[f"{HERE}:DampedTracker"], ev.errors["rieck-rules"]
    assert np.array_equal(mine.C_world, builtin.C_world)
    assert ev.metrics["methods"][f"{HERE}:DampedTracker"] == ev.metrics["methods"]["rieck-rules"]


def test_a_plugin_that_raises_loses_that_frame_and_the_others_go_on(dataset_copy):
    track_sequence(dataset_copy, ["rieck", f"{HERE}:FailsOnFifthFrame"], init="gt",
                   progress=False)
    rows = read_estimates(dataset_copy, f"{HERE}:FailsOnFifthFrame")
    assert rows[4]["state"] == "lost" and "cannot handle this frame" in rows[4]["error"]
    assert rows[5]["C_world"] is not None  # re-initialised on the next frame
    assert all(r["C_world"] is not None for r in read_estimates(dataset_copy, "rieck"))


@pytest.mark.parametrize("name, what", [
    (f"{HERE}:NoStep", "no step()"),
    (f"{HERE}:WrongSignature", "must take"),
    (f"{HERE}:Missing", "has no class"),
    ("no_such_module_xyz:Tracker", "cannot import"),
])
def test_a_broken_plugin_is_one_clear_error_before_any_frame(name, what, dataset_copy, capsys):
    with pytest.raises(EvalError, match=what):
        check_methods(["rieck", name])
    before = sorted(p.name for p in (dataset_copy / "estimates").iterdir())
    assert main(["track", str(dataset_copy), "--methods", "rieck", name]) == 2
    err = capsys.readouterr().err
    assert name in err and err.count("\n") == 1
    assert sorted(p.name for p in (dataset_copy / "estimates").iterdir()) == before


def test_a_plugin_runs_through_p3p_run_into_metrics_and_recording(tmp_path):
    import scenes
    from eval.pipeline import run
    from eval.rerun_log import method_path

    from .conftest import small_crossing_dict
    from .test_rerun_log import entity_paths

    name = f"{HERE}:DampedTracker"
    res = run(scenes.load(small_crossing_dict()), tmp_path / "run", ["rieck", name], frames=16,
              init="gt", progress=False, screenshots=False)
    assert name in res.evaluation.metrics["methods"]
    assert (tmp_path / "run" / "estimates" / f"{HERE}__DampedTracker.txt").is_file()
    paths = entity_paths(res.recording)
    assert method_path(name, "camera") in paths
    assert method_path("rieck", "camera") in paths


def test_a_plugin_that_asks_for_the_camera_gets_it(dataset_copy):
    WantsTheCamera.seen.clear()
    track_sequence(dataset_copy, [f"{HERE}:WantsTheCamera"], init="gt", progress=False)
    cam = WantsTheCamera.seen[-1]
    assert (cam.width, cam.height) == (640, 480)
    assert np.allclose(cam.K, json.loads((dataset_copy / "camera.json").read_text())["K"])
