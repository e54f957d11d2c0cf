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
    (section 5.2), within ``gate`` of the best prediction pb."""
    side = np.where(pb[i, 2] >= 0, 1.0, -1.0)
    c1, c2, c3 = c_meas[i, 0], c_meas[i, 1], c_meas[i, 2]
    (lx, ly, lz), *_ = lock_onto_cylinder(c1, c2, c3, k, side, refine_steps=2)
    plus, minus, _ = exit_points(lx, ly, lz, c1, c2, c3, k)
    plus = polish(plus, c1, c2, c3, k, steps=1, max_step=0.25)
    minus = polish(minus, c1, c2, c3, k, steps=1, max_step=0.25)
    for pt in ((lx, ly, lz), plus, minus):
        P = np.stack(pt, axis=-1)
        ok = np.all(np.isfinite(P), axis=1) & (np.linalg.norm(P - pb[i], axis=1) <= gate)
        yield i[ok], P[ok]


def nearest_parent(tr, p, mean_p, cov_p, active):
    """Index of the active hypothesis of track tr whose prediction is nearest p (Mahalanobis)."""
    if tr.size == 0:
        return np.zeros(0, np.int64)
    m = mean_p[tr, :, :3]                                   # (K, H, 3)
    Pinv = np.linalg.inv(cov_p[tr][:, :, :3, :3])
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
    order = np.lexsort((-logw, tr))  # by track, most likely first
    tr, par, mean, cov, logw, f = tr[order], par[order], mean[order], cov[order], \
        logw[order], f[order]
    prior_m, prior_P = prior_m[order], prior_P[order]
    bounds = np.searchsorted(tr, np.arange(n + 1))
    log_prune = math.log(cfg.prune)
    for t in range(n):
        a, b = bounds[t], bounds[t + 1]
        if a == b:
            continue
        kept = []
        for j in range(a, b):
            if logw[j] < logw[a] + log_prune:
                break
            merged = False
            for slot, i in enumerate(kept):
                # position and velocity: where two branches meet (a crossing and its
                # mirror touching on the cylinder) they move apart again, and stay two
                d = mean[j] - mean[i]
                Psum = cov[i] + cov[j]
                if d @ np.linalg.solve(Psum, d) < cfg.merge ** 2:
                    if par[j] != par[i]:  # two branches met: one hypothesis, both weights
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
