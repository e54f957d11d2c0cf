"""Atomic file writes: a temporary file in the same folder, then ``os.replace``.

A reader (or a resumed render) never sees a half-written file: either the old one, or none, or
the complete new one. Temporary names start with ``.`` and contain ``.tmp-``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

TMP_MARK = ".tmp-"


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, fsync: bool = False) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path, text: str, *, fsync: bool = True) -> None:
    atomic_write_bytes(path, text.encode("utf-8"), fsync=fsync)


def atomic_write_json(path, obj, *, indent: int | None = 2) -> None:
    atomic_write_text(path, json.dumps(obj, indent=indent) + "\n")


def remove_stale_temporaries(folder: str | os.PathLike) -> int:
    """Delete temporary files an interrupted run left in ``folder``; returns how many."""
    n = 0
    folder = Path(folder)
    if folder.is_dir():
        for p in folder.iterdir():
            if p.name.startswith(".") and TMP_MARK in p.name:
                p.unlink(missing_ok=True)
                n += 1
    return n
