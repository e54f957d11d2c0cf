"""One writer per dataset folder: a lock file naming its holder.

The stages that write into a dataset folder (``p3p render``, ``p3p detect``, ``p3p track``)
hold ``DIR/.p3p.lock`` while they write: a JSON record of the host, process id, command and
start time. It appears complete or not at all: the record is written to a temporary file that is
then hard-linked to the lock's name, which fails when a lock is there, so a process killed at
any point leaves either no lock or a whole one naming it (and at most its temporary, which the
next writer removes). A second writer is refused with one line naming the holder; a lock left by
a process that no longer runs on this host (gone, or a zombie) is stale and taken over. Readers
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
    try:  # a killed process nobody has reaped yet still answers kill(0): not alive on Linux
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat[stat.rindex(")") + 2] not in "ZX"
    except (OSError, ValueError, IndexError):
        return True


def _tmp_name(host: str, pid: int) -> str:
    return f"{LOCK_NAME}.tmp-{host}-{pid}"


def _publish(path: Path, me: dict) -> bool:
    """Create ``path`` holding ``me``, whole or not at all; False when a lock is there."""
    data = json.dumps(me).encode()
    tmp = path.with_name(_tmp_name(me["host"], me["pid"]))
    try:
        with open(tmp, "wb") as f:
            f.write(data)
        try:
            os.link(tmp, path)
            return True
        except FileExistsError:
            return False
        except OSError:  # a filesystem without hard links: create exclusively, one write
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                return False
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            return True
    finally:
        tmp.unlink(missing_ok=True)


def _remove_stale_temporaries(folder: Path, host: str) -> None:
    """Lock temporaries left by processes of this host that were killed while taking a lock."""
    prefix = _tmp_name(host, 0)[:-1]
    for p in folder.glob(f"{LOCK_NAME}.tmp-*"):
        pid = p.name[len(prefix):]
        if p.name.startswith(prefix) and pid.isdigit() and not _alive(int(pid)):
            p.unlink(missing_ok=True)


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
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise error(f"cannot create the folder {folder} ({exc.strerror or exc}); give a folder "
                    "this user can write (created when missing)") from None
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
    try:
        for _attempt in range(3):
            if _publish(path, me):
                break
            holder = _read(path)
            stale = (holder is not None and holder.get("host") == me["host"]
                     and isinstance(holder.get("pid"), int) and not _alive(holder["pid"]))
            if stale:
                path.unlink(missing_ok=True)
                continue
            raise error(f"{folder} is being written by {_describe(holder)}; wait for it to "
                        f"finish, or remove {path} if that process is gone")
        else:
            raise error(f"could not take the lock {path}; remove it if no p3p process uses "
                        f"{folder}")
        _remove_stale_temporaries(folder, me["host"])
    except OSError as exc:
        raise error(f"cannot write the lock file {path} ({exc.strerror or exc}); give a folder "
                    "this user can write") from None
    _held[key] = 1
    try:
        yield
    finally:
        _held.pop(key, None)
        holder = _read(path)
        if holder is not None and holder.get("pid") == me["pid"] and holder.get("host") == me["host"]:
            path.unlink(missing_ok=True)
