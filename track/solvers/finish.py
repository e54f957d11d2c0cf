"""Grunert's back end in numpy: refined candidate distances -> accepted, deduplicated poses,
padded to four (:func:`finish`). The candidates and their refinement are compiled
(:mod:`track.solvers.grunert`); the compiled Gao & Chen has its own back end
(:mod:`track.solvers._kernel_finish`), which adds the polish next to a repeated root and the merge
of more than four candidates.
"""

from __future__ import annotations

import numpy as np

from . import solutions as _sol
from .problem import Problem
from .solutions import BatchSolutions, bearing_errors, poses_from_distances
from .tolerances import TOLERANCES as TOL


def finish(dist, ok, prob: Problem, bearings, points) -> BatchSolutions:
    """Candidate distances (N, k, 3), k <= 4, in normalised units with mask (N, k) -> reality
    conditions (2), poses, acceptance (bearing error <= ``accept`` rad), deduplication
    (distances within ``dedup``: the survivor is flagged ``double_root``), padding to
    MAX_SOLUTIONS (read at each call)."""
    ok = ok & np.all(np.isfinite(dist), -1) & np.all(dist > 0, -1)  # reality conditions (2)
    dist = np.where(ok[..., None], dist, 1.0)
    world = dist * prob.scale[:, None, None]
    R, C = poses_from_distances(world, bearings, points)
    err = bearing_errors(R, C, bearings, points)
    ok = ok & np.isfinite(err) & (err <= TOL.accept)
    err = np.where(ok, err, np.inf)
    # deduplicate: sort candidates by error, drop one that repeats a better one
    order = np.argsort(err, axis=1, kind="stable")
    take = lambda a: np.take_along_axis(a, order.reshape(order.shape + (1,) * (a.ndim - 2)), 1)
    dist, ok, err, R, C = (take(a) for a in (dist, ok, err, R, C))
    # rejected candidates sort last (error inf): only the accepted columns need comparing
    k = max(int(ok.sum(axis=1).max(initial=0)), 1)
    dist, ok, err, R, C = dist[:, :k], ok[:, :k], err[:, :k], R[:, :k], C[:, :k]
    dup = np.zeros_like(ok)
    double = np.zeros_like(ok)
    for j in range(1, k):
        for i in range(j):
            same = (np.abs(dist[:, i] - dist[:, j]).max(-1) <= TOL.dedup) & ok[:, i] & \
                ok[:, j] & ~dup[:, i]
            dup[:, j] |= same
            double[:, i] |= same
    ok = ok & ~dup
    # compact valid ones to the front, keep at most 4
    order = np.argsort(~ok, axis=1, kind="stable")[:, :_sol.MAX_SOLUTIONS]
    pad = _sol.MAX_SOLUTIONS - order.shape[1]
    order = np.concatenate([order, np.repeat(order[:, :1], pad, axis=1)], axis=1)
    dist, ok, err, R, C, double = (take(a) for a in (dist, ok, err, R, C, double))
    if pad:
        ok[:, -pad:] = False
    nan = np.where(ok, 0.0, np.nan)
    return BatchSolutions(R + nan[..., None, None], C + nan[..., None],
                          dist * prob.scale[:, None, None] + nan[..., None], ok, double & ok,
                          np.where(ok, err, np.nan))
