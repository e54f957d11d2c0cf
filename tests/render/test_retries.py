"""Running out of retries: a sequence whose every attempt fails is recorded ``failed`` after
``retries`` + 1 attempts, with the error and the node, while the others finish; on the Ray
engine a task's error arrives as RayEngine.wait reports it."""

from pathlib import Path

import pytest

from render import RenderError
from render import engines
from render.dataset import render_dataset
from render.manifest import read_manifest
from render.sweep import expand_sweep

from .test_sweep import IDS, SMALL_SWEEP


@pytest.fixture
def planned(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL_SWEEP)
    return expand_sweep(path, tmp_path / "root")[:2]


class TaskError(Exception):
    """Stands for ray.exceptions.RayTaskError: the task raised; ``cause`` is its exception."""

    def __init__(self, cause, ip):
        super().__init__(str(cause))
        self.cause, self.ip = cause, ip


class OtherRayError(Exception):
    """Stands for ray.exceptions.RayError: the worker died, the node was lost."""


class FakeRay:
    """The part of the ray module RayEngine.wait uses; ``outcomes`` maps a handle to its result
    or to the exception ray.get raises for it."""

    class exceptions:
        RayTaskError = TaskError
        RayError = OtherRayError

    def __init__(self, outcomes):
        self.outcomes = outcomes

    def wait(self, refs, num_returns, timeout):
        return list(refs[:num_returns]), list(refs[num_returns:])

    def get(self, ref):
        out = self.outcomes[ref]
        if isinstance(out, BaseException):
            raise out
        return out


def test_ray_engine_wait_reports_a_task_error_with_its_node_and_a_lost_worker_without():
    eng = object.__new__(engines.RayEngine)
    eng.ray = FakeRay({"a": TaskError(RenderError("disk full"), "10.0.0.7"),
                       "b": OtherRayError("The worker died unexpectedly"),
                       "c": {"frames": 3}})
    out = eng.wait(["a", "b", "c"], timeout=0.5)
    assert out == [("a", False, ("RenderError: disk full", "10.0.0.7")),
                   ("b", False, ("OtherRayError: The worker died unexpectedly", None)),
                   ("c", True, {"frames": 3})]


class FailingRayEngine:
    """A Ray engine as render_dataset sees it, whose tasks for ``failing`` always fail the way
    RayEngine.wait reports a task error; the others succeed. Nothing renders."""

    def __init__(self, failing):
        self.failing, self.slots, self.threads = failing, 2, 1
        self.submitted, self.closed, self.cancelled = [], False, []
        self._next = 0

    def check_root(self, root):
        pass

    def submit(self, fn, job, inject):
        self._next += 1
        self.submitted.append(Path(job.out_dir).name)
        return (self._next, Path(job.out_dir).name)

    def wait(self, handles, timeout):
        out = []
        for h in handles:
            if h[1] in self.failing:
                out.append((h, False, ("RenderError: every attempt fails", "10.0.0.7")))
            else:
                out.append((h, True, {"frames": 3, "rendered": 3, "seconds": 0.1,
                                      "variant": "llvm_ad_rgb", "node": "node-2"}))
        return out

    def cancel(self, handles):
        self.cancelled += list(handles)

    def close(self):
        self.closed = True


@pytest.mark.parametrize("retries", [0, 2])
def test_a_ray_task_that_keeps_failing_runs_out_of_retries_and_the_others_finish(
        planned, tmp_path, monkeypatch, retries):
    fake = FailingRayEngine({IDS[0]})
    asked = []

    def make_engine(name, **kw):
        asked.append(name)
        return fake
    monkeypatch.setattr(engines, "make_engine", make_engine)
    with pytest.raises(RenderError, match=rf"^1 of 2 sequences failed: {IDS[0]}: RenderError: "
                                          "every attempt fails"):
        render_dataset(planned, tmp_path / "root", engine="ray", retries=retries,
                       progress=False)
    assert asked == ["ray"] and fake.closed and not fake.cancelled
    assert fake.submitted.count(IDS[0]) == retries + 1 and fake.submitted.count(IDS[1]) == 1
    failed, done = read_manifest(tmp_path / "root")
    assert (failed["id"], failed["status"], failed["attempts"]) == (IDS[0], "failed", retries + 1)
    assert failed["error"] == "RenderError: every attempt fails" and failed["node"] == "10.0.0.7"
    assert (done["id"], done["status"], done["attempts"], done["node"]) == (
        IDS[1], "done", 1, "node-2")


@pytest.mark.slow
def test_on_a_real_ray_cluster_a_sequence_that_keeps_failing_runs_out_of_retries(
        planned, tmp_path, llvm_variant):
    pytest.importorskip("ray", reason="Ray is not installed (pip install '.[cluster]')")
    blocker = Path(planned[0].job.out_dir)
    blocker.mkdir(parents=True)
    (blocker / "mine.txt").write_text("not a dataset")  # every attempt is refused
    with pytest.raises(RenderError, match=f"1 of 2 sequences failed: {IDS[0]}: RenderError"):
        render_dataset(planned, tmp_path / "root", engine="ray", jobs=2, retries=1,
                       progress=False)
    failed, done = read_manifest(tmp_path / "root")
    assert failed["status"] == "failed" and failed["attempts"] == 2
    # (no node: Ray 2.61's RayTaskError(cause) carries no ip, so RayEngine.wait reports None)
    assert "not empty" in failed["error"]
    assert done["status"] == "done" and done["attempts"] == 1
