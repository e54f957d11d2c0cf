"""Run one ``p3p`` command with its file operations logged and, optionally, SIGKILL at one of them.

    python killer.py ROOT LOG [N:WHEN] -- p3p arguments...

Every file operation on a path under ``ROOT`` is an event, numbered from 0 in the order it
happens, and appended to ``LOG`` as ``<n> <kind> <monotonic seconds> <path relative to ROOT>``:

    open     a file opened for writing (``open``, ``io.open``, ``Path.write_*``)
    write    one ``write`` call on such a file (or on an ``os.fdopen`` of a created file)
    create   ``os.open`` with ``O_CREAT`` (the lock file)
    link     ``os.link`` (a file published under its final name)
    replace  ``os.replace`` (an atomic write's rename)
    unlink   ``os.unlink`` (a temporary or the lock removed)

With ``N:WHEN`` the process kills itself with SIGKILL at event ``N``: ``before`` the operation,
``after`` it, or (a ``write``) ``mid``: half of the data written and flushed to the kernel.
Nothing runs after the signal: no ``finally``, no ``atexit``, no buffered output. This is what
the crash tests run as a subprocess; it is not part of the project.
"""

from __future__ import annotations

import builtins
import io
import os
import signal
import sys
import time

MODES = {"open": ("before", "after"), "write": ("before", "mid", "after"),
         "create": ("before", "after"), "link": ("before", "after"),
         "replace": ("before", "after"), "unlink": ("before", "after")}


def main(argv: list[str]) -> int:
    sep = argv.index("--")
    opts, p3p_args = argv[:sep], argv[sep + 1:]
    root = os.path.realpath(opts[0])
    log_path = opts[1]
    kill_n, kill_when = (None, None)
    if len(opts) > 2:
        n, kill_when = opts[2].split(":")
        kill_n = int(n)

    _open, _io_open, _os_open = builtins.open, io.open, os.open
    _replace, _link, _unlink, _fdopen = os.replace, os.link, os.unlink, os.fdopen
    log = _open(log_path, "a", buffering=1)
    state = {"n": 0}
    created_fds: dict[int, str] = {}

    def rel(path) -> str | None:
        try:
            p = os.path.realpath(os.fsdecode(path))
        except (TypeError, ValueError):
            return None
        if p == root or p.startswith(root + os.sep):
            return os.path.relpath(p, root)
        return None

    def die() -> None:
        os.kill(os.getpid(), signal.SIGKILL)

    def attempt(when, op, *args, **kw):
        """``op(*args, **kw)``, then SIGKILL when ``when`` is "after", also when it raised
        (an unlink of a file that is not there)."""
        try:
            return op(*args, **kw)
        finally:
            if when == "after":
                die()

    def event(kind: str, path: str) -> str | None:
        n = state["n"]
        state["n"] += 1
        log.write(f"{n} {kind} {time.monotonic():.6f} {path}\n")
        if n != kill_n:
            return None
        return kill_when if kill_when in MODES[kind] else "before"

    class Writer:
        """A file opened for writing under ROOT: each write is an event."""

        def __init__(self, f, path):
            self._f, self._path = f, path

        def write(self, data):
            when = event("write", self._path)
            if when == "before":
                die()
            if when == "mid":
                self._f.write(data[: len(data) // 2])
                self._f.flush()
                die()
            out = self._f.write(data)
            if when == "after":
                self._f.flush()
                die()
            return out

        def __enter__(self):
            self._f.__enter__()
            return self

        def __exit__(self, *exc):
            return self._f.__exit__(*exc)

        def __iter__(self):
            return iter(self._f)

        def __getattr__(self, name):
            return getattr(self._f, name)

    def writing(mode) -> bool:
        return isinstance(mode, str) and any(c in mode for c in "wax+")

    def make_open(original):
        def hooked(file, mode="r", *args, **kw):
            path = rel(file) if isinstance(file, (str, bytes, os.PathLike)) else None
            if path is None or not writing(mode):
                return original(file, mode, *args, **kw)
            when = event("open", path)
            if when == "before":
                die()
            return Writer(attempt(when, original, file, mode, *args, **kw), path)
        return hooked

    def os_open(path, flags, *args, **kw):
        p = rel(path)
        if p is None or not flags & os.O_CREAT:
            return _os_open(path, flags, *args, **kw)
        when = event("create", p)
        if when == "before":
            die()
        try:
            fd = _os_open(path, flags, *args, **kw)
        finally:
            if when == "after":
                die()
        created_fds[fd] = p
        return fd

    def fdopen(fd, mode="r", *args, **kw):
        f = _fdopen(fd, mode, *args, **kw)
        path = created_fds.pop(fd, None)
        return Writer(f, path) if path is not None and writing(mode) else f

    def two_paths(kind, original):
        def hooked(src, dst, *args, **kw):
            p = rel(dst)
            if p is None:
                return original(src, dst, *args, **kw)
            when = event(kind, p)
            if when == "before":
                die()
            return attempt(when, original, src, dst, *args, **kw)
        return hooked

    def unlink(path, *args, **kw):
        p = rel(path)
        if p is None:
            return _unlink(path, *args, **kw)
        when = event("unlink", p)
        if when == "before":
            die()
        return attempt(when, _unlink, path, *args, **kw)

    builtins.open = io.open = make_open(_open)
    os.open, os.fdopen, os.unlink = os_open, fdopen, unlink
    os.replace, os.link = two_paths("replace", _replace), two_paths("link", _link)

    from eval.cli import main as p3p_main

    return p3p_main(p3p_args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
