"""The back end all algebraic solvers share: candidate distances -> refined, accepted,
deduplicated poses, padded to four (:func:`finish`).
"""

from __future__ import annotations

import numpy as np

from .problem import Problem, law_of_cosines_residual
from .refine import near_singular, polish_distances, precise_parameters, refine_distances
from .solutions import _FIELDS, MAX_SOLUTIONS, BatchSolutions, bearing_errors, \
    poses_from_distances
from .tolerances import TOLERANCES as TOL


def _copies(di, dj, pi, pj):
    """Candidates (M, 3) di (the better one) and dj with ``precise`` flags pi, pj (M,): (same,
    near), both (M,) bool. ``same``: dj repeats di, their distances agree within TOL.dedup, or
    within TOL.precise_dedup of the distances where both are polished roots
    (:func:`polish_distances`). ``near``: within TOL.dedup but not the same, two distinct
    roots of a nearly repeated root (the pose moves much more than the distances there: 1e-8
    apart in distances can be 1e-6 apart in pose)."""
    diff = np.abs(di - dj).max(-1)
    close = diff <= TOL.dedup
    polished = close & pi & pj
    if not polished.any():  # the common case: no polished pair to look at more closely
        return close, polished
    size = np.maximum(np.abs(di).max(-1), np.abs(dj).max(-1))
    same = close & (~polished | (diff <= TOL.precise_dedup * size))
    return same, close & ~same


def _closest_pair(dist, precise, live):
    """(a, b): the pair of columns in ``live`` (in order of error) of dist (k, 3) to merge, the
    first closest pair (max norm of the distances) in that order, a before b; while some of
    them are not polished roots (``precise`` (k,)), only pairs with such a one count."""
    stalled = not all(precise[a] for a in live)
    best, pair = np.inf, None
    for ii, a in enumerate(live):
        for b in live[ii + 1:]:
            if stalled and precise[a] and precise[b]:
                continue
            d = np.abs(dist[a] - dist[b]).max()
            if d < best or pair is None:
                best, pair = d, (a, b)
    return pair


def finish(dist, ok, prob: Problem, bearings, points, refine: bool = True,
           extra=None, polish: bool = False) -> BatchSolutions:
    """Shared back end: candidate distances (N, k, 3) in normalised units with mask (N, k) ->
    refinement (with the polish of :func:`polish_distances` next to a repeated root), reality
    conditions (2), poses, acceptance, deduplication (:func:`_copies`; more than four left are
    merged pairwise, :func:`_closest_pair`), padding to 4.

    ``extra = (rows, dist_e, ok_e)`` adds candidates (len(rows), k_e, 3) for a few rows only
    (degenerate components, ill-conditioned roots): those rows are finished again with all
    their candidates, so the common rows pay nothing for the rare ones. ``polish`` (with
    ``refine``): the polish of :func:`polish_distances` next to a repeated root (Gao & Chen;
    Grunert, the paper's baseline, keeps the refinement alone).
    """
    if extra is not None and len(extra[0]):
        rows, de, oe = extra
        out = finish(dist, ok, prob, bearings, points, refine, polish=polish)
        sub = Problem(*(getattr(prob, f)[rows] for f in
                        ("p", "q", "r", "a2", "b2", "c2", "scale")))
        more = finish(np.concatenate([dist[rows], de], axis=1),
                      np.concatenate([ok[rows], oe], axis=1), sub, bearings[rows],
                      points[rows], refine, polish=polish)
        for f in _FIELDS:
            getattr(out, f)[rows] = getattr(more, f)
        return out
    dist = np.where(ok[..., None], dist, np.nan)
    if dist.shape[1] > MAX_SOLUTIONS:
        # many candidates (the rare rows of the safeguards): drop the hopeless ones first and
        # keep only as many columns as the fullest row needs
        with np.errstate(invalid="ignore"):
            F = np.abs(law_of_cosines_residual(dist, prob)).max(-1)
            ok = ok & (F < TOL.prefilter * np.einsum("nki,nki->nk", dist, dist))
        order = np.argsort(~ok, axis=1, kind="stable")[:, :max(int(ok.sum(1).max()), 1)]
        dist = np.take_along_axis(dist, order[..., None], 1)
        ok = np.take_along_axis(ok, order, 1)
    precise = np.zeros_like(ok)  # polished to a root of the inputs as given
    if refine:
        with np.errstate(invalid="ignore"):
            dist = refine_distances(dist, prob)
            # Near a repeated root Newton converges only linearly: give the candidates that are
            # close but not yet there (a few per hundred problems) many more steps.
            F = np.abs(law_of_cosines_residual(dist, prob)).max(-1)
            slow = ok & (F > TOL.slow_lo) & (F < TOL.slow_hi)
            if np.any(slow):
                n_, k_ = np.nonzero(slow)
                sub = Problem(*(getattr(prob, f)[n_] for f in
                                ("p", "q", "r", "a2", "b2", "c2", "scale")))
                dist[n_, k_] = refine_distances(dist[n_, k_][:, None], sub, TOL.slow_steps)[:, 0]
                F[n_, k_] = np.abs(law_of_cosines_residual(dist[n_, k_][:, None],
                                                           sub)).max(-1)[:, 0]
            # Next to a repeated root the rounded parameters decide where Newton ends: polish
            # against the inputs themselves (about one random problem in 250).
            near = ok & (F < TOL.slow_hi)
            near = near & near_singular(dist, prob) if polish else near & False
            if np.any(near):
                n_, k_ = np.nonzero(near)
                prm = precise_parameters(bearings[n_], points[n_], prob.scale[n_])
                dist[n_, k_], precise[n_, k_] = polish_distances(dist[n_, k_], prm)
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
    dist, ok, err, R, C, precise = (take(a) for a in (dist, ok, err, R, C, precise))
    # rejected candidates sort last (error inf): only the accepted columns need comparing
    k = max(int(ok.sum(axis=1).max(initial=0)), 1)
    dist, ok, err, R, C = dist[:, :k], ok[:, :k], err[:, :k], R[:, :k], C[:, :k]
    precise = precise[:, :k]
    dup = np.zeros_like(ok)
    double = np.zeros_like(ok)
    for j in range(1, k):
        if k <= MAX_SOLUTIONS:  # few columns: compare whole columns
            for i in range(j):
                same, near = _copies(dist[:, i], dist[:, j], precise[:, i], precise[:, j])
                both = ok[:, i] & ok[:, j] & ~dup[:, i]
                same, near = same & both, near & both
                dup[:, j] |= same
                double[:, i] |= same | near
                double[:, j] |= near
            continue
        rows = np.nonzero(ok[:, j])[0]  # compare only the rows with a candidate in column j
        for i in range(j):
            rr = rows[ok[rows, i] & ~dup[rows, i]]
            rr = rr[np.abs(dist[rr, i] - dist[rr, j]).max(-1) <= TOL.dedup]
            if not len(rr):
                continue
            same, near = _copies(dist[rr, i], dist[rr, j], precise[rr, i], precise[rr, j])
            dup[rr[same], j] = True
            double[rr[same | near], i] = True
            double[rr[near], j] = True
    ok = ok & ~dup
    # More than MAX_SOLUTIONS left: some are copies of one another (P3P has at most four
    # solutions) known too poorly to be merged above. Next to a repeated root, a candidate whose
    # polish stalled (on a complex pair that round-off made of the repeated root, or between
    # two roots 1e-7 .. 1e-3 apart) is known to about the square root of the working precision,
    # or is no root at all; the polished ones are roots of the inputs as given, four at most.
    # So rather than dropping the worst-ranked, which may be a solution of its own, merge the
    # closest pair with a stalled candidate in it until four remain (the closest pair of
    # polished roots if only those are left), keeping the polished root of the two if one is
    # (bearing errors at round-off, 1e-16, do not rank candidates), else the one with the
    # smaller bearing error, and flag it double_root.
    for n_ in np.nonzero(ok.sum(axis=1) > MAX_SOLUTIONS)[0]:
        live = list(np.nonzero(ok[n_])[0])  # columns in order of error
        while len(live) > MAX_SOLUTIONS:
            a, b = _closest_pair(dist[n_], precise[n_], live)
            if precise[n_, b] and not precise[n_, a]:
                a, b = b, a
            ok[n_, b] = False
            double[n_, a] = True
            live.remove(b)
    # compact valid ones to the front, keep at most 4
    order = np.argsort(~ok, axis=1, kind="stable")[:, :MAX_SOLUTIONS]
    if order.shape[1] < MAX_SOLUTIONS:
        pad = MAX_SOLUTIONS - order.shape[1]
        order = np.concatenate([order, np.repeat(order[:, :1], pad, axis=1)], axis=1)
        extra = np.zeros((len(ok), pad), bool)
    else:
        extra = None
    take = lambda a: np.take_along_axis(a, order.reshape(order.shape + (1,) * (a.ndim - 2)), 1)
    dist, ok, err, R, C, double = (take(a) for a in (dist, ok, err, R, C, double))
    if extra is not None:
        ok[:, -extra.shape[1]:] = False
    nan = np.where(ok, 0.0, np.nan)
    return BatchSolutions(R + nan[..., None, None], C + nan[..., None],
                          dist * prob.scale[:, None, None] + nan[..., None], ok, double & ok,
                          np.where(ok, err, np.nan))
