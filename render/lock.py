"""One writer per dataset folder: a lock file naming its holder.

The stages that write into a dataset folder (``p3p render``, ``p3p detect``, ``p3p track``)
hold ``DIR/.p3p.lock`` while they write: a JSON record of the host, process id, command and
start time, created exclusively. A second writer is refused with one line naming the holder; a
lock left by a process that no longer runs on this host is stale and taken over. Readers
(``p3p eval``, ``p3p view``, ``eval.Dataset``) take no lock. A process may take the lock of a
folder it already holds (nested stages).
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from contextlib import contextmanager
from pathlib import Path

LOCK_NAME = ".p3p.lock"
_held: dict[Path, int] = {}   # folders this process holds, with their nesting depth


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:    # it exists, under another user
        return True
    return True


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _describe(holder: dict | None) -> str:
    if not holder:
        return "another process (its lock file cannot be read)"
    return (f"{holder.get('command', 'a p3p command')} (pid {holder.get('pid')} on "
            f"{holder.get('host')}, since {holder.get('started')})")


@contextmanager
def folder_lock(folder, command: str, error=RuntimeError):
    """Hold ``folder``'s write lock for the ``with`` block; raises ``error`` naming the holder
    when another live process holds it."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise error(f"{folder} exists and is not a folder")
    folder.mkdir(parents=True, exist_ok=True)
    key = folder.resolve()
    if key in _held:
        _held[key] += 1
        try:
            yield
        finally:
            _held[key] -= 1
        return
    path = folder / LOCK_NAME
    me = {"host": socket.gethostname(), "pid": os.getpid(), "command": command,
          "started": time.strftime("%Y-%m-%d %H:%M:%S"), "argv": sys.argv[1:]}
    for _attempt in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = _read(path)
            stale = (holder is not None and holder.get("host") == me["host"]
                     and isinstance(holder.get("pid"), int) and not _alive(holder["pid"]))
            if stale:
                path.unlink(missing_ok=True)
                continue
            raise error(f"{folder} is being written by {_describe(holder)}; wait for it to "
                        f"finish, or remove {path} if that process is gone") from None
        with os.fdopen(fd, "w") as f:
            json.dump(me, f)
        break
    else:
        raise error(f"could not take the lock {path}; remove it if no p3p process uses {folder}")
    _held[key] = 1
    try:
        yield
    finally:
        _held.pop(key, None)
        holder = _read(path)
        if holder is not None and holder.get("pid") == me["pid"] and holder.get("host") == me["host"]:
            path.unlink(missing_ok=True)
