"""The filter's measurement compiled with numba: the cosines c(p), their Jacobian's factors and
the MAP cost, row by row, for :mod:`track.tracker.update`.

There is one source of the formulas: :func:`track.cosines.distances`, :func:`track.cosines.cosines`
and :func:`track.cosines.jacobian` are compiled here as they are written (their ``_ops`` helpers
get compiled overloads), so a row computes the same IEEE operations, in the same order, as the
numpy expressions over a batch did, and gives the same bits. The control-point constants travel
as :data:`Constants`, a named tuple of :class:`track.cylinder.CanonicalPoints`'s fields.

Compilation is lazy and cached on disk (``cache=True``, in ``track/tracker/__pycache__``); numba
keys that cache on this file alone, so on import :func:`drop_stale_cache` deletes it when any of
:data:`COMPILED_SOURCES` changed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections import namedtuple
from pathlib import Path

import numba
import numpy as np
from numba.extending import overload

from .. import _ops
from .. import cosines as _cos
from ..cylinder import CanonicalPoints

#: Source files whose functions the kernels compile in, relative to track/.
COMPILED_SOURCES = ("tracker/_kernels.py", "cosines.py", "_ops.py")


def drop_stale_cache(source_dir: Path, cache_dir: Path) -> bool:
    """Delete this module's numba cache files in ``cache_dir`` when any of COMPILED_SOURCES
    (under ``source_dir``, track/) changed since they were written. Returns whether it deleted
    anything; a folder that cannot be written is left alone (numba then compiles in memory)."""
    try:
        digest = hashlib.sha256(b"".join((source_dir / f).read_bytes()
                                         for f in COMPILED_SOURCES)).hexdigest()
        stamp = cache_dir / "_kernels.sources"
        if stamp.is_file() and stamp.read_text() == digest:
            return False
        stale = list(cache_dir.glob("_kernels.*.nb[ci]"))
        for f in stale:
            f.unlink()
        cache_dir.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
        return bool(stale)
    except OSError:
        return False


drop_stale_cache(Path(__file__).parent.parent, Path(__file__).parent / "__pycache__")

_OPTS = dict(cache=True, nogil=True, error_model="numpy")

#: :class:`track.cylinder.CanonicalPoints`'s fields as a named tuple numba can read.
Constants = namedtuple("Constants", [f.name for f in dataclasses.fields(CanonicalPoints)])


def constants(k: CanonicalPoints) -> Constants:
    """The kernels' form of the canonical constants ``k``."""
    return Constants(*(float(getattr(k, f)) for f in Constants._fields))


@overload(_ops.sqrt, jit_options=dict(error_model="numpy"))
def _sqrt(v):
    return lambda v: math.sqrt(v)


_distances = numba.njit(inline="always", error_model="numpy")(_cos.distances)
_cosines = numba.njit(inline="always", error_model="numpy")(_cos.cosines)
_jacobian = numba.njit(inline="always", error_model="numpy")(_cos.jacobian)


@numba.njit(**_OPTS)
def cosines_rows(p, k, c):
    """c(p) into c (M, 3) for canonical positions p (M, 3)."""
    for m in range(p.shape[0]):
        r1, r2, r3 = _distances(p[m, 0], p[m, 1], p[m, 2], k)
        c[m, 0], c[m, 1], c[m, 2] = _cosines(r1, r2, r3, k)


@numba.njit(**_OPTS)
def cosines_jacobian_rows(p, k, c, J, G):
    """c(p) into c (M, 3), J = dc/dr into J (M, 3, 3) (its zero diagonal left as given) and G,
    the rows g_j = (p - P_j) / r_j, into G (M, 3, 3), for canonical positions p (M, 3)."""
    for m in range(p.shape[0]):
        x, y, z = p[m, 0], p[m, 1], p[m, 2]
        r1, r2, r3 = _distances(x, y, z, k)
        c[m, 0], c[m, 1], c[m, 2] = _cosines(r1, r2, r3, k)
        a12, a13, a21, a23, a31, a32 = _jacobian(r1, r2, r3, k)
        J[m, 0, 1], J[m, 0, 2], J[m, 1, 0] = a12, a13, a21
        J[m, 1, 2], J[m, 2, 0], J[m, 2, 1] = a23, a31, a32
        G[m, 0, 0], G[m, 0, 1], G[m, 0, 2] = (x - k.x1) / r1, (y - k.y1) / r1, z / r1
        G[m, 1, 0], G[m, 1, 1], G[m, 1, 2] = (x - k.x2) / r2, (y - k.y2) / r2, z / r2
        G[m, 2, 0], G[m, 2, 1], G[m, 2, 2] = (x - k.x3) / r3, (y - k.y3) / r3, z / r3


def as_rows(p):
    """p (..., 3) as a C-contiguous float (M, 3) array."""
    return np.ascontiguousarray(p, dtype=float).reshape(-1, 3)


@numba.njit(**_OPTS)
def map_cost_rows(q, k, c_meas, W, p_prior, Pinv, f):
    """The MAP cost |c^ - c(q)|^2_W + |q - p^-|^2_Pinv into f (M,), for canonical positions q,
    measured cosines c^ and prior positions p^- (M, 3), weights W and Pinv (M, 3, 3); each
    quadratic form summed over (i, j) in row-major order, as numpy's einsum does."""
    for m in range(q.shape[0]):
        r1, r2, r3 = _distances(q[m, 0], q[m, 1], q[m, 2], k)
        c1, c2, c3 = _cosines(r1, r2, r3, k)
        e = (c_meas[m, 0] - c1, c_meas[m, 1] - c2, c_meas[m, 2] - c3)
        d = (q[m, 0] - p_prior[m, 0], q[m, 1] - p_prior[m, 1], q[m, 2] - p_prior[m, 2])
        a = 0.0
        b = 0.0
        for i in range(3):
            for j in range(3):
                a += e[i] * W[m, i, j] * e[j]
        for i in range(3):
            for j in range(3):
                b += d[i] * Pinv[m, i, j] * d[j]
        f[m] = a + b
