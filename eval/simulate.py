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

Choices the paper leaves open, made here: positions are uniform in volume; the camera's
orientation is the identity (the cosines, hence every position estimate, do not depend on it);
Grunert's method is the quartic of :mod:`track.grunert` with positions from system (2), not
Newton-refined ("as specified in his original paper"), and a trial where it finds no solution
keeps the previous estimate.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from track import DangerCylinder, RieckTracker, TrackerConfig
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
          "default tracker, two iterations", "Grunert with and without locking")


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


def simulate(trials: int = 500_000, seed: int = 0, out_dir=None, progress: bool = True) -> dict:
    """Run the paper's simulations and compare with its reported numbers.

    Parameters
    ----------
    trials : trials of section 5.3 (the paper: 500,000); the Grunert comparison draws as many.
    seed : seed of all random draws (the same seed gives the same numbers).
    out_dir : where to write ``simulate.json`` and the PNG figures (None: nothing written).
    progress : show a progress bar over the stages.

    Returns
    -------
    dict with ``rows`` (``{"quantity", "ours", "paper"}``; ``paper`` None where the paper shows
    only a figure; ``ours`` NaN where no trial fell in the bin), ``curves`` (the binned data of
    the figures), ``counts``, ``trials``, ``seed``, ``timing`` (seconds: ``simulation``,
    ``plots``) and, with ``out_dir``, ``files``.
    """
    _check_arguments(trials, seed)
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
    P0 = sample_band(rng_main, n)
    C1 = sample_near(rng_main, P0, MOVE)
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
    pts, mis = lock_points(cos1, side1, k)
    mismatch = np.full(n, np.inf)
    mismatch[j] = mis
    lock_err = np.full(n, np.nan)
    lock_err[j] = np.linalg.norm(pts - C1[j], axis=1)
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
    G0 = sample_band(rng_grunert, n)
    G1 = sample_near(rng_grunert, G0, GRUNERT_MOVE)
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
    bar.close()
    t_sim = time.perf_counter() - t_start
    stage_s[STAGES[-1]] = time.perf_counter() - clock[0]

    # -- figures' data and the table ------------------------------------------------------------
    curves = _curves(paper, ours, sweep, paper_frame, may_lock, d_prev, d_cam, d_away,
                     err_g, err_gl, dg_prev, dg_cam)
    rows = _rows(paper, ours, sweep[COSTOL_LOOSE], lock_err, paper_frame, may_lock, d_prev,
                 d_cam, d_away,
                 err_g, err_gl, err_gl1, g_locked, g_plain[1], dg_prev, dg_cam)
    result = dict(
        trials=n, seed=int(seed), rows=rows, curves=curves,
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


def _rows(paper, ours, loose_locked, lock_err, paper_frame, may_lock, d_prev, d_cam, d_away,
          err_g, err_gl, err_gl1, g_locked, g_found, dg_prev, dg_cam) -> list[dict]:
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
    for (lo, hi), p_lock, p_err in ((bands[0], PAPER_LOOSE_LOCK_NEAR_PCT, PAPER_LOOSE_ERROR_NEAR),
                                    (bands[-1], PAPER_LOOSE_LOCK_FAR_PCT, PAPER_LOOSE_ERROR_FAR)):
        m = may_lock & within(d_cam, lo, hi)
        rows.append(_row(f"COSTOL 5e-4: lockings %, cam {rng(lo, hi)}, prev <= {CLOSE}",
                         _pct(loose_locked, m), p_lock))
        rows.append(_row(f"COSTOL 5e-4: lockings %, cam {rng(lo, hi)}, any prev (<= {BAND})",
                         _pct(loose_locked, within(d_cam, lo, hi)), p_lock))
        rows.append(_row(f"COSTOL 5e-4: mean error of those lockings, cam {rng(lo, hi)}",
                         _mean(lock_err, m & loose_locked), p_err))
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
    rows.append(_row(f"Grunert (nearest prev): mean error, {what}", _mean(err_g, m),
                     PAPER_GRUNERT_ERROR))
    rows.append(_row(f"Grunert with locking: mean error, {what}", _mean(err_gl, m),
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
