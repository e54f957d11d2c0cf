"""Section 5.4's six numbers under readings of the paper's open choices (Rieck, section 5.4):
one reading (:func:`reading_numbers`) or every combination of :data:`SWITCHES`
(:func:`simulate_readings`, ``p3p simulate --readings``). Rates in %, errors in R."""

from __future__ import annotations

import time

import numpy as np

from track import DangerCylinder
from track.conventions import cosines_from_bearings
from track.testing import PAPER_T, points_on_circle
from track.tracker.basic import basic_iteration
from track.tracker.paper import CLOSE, JCLIP

from ..errors import EvalError
from .binning import average_over, percent_over, within
from .config import BAND, COSTOL_LOOSE, paper_frame_constants
from .readings import (BASELINE, BOUNDS, ERRORS_OVER, FRAMES, GRUNERT_COSTOLS, GRUNERT_ERRORS_OVER,
                       GRUNERT_NEAR, HEIGHT_LIMITS, MATCH, MOVES, PAPER_NUMBERS, PREVIOUS_BANDS,
                       RATES_OVER, REFINES, STATISTICS, SWITCHES, Z_VARIANTS, Reading,
                       cosine_mismatch, reading_lock_points)
from .sampling import (canonical_to_world, check_arguments, cylinder_distance, draw_trials,
                       exact_bearings)
from .trackers import grunert_nearest


class _Sample:
    """One sampling reading's trials, and what every lock reading shares on them."""

    def __init__(self, P0, C1, G0, G1, cyl, points):
        k = cyl.canonical
        d_prev, d_cam = np.abs(cylinder_distance(P0)), np.abs(cylinder_distance(C1))
        self.near, self.far = within(d_cam, 0.0, 0.01), within(d_cam, 0.03, BAND)
        # Only trials in the two camera bins count; of those only the ones within CLOSE lock.
        self.counted = np.nonzero(self.near | self.far)[0]
        may = d_prev[self.counted] <= CLOSE
        self.may_lock = may
        j = self.counted
        C1_w, P0_w = canonical_to_world(cyl, C1[j]), canonical_to_world(cyl, P0[j])
        self.cos = cosines_from_bearings(exact_bearings(points, C1_w))
        self.C = {"canonical": C1[j], "paper": C1_w / cyl.radius}
        self.side = {"canonical": np.where(P0[j, 2] >= 0, 1.0, -1.0),
                     "paper": np.where(P0_w[:, 2] >= 0, 1.0, -1.0)}
        self.Z_prev = P0[j, 2] ** 2
        # an unlocked trial keeps basic-iteration's estimate (Appendix B, one step)
        x, y, z, *_ = basic_iteration(P0[j, 0], P0[j, 1], P0[j, 2], *self.cos.T, k, JCLIP,
                                      full=False)
        with np.errstate(invalid="ignore", over="ignore"):
            self.err_basic = np.linalg.norm(np.stack([x, y, z], axis=1) - C1[j], axis=1)
        self.bin_near = self.near[j]
        # Section 5.4's Grunert comparison: previous within 0.01, camera within 0.02.
        g = np.nonzero((np.abs(cylinder_distance(G0)) <= 0.01)
                       & (np.abs(cylinder_distance(G1)) <= 0.02))[0]
        G1_w, G0_w = canonical_to_world(cyl, G1[g]), canonical_to_world(cyl, G0[g])
        self.g_cos = cosines_from_bearings(exact_bearings(points, G1_w))
        est, _ = grunert_nearest(self.g_cos, G0[g], k)
        self.g_err = np.linalg.norm(est - G1[g], axis=1)
        self.g_near = {"previous": np.abs(cylinder_distance(G0[g])) <= CLOSE,
                       "new": np.abs(cylinder_distance(est)) <= CLOSE}
        self.g_C = {"canonical": G1[g], "paper": G1_w / cyl.radius}
        self.g_side = {"canonical": np.where(G0[g, 2] >= 0, 1.0, -1.0),
                       "paper": np.where(G0_w[:, 2] >= 0, 1.0, -1.0)}
        self.g_Z_prev = G0[g, 2] ** 2


def reading_numbers(P0, C1, G0, G1, reading: Reading, cyl=None, points=None) -> dict:
    """Section 5.4's six numbers under one reading, on given trials (canonical (n, 3) each;
    P0, C1 of section 5.3, G0, G1 of the Grunert comparison). The reading's sampling switches
    are not applied here (they chose the trials). Returns a dict with ``values`` (the six, in
    :data:`NUMBER_NAMES`' order) and ``rates_over_all`` (the two lock rates over every trial in
    the camera's bin) and ``rates_may_lock`` (over the trials within CLOSE)."""
    points = points_on_circle(PAPER_T) if points is None else points
    cyl = DangerCylinder(points) if cyl is None else cyl
    frame_k = cyl.canonical if reading.frame == "canonical" else paper_frame_constants()
    s = _Sample(P0, C1, G0, G1, cyl, points)
    lock_vals, g_vals = _lock_numbers(s, frame_k, reading.frame, reading.z,
                                      reading.refine)[reading.bounds]
    i = {n: SWITCHES[n].index(getattr(reading, n)) for n in SWITCHES}
    lock = lock_vals[:, i["errors_over"], i["statistic"]]
    g = g_vals[i["statistic"], i["grunert_near"], i["grunert_errors_over"], i["grunert_costol"]]
    rate = {over: [float(lock[a][0]), float(lock[a][2])] for a, over in enumerate(RATES_OVER)}
    return dict(values=[*map(float, lock[i["rates_over"]]), *map(float, g)],
                rates_may_lock=rate["may lock"], rates_over_all=rate["all"])


# Not track's RieckTracker or SolverTracker: the lock and Grunert with locking under the
# reading's Z', frame, refinement, bound and nearness test, variants track's trackers lack.
def _lock_numbers(s: _Sample, frame_k, frame, z, refine):
    """Per bounds level: lock rates and errors (first four numbers, over rates_over x
    errors_over x statistic) and the two Grunert numbers (over statistic x grunert switches)."""
    pts, lc = reading_lock_points(s.cos, s.side[frame], frame_k, z, refine, s.Z_prev)
    err = np.linalg.norm(pts - s.C[frame], axis=1)
    g_pts, g_lc = reading_lock_points(s.g_cos, s.g_side[frame], frame_k, z, refine, s.g_Z_prev)
    g_lock_err = np.linalg.norm(g_pts - s.g_C[frame], axis=1)
    lock_shape = (len(RATES_OVER), len(ERRORS_OVER), len(STATISTICS), 4)
    g_shape = (len(STATISTICS), len(GRUNERT_NEAR), len(GRUNERT_ERRORS_OVER), len(GRUNERT_COSTOLS),
               2)
    out = {}
    for bounds in BOUNDS:
        locked = s.may_lock & (cosine_mismatch(s.cos, lc, bounds) <= COSTOL_LOOSE)
        lock_vals = np.empty(lock_shape)
        for a, over in enumerate(RATES_OVER):
            base = s.may_lock if over == "may lock" else np.ones_like(s.may_lock)
            for b, eover in enumerate(ERRORS_OVER):
                e = err if eover == "locked" else np.where(locked, err, s.err_basic)
                sel = locked if eover == "locked" else base
                for c, stat in enumerate(STATISTICS):
                    for i, in_bin in enumerate((s.bin_near, ~s.bin_near)):
                        lock_vals[a, b, c, 2 * i] = percent_over(locked, base & in_bin)
                        lock_vals[a, b, c, 2 * i + 1] = average_over(e, sel & in_bin, stat)
        g_mis = cosine_mismatch(s.g_cos, g_lc, bounds)
        g_vals = np.empty(g_shape)
        everyone = np.ones(len(s.g_err), bool)
        for c, stat in enumerate(STATISTICS):
            plain = average_over(s.g_err, everyone, stat)
            for a, near in enumerate(GRUNERT_NEAR):
                for d, costol in enumerate(GRUNERT_COSTOLS):
                    g_locked = s.g_near[near] & (g_mis <= costol)
                    e = np.where(g_locked, g_lock_err, s.g_err)
                    for b, eover in enumerate(GRUNERT_ERRORS_OVER):
                        g_vals[c, a, b, d] = (plain, average_over(e, everyone if eover == "all"
                                                              else g_locked, stat))
        out[bounds] = (lock_vals, g_vals)
    return out


def _score(values):
    """(cells within MATCH of the paper's, sum of squared log ratios) per row of (..., 6)."""
    paper = np.asarray(PAPER_NUMBERS)
    v = np.asarray(values, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = v / paper
        hit = np.abs(ratio - 1.0) <= MATCH
        dist = np.nansum(np.where(np.isfinite(np.log(ratio)), np.log(ratio) ** 2, 1e6), axis=-1)
    return hit.sum(axis=-1), dist


def simulate_readings(trials: int = 500_000, seed: int = 0, progress: bool = True,
                      levels: dict | None = None) -> dict:
    """Section 5.4's six numbers under every reading (every combination of :data:`SWITCHES`).

    ``trials`` and ``seed`` as for :func:`simulate` (the same seed draws the same trials for the
    default sampling); ``levels``: name -> the levels to sweep of that switch (None: all of
    every switch); the others sweep all theirs.

    Returns a dict: ``switches`` (name -> levels swept), ``levels`` (int array (R, S): each
    reading's level index per switch), ``values`` ((R, 6): the numbers
    in :data:`NUMBER_NAMES`' order, rates in %, errors in R), ``hits`` ((R,): cells within MATCH
    of the paper's), ``changes`` ((R,): switches that differ from :data:`BASELINE`),
    ``distance`` ((R,): sum of squared log ratios to the paper's), ``order`` (rows from the
    closest: most hits, then fewest changes, then smallest distance), ``best`` (the closest
    row), ``default`` and ``baseline`` (the rows of ``Reading()`` and :data:`BASELINE`, None
    if not swept), ``trials``, ``seed``, ``seconds`` (the sweep's wall time).
    """
    check_arguments(trials, seed)
    from tqdm import tqdm

    chosen = {n: list(v) for n, v in SWITCHES.items()}
    for name, wanted in (levels or {}).items():
        if name not in SWITCHES:
            raise EvalError(f"unknown reading switch {name!r}; the switches are "
                            f"{', '.join(SWITCHES)}")
        wanted = list(wanted)
        bad = [w for w in wanted if w not in SWITCHES[name]]
        if bad or not wanted:
            raise EvalError(f"levels of {name} must be some of "
                            f"{', '.join(map(str, SWITCHES[name]))}; got {wanted!r}")
        chosen[name] = wanted
    pick = {n: [SWITCHES[n].index(v) for v in chosen[n]] for n in SWITCHES}

    t0 = time.perf_counter()
    points = points_on_circle(PAPER_T)
    cyl = DangerCylinder(points)
    frames = {"canonical": cyl.canonical, "paper": paper_frame_constants()}
    names = list(SWITCHES)
    sizes = [len(SWITCHES[n]) for n in names]
    values = np.full((*sizes, 6), np.nan)
    samplings = [(a, b, c) for a in pick["move"] for b in pick["heights"]
                 for c in pick["previous_band"]]
    locks = [(z, f, r) for z in pick["z"] for f in pick["frame"] for r in pick["refine"]]
    bar = tqdm(total=len(samplings) * len(locks), desc="p3p simulate --readings", unit="lock",
               disable=not progress, leave=False)
    for mi, hi, pi in samplings:
        drawn = draw_trials(seed, int(trials), Reading(move=MOVES[mi], heights=HEIGHT_LIMITS[hi],
                                                 previous_band=PREVIOUS_BANDS[pi]))
        s = _Sample(*drawn, cyl, points)
        for zi, fi, ri in locks:
            res = _lock_numbers(s, frames[FRAMES[fi]], FRAMES[fi], Z_VARIANTS[zi], REFINES[ri])
            for bi, bounds in enumerate(BOUNDS):
                lock_vals, g_vals = res[bounds]
                cell = values[zi, fi, ri, bi, mi, hi, pi]
                # axes: rates_over, errors_over, statistic, grunert_near, grunert_errors_over,
                # grunert_costol, the six numbers
                cell[..., :4] = lock_vals[:, :, :, None, None, None, :]
                cell[..., 4:] = g_vals[None, None]
            bar.update()
    bar.close()
    values = values[np.ix_(*(pick[n] for n in names))]
    kept = [len(pick[n]) for n in names]
    flat = values.reshape(-1, 6)
    local = np.stack(np.unravel_index(np.arange(len(flat)), kept), axis=1)
    hits, dist = _score(flat)
    changes = np.zeros(len(flat), int)
    for i, n in enumerate(names):
        changes += np.asarray(chosen[n], dtype=object)[local[:, i]] != getattr(BASELINE, n)
    order = np.lexsort((dist, changes, -hits))

    def row_of(reading):
        try:
            return int(np.ravel_multi_index([chosen[n].index(getattr(reading, n))
                                             for n in names], kept))
        except ValueError:
            return None

    return dict(switches=chosen, levels=local, values=flat, hits=hits, distance=dist,
                changes=changes, order=order, best=int(order[0]), default=row_of(Reading()),
                baseline=row_of(BASELINE), trials=int(trials), seed=int(seed),
                seconds=time.perf_counter() - t0)


def reading_of(sweep: dict, row: int) -> Reading:
    """The :class:`Reading` of one row of :func:`simulate_readings`."""
    return Reading(**{n: sweep["switches"][n][i] for n, i in zip(sweep["switches"],
                                                                 sweep["levels"][row])})


def readings_shown(sweep: dict, top: int = 20) -> list[int]:
    """Rows of the printed table: the default reading, the baseline, each single switch changed
    from the default, and the ``top`` closest readings (:func:`simulate_readings`' order)."""
    sizes = [len(v) for v in sweep["switches"].values()]
    rows = [r for r in (sweep["default"], sweep["baseline"]) if r is not None]
    if sweep["default"] is not None:
        base = list(np.unravel_index(sweep["default"], sizes))
        for s, size in enumerate(sizes):
            for level in range(size):
                if level != base[s]:
                    idx = list(base)
                    idx[s] = level
                    rows.append(int(np.ravel_multi_index(idx, sizes)))
    for r in sweep["order"][:top]:
        rows.append(int(r))
    return list(dict.fromkeys(rows))
