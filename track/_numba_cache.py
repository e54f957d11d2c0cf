"""Numba's disk cache of a compiled module, kept in step with every source it compiles in.

Numba keys a module's cache on that module's file alone; a kernel that compiles functions
from other files keeps a fingerprint of all of them beside its cache and drops the cache when
it changes.
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def drop_stale_cache(module: str, sources, source_dir: Path, cache_dir: Path) -> bool:
    """Delete ``module``'s numba cache files (``<module>.*.nbi``/``.nbc``) in ``cache_dir`` when
    any of ``sources`` (paths under ``source_dir``) changed since they were written. Returns
    whether it deleted anything; a folder that cannot be written is left alone (numba then
    compiles in memory)."""
    try:
        digest = hashlib.sha256(b"".join((source_dir / f).read_bytes()
                                         for f in sources)).hexdigest()
        stamp = cache_dir / f"{module}.sources"
        if stamp.is_file() and stamp.read_text() == digest:
            return False
        stale = list(cache_dir.glob(f"{module}.*.nb[ci]"))
        for f in stale:
            f.unlink()
        cache_dir.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
        return bool(stale)
    except OSError:
        return False
