"""One writer per dataset folder: a second writer is refused naming the holder, a stale lock is
taken over, readers need none."""

import json
import os
import socket
import subprocess
import sys

import pytest

from render.lock import LOCK_NAME, folder_lock


class Refused(Exception):
    pass


def _lock_held_by(folder, pid, host=None):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / LOCK_NAME).write_text(json.dumps({"host": host or socket.gethostname(),
                                                "pid": pid, "command": "p3p render",
                                                "started": "2026-01-01 00:00:00"}))


def test_the_lock_is_held_while_writing_and_gone_after(tmp_path):
    with folder_lock(tmp_path / "ds", "p3p detect", Refused):
        rec = json.loads((tmp_path / "ds" / LOCK_NAME).read_text())
        assert rec["pid"] == os.getpid() and rec["command"] == "p3p detect"
    assert not (tmp_path / "ds" / LOCK_NAME).exists()


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        _lock_held_by(tmp_path, sleeper.pid)
        with pytest.raises(Refused, match=rf"being written by p3p render \(pid {sleeper.pid} on "):
            with folder_lock(tmp_path, "p3p detect", Refused):
                pass
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == sleeper.pid
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_lock_of_another_host_is_respected(tmp_path):
    _lock_held_by(tmp_path, 1, host="some-other-host")
    with pytest.raises(Refused, match="some-other-host"):
        with folder_lock(tmp_path, "p3p track", Refused):
            pass


def test_a_stale_lock_from_a_dead_process_is_taken_over(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    _lock_held_by(tmp_path, dead.pid)
    with folder_lock(tmp_path, "p3p track", Refused):
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert not (tmp_path / LOCK_NAME).exists()


def test_nested_stages_of_one_process_share_the_lock(tmp_path):
    with folder_lock(tmp_path, "p3p run", Refused):
        with folder_lock(tmp_path, "p3p track", Refused):
            pass
        assert (tmp_path / LOCK_NAME).exists()
    assert not (tmp_path / LOCK_NAME).exists()


# -- p3p dataset: the lock on the dataset root -------------------------------------------------
SWEEP = """
scenes = ["paper-crossing"]
seeds = 2
[render]
frames = 2
[scene]
camera = { width = 160, height = 120, fov_x_deg = 70.0 }
look = { min_tag_px = 2.0, margin_px = 1.0 }
"""


@pytest.fixture
def sweep_file(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    return path


@pytest.mark.parametrize("what", [["--sweep", "SWEEP"], ["--scenes", "paper-crossing"]])
def test_p3p_dataset_refuses_a_second_writer_in_one_line_naming_the_holder(tmp_path, sweep_file,
                                                                          capsys, what):
    from eval.cli import main

    root = tmp_path / "root"
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        _lock_held_by(root, sleeper.pid)
        argv = ["dataset", *[str(sweep_file) if w == "SWEEP" else w for w in what],
                "--out", str(root), "--no-progress"]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"pid {sleeper.pid} on {socket.gethostname()}" in err
        assert "being written by p3p render" in err
        assert sorted(p.name for p in root.iterdir()) == [LOCK_NAME]  # nothing was written
        assert json.loads((root / LOCK_NAME).read_text())["pid"] == sleeper.pid
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_dataset_run_holds_the_root_lock_and_readers_need_none(tmp_path, sweep_file,
                                                                 monkeypatch):
    import render.dataset as dataset
    from render.manifest import Manifest, read_manifest
    from render.sweep import expand_sweep

    root = tmp_path / "root"
    seen = []

    def fake_task(job, inject_failure=False):  # what a worker sees while the run goes on
        seen.append(json.loads((root / LOCK_NAME).read_text()))
        seen[-1]["manifest"] = [r["id"] for r in read_manifest(root)]  # a reader, no lock
        return {"scene": job.source, "out_dir": job.out_dir, "frames": 2, "rendered": 2,
                "skipped": 0, "variant": "llvm_ad_rgb", "seconds": 0.0, "node": "here"}

    monkeypatch.setattr(dataset, "run_task", fake_task)
    planned = expand_sweep(sweep_file, root)
    run = dataset.render_dataset(planned, root, progress=False)
    assert [s["command"] for s in seen] == ["p3p dataset", "p3p dataset"]
    assert all(s["pid"] == os.getpid() for s in seen)
    assert seen[1]["manifest"] == [planned[0].id]
    assert [r["status"] for r in run.records] == ["done", "done"]
    assert not (root / LOCK_NAME).exists()
    # a reader of a root some writer holds reads it as it is
    _lock_held_by(root, 1, host="some-other-host")
    assert [r["id"] for r in read_manifest(root)] == [p.id for p in planned]
    assert Manifest(root, [p.id for p in planned]).get(planned[1].id)["status"] == "done"


def test_a_stale_lock_on_the_dataset_root_is_taken_over(tmp_path, sweep_file, monkeypatch):
    import render.dataset as dataset
    from render.sweep import expand_sweep

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    root = tmp_path / "root"
    _lock_held_by(root, dead.pid)
    (root / f"{LOCK_NAME}.tmp-{socket.gethostname()}-{dead.pid}").write_text("{")
    monkeypatch.setattr(dataset, "run_task", lambda job, inject=False: {
        "frames": 2, "rendered": 2, "variant": None, "seconds": 0.0, "node": "here"})
    dataset.render_dataset(expand_sweep(sweep_file, root), root, progress=False)
    assert sorted(p.name for p in root.iterdir()) == ["manifest.jsonl"]


def test_a_lock_killed_while_it_was_written_leaves_no_partial_lock(tmp_path):
    """The record is linked into place whole: a process killed while writing it leaves only
    its temporary, which the next writer removes."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    tmp = tmp_path / f"{LOCK_NAME}.tmp-{socket.gethostname()}-{dead.pid}"
    tmp.write_text('{"host": "')  # cut short
    with folder_lock(tmp_path, "p3p detect", Refused):
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
        assert not tmp.exists()
    assert list(tmp_path.iterdir()) == []


def test_a_folder_that_cannot_be_made_is_one_error(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(Refused, match="cannot create the folder"):
        with folder_lock(tmp_path / "file" / "sub", "p3p render", Refused):
            pass
