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
