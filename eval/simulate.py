"""The paper's simulations (Rieck, sections 5.3 and 5.4), vectorised over trials: ``p3p simulate``.

Everything happens in the canonical frame of :class:`track.cylinder.DangerCylinder` (circumradius
R = 1, the danger cylinder x^2 + y^2 = 1), over the paper's control points t = (4.3, -4.0, -0.3);
distances and errors are in units of R. With d(P) = sqrt(x^2 + y^2) - 1 the signed distance of a
point to the cylinder, one trial of section 5.3 is

1. a previous estimate P0, uniform in the volume with |d| <= BAND = 0.04 and heights 1 to 4
   above the control points' plane;
2. a new camera C1, uniform in the part of that region within MOVE = 0.1 of P0;
3. one iteration of the tracker from P0 (initially unlocked) on C1's exact bearings, then a
   second: with the camera stopped (same bearings) where the first iteration did not lock, and
   with the camera moved away from the cylinder (C2 below) where it did.

From these, with the paper's algorithm (:func:`paper_config`; CLOSE = 0.03, COSTOL = 1e-6,
JCLIP = 1e-50):

- Figure 5: the percentage of first iterations that lock, against |d(C1)|, for |d(P0)| <= CLOSE
  (the only trials that may lock).
- Figure 6: the mean error |E1 - C1| of first iterations that end unlocked, against |d(P0)|, one
  curve per band of |d(C1)|.  Figure 7: the same trials after the second iteration.
- Figure 8: the mean error of first iterations that lock.
- Figure 9: those locked tracks after the camera moves to C2, uniform within MOVE of C1 at
  0.04 to 0.1 from the cylinder (out of the band the other positions come from, "suddenly moved
  away"): the mean error |E2 - C2| where the track leaves by exit-cylinder, which picks the
  candidate nearer the true camera (``exit_selection="oracle"``, as the paper did). Axes: |d(C1)|
  (where the track locked; the locked estimate itself is on the cylinder) and |d(C2)|.
- COSTOL = 5e-4: lockings and their mean error within 0.01 and at 0.03-0.04 (section 5.4).
  Appendix A's lock decision is the lock point's cosine mismatch <= COSTOL, so one call of the
  tracker's own kernel (:func:`lock_points`) gives it for every COSTOL (Figure 5 shows 1e-6 to
  5e-4); ``counts["lock_decision_differences"]`` checks it against the tracker at 1e-6. The same
  decision is also made in the paper's own canonical frame (:func:`paper_frame_constants`), in
  which Appendix C's closed form behaves differently off the cylinder.
- Section 5.4's Grunert comparison: the same set-up with moves within 0.5; Grunert's solution
  nearest the previous estimate, against the same with locking (previous estimate within CLOSE
  and the lock point's cosines within COSTOL: the point on the cylinder, otherwise Grunert).

Beside the paper's algorithm, the figures show this project's default tracker
(:class:`track.TrackerConfig` with ``exit_selection="oracle"``), which adds a bounded Newton step,
a refined lock and an exit-distance test (see :mod:`track.rieck`). Its motion model has learned a
velocity only where the first iteration was a basic one outside the CLOSE band; in Figure 7 it
then extrapolates that move although the camera stopped.

Section 5.4's six numbers (lockings and their error at COSTOL = 5e-4 within 0.01 and at
0.03-0.04; Grunert with and without locking) depend on choices the text leaves open. Each is a
switch of :class:`Reading` (:data:`SWITCHES`: the lock point's Z', its frame and refinement,
what COSTOL bounds, the sampling, what is averaged, Grunert with locking), and
:func:`simulate_readings` (``p3p simulate --readings``) runs every combination. The default
reading is the one with the fewest changes from :data:`BASELINE` (the choices made before the
sweep) that reproduces all six within 15 %: Z' from the first two laws of cosines, one
Gauss-Newton step along the cylinder, COSTOL bounding max_j |c'_j - c^_j| instead of the printed
sum of squares, and Grunert-with-locking's error over its locked trials only. The figures keep
the tracker's own lock (Appendix A as printed, through :func:`paper_config`).

Choices the paper leaves open, made here: positions are uniform in volume; the camera's
orientation is the identity (the cosines, hence every position estimate, do not depend on it);
Grunert's method is the quartic of :mod:`track.grunert` with positions from system (2), not
Newton-refined ("as specified in his original paper"), and a trial where it finds no solution
keeps the previous estimate.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from track import DangerCylinder, RieckTracker, TrackerConfig
from track.basic import basic_iteration
from track.conventions import cosines_from_bearings
from track.cosines import cosines as model_cosines
from track.cylinder import CanonicalPoints
from track.cosines import distances, position_from_distances
from track.estimate import LOCKED
from track.grunert import grunert_distances
from track.lock import lock_onto_cylinder, refine_on_cylinder
from track.paper import CLOSE, COSTOL, JCLIP
from track.solvers import Problem
from track.synthetic import PAPER_T, points_on_circle

from .errors import EvalError

#: Section 5.3's set-up, in units of R.
BAND = 0.04              # previous estimates and new cameras lie within this of the cylinder
MOVE = 0.1               # the camera moves at most this far from the previous estimate
GRUNERT_MOVE = 0.5       # ... in the Grunert comparison of section 5.4
HEIGHTS = (1.0, 4.0)     # distance to the control points' plane
AWAY = (0.04, 0.1)       # Figure 9: the moved camera's distance to the cylinder (our choice)
COSTOL_LOOSE = 5e-4      # section 5.4's larger tolerance (CLOSE, COSTOL, JCLIP: track.paper)

#: Bin edges of the figures: the camera's distance (0.01 wide) and the previous estimate's.
CAMERA_EDGES = np.linspace(0.0, BAND, 5)
PREVIOUS_EDGES = np.linspace(0.0, BAND, 9)
AWAY_EDGES = np.linspace(AWAY[0], AWAY[1], 4)

#: What the paper reports (section 5.4).
PAPER_LOOSE_LOCK_NEAR_PCT = 88.0     # COSTOL = 5e-4, camera within 0.01
PAPER_LOOSE_ERROR_NEAR = 0.014
PAPER_LOOSE_LOCK_FAR_PCT = 57.0      # COSTOL = 5e-4, camera 0.03-0.04
PAPER_LOOSE_ERROR_FAR = 0.075
PAPER_GRUNERT_ERROR = 0.04           # previous within 0.01, camera within 0.02, moves <= 0.5
PAPER_GRUNERT_LOCK_ERROR = 0.01

#: COSTOL values of Figure 5's curves (Appendix A's lock decision, for the paper's algorithm).
COSTOL_SWEEP = (COSTOL, 1e-5, 1e-4, COSTOL_LOOSE)

STAGES = ("sampling", "paper algorithm, two iterations", "lock decisions for other COSTOL",
          "default tracker, two iterations", "Grunert with and without locking",
          "section 5.4 under the reading")


def paper_config(**changes) -> TrackerConfig:
    """The tracker as printed in the paper (Appendix A, section 5.3's parameters)."""
    cfg = dict(close=CLOSE, costol=COSTOL, jclip=JCLIP, exit_selection="oracle")
    cfg.update(changes)
    return TrackerConfig.as_printed(**cfg)


def default_config() -> TrackerConfig:
    """This project's default tracker, with the paper's oracle exit choice for Figure 9, and
    ``exit_frames=1``: the study moves the camera away once, so a track has one frame to leave
    the cylinder in (the default waits for a second frame)."""
    return TrackerConfig(exit_selection="oracle", exit_frames=1)


def paper_frame_constants(t=PAPER_T) -> CanonicalPoints:
    """The canonical constants in the paper's own frame: control points at t_j = tan(phi_j / 2)
    with t = (4.3, -4.0, -0.3), the world frame of :func:`track.synthetic.points_on_circle`.

    :class:`track.cylinder.DangerCylinder` picks another rotation with t1 + t2 + t3 = 0 (the best
    conditioned, here t = (-0.83, -0.22, 1.06)). Appendix C's point is exact on the cylinder in
    either frame, but off it the closed form depends on the frame, and so do the lock decisions.
    """
    t = np.asarray(t, dtype=float)
    phi = 2.0 * np.arctan(t)
    x, y = np.cos(phi), np.sin(phi)
    D = [(x[a] - x[b]) ** 2 + (y[a] - y[b]) ** 2 for a, b in ((1, 2), (2, 0), (0, 1))]
    iota = (x[0] - x[2]) * (y[1] - y[2]) - (x[1] - x[2]) * (y[0] - y[2])
    return CanonicalPoints(*map(float, (*x, *y, *t, *D)), t_pi=float(np.prod(t)),
                           t_sigma=float(t @ t), iota=float(iota))


# ---------------------------------------------------------------------------------------------
# Sampling (canonical frame, radius 1)
# ---------------------------------------------------------------------------------------------
def cylinder_distance(P_can) -> np.ndarray:
    """Signed distance d = sqrt(x^2 + y^2) - 1 of canonical points (..., 3) to the cylinder."""
    P = np.asarray(P_can, dtype=float)
    return np.hypot(P[..., 0], P[..., 1]) - 1.0


def _from_cylindrical(rho, phi, h):
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), h], axis=-1)


def sample_band(rng: np.random.Generator, n: int, band: float = BAND,
                heights=HEIGHTS) -> np.ndarray:
    """(n, 3) canonical points uniform in volume with |d| <= band and height in ``heights``.

    In (rho^2, phi, h) the volume element is uniform (dV = d(rho^2)/2 dphi dh).
    """
    phi = rng.uniform(-math.pi, math.pi, n)
    rho = np.sqrt(rng.uniform((1.0 - band) ** 2, (1.0 + band) ** 2, n))
    h = rng.uniform(heights[0], heights[1], n)
    return _from_cylindrical(rho, phi, h)


def sample_near(rng: np.random.Generator, centre_can, move: float, distance=(0.0, BAND),
                heights=HEIGHTS, max_rounds: int = 200) -> np.ndarray:
    """Per row of ``centre_can`` (n, 3), a point uniform in volume in the region

        |p - centre| <= move,  distance[0] <= |d(p)| <= distance[1],  height in ``heights``,

    by rejection from a box in (rho^2, phi, h) around the centre, less the radii nearer the
    cylinder than distance[0] (uniform in volume there too).
    """
    C = np.asarray(centre_can, dtype=float)
    d_lo, d_hi = distance
    rho0, phi0, h0 = np.hypot(C[:, 0], C[:, 1]), np.arctan2(C[:, 1], C[:, 0]), C[:, 2]
    rho_min = 1.0 - d_hi
    # Two points at radii >= rho_min, an angle a apart, are >= 2 rho_min sin(a/2) apart.
    half = math.pi if move >= 2.0 * rho_min else 2.0 * math.asin(move / (2.0 * rho_min))
    # rho^2 uniform on [lo2, in2] + [out2, hi2]: the radii within reach, less the inner band.
    lo2 = np.maximum(1.0 - d_hi, rho0 - move) ** 2
    hi2 = np.minimum(1.0 + d_hi, rho0 + move) ** 2
    in2 = np.minimum((1.0 - d_lo) ** 2, hi2)
    out2 = np.maximum((1.0 + d_lo) ** 2, lo2)
    len_in = np.maximum(in2 - lo2, 0.0)
    len_all = len_in + np.maximum(hi2 - out2, 0.0)
    h_lo = np.maximum(heights[0], h0 - move)
    h_hi = np.minimum(heights[1], h0 + move)
    out = np.empty_like(C)
    todo = np.arange(len(C))
    for _ in range(max_rounds):
        if not todo.size:
            return out
        n = todo.size
        u = rng.uniform(0.0, 1.0, n) * len_all[todo]
        rho2 = np.where(u < len_in[todo], lo2[todo] + u, out2[todo] + (u - len_in[todo]))
        rho = np.sqrt(rho2)
        phi = phi0[todo] + rng.uniform(-half, half, n)
        h = rng.uniform(h_lo[todo], h_hi[todo], n)
        x, y = rho * np.cos(phi), rho * np.sin(phi)
        c = C[todo]
        ok = (x - c[:, 0]) ** 2 + (y - c[:, 1]) ** 2 + (h - c[:, 2]) ** 2 <= move * move
        out[todo[ok]] = np.stack([x[ok], y[ok], h[ok]], axis=1)
        todo = todo[~ok]
    raise EvalError(f"could not place {todo.size} cameras within {move} of their previous "
                    f"positions and {d_lo}-{d_hi} from the cylinder; the region is too small")


# ---------------------------------------------------------------------------------------------
# The methods on a batch of trials
# ---------------------------------------------------------------------------------------------
def two_iterations(points_world, config: TrackerConfig, P0_w, C1_w, C2_w, B1, B2) -> dict:
    """Two tracker iterations from P0 (world (N, 3)), unlocked: first on C1's bearings B1, then
    on B1 again (camera stopped) where the first did not lock and on C2's B2 where it did.

    Returns per-trial arrays (N,): err1, locked1, event1, err2, locked2, event2 (errors in R,
    against C1 after the first iteration and the second's camera after the second).
    """
    cyl = DangerCylinder(points_world)
    trk = RieckTracker(points_world, config)
    trk.reset(P0_w)
    e1 = trk.step(B1, C_true_world=C1_w)
    locked1 = e1.state == LOCKED
    B = np.where(locked1[:, None, None], B2, B1)
    truth2 = np.where(locked1[:, None], C2_w, C1_w)
    e2 = trk.step(B, C_true_world=truth2)
    return dict(err1=np.linalg.norm(e1.C_world - C1_w, axis=1) / cyl.radius, locked1=locked1,
                event1=e1.event,
                err2=np.linalg.norm(e2.C_world - truth2, axis=1) / cyl.radius,
                locked2=e2.state == LOCKED, event2=e2.event)


def canonical_to_world(cylinder: DangerCylinder, X_can) -> np.ndarray:
    """:meth:`track.cylinder.DangerCylinder.to_world` for (N, 3) points, written per component.

    Same result; ``X @ R`` on (N, 3) goes to a multithreaded BLAS whose idle threads keep
    spinning after the call, which on a busy 2-core machine slows everything after it.
    """
    X = np.asarray(X_can, dtype=float)
    A = cylinder.radius * cylinder.R_can_world
    out = np.empty_like(X)
    for i in range(3):
        out[:, i] = (cylinder.center_world[i] + X[:, 0] * A[0, i] + X[:, 1] * A[1, i]
                     + X[:, 2] * A[2, i])
    return out


def exact_bearings(points_world, C_world) -> np.ndarray:
    """(N, 3, 3) unit bearings of the control points from cameras at C_world (N, 3), with the
    identity orientation (camera axes = world axes: the cosines do not depend on it)."""
    P = np.asarray(points_world, dtype=float)
    C = np.asarray(C_world, dtype=float)
    cx, cy, cz = C[:, 0], C[:, 1], C[:, 2]
    out = np.empty((len(C), 3, 3))
    for j in range(3):  # per component: much faster than reducing a length-3 axis
        vx, vy, vz = P[j, 0] - cx, P[j, 1] - cy, P[j, 2] - cz
        inv = 1.0 / np.sqrt(vx * vx + vy * vy + vz * vz)
        out[:, j, 0], out[:, j, 1], out[:, j, 2] = vx * inv, vy * inv, vz * inv
    return out


def lock_points(cosines, side, k, refine_steps=0):
    """Appendix C's point on the cylinder for each trial and its cosine mismatch
    sum_j (c'_j - c^_j)^2, the quantity Appendix A compares with COSTOL.

    This is the kernel the tracker calls on an unlocked track within CLOSE of the cylinder
    (:func:`track.lock.lock_onto_cylinder`), so ``mismatch <= costol`` is its decision to lock;
    one call gives the decision for every COSTOL. Returns (points (N, 3) canonical, mismatch (N,)).
    """
    cos = np.asarray(cosines, dtype=float)
    c1, c2, c3 = cos[:, 0], cos[:, 1], cos[:, 2]
    (x, y, z), _, (l1, l2, l3), _ = lock_onto_cylinder(c1, c2, c3, k, side, refine_steps)
    return np.stack([x, y, z], axis=1), (l1 - c1) ** 2 + (l2 - c2) ** 2 + (l3 - c3) ** 2


def grunert_positions(cosines, k):
    """Grunert's solutions as canonical positions: (N, 4, 3) and a validity mask (N, 4).

    The quartic of :func:`track.grunert.grunert_distances` gives the distances r_j; system (2)
    (:func:`track.cosines.position_from_distances`) gives the point, above the control points'
    plane. No Newton refinement, as in the paper's Grunert; a candidate whose distances admit no
    real point (Z < 0) is dropped.
    """
    cos = np.asarray(cosines, dtype=float)
    sides = np.sqrt([k.D1, k.D2, k.D3])
    prob = Problem.from_cosines_and_sides(cos, np.broadcast_to(sides, cos.shape))
    dist, ok, _ = grunert_distances(prob)
    r = dist * prob.scale[:, None, None]
    with np.errstate(invalid="ignore"):
        x, y, Z = position_from_distances(r[..., 0] ** 2, r[..., 1] ** 2, r[..., 2] ** 2, k)
        pos = np.stack([x, y, np.sqrt(np.maximum(Z, 0.0))], axis=-1)
        ok = ok & (Z >= 0.0) & np.all(np.isfinite(pos), axis=-1)
    return pos, ok


def grunert_nearest(cosines, prev_can, k):
    """Section 5.4's Grunert: the solution nearest the previous estimate, (N, 3) canonical.

    Returns (estimates, found) where ``found`` is False for trials with no solution (those keep
    the previous estimate).
    """
    pos, ok = grunert_positions(cosines, k)
    d2 = np.where(ok, np.sum((pos - prev_can[:, None, :]) ** 2, axis=-1), np.inf)
    best = np.argmin(d2, axis=1)
    found = np.isfinite(d2[np.arange(len(d2)), best])
    est = np.where(found[:, None], pos[np.arange(len(pos)), best], prev_can)
    return est, found


def refine_lock(points_can, cosines, k):
    """One Gauss-Newton step along the cylinder (:func:`track.lock.refine_on_cylinder`, our
    default tracker's ``lock_refine_steps=1``) from lock points; returns (points, mismatch)."""
    cos = np.asarray(cosines, dtype=float)
    c1, c2, c3 = cos[:, 0], cos[:, 1], cos[:, 2]
    x, y, z = refine_on_cylinder(points_can[:, 0], points_can[:, 1], points_can[:, 2],
                                 c1, c2, c3, k)
    l1, l2, l3 = model_cosines(*distances(x, y, z, k), k)
    return np.stack([x, y, z], axis=1), (l1 - c1) ** 2 + (l2 - c2) ** 2 + (l3 - c3) ** 2


def grunert_with_lock(cosines, prev_can, k, close=CLOSE, costol=COSTOL, grunert=None,
                      lock=None):
    """Section 5.4's Grunert with locking: where the previous estimate is within ``close`` of
    the cylinder and the lock point's cosines match within ``costol``, the point on the cylinder
    (Appendix C); otherwise Grunert's solution nearest the previous estimate.

    ``grunert``: the result of :func:`grunert_nearest`, if already computed; ``lock``: (indices,
    points, mismatch) of :func:`lock_points` for the trials within ``close``, if already
    computed (e.g. refined by :func:`refine_lock`).
    Returns (estimates (N, 3) canonical, locked (N,) bool).
    """
    cos = np.asarray(cosines, dtype=float)
    est = (grunert if grunert is not None else grunert_nearest(cos, prev_can, k))[0].copy()
    if lock is None:
        j = np.nonzero(np.abs(cylinder_distance(prev_can)) <= close)[0]
        side = np.where(prev_can[j, 2] >= 0.0, 1.0, -1.0)
        pts, mismatch = lock_points(cos[j], side, k) if j.size else (np.zeros((0, 3)),
                                                                     np.zeros(0))
    else:
        j, pts, mismatch = lock
    ok = mismatch <= costol
    est[j[ok]] = pts[ok]
    locked = np.zeros(len(cos), bool)
    locked[j[ok]] = True
    return est, locked


# ---------------------------------------------------------------------------------------------
# Binning
# ---------------------------------------------------------------------------------------------
def _bin_index(x, edges):
    """Bin of each x (-1 outside [edges[0], edges[-1]]; the last edge belongs to the last bin)."""
    i = np.searchsorted(edges, x, side="right") - 1
    i = np.where(x == edges[-1], len(edges) - 2, i)
    return np.where((x < edges[0]) | (x > edges[-1]), -1, i)


def binned_mean(values, mask, x, x_edges, y=None, y_edges=None):
    """Means of ``values[mask]`` in bins of x (and y): (nx,) or (ny, nx), with the counts.

    Empty bins are NaN.
    """
    ix = _bin_index(x, x_edges)
    nx = len(x_edges) - 1
    if y is None:
        idx, shape = ix, (nx,)
        keep = mask & (ix >= 0)
    else:
        iy = _bin_index(y, y_edges)
        idx, shape = iy * nx + ix, (len(y_edges) - 1, nx)
        keep = mask & (ix >= 0) & (iy >= 0)
    size = int(np.prod(shape))
    s = np.bincount(idx[keep], weights=np.asarray(values, float)[keep], minlength=size)
    c = np.bincount(idx[keep], minlength=size)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = s / c
    return m.reshape(shape), c.reshape(shape)


def _mean(values, mask):
    return float(np.mean(values[mask])) if np.any(mask) else math.nan


def _pct(flags, mask):
    return 100.0 * float(np.mean(flags[mask])) if np.any(mask) else math.nan


# ---------------------------------------------------------------------------------------------
# The simulation
# ---------------------------------------------------------------------------------------------
def _check_arguments(trials, seed):
    if not (isinstance(trials, (int, np.integer)) and not isinstance(trials, bool)
            and trials >= 1):
        raise EvalError(f"trials must be a positive integer, got {trials!r}")
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0):
        raise EvalError(f"seed must be a non-negative integer, got {seed!r}")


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
    _check_arguments(trials, seed)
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
    rng_main, rng_away, rng_grunert = (np.random.default_rng(s)
                                       for s in np.random.SeedSequence(int(seed)).spawn(3))

    # -- the trials of section 5.3 --------------------------------------------------------------
    stage(0)
    P0, C1 = sample_trials(rng_main, n, MOVE, reading)
    C2 = sample_near(rng_away, C1, MOVE, distance=AWAY)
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
    cos_g = cosines_from_bearings(exact_bearings(points, canonical_to_world(cyl, G1)))
    g_plain = grunert_nearest(cos_g, G0, k)
    jg = np.nonzero(np.abs(cylinder_distance(G0)) <= CLOSE)[0]
    lock0 = lock_points(cos_g[jg], np.where(G0[jg, 2] >= 0, 1.0, -1.0), k)
    lock1 = refine_lock(lock0[0], cos_g[jg], k)
    g_lock, g_locked = grunert_with_lock(cos_g, G0, k, grunert=g_plain, lock=(jg, *lock0))
    g_lock1, _ = grunert_with_lock(cos_g, G0, k, grunert=g_plain, lock=(jg, *lock1))
    err_g = np.linalg.norm(g_plain[0] - G1, axis=1)
    err_gl = np.linalg.norm(g_lock - G1, axis=1)
    err_gl1 = np.linalg.norm(g_lock1 - G1, axis=1)
    dg_prev, dg_cam = np.abs(cylinder_distance(G0)), np.abs(cylinder_distance(G1))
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
                 err_g, err_gl1, g_locked, g_plain[1], dg_prev, dg_cam)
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
                    grunert_comparison=int(((dg_prev <= 0.01) & (dg_cam <= 0.02)).sum())),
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
          err_g, err_gl1, g_locked, g_found, dg_prev, dg_cam) -> list[dict]:
    """The table. Distances are to the cylinder, in R; "cam" is the new camera, "prev" the
    previous estimate; "[fig]" marks a quantity the paper shows only as a figure."""
    rows = []
    fig = " (paper: figure only)"
    bands = [(CAMERA_EDGES[i], CAMERA_EDGES[i + 1]) for i in range(len(CAMERA_EDGES) - 1)]

    def within(d, lo, hi):
        return (d >= lo) & ((d < hi) | ((hi == BAND) & (d <= hi)))

    def rng(lo, hi):
        return f"{lo:.2f}-{hi:.2f}"

    for lo, hi in bands:
        m = may_lock & within(d_cam, lo, hi)
        rows.append(_row(f"Fig 5: lockings %, cam {rng(lo, hi)}, prev <= {CLOSE}{fig}",
                         _pct(paper["locked1"], m)))
    for lo, hi in (bands[0], bands[-1]):
        m = may_lock & within(d_cam, lo, hi)
        rows.append(_row(f"Fig 5, default tracker: lockings %, cam {rng(lo, hi)}{fig}",
                         _pct(ours["locked1"], m)))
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
                         _pct(paper_frame[COSTOL], m)))
    for (lo, hi), p_lock, p_err in ((bands[0], PAPER_LOOSE_LOCK_NEAR_PCT, PAPER_LOOSE_ERROR_NEAR),
                                    (bands[-1], PAPER_LOOSE_LOCK_FAR_PCT, PAPER_LOOSE_ERROR_FAR)):
        m = may_lock & within(d_cam, lo, hi)
        rows.append(_row(f"COSTOL 5e-4, lock in the {pf}: lockings %, cam {rng(lo, hi)}",
                         _pct(paper_frame[COSTOL_LOOSE], m), p_lock))
        rows.append(_row(f"COSTOL 5e-4, lock in the {pf}: mean error, cam {rng(lo, hi)}",
                         _mean(paper_frame["err"], m & paper_frame[COSTOL_LOOSE]), p_err))
    for figname, key, label in (("Fig 6", "err1", "unlocked, 1 iteration"),
                                ("Fig 7", "err2", "unlocked, 2nd iteration, cam stopped")):
        for who, res in (("", paper), (", default tracker", ours)):
            for lo, hi in ((0.0, 0.01), (0.03, BAND)):
                m = ~res["locked1"] & within(d_prev, lo, hi)
                rows.append(_row(f"{figname}{who}: mean error, {label}, prev {rng(lo, hi)}{fig}",
                                 _mean(res[key], m)))
            m = ~res["locked1"]
            rows.append(_row(f"{figname}{who}: median error, {label}, all{fig}",
                             float(np.median(res[key][m])) if m.any() else math.nan))
    for who, res in (("", paper), (", default tracker", ours)):
        for lo, hi in (bands[0], bands[-1]):
            m = res["locked1"] & within(d_cam, lo, hi)
            rows.append(_row(f"Fig 8{who}: mean error of lockings, cam {rng(lo, hi)}{fig}",
                             _mean(res["err1"], m)))
    for who, res in (("", paper), (", default tracker", ours)):
        exits = res["locked1"] & (res["event2"] == "exit")
        rows.append(_row(f"Fig 9{who}: locked tracks that leave %, cam moved to "
                         f"{rng(*AWAY)}{fig}", _pct(exits, res["locked1"])))
        for lo, hi in ((AWAY_EDGES[0], AWAY_EDGES[1]), (AWAY_EDGES[-2], AWAY_EDGES[-1])):
            m = exits & (d_away >= lo) & (d_away <= hi)
            rows.append(_row(f"Fig 9{who}: mean error after leaving (oracle), cam "
                             f"{rng(lo, hi)}{fig}", _mean(res["err2"], m)))
    m = (dg_prev <= 0.01) & (dg_cam <= 0.02)
    what = "prev <= 0.01, cam <= 0.02, moves <= 0.5"
    rows.append(_row(f"Grunert (nearest prev): {stat} error, {what}", v[4], PAPER_GRUNERT_ERROR))
    g_over = ", over the locked trials" if reading.grunert_errors_over == "locked" else ""
    rows.append(_row(f"Grunert with locking: {stat} error, {what}{g_over}", v[5],
                     PAPER_GRUNERT_LOCK_ERROR))
    rows.append(_row(f"Grunert with refined locking (default lock): mean error, {what}",
                     _mean(err_gl1, m), PAPER_GRUNERT_LOCK_ERROR))
    rows.append(_row(f"Grunert: wrong solution % (error > 1e-3), {what} (paper: not reported)",
                     _pct(err_g > 1e-3, m)))
    rows.append(_row(f"Grunert: no solution found % (previous estimate kept), {what} "
                     f"(paper: not reported)", _pct(~g_found, m)))
    rows.append(_row(f"Grunert with locking: locked %, {what} (paper: not reported)",
                     _pct(g_locked, m)))
    return rows


# ---------------------------------------------------------------------------------------------
# Readings: the open choices of the paper's text, each a switch (p3p simulate --readings)
# ---------------------------------------------------------------------------------------------
#: The lock point's Z' (Appendix C; the printed formula lost its signs). Each squared law of
#: cosines of system (1) is a quadratic alpha_j Z^2 + beta_j Z + gamma_j = 0 in Z = z^2 once
#: (x', y') is known; "laws j-k" eliminates Z^2 between two of them, "printed" sums the three
#: such eliminations (the printed formula's terms, signs restored), "least-squares" eliminates
#: Z^2 with least-squares weights (track.lock's, the baseline) and "previous" keeps the previous
#: estimate's Z.
Z_VARIANTS = ("least-squares", "printed", "laws 1-2", "laws 2-3", "laws 3-1", "previous")
#: The frame of Appendix C's closed form: DangerCylinder's (t = (-0.83, -0.22, 1.06)) or the
#: paper's t = (4.3, -4.0, -0.3). A cyclic relabelling of the points gives the same point for
#: the symmetric Z' variants and swaps the "laws j-k" ones (tests/eval/test_simulate_readings).
FRAMES = ("canonical", "paper")
#: Gauss-Newton steps along the cylinder after the closed form (track.lock.refine_on_cylinder).
REFINES = (0, 1)
#: What COSTOL bounds, for measured cosines c^_j, the lock point's c'_j and their angles:
#: sum_j (c'_j - c^_j)^2 (Appendix A as printed), sum_j |c'_j - c^_j|, max_j |c'_j - c^_j|,
#: sum_j (arccos c'_j - arccos c^_j)^2 (radians^2).
BOUNDS = ("squares", "sum", "max", "angles")
#: The camera "within a distance 0.1 of the previously estimated position": uniform in the
#: ball, on its sphere, per coordinate (a cube), or pairs uniform jointly (both drawn in the
#: band, kept when within the move: previous estimates with more room around them weigh more).
MOVES = ("ball", "sphere", "cube", "pairs")
#: Heights "between 1 and 4" for both positions, or for the previous estimate only.
HEIGHT_LIMITS = ("both", "previous")
#: The previous estimate's band (the camera's stays BAND): 0.04 as printed, or wider.
PREVIOUS_BANDS = (BAND, 0.1)
#: Lock rates over the trials that may lock (previous estimate within CLOSE; Figure 5's text)
#: or over every trial in the camera's bin.
RATES_OVER = ("may lock", "all")
#: Errors averaged over the locked trials, or over every trial counted in the rate (an unlocked
#: one keeps basic-iteration's estimate, as in the tracker).
ERRORS_OVER = ("locked", "all")
#: The average: the mean or the root mean square of the distances (in R).
STATISTICS = ("mean", "rms")
#: Grunert with locking: the nearness test (|d| <= CLOSE) on the previous estimate or on
#: Grunert's new solution; the error over all trials of the comparison or the locked ones only;
#: the COSTOL of its lock decision.
GRUNERT_NEAR = ("previous", "new")
GRUNERT_ERRORS_OVER = ("all", "locked")
GRUNERT_COSTOLS = (COSTOL, COSTOL_LOOSE)

#: The switches in the order of the table, each with its levels (the first: the baseline's).
SWITCHES = {"z": Z_VARIANTS, "frame": FRAMES, "refine": REFINES, "bounds": BOUNDS,
            "move": MOVES, "heights": HEIGHT_LIMITS, "previous_band": PREVIOUS_BANDS,
            "rates_over": RATES_OVER, "errors_over": ERRORS_OVER, "statistic": STATISTICS,
            "grunert_near": GRUNERT_NEAR, "grunert_errors_over": GRUNERT_ERRORS_OVER,
            "grunert_costol": GRUNERT_COSTOLS}

#: The six numbers of section 5.4, in the order of the readings table's columns.
PAPER_NUMBERS = (PAPER_LOOSE_LOCK_NEAR_PCT, PAPER_LOOSE_ERROR_NEAR, PAPER_LOOSE_LOCK_FAR_PCT,
                 PAPER_LOOSE_ERROR_FAR, PAPER_GRUNERT_ERROR, PAPER_GRUNERT_LOCK_ERROR)
NUMBER_NAMES = ("lock % near", "error near", "lock % far", "error far", "Grunert",
                "Grunert+lock")
#: A cell reproduces the paper's number when within this fraction of it.
MATCH = 0.15


@dataclass(frozen=True)
class Reading:
    """One reading of the paper's open choices: a level of each of :data:`SWITCHES`.

    The defaults are the reading that reproduces all six of section 5.4's numbers within 15 %
    (found by :func:`simulate_readings` over every combination; see :data:`BASELINE` for the
    choices made before it): Z' from the first two laws of cosines, one refinement step,
    COSTOL bounding max_j |c'_j - c^_j|, Grunert-with-locking's error over its locked trials.
    """

    z: str = "laws 1-2"
    frame: str = FRAMES[0]
    refine: int = 1
    bounds: str = "max"
    move: str = MOVES[0]
    heights: str = HEIGHT_LIMITS[0]
    previous_band: float = PREVIOUS_BANDS[0]
    rates_over: str = RATES_OVER[0]
    errors_over: str = ERRORS_OVER[0]
    statistic: str = STATISTICS[0]
    grunert_near: str = GRUNERT_NEAR[0]
    grunert_errors_over: str = "locked"
    grunert_costol: float = GRUNERT_COSTOLS[0]

    def __post_init__(self):
        for name, levels in SWITCHES.items():
            if getattr(self, name) not in levels:
                raise EvalError(f"reading switch {name} must be one of "
                                f"{', '.join(map(str, levels))}; got {getattr(self, name)!r}")

    def label(self) -> str:
        """The switches that differ from :data:`BASELINE`, as ``name=level`` (``baseline`` if
        none)."""
        diff = [f"{n}={getattr(self, n)}" for n in SWITCHES
                if getattr(self, n) != getattr(BASELINE, n)]
        return ", ".join(diff) or "baseline"

    def changes(self) -> int:
        """How many switches differ from :data:`BASELINE`."""
        return sum(getattr(self, n) != getattr(BASELINE, n) for n in SWITCHES)


#: The choices made before the readings were swept (the first level of every switch): the
#: lock of track.lock without refinement, the printed sum of squares, the whole comparison
#: averaged. It gives 4 of the six numbers (lock rates at 5e-4: 99 % and 91 %).
BASELINE = Reading(**{name: levels[0] for name, levels in SWITCHES.items()})


def parse_reading(text: str) -> Reading:
    """A :class:`Reading` from ``"switch=level,switch=level"`` (switches not named keep the
    default's levels), e.g. ``"z=least-squares,refine=0"``; an empty text is the default."""
    changes = {}
    for part in filter(None, (p.strip() for p in str(text).split(","))):
        name, eq, level = (x.strip() for x in part.partition("="))
        if not eq or name not in SWITCHES:
            raise EvalError(f"a reading is switch=level pairs separated by commas, the switches "
                            f"being {', '.join(SWITCHES)}; got {part!r}")
        found = [v for v in SWITCHES[name] if str(v) == level
                 or (not isinstance(v, str) and _same_number(level, v))]
        if not found:
            raise EvalError(f"reading switch {name} must be one of "
                            f"{', '.join(map(str, SWITCHES[name]))}; got {level!r}")
        changes[name] = found[0]
    return Reading(**changes)


def _same_number(text, value) -> bool:
    try:
        return float(text) == float(value)
    except ValueError:
        return False


def law_coefficients(E, D, C):
    """System (1)'s laws of cosines, squared, as quadratics in Z = z^2 for a point above (x, y):
    alpha_j Z^2 + beta_j Z + gamma_j = 0, from E_j = (x - x_j)^2 + (y - y_j)^2, D_j = d_j^2 and
    C_j = c_j^2 (three sequences of arrays). Returns (alpha, beta, gamma), each a list of three."""
    alpha, beta, gamma = [], [], []
    for j, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):
        s = E[a] + E[b]
        # (r_a^2 + r_b^2 - D_j)^2 = 4 C_j r_a^2 r_b^2 with r^2 = E + Z.
        alpha.append(4.0 - 4.0 * C[j])
        beta.append(4.0 * (s - D[j]) - 4.0 * C[j] * s)
        gamma.append((s - D[j]) ** 2 - 4.0 * C[j] * E[a] * E[b])
    return alpha, beta, gamma


def lock_height(E, D, C, variant="least-squares", Z_previous=None):
    """The lock point's Z' = z'^2 by one of :data:`Z_VARIANTS` (arguments of
    :func:`law_coefficients`; ``Z_previous``, the previous estimate's z^2, for "previous")."""
    if variant == "previous":
        if Z_previous is None:
            raise EvalError("the 'previous' Z' needs the previous estimate's Z")
        return np.asarray(Z_previous, dtype=float)
    al, be, ga = law_coefficients(E, D, C)
    if variant == "least-squares":
        ab = sum(a * b for a, b in zip(al, be))
        aa = sum(a * a for a in al)
        lam = [ab * a - aa * b for a, b in zip(al, be)]
        num, den = -sum(m * g for m, g in zip(lam, ga)), sum(m * b for m, b in zip(lam, be))
    else:
        pairs = {"printed": ((0, 1), (1, 2), (2, 0)), "laws 1-2": ((0, 1),),
                 "laws 2-3": ((1, 2),), "laws 3-1": ((2, 0),)}.get(variant)
        if pairs is None:
            raise EvalError(f"Z' variant must be one of {', '.join(Z_VARIANTS)}; got {variant!r}")
        # alpha_k q_j - alpha_j q_k has no Z^2 term.
        num = -sum(al[k] * ga[j] - al[j] * ga[k] for j, k in pairs)
        den = sum(al[k] * be[j] - al[j] * be[k] for j, k in pairs)
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den


def reading_lock_points(cosines, side, k, z="least-squares", refine=0, Z_previous=None):
    """Appendix C's lock point with the reading's Z' and refinement: (points (N, 3), their
    cosines c' (N, 3)), in the frame of the constants k (radius 1)."""
    cos = np.asarray(cosines, dtype=float)
    c1, c2, c3 = cos[:, 0], cos[:, 1], cos[:, 2]
    (x, y, _), _, _, Z = lock_onto_cylinder(c1, c2, c3, k, side, 0)
    if z != "least-squares":
        E = [(x - k.x1) ** 2 + (y - k.y1) ** 2, (x - k.x2) ** 2 + (y - k.y2) ** 2,
             (x - k.x3) ** 2 + (y - k.y3) ** 2]
        Z = lock_height(E, (k.D1, k.D2, k.D3), (c1 * c1, c2 * c2, c3 * c3), z, Z_previous)
    zz = side * np.sqrt(np.nan_to_num(np.maximum(Z, 0.0), nan=0.0, posinf=0.0))
    for _ in range(refine):
        x, y, zz = refine_on_cylinder(x, y, zz, c1, c2, c3, k)
    lc = model_cosines(*distances(x, y, zz, k), k)
    return np.stack([x, y, zz], axis=1), np.stack(lc, axis=1)


def cosine_mismatch(measured, lock, bounds="squares"):
    """What COSTOL bounds (:data:`BOUNDS`) between measured cosines and the lock point's, (N,)."""
    m, c = np.asarray(measured, dtype=float), np.asarray(lock, dtype=float)
    if bounds == "squares":
        return np.sum((c - m) ** 2, axis=1)
    if bounds == "sum":
        return np.sum(np.abs(c - m), axis=1)
    if bounds == "max":
        return np.max(np.abs(c - m), axis=1)
    if bounds == "angles":
        return np.sum((np.arccos(np.clip(c, -1.0, 1.0))
                       - np.arccos(np.clip(m, -1.0, 1.0))) ** 2, axis=1)
    raise EvalError(f"bounds must be one of {', '.join(BOUNDS)}; got {bounds!r}")


def _in_region(P, band, heights):
    h = P[:, 2]
    return (np.abs(cylinder_distance(P)) <= band) & (h >= heights[0]) & (h <= heights[1])


def sample_moves(rng, P0, move, shape="ball", heights=HEIGHTS, max_rounds=400):
    """Per previous estimate (n, 3), a camera within ``move`` of it, |d| <= BAND, heights in
    ``heights``: uniform in the ball ("ball", :func:`sample_near`), on its sphere ("sphere") or
    per coordinate in the cube ("cube")."""
    if shape == "ball":
        return sample_near(rng, P0, move, heights=heights)
    out = np.empty_like(P0)
    todo = np.arange(len(P0))
    for _ in range(max_rounds):
        if not todo.size:
            return out
        if shape == "sphere":
            u = rng.normal(size=(todo.size, 3))
            step = move * u / np.linalg.norm(u, axis=1)[:, None]
        elif shape == "cube":
            step = rng.uniform(-move, move, (todo.size, 3))
        else:
            raise EvalError(f"move must be one of {', '.join(MOVES)}; got {shape!r}")
        C = P0[todo] + step
        ok = _in_region(C, BAND, heights)
        out[todo[ok]] = C[ok]
        todo = todo[~ok]
    raise EvalError(f"could not place {todo.size} cameras {shape}-wise within {move} of their "
                    "previous positions")


def sample_trials(rng, n, move, reading: Reading = Reading(), max_rounds=400):
    """Previous estimates and cameras (each (n, 3) canonical) as the reading samples them.

    The default reading draws exactly as :func:`simulate` does (same generator calls)."""
    lim = HEIGHTS if reading.heights == "both" else (-math.inf, math.inf)
    band = reading.previous_band
    if reading.move != "pairs":
        P0 = sample_band(rng, n, band=band)
        return P0, sample_moves(rng, P0, move, reading.move, heights=lim)
    P0, C1 = np.empty((n, 3)), np.empty((n, 3))
    todo = np.arange(n)
    for _ in range(max_rounds):
        if not todo.size:
            return P0, C1
        p = sample_band(rng, todo.size, band=band)
        c = p + rng.uniform(-move, move, (todo.size, 3))  # same volume for every p: pairs uniform
        ok = (np.sum((c - p) ** 2, axis=1) <= move * move) & _in_region(c, BAND, lim)
        P0[todo[ok]], C1[todo[ok]] = p[ok], c[ok]
        todo = todo[~ok]
    raise EvalError(f"could not draw {todo.size} pairs within {move} of each other")


def _average(values, mask, statistic):
    if not np.any(mask):
        return math.nan
    v = values[mask]
    return float(np.mean(v)) if statistic == "mean" else float(np.sqrt(np.mean(v * v)))


def _within(d, lo, hi):
    return (d >= lo) & ((d < hi) | ((hi == BAND) & (d <= hi)))


class _Sample:
    """One sampling reading's trials, and what every lock reading shares on them."""

    def __init__(self, P0, C1, G0, G1, cyl, points):
        k = cyl.canonical
        d_prev, d_cam = np.abs(cylinder_distance(P0)), np.abs(cylinder_distance(C1))
        self.near, self.far = _within(d_cam, 0.0, 0.01), _within(d_cam, 0.03, BAND)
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


def _draw(seed, n, reading: Reading):
    """The trials of section 5.3 and of the Grunert comparison as the reading samples them,
    from the same generators as :func:`simulate`: (P0, C1, G0, G1), canonical (n, 3) each."""
    rng_main, _, rng_grunert = (np.random.default_rng(s)
                                for s in np.random.SeedSequence(int(seed)).spawn(3))
    P0, C1 = sample_trials(rng_main, n, MOVE, reading)
    G0, G1 = sample_trials(rng_grunert, n, GRUNERT_MOVE, reading)
    return P0, C1, G0, G1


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
                        lock_vals[a, b, c, 2 * i] = _pct(locked, base & in_bin)
                        lock_vals[a, b, c, 2 * i + 1] = _average(e, sel & in_bin, stat)
        g_mis = cosine_mismatch(s.g_cos, g_lc, bounds)
        g_vals = np.empty(g_shape)
        everyone = np.ones(len(s.g_err), bool)
        for c, stat in enumerate(STATISTICS):
            plain = _average(s.g_err, everyone, stat)
            for a, near in enumerate(GRUNERT_NEAR):
                for d, costol in enumerate(GRUNERT_COSTOLS):
                    g_locked = s.g_near[near] & (g_mis <= costol)
                    e = np.where(g_locked, g_lock_err, s.g_err)
                    for b, eover in enumerate(GRUNERT_ERRORS_OVER):
                        g_vals[c, a, b, d] = (plain, _average(e, everyone if eover == "all"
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
    _check_arguments(trials, seed)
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
        drawn = _draw(seed, int(trials), Reading(move=MOVES[mi], heights=HEIGHT_LIMITS[hi],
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


def format_readings(sweep: dict, rows=None) -> str:
    """The readings table: one row per reading (the switches that differ from the baseline;
    the default marked), one column per printed number; a cell within MATCH of the paper's
    number is marked '*'."""
    rows = readings_shown(sweep) if rows is None else rows
    labels = [reading_of(sweep, r).label() + (" [default]" if r == sweep["default"] else "")
              for r in rows]
    title = "reading (switches that differ from the baseline)"
    w = max(len(title), *map(len, labels))
    head = f"{title:<{w}}  " + "  ".join(f"{n:>12}" for n in NUMBER_NAMES) + "  within"
    paper = f"{'paper (section 5.4)':<{w}}  " + "  ".join(f"{_fmt(p):>12}" for p in PAPER_NUMBERS)
    lines = [head, paper, "-" * len(head)]
    for r, label in zip(rows, labels):
        cells = []
        for v, p in zip(sweep["values"][r], PAPER_NUMBERS):
            mark = "*" if math.isfinite(v) and abs(v / p - 1.0) <= MATCH else " "
            cells.append(f"{_fmt(float(v)) + mark:>12}")
        lines.append(f"{label:<{w}}  " + "  ".join(cells) + f"  {int(sweep['hits'][r])}/6")
    return "\n".join(lines)


def write_readings_csv(sweep: dict, path) -> str:
    """Every reading of the sweep as one CSV row: its switches and the six numbers."""
    names = list(sweep["switches"])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*names, *NUMBER_NAMES, "within_15_percent", "changes_from_baseline",
                    "log_distance"])
        for r in range(len(sweep["values"])):
            lv = [sweep["switches"][n][i] for n, i in zip(names, sweep["levels"][r])]
            w.writerow([*lv, *(f"{v:.6g}" for v in sweep["values"][r]), int(sweep["hits"][r]),
                        int(sweep["changes"][r]), f"{sweep['distance'][r]:.6g}"])
    return str(path)


# ---------------------------------------------------------------------------------------------
# Output: the table, simulate.json and the figures
# ---------------------------------------------------------------------------------------------
def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, float) and math.isnan(v):
        return "n/a"
    return f"{v:.4g}"


def format_table(rows) -> str:
    """The rows as a plain-text table: quantity, ours, paper."""
    w = max(len(r["quantity"]) for r in rows)
    lines = [f"{'quantity':<{w}}  {'ours':>9}  {'paper':>7}", "-" * (w + 20)]
    for r in rows:
        lines.append(f"{r['quantity']:<{w}}  {_fmt(r['ours']):>9}  {_fmt(r['paper']):>7}")
    return "\n".join(lines)


def _json_safe(v):
    if isinstance(v, float):
        return None if not math.isfinite(v) else v
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    return v


def write_outputs(result: dict, out_dir) -> list[str]:
    """Write ``simulate.json`` and the figures into out_dir; returns the paths written."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise EvalError(f"cannot create the output folder {out}: {exc}") from None
    doc = {"rows": result["rows"], "trials": result["trials"], "seed": result["seed"],
           "setup": result["setup"], "counts": result["counts"], "curves": result["curves"]}
    path = out / "simulate.json"
    path.write_text(json.dumps(_json_safe(doc), indent=1) + "\n")
    return [str(path)] + plot_figures(result["curves"], out)


def write_series(curves: dict, out_dir) -> list[str]:
    """Each figure's series as CSV beside its PNG (same name, ``.csv``): one row per curve and
    bin, distances in R (bin edges), rates in %, errors in R, and the trials in the bin."""
    out = Path(out_dir)
    files = []

    def write(name, header, rows):
        p = out / name
        with open(p, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            w.writerows(rows)
        files.append(str(p))

    def num(v):
        return "" if v is None or not math.isfinite(v) else f"{v:.8g}"

    f5 = curves["fig5"]
    e = f5["x_edges"]
    write("fig5_lockings.csv", ["series", "camera_from_R", "camera_to_R", "lockings_percent",
                                "trials"],
          [[name, num(e[i]), num(e[i + 1]), num(s["percent"][i]), s["count"][i]]
           for name, s in f5["series"].items() for i in range(len(e) - 1)])
    for key, name, x_name, y_name in (
            ("fig6", "fig6_unlocked.csv", "previous", "camera"),
            ("fig7", "fig7_two_iterations.csv", "previous", "camera"),
            ("fig8", "fig8_locked.csv", "previous", "camera"),
            ("fig9", "fig9_exit.csv", "camera_when_locked", "moved_camera")):
        f = curves[key]
        xe, ye = f["x_edges"], f["y_edges"]
        extra = ["exit_percent"] if key == "fig9" else []
        rows = []
        for who in ("paper", "default tracker"):
            g = f[who]
            for iy in range(len(ye) - 1):
                for ix in range(len(xe) - 1):
                    row = [who, num(xe[ix]), num(xe[ix + 1]), num(ye[iy]), num(ye[iy + 1]),
                           num(g["mean"][iy][ix]), g["count"][iy][ix]]
                    if extra:
                        row.append(num(g["exit_percent"][iy]))
                    rows.append(row)
        write(name, ["method", f"{x_name}_from_R", f"{x_name}_to_R", f"{y_name}_from_R",
                     f"{y_name}_to_R", "mean_error_R", "trials", *extra], rows)
    g = curves["grunert"]
    e = g["x_edges"]
    write("grunert_locking.csv", ["method", "camera_from_R", "camera_to_R", "mean_error_R",
                                  "trials"],
          [[name, num(e[i]), num(e[i + 1]), num(g[name]["mean"][i]), g[name]["count"][i]]
           for name in ("Grunert", "Grunert with locking") for i in range(len(e) - 1)])
    return files


# Mathematica's default plot colours (the paper's figures were made with it).
_COLOURS = ("#5e81b5", "#e19c24", "#8fb032", "#eb6235", "#8778b3", "#c56e1a")


def _axes_style(ax):
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.tick_params(direction="out", labelsize=8)


def _centres(edges):
    e = np.asarray(edges)
    return 0.5 * (e[:-1] + e[1:])


def plot_figures(curves: dict, out_dir) -> list[str]:
    """The paper's Figures 5 to 9 and the Grunert comparison as PNGs in out_dir."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    files = []

    def save(fig, name, caption):
        fig.text(0.5, 0.01, caption, ha="center", va="bottom", fontsize=9)
        fig.tight_layout(rect=(0, 0.06, 1, 1))
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(str(p))

    # Figure 5
    f5 = curves["fig5"]
    x = _centres(f5["x_edges"])
    fig, ax = plt.subplots(figsize=(6.8, 3.9))
    for (name, s), col in zip(f5["series"].items(), _COLOURS):
        ax.plot(x, s["percent"], "o-", color=col, ms=4, lw=1.4, label=name)
    ax.plot([x[0], x[-1]], [PAPER_LOOSE_LOCK_NEAR_PCT, PAPER_LOOSE_LOCK_FAR_PCT], "s",
            mfc="none", mec="black", ms=7, label="paper's reported values, COSTOL = 5e-4")
    ax.set_xlim(0, BAND)
    ax.set_ylim(0, 105)
    ax.set_xlabel("distance of the camera to the cylinder (R)", fontsize=9)
    ax.set_ylabel("% lockings", fontsize=9)
    ax.legend(fontsize=7, frameon=False, loc="lower left")
    _axes_style(ax)
    save(fig, "fig5_lockings.png", "Figure 5: % lockings based on distance to cylinder "
                                   f"(previous estimate within {CLOSE} R)")

    def error_figure(key, name, caption, xlabel, series_label):
        f = curves[key]
        x = _centres(f["x_edges"])
        fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.7), sharey=True)
        for ax, who in zip(axes, ("paper", "default tracker")):
            mean = np.asarray(f[who]["mean"], dtype=float)
            for i, (row, col) in enumerate(zip(mean, _COLOURS)):
                lo, hi = f["y_edges"][i], f["y_edges"][i + 1]
                ax.plot(x, row, "o-", color=col, ms=3.5, lw=1.3,
                        label=f"{series_label} {lo:.2f}-{hi:.2f}")
            ax.set_yscale("log")
            ax.set_xlabel(xlabel, fontsize=9)
            ax.set_title("paper's algorithm" if who == "paper" else "our default tracker",
                         fontsize=9)
            _axes_style(ax)
        axes[0].set_ylabel("average error (R)", fontsize=9)
        axes[0].legend(fontsize=7, frameon=False, loc="best")
        save(fig, name, caption)

    prev = "distance of the previous estimate to the cylinder (R)"
    error_figure("fig6", "fig6_unlocked.png", "Figure 6: Average errors in unlocked cases",
                 prev, "camera")
    error_figure("fig7", "fig7_two_iterations.png",
                 "Figure 7: Average errors after two iterations (camera stopped)", prev, "camera")
    error_figure("fig8", "fig8_locked.png", "Figure 8: Average errors in locked cases", prev,
                 "camera")
    error_figure("fig9", "fig9_exit.png",
                 "Figure 9: Average errors after leaving cylinder (oracle choice)",
                 "distance of the camera when the track locked (R)", "moved camera")

    # Grunert with and without locking
    g = curves["grunert"]
    x = _centres(g["x_edges"])
    fig, ax = plt.subplots(figsize=(6.8, 3.9))
    for (name, col) in zip(("Grunert", "Grunert with locking"), _COLOURS):
        ax.plot(x, g[name]["mean"], "o-", color=col, ms=4, lw=1.4, label=name)
    ax.set_xlim(0, BAND)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("distance of the camera to the cylinder (R)", fontsize=9)
    ax.set_ylabel("average error (R)", fontsize=9)
    ax.legend(fontsize=8, frameon=False, loc="upper left")
    _axes_style(ax)
    save(fig, "grunert_locking.png", "Grunert with and without locking (previous estimate "
                                     "within 0.01 R, moves within 0.5 R)")
    return files
