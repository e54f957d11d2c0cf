"""The study of Rieck's sections 5.3 and 5.4 (``p3p simulate``): track's trackers over sampled
trials, binned into Figures 5-9 and the table beside the paper's numbers. Canonical frame of
:class:`track.cylinder.DangerCylinder`, distances and errors in R."""

from __future__ import annotations

import math
import os
import time

import numpy as np

from track import DangerCylinder
from track.conventions import cosines_from_bearings
from track.testing import PAPER_T, points_on_circle
from track.tracker.paper import CLOSE, COSTOL, JCLIP

from ..errors import EvalError
from .binning import binned_mean, mean_over, percent_over, within
from .config import (AWAY, AWAY_EDGES, BAND, CAMERA_EDGES, COSTOL_LOOSE, COSTOL_SWEEP,
                     GRUNERT_MOVE, HEIGHTS, MOVE, PAPER_GRUNERT_ERROR, PAPER_GRUNERT_LOCK_ERROR,
                     PAPER_LOOSE_ERROR_FAR, PAPER_LOOSE_ERROR_NEAR, PAPER_LOOSE_LOCK_FAR_PCT,
                     PAPER_LOOSE_LOCK_NEAR_PCT, PREVIOUS_EDGES, default_config, paper_config,
                     paper_frame_constants)
from .readings import Reading
from .sampling import (canonical_to_world, check_arguments, cylinder_distance, exact_bearings,
                       generators, sample_near, sample_trials)
from .sweep import reading_numbers
from .tables import write_outputs, write_series
from .trackers import (grunert_nearest, grunert_tracker, grunert_with_lock, lock_points,
                       two_iterations)


STAGES = ("sampling", "paper algorithm, two iterations", "lock decisions for other COSTOL",
          "default tracker, two iterations", "Grunert with and without locking",
          "section 5.4 under the reading")


def simulate(trials: int = 500_000, seed: int = 0, out_dir=None, progress: bool = True,
             reading: Reading | None = None) -> dict:
    """Run the paper's simulations and compare with its reported numbers.

    Parameters
    ----------
    trials : trials of section 5.3 (the paper: 500,000); the Grunert comparison draws as many.
    seed : seed of all random draws (the same seed gives the same numbers).
    out_dir : where to write ``simulate.json``, the PNG figures and their CSV series (None:
        nothing written).
    progress : show a progress bar over the stages.
    reading : the reading of the paper's open choices for section 5.4's six numbers
        (:class:`Reading`; None: ``Reading()``). Its sampling switches apply to the whole run;
        the figures keep the tracker's own lock (Appendix A as :func:`paper_config` runs it).

    Returns
    -------
    dict with ``rows`` (``{"quantity", "ours", "paper"}``; ``paper`` None where the paper shows
    only a figure; ``ours`` NaN where no trial fell in the bin), ``curves`` (the binned data of
    the figures), ``counts``, ``trials``, ``seed``, ``reading`` (its label), ``timing``
    (seconds: ``simulation``, ``plots``) and, with ``out_dir``, ``files`` (simulate.json and the
    PNGs) and ``series_files`` (the figures' series as CSV, :func:`write_series`).
    """
    check_arguments(trials, seed)
    reading = Reading() if reading is None else reading
    if not isinstance(reading, Reading):
        raise EvalError(f"reading must be a Reading, got {type(reading).__name__}")
    from tqdm import tqdm

    n = int(trials)
    t_start = time.perf_counter()
    bar = tqdm(total=len(STAGES), desc="p3p simulate", unit="stage", disable=not progress,
               leave=False)

    stage_s = {}
    clock = [time.perf_counter()]

    def stage(i):
        bar.set_postfix_str(STAGES[i])
        if i:
            now = time.perf_counter()
            stage_s[STAGES[i - 1]] = now - clock[0]
            clock[0] = now

    points = points_on_circle(PAPER_T)
    cyl = DangerCylinder(points)
    k = cyl.canonical
    rng_main, rng_away, rng_grunert = generators(seed)

    # -- the trials of section 5.3 --------------------------------------------------------------
    stage(0)
    P0, C1 = sample_trials(rng_main, n, MOVE, reading)
    C2 = sample_near(rng_away, C1, MOVE, distance=AWAY)  # Figure 9: moved away, out of the band
    P0_w, C1_w, C2_w = (canonical_to_world(cyl, p) for p in (P0, C1, C2))
    B1, B2 = exact_bearings(points, C1_w), exact_bearings(points, C2_w)
    d_prev, d_cam, d_away = (np.abs(cylinder_distance(p)) for p in (P0, C1, C2))
    bar.update()

    stage(1)
    paper = two_iterations(points, paper_config(), P0_w, C1_w, C2_w, B1, B2)
    bar.update()

    # Appendix A's lock decision for other COSTOL values: the same kernel as the tracker's.
    stage(2)
    may_lock = d_prev <= CLOSE
    j = np.nonzero(may_lock)[0]
    cos1, side1 = cosines_from_bearings(B1[j]), np.where(P0[j, 2] >= 0, 1.0, -1.0)
    _, mis = lock_points(cos1, side1, k)
    mismatch = np.full(n, np.inf)
    mismatch[j] = mis
    sweep = {c: mismatch <= c for c in COSTOL_SWEEP}
    # The same in the paper's own canonical frame (world coordinates here).
    pts_p, mis_p = lock_points(cos1, side1, paper_frame_constants())
    paper_frame = dict(err=np.full(n, np.nan))
    paper_frame["err"][j] = np.linalg.norm(pts_p - C1_w[j], axis=1) / cyl.radius
    for c in (COSTOL, COSTOL_LOOSE):
        paper_frame[c] = np.zeros(n, bool)
        paper_frame[c][j] = mis_p <= c
    bar.update()

    stage(3)
    ours = two_iterations(points, default_config(), P0_w, C1_w, C2_w, B1, B2)
    bar.update()

    # -- section 5.4's Grunert comparison -------------------------------------------------------
    stage(4)
    G0, G1 = sample_trials(rng_grunert, n, GRUNERT_MOVE, reading)
    G1_w = canonical_to_world(cyl, G1)
    B_g = exact_bearings(points, G1_w)
    cos_g = cosines_from_bearings(B_g)
    g_plain = grunert_nearest(cos_g, G0, k)
    jg = np.nonzero(np.abs(cylinder_distance(G0)) <= CLOSE)[0]
    lock0 = lock_points(cos_g[jg], np.where(G0[jg, 2] >= 0, 1.0, -1.0), k)
    g_lock, g_locked = grunert_with_lock(cos_g, G0, k, grunert=g_plain, lock=(jg, *lock0))
    err_g = np.linalg.norm(g_plain[0] - G1, axis=1)
    err_gl = np.linalg.norm(g_lock - G1, axis=1)
    dg_prev, dg_cam = np.abs(cylinder_distance(G0)), np.abs(cylinder_distance(G1))
    # track's own Grunert with locking, on the trials of the comparison (its only row)
    jc = np.nonzero((dg_prev <= 0.01) & (dg_cam <= 0.02))[0]
    err_gt = np.full(n, np.nan)
    if jc.size:
        tracked = grunert_tracker(points, canonical_to_world(cyl, G0[jc]), B_g[jc])
        err_gt[jc] = np.linalg.norm(tracked.C_world - G1_w[jc], axis=1) / cyl.radius
    bar.update()

    stage(5)
    sec54 = reading_numbers(P0, C1, G0, G1, reading, cyl, points)
    bar.update()
    bar.close()
    t_sim = time.perf_counter() - t_start
    stage_s[STAGES[-1]] = time.perf_counter() - clock[0]

    # -- figures' data and the table ------------------------------------------------------------
    curves = _curves(paper, ours, sweep, paper_frame, may_lock, d_prev, d_cam, d_away,
                     err_g, err_gl, dg_prev, dg_cam)
    rows = _rows(paper, ours, sec54, reading, paper_frame, may_lock, d_prev, d_cam, d_away,
                 err_g, err_gt, g_locked, g_plain[1], dg_prev, dg_cam)
    result = dict(
        trials=n, seed=int(seed), rows=rows, curves=curves, reading=reading.label(),
        counts=dict(may_lock=int(may_lock.sum()),
                    # the tracker's lock decisions that the direct kernel call does not repeat
                    # (0 when the COSTOL sweep is the tracker's own decision)
                    lock_decision_differences=int(np.sum(sweep[COSTOL][may_lock]
                                                         != paper["locked1"][may_lock])),
                    locked_first=int(paper["locked1"].sum()),
                    exits=int((paper["locked1"] & (paper["event2"] == "exit")).sum()),
                    grunert_no_solution=int((~g_plain[1]).sum()),
                    grunert_comparison=int(jc.size)),
        setup=dict(t=list(PAPER_T), band=BAND, move=MOVE, grunert_move=GRUNERT_MOVE,
                   heights=list(HEIGHTS), away=list(AWAY), close=CLOSE, costol=COSTOL,
                   costol_loose=COSTOL_LOOSE, jclip=JCLIP),
        timing=dict(simulation=t_sim, plots=0.0, stages=stage_s,
                    load_average=os.getloadavg()[0], cpus=os.cpu_count()),
    )
    if out_dir is not None:
        t0 = time.perf_counter()
        result["files"] = write_outputs(result, out_dir)
        result["series_files"] = write_series(result["curves"], out_dir)
        result["timing"]["plots"] = time.perf_counter() - t0
    return result


def _curves(paper, ours, sweep, paper_frame, may_lock, d_prev, d_cam, d_away, err_g, err_gl,
            dg_prev, dg_cam) -> dict:
    """The figures' binned data. Figure 5: lock rate against |d(C1)| (|d(P0)| <= CLOSE); 6 and
    7: mean error of first iterations that end unlocked, after one and two (camera stopped),
    against |d(P0)| per band of |d(C1)|; 8: of those that lock; 9: |E2 - C2| of locked tracks
    that exit (oracle choice) against |d(C1)| per band of |d(C2)|; Grunert with and without
    locking against |d(G1)| (|d(G0)| <= 0.01)."""

    def rate(locked, mask):
        m, c = binned_mean(locked.astype(float), mask, d_cam, CAMERA_EDGES)
        return (100.0 * m).tolist(), c.tolist()

    def grid(err, mask, x, x_edges, y, y_edges):
        m, c = binned_mean(err, mask, x, x_edges, y, y_edges)
        return dict(mean=m.tolist(), count=c.tolist())

    out = {"fig5": dict(x_edges=CAMERA_EDGES.tolist(), series={})}
    series = [("paper's algorithm, COSTOL = 1e-6", paper["locked1"])]
    series += [(f"COSTOL = {c:g}", sweep[c]) for c in COSTOL_SWEEP if c != COSTOL]
    series += [("paper's frame t = (4.3, -4.0, -0.3), COSTOL = 1e-6", paper_frame[COSTOL]),
               ("paper's frame, COSTOL = 5e-4", paper_frame[COSTOL_LOOSE]),
               ("our default tracker (COSTOL = 1e-6)", ours["locked1"])]
    for name, locked in series:
        m, c = rate(locked, may_lock)
        out["fig5"]["series"][name] = dict(percent=m, count=c)
    for fig, key, which in (("fig6", "err1", "unlocked"), ("fig7", "err2", "unlocked"),
                            ("fig8", "err1", "locked")):
        out[fig] = dict(x_edges=PREVIOUS_EDGES.tolist(), y_edges=CAMERA_EDGES.tolist())
        for name, res in (("paper", paper), ("default tracker", ours)):
            sel = res["locked1"] if which == "locked" else ~res["locked1"]
            out[fig][name] = grid(res[key], sel, d_prev, PREVIOUS_EDGES, d_cam, CAMERA_EDGES)
    out["fig9"] = dict(x_edges=CAMERA_EDGES.tolist(), y_edges=AWAY_EDGES.tolist())
    for name, res in (("paper", paper), ("default tracker", ours)):
        sel = res["locked1"] & (res["event2"] == "exit")
        out["fig9"][name] = grid(res["err2"], sel, d_cam, CAMERA_EDGES, d_away, AWAY_EDGES)
        m, c = binned_mean((res["event2"] == "exit").astype(float), res["locked1"], d_away,
                           AWAY_EDGES)
        out["fig9"][name]["exit_percent"] = (100.0 * m).tolist()
    out["grunert"] = dict(x_edges=CAMERA_EDGES.tolist())
    near = dg_prev <= 0.01
    for name, err in (("Grunert", err_g), ("Grunert with locking", err_gl)):
        m, c = binned_mean(err, near, dg_cam, CAMERA_EDGES)
        out["grunert"][name] = dict(mean=m.tolist(), count=c.tolist())
    return out


def _row(quantity, ours, paper=None):
    return {"quantity": quantity, "ours": float(ours), "paper": paper}


def _rows(paper, ours, sec54, reading, paper_frame, may_lock, d_prev, d_cam, d_away,
          err_g, err_gt, g_locked, g_found, dg_prev, dg_cam) -> list[dict]:
    """The table. Distances are to the cylinder, in R; "cam" is the new camera, "prev" the
    previous estimate; "[fig]" marks a quantity the paper shows only as a figure. ``err_gt``:
    track's Grunert with locking, NaN outside the comparison."""
    rows = []
    fig = " (paper: figure only)"
    bands = [(CAMERA_EDGES[i], CAMERA_EDGES[i + 1]) for i in range(len(CAMERA_EDGES) - 1)]

    def rng(lo, hi):
        return f"{lo:.2f}-{hi:.2f}"

    for lo, hi in bands:
        m = may_lock & within(d_cam, lo, hi)
        rows.append(_row(f"Fig 5: lockings %, cam {rng(lo, hi)}, prev <= {CLOSE}{fig}",
                         percent_over(paper["locked1"], m)))
    for lo, hi in (bands[0], bands[-1]):
        m = may_lock & within(d_cam, lo, hi)
        rows.append(_row(f"Fig 5, default tracker: lockings %, cam {rng(lo, hi)}{fig}",
                         percent_over(ours["locked1"], m)))
    # Section 5.4's numbers under the reading (p3p simulate --readings sweeps the others).
    v, stat = sec54["values"], reading.statistic
    over = "every trial in the bin" if reading.errors_over == "all" else "those lockings"
    for i, ((lo, hi), p_lock, p_err) in enumerate((
            (bands[0], PAPER_LOOSE_LOCK_NEAR_PCT, PAPER_LOOSE_ERROR_NEAR),
            (bands[-1], PAPER_LOOSE_LOCK_FAR_PCT, PAPER_LOOSE_ERROR_FAR))):
        prev = (f"prev <= {CLOSE}" if reading.rates_over == "may lock"
                else f"any prev (<= {reading.previous_band})")
        rows.append(_row(f"COSTOL 5e-4: lockings %, cam {rng(lo, hi)}, {prev}", v[2 * i],
                         p_lock))
        if reading.rates_over == "may lock":
            rows.append(_row(f"COSTOL 5e-4: lockings %, cam {rng(lo, hi)}, any prev "
                             f"(<= {reading.previous_band})", sec54["rates_over_all"][i],
                             p_lock))
        else:
            rows.append(_row(f"COSTOL 5e-4: lockings %, cam {rng(lo, hi)}, prev <= {CLOSE}",
                             sec54["rates_may_lock"][i], p_lock))
        rows.append(_row(f"COSTOL 5e-4: {stat} error of {over}, cam {rng(lo, hi)}",
                         v[2 * i + 1], p_err))
    pf = "paper's frame t = (4.3, -4.0, -0.3)"
    for lo, hi in (bands[0], bands[-1]):
        m = may_lock & within(d_cam, lo, hi)
        rows.append(_row(f"Fig 5, lock in the {pf}: lockings %, cam {rng(lo, hi)}{fig}",
                         percent_over(paper_frame[COSTOL], m)))
    for (lo, hi), p_lock, p_err in ((bands[0], PAPER_LOOSE_LOCK_NEAR_PCT, PAPER_LOOSE_ERROR_NEAR),
                                    (bands[-1], PAPER_LOOSE_LOCK_FAR_PCT, PAPER_LOOSE_ERROR_FAR)):
        m = may_lock & within(d_cam, lo, hi)
        rows.append(_row(f"COSTOL 5e-4, lock in the {pf}: lockings %, cam {rng(lo, hi)}",
                         percent_over(paper_frame[COSTOL_LOOSE], m), p_lock))
        rows.append(_row(f"COSTOL 5e-4, lock in the {pf}: mean error, cam {rng(lo, hi)}",
                         mean_over(paper_frame["err"], m & paper_frame[COSTOL_LOOSE]), p_err))
    for figname, key, label in (("Fig 6", "err1", "unlocked, 1 iteration"),
                                ("Fig 7", "err2", "unlocked, 2nd iteration, cam stopped")):
        for who, res in (("", paper), (", default tracker", ours)):
            for lo, hi in ((0.0, 0.01), (0.03, BAND)):
                m = ~res["locked1"] & within(d_prev, lo, hi)
                rows.append(_row(f"{figname}{who}: mean error, {label}, prev {rng(lo, hi)}{fig}",
                                 mean_over(res[key], m)))
            m = ~res["locked1"]
            rows.append(_row(f"{figname}{who}: median error, {label}, all{fig}",
                             float(np.median(res[key][m])) if m.any() else math.nan))
    for who, res in (("", paper), (", default tracker", ours)):
        for lo, hi in (bands[0], bands[-1]):
            m = res["locked1"] & within(d_cam, lo, hi)
            rows.append(_row(f"Fig 8{who}: mean error of lockings, cam {rng(lo, hi)}{fig}",
                             mean_over(res["err1"], m)))
    for who, res in (("", paper), (", default tracker", ours)):
        exits = res["locked1"] & (res["event2"] == "exit")
        rows.append(_row(f"Fig 9{who}: locked tracks that leave %, cam moved to "
                         f"{rng(*AWAY)}{fig}", percent_over(exits, res["locked1"])))
        for lo, hi in ((AWAY_EDGES[0], AWAY_EDGES[1]), (AWAY_EDGES[-2], AWAY_EDGES[-1])):
            m = exits & (d_away >= lo) & (d_away <= hi)
            rows.append(_row(f"Fig 9{who}: mean error after leaving (oracle), cam "
                             f"{rng(lo, hi)}{fig}", mean_over(res["err2"], m)))
    m = (dg_prev <= 0.01) & (dg_cam <= 0.02)
    what = "prev <= 0.01, cam <= 0.02, moves <= 0.5"
    rows.append(_row(f"Grunert (nearest prev): {stat} error, {what}", v[4], PAPER_GRUNERT_ERROR))
    g_over = ", over the locked trials" if reading.grunert_errors_over == "locked" else ""
    rows.append(_row(f"Grunert with locking: {stat} error, {what}{g_over}", v[5],
                     PAPER_GRUNERT_LOCK_ERROR))
    rows.append(_row(f"Grunert with refined locking (default lock): mean error, {what}",
                     mean_over(err_gt, m), PAPER_GRUNERT_LOCK_ERROR))
    rows.append(_row(f"Grunert: wrong solution % (error > 1e-3), {what} (paper: not reported)",
                     percent_over(err_g > 1e-3, m)))
    rows.append(_row(f"Grunert: no solution found % (previous estimate kept), {what} "
                     f"(paper: not reported)", percent_over(~g_found, m)))
    rows.append(_row(f"Grunert with locking: locked %, {what} (paper: not reported)",
                     percent_over(g_locked, m)))
    return rows
