"""``p3p run`` from the command line: a small scene end to end, and Ctrl-C (exit code 130, the
finished images kept) followed by a rerun that resumes."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from eval.cli import main
from tests.render.test_cli import _write_scene

from .conftest import small_crossing_dict

ROOT = Path(__file__).resolve().parents[2]


def _scene(tmp_path):
    """The eval tests' small crossing (640 x 480, 0.03 R per frame) as a scene file."""
    d = small_crossing_dict()
    return _write_scene(tmp_path / "small-crossing.toml", camera=d["camera"], look=d["look"],
                        trajectory=d["trajectory"])


def _run_argv(scene, out, frames):
    return ["run", "--scene", str(scene), "--out", str(out), "--frames", str(frames),
            "--methods", "rieck", "--no-smooth", "--no-screenshots", "--no-progress"]


def test_p3p_run_renders_detects_tracks_and_reports_a_scene(tmp_path, capsys, llvm_variant):
    out = tmp_path / "run"
    assert main(_run_argv(_scene(tmp_path), out, 12)) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    row = next(line.split() for line in lines if line.startswith("rieck "))
    assert len(row) == 9  # method, 3 errors, near-cylinder median, ghosts, locked, lost, cov95
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics["methods"]) == ["rieck"]
    m = metrics["methods"]["rieck"]
    assert row[5] == str(m["ghost_events"]) and row[7] == str(m["frames_lost"])
    assert m["frames_lost"] == 0 and m["position_error_median"] is not None
    stages = next(line for line in lines if line.startswith("time per stage: "))
    for stage in ("render", "detect", "track", "log", "eval"):
        assert f"{stage} " in stages
    assert f"report:    {out / 'report.md'}" in lines and (out / "report.md").is_file()
    assert f"metrics:   {out / 'metrics.json'}" in lines
    assert any(line.startswith(f"recording: {out / 'run.rrd'}") for line in lines)
    assert (out / "run.rrd").stat().st_size > 0
    assert len(list((out / "images").glob("*.png"))) == 12
    assert len((out / "estimates" / "rieck.jsonl").read_text().splitlines()) == 12
    assert "viewer pictures" not in text  # --no-screenshots


def _images(out):
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns)
            for p in sorted((out / "images").glob("*.png"))}


def test_ctrl_c_during_p3p_run_exits_130_and_a_rerun_resumes(tmp_path, capsys, llvm_variant):
    scene, out, frames = _scene(tmp_path), tmp_path / "run", 30
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # p3p as started from a terminal, where Ctrl-C reaches Python's own handler: a shell that
    # runs the tests in the background starts them with SIGINT ignored, and children inherit it.
    # Each frame also waits 0.5 s after it is written, so the interrupt lands while rendering
    # however busy the machine is (without it, 30 frames took 2.7 s, and a test process kept
    # waiting for a core could see the second image only after the last).
    p3p = ("import signal, sys, time; signal.signal(signal.SIGINT, signal.default_int_handler); "
           "import render.sequence; render.sequence._after_frame = lambda i: time.sleep(0.5); "
           "from eval.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.Popen([sys.executable, "-c", p3p, *_run_argv(scene, out, frames)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 120
        while len(_images(out)) < 2 if (out / "images").is_dir() else True:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no image rendered within 120 s"
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1] == ("p3p run: interrupted; finished work is kept, "
                                               "rerun the same command to continue")
    assert "Traceback" not in stderr and "report:" not in stdout
    kept = _images(out)
    assert 2 <= len(kept) < frames  # stopped while rendering
    # the rerun renders only what is missing: the kept images are the same files, untouched
    assert main(_run_argv(scene, out, frames)) == 0
    after = _images(out)
    assert len(after) == frames == len((out / "frames.jsonl").read_text().splitlines())
    assert all(after[name] == kept[name] for name in kept)
    assert json.loads((out / "metadata.json").read_text())["complete"] is True
    assert (out / "metrics.json").is_file() and "report:" in capsys.readouterr().out


def test_ctrl_c_that_mitsuba_wraps_in_another_error_still_exits_130(monkeypatch, capsys):
    """Dr.Jit turns a KeyboardInterrupt inside Mitsuba's render (a frozen function being
    recorded) into a RuntimeError raised from it; p3p still reports the interrupt. Another
    error keeps its traceback."""
    import eval.pipeline

    def interrupted_render(*args, **kwargs):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            try:
                raise RuntimeError("drjit.custom(<mitsuba.python.util._RenderOp>): error while "
                                   "performing a custom differentiable operation.") from exc
            except RuntimeError as inner:
                raise RuntimeError("record(): error encountered while recording a frozen "
                                   "function (see above).") from inner
    monkeypatch.setattr(eval.pipeline, "run", interrupted_render)
    assert main(["run", "--out", "unused", "--no-progress"]) == 130
    assert capsys.readouterr().err.strip() == ("p3p run: interrupted; finished work is kept, "
                                               "rerun the same command to continue")

    def failing_render(*args, **kwargs):
        raise RuntimeError("a real failure")
    monkeypatch.setattr(eval.pipeline, "run", failing_render)
    with pytest.raises(RuntimeError, match="a real failure"):
        main(["run", "--out", "unused", "--no-progress"])
