"""The filter's hypotheses: where new ones start (Rieck's lock point and exit candidates,
section 5.2 and Appendix C; the algebraic solutions), which existing one each comes from, and
which survive a frame (merged, pruned, at most H per track).

Positions are canonical (units of R); per track n of N, H hypothesis slots.
"""

from __future__ import annotations

import math

import numpy as np

from ..solvers import solve_p3p
from .exit import exit_points, polish
from .lock import lock_onto_cylinder
from .update import inv3


def candidates(branches, k, cylinder, points_world, bearings, logw, surprised, mean_p, active,
               c_meas, in_plane):
    """Yield (track index (K,), canonical start positions (K, 3)) of candidate branches: near
    the cylinder the geometry's (:func:`geometry_candidates`), and near the cylinder or where
    the filter was surprised the algebraic solutions of the frame's ``bearings`` (N, 3, 3).
    ``logw`` (N, H) and ``surprised`` (N,) are the filter's state before the frame."""
    cfg = branches
    best = np.argmax(logw, axis=1)
    n = len(best)
    pb = mean_p[np.arange(n), best, :3]
    d = np.abs(np.hypot(mean_p[..., 0], mean_p[..., 1]) - 1.0)
    near = np.any(active & (d <= cfg.band), axis=1) & ~in_plane
    i = np.nonzero(near)[0]
    if i.size:
        with np.errstate(all="ignore"):  # far exit candidates overflow; they are gated out
            found = list(geometry_candidates(i, pb, c_meas, k, cfg.gate))
        yield from found
    alg = (near | surprised) & ~in_plane
    i = np.nonzero(alg)[0]
    if i.size:
        sol = solve_p3p(bearings[i], points_world, method="gao-chen")
        Cc = cylinder.to_canonical(sol.C_world)  # (K, 4, 3)
        dist = np.linalg.norm(Cc[:, :, None, :] - mean_p[i][:, None, :, :3], axis=-1)
        dist = np.where(active[i][:, None, :], dist, np.inf).min(axis=-1)  # (K, 4)
        keep = sol.valid & np.all(np.isfinite(Cc), axis=-1)
        keep &= (dist <= cfg.gate) | surprised[i][:, None]
        ti, si = np.nonzero(keep)
        if ti.size:
            yield i[ti], Cc[ti, si]


def geometry_candidates(i, pb, c_meas, k, gate):
    """Rieck's lock point (Appendix C) and the two exit-cylinder candidates around it
    (section 5.2), within ``gate`` of the best prediction pb.

    For one track the geometry's kernels run on Python floats (their scalar path, without
    numpy's overhead); where a float overflows or divides by zero, as far exit candidates do,
    the frame takes the array path, whose inf and NaN the gate drops."""
    side = np.where(pb[i, 2] >= 0, 1.0, -1.0)
    c1, c2, c3 = c_meas[i, 0], c_meas[i, 1], c_meas[i, 2]
    points = None
    if len(i) == 1:
        try:
            points = [np.array([pt], dtype=float) for pt in _geometry_points(
                float(c1[0]), float(c2[0]), float(c3[0]), k, float(side[0]))]
        except (OverflowError, ZeroDivisionError, ValueError):
            pass
    if points is None:
        points = [np.stack(pt, axis=-1) for pt in _geometry_points(c1, c2, c3, k, side)]
    for P in points:
        ok = np.all(np.isfinite(P), axis=1) & (np.linalg.norm(P - pb[i], axis=1) <= gate)
        yield i[ok], P[ok]


def _geometry_points(c1, c2, c3, k, side):
    """The lock point and the two polished exit candidates, (x, y, z) each, from the cosines
    (floats, or (N,) arrays)."""
    lock, *_ = lock_onto_cylinder(c1, c2, c3, k, side, refine_steps=2)
    plus, minus, _ = exit_points(*lock, c1, c2, c3, k)
    plus = polish(plus, c1, c2, c3, k, steps=1, max_step=0.25)
    minus = polish(minus, c1, c2, c3, k, steps=1, max_step=0.25)
    return lock, plus, minus


def nearest_parent(tr, p, mean_p, cov_p, active):
    """Index of the active hypothesis of track tr whose prediction is nearest p (Mahalanobis)."""
    if tr.size == 0:
        return np.zeros(0, np.int64)
    m = mean_p[tr, :, :3]                                   # (K, H, 3)
    Pinv = inv3(cov_p[tr][:, :, :3, :3])
    d = p[:, None, :] - m
    md = np.einsum("khi,khij,khj->kh", d, Pinv, d)
    md = np.where(active[tr], md, np.inf)
    return np.argmin(md, axis=1)


def select_hypotheses(branches, tr, par, mean, cov, logw, f, prior_m, prior_P, n, H):
    """Per track: merge hypotheses that met, keep the H most likely, normalise weights.

    Each kept hypothesis also keeps the prior it was updated from (for the smoother)."""
    cfg = branches
    out_m = np.zeros((n, H, 6))
    out_P = np.zeros((n, H, 6, 6))
    out_pm = np.zeros((n, H, 6))
    out_pP = np.zeros((n, H, 6, 6))
    out_w = np.full((n, H), -np.inf)
    out_par = np.full((n, H), -1)
    surprised = np.zeros(n, bool)
    if len(tr) == 1:  # one row in all (one track far from the cylinder): kept, weight 1
        t = tr[0]
        out_m[t, 0], out_P[t, 0], out_pm[t, 0], out_pP[t, 0] = mean[0], cov[0], prior_m[0], \
            prior_P[0]
        out_w[t, 0], out_par[t, 0], surprised[t] = logw[0], par[0], f[0] > cfg.surprise
        out_w[t] -= logw[0] if np.isfinite(logw[0]) else -np.inf
        return dict(mean=out_m, cov=out_P, logw=out_w, parent=out_par, surprised=surprised,
                    prior_m=out_pm, prior_P=out_pP)
    order = np.lexsort((-logw, tr))  # by track, most likely first
    tr, par, mean, cov, logw, f = tr[order], par[order], mean[order], cov[order], \
        logw[order], f[order]
    prior_m, prior_P = prior_m[order], prior_P[order]
    bounds = np.searchsorted(tr, np.arange(n + 1))
    log_prune = math.log(cfg.prune)
    count = np.diff(bounds)
    # One row: kept as it is, weight 1 (log 0).
    one = np.nonzero(count == 1)[0]
    a = bounds[one]
    out_m[one, 0], out_P[one, 0] = mean[a], cov[a]
    out_pm[one, 0], out_pP[one, 0] = prior_m[a], prior_P[a]
    out_w[one, 0] = logw[a]
    out_w[one] -= np.where(np.isfinite(logw[a]), logw[a], -np.inf)[:, None]
    out_par[one, 0] = par[a]
    surprised[one] = f[a] > cfg.surprise
    # More rows: the Mahalanobis distance of every pair of rows of a track that the merge test
    # may compare (both above the pruning threshold), in one batched solve.
    many = np.nonzero(count > 1)[0]
    if many.size == 0:
        return dict(mean=out_m, cov=out_P, logw=out_w, parent=out_par, surprised=surprised,
                    prior_m=out_pm, prior_P=out_pP)
    live = ~(logw < logw[bounds[tr]] + log_prune)
    ii, jj = np.triu_indices(int(count.max()), 1)
    pi, pj = bounds[many][:, None] + ii, bounds[many][:, None] + jj
    ok = jj < count[many][:, None]
    pi, pj = pi[ok], pj[ok]
    ok = live[pi] & live[pj]
    pi, pj = pi[ok], pj[ok]
    d = mean[pj] - mean[pi]
    try:
        md = (d[:, None, :] @ np.linalg.solve(cov[pi] + cov[pj], d[..., None]))[:, 0, 0]
        close = dict(zip(zip(pi.tolist(), pj.tolist()), (md < cfg.merge ** 2).tolist()))
    except np.linalg.LinAlgError:  # a singular pair: test only the pairs the loop reaches
        close = _LazyMergeTest(mean, cov, cfg.merge ** 2)
    logw_l, par_l = logw.tolist(), par.tolist()
    for t in many.tolist():
        a, b = bounds[t], bounds[t + 1]
        kept = []
        for j in range(a, b):
            if logw_l[j] < logw_l[a] + log_prune:
                break
            merged = False
            for slot, i in enumerate(kept):
                # position and velocity: where two branches meet (a crossing and its
                # mirror touching on the cylinder) they move apart again, and stay two
                if close[i, j]:
                    if par_l[j] != par_l[i]:  # two branches met: one hypothesis, both weights
                        out_w[t, slot] = np.logaddexp(out_w[t, slot], logw[j])
                    merged = True
                    break
            if merged:
                continue
            if len(kept) == H:
                continue
            out_m[t, len(kept)], out_P[t, len(kept)] = mean[j], cov[j]
            out_pm[t, len(kept)], out_pP[t, len(kept)] = prior_m[j], prior_P[j]
            out_w[t, len(kept)], out_par[t, len(kept)] = logw[j], par[j]
            kept.append(j)
        out_w[t] -= np.logaddexp.reduce(out_w[t][np.isfinite(out_w[t])])
        surprised[t] = f[a] > cfg.surprise
    return dict(mean=out_m, cov=out_P, logw=out_w, parent=out_par, surprised=surprised,
                prior_m=out_pm, prior_P=out_pP)


class _LazyMergeTest:
    """close[i, j]: rows i and j closer than the merge threshold, solved when asked."""

    def __init__(self, mean, cov, threshold):
        self.mean, self.cov, self.threshold = mean, cov, threshold

    def __getitem__(self, ij):
        i, j = ij
        d = self.mean[j] - self.mean[i]
        return bool(d @ np.linalg.solve(self.cov[i] + self.cov[j], d) < self.threshold)
