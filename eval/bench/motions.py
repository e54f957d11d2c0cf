"""Trackers on seven camera motions near the danger cylinder, with bearing noise, as a table.

    python -m eval.bench.motions [--runs 50] [--frames 200] [--layouts 10] [--seed 0]
                                 [--methods rieck rieck-rules ...] [--motions along-arc ...]
                                 [--noise 1e-5 5e-5]

Each motion is built in the canonical frame of the danger cylinder (units of the circumradius
R: the cylinder is x^2 + y^2 = 1, the control points lie in z = 0) and mapped to the world:

``along-arc``
    on the cylinder (rho = 1), going round it at 0.5 deg per frame at constant height;
``weave``
    an orbit weaving through the cylinder, rho = 1 + 0.05 sin(2 pi t / period) (period 40-80
    frames), phi advancing 0.3-0.7 deg per frame;
``random-walk``
    a smooth random walk started on the cylinder (velocity an exponentially smoothed Gaussian
    process, typical speed 0.003-0.006 R per frame);
``rest-leave``
    exactly still on the cylinder for the first half, then leaving radially (outwards or
    inwards) at 0.005-0.01 R per frame;
``radial-slow``
    a straight radial crossing at 0.01 R per frame, crossing the cylinder near the middle;
``along-axis``
    on the cylinder, moving parallel to its axis at 0.005-0.01 R per frame, reflected at the
    heights 1.5 R and 3.5 R;
``oblique-fast``
    0.06 R per frame at 30-60 deg from radial, the radial component reflected at rho = 0.6 and
    rho = 1.4, so the camera crosses the cylinder many times.

Every run draws a height of 1.5-3.5 R above the control points' plane and a starting angle phi.
Runs are grouped by layout (``--layouts`` groups; three control points on a circle of radius
1-2 m in the world z = 0 plane, every chord at least 0.25 R); one batched tracker per method and
layout tracks the group's runs (one tracker per run when the tracker refuses a batch). The
camera looks at the control points' centroid. Bearings are exact, plus isotropic angular noise:
``rng.normal(scale=sigma, size=B.shape)`` added to the unit bearings, which are then
renormalised. Every tracker is reset at the true position of frame 0 and steps every frame,
frame 0 included. ``--start-velocity`` also gives the trackers that take one the true velocity:
a camera that starts on the cylinder leaves it by a side that its frames alone cannot tell.
``--lost`` lists every run with a frame more than 0.5 R off after the table: where it first went
more than 0.1 R off, and whether that frame's cosines separate the camera's solution from its
mirror's (:func:`mirror_barrier`).

Columns, per noise level, motion and method: the median and 95th percentile of the position
error (units of R) over all frames of all runs, the share of frames more than 0.1 R off, the
share of runs with a frame more than 0.5 R off, and the 95 % coverage of the tracker's
covariance (share of frames with e^T Sigma^-1 e <= 7.8147, the chi-square 95 % quantile with 3
degrees of freedom; "-" for a tracker that gives no covariance). The last rows of each noise
level pool all motions; their runs > 0.5 R column is the worst motion's share, and the motion is
named beside it.
"""

from __future__ import annotations

import argparse
import inspect
import sys
import time

import numpy as np

from eval.metrics import CHI2_3DOF_95
from track import DangerCylinder
from track.testing import bearings, look_at

# the table's numbers and the lost runs' diagnosis, part of this module's API too
from .lost_runs import format_lost, lost_run, mirror_barrier  # noqa: F401
from .motion_metrics import (FRAME_OFF_R, RUN_LOST_R, coverage, error_quantile,  # noqa: F401
                             mahalanobis_sq, position_errors, share_frames_over,
                             share_runs_over, summarize)

#: The motions, in table order.
MOTIONS = ("along-arc", "weave", "random-walk", "rest-leave", "radial-slow", "along-axis",
           "oblique-fast")

#: The methods of a plain run.
DEFAULT_METHODS = ("rieck", "rieck-rules", "rieck-paper", "gao-chen+cv+hold", "poselib+cv")

#: Bearing noise levels (rad per axis) of a plain run.
DEFAULT_NOISE_RAD = (1e-5, 5e-5)

#: Heights of the camera above the control points' plane (units of R).
HEIGHTS_R = (1.5, 3.5)



# -- motions -----------------------------------------------------------------------------------

def reflect(u, lo: float, hi: float) -> np.ndarray:
    """Fold values ``u`` into [lo, hi] by reflection at both ends (a triangle wave).

    A path ``u(t)`` that would leave the interval bounces back into it instead, keeping the
    magnitude of its rate of change.
    """
    width = hi - lo
    m = np.mod(np.asarray(u, dtype=float) - lo, 2.0 * width)
    return lo + np.where(m <= width, m, 2.0 * width - m)


def _cylindrical(rho, phi, z) -> np.ndarray:
    """Canonical positions (frames, 3) from cylindrical coordinates (units of R, radians)."""
    rho, phi, z = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (rho, phi, z)))
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=-1)


def motion_path(name: str, rng: np.random.Generator, frames: int) -> np.ndarray:
    """The canonical camera centres C_can (frames, 3) of one run of motion ``name`` (one of
    :data:`MOTIONS`), in units of R (the cylinder is x^2 + y^2 = 1, z the height above the
    control points' plane); every random choice of the run (height, starting angle, direction,
    speeds, the random walk's velocity) comes from ``rng``. ``rest-leave`` inwards and
    ``radial-slow`` move along a line through the axis, which they reach only at the run's end.
    """
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    k = np.arange(frames, dtype=float)
    z0_R = rng.uniform(*HEIGHTS_R)
    phi0 = rng.uniform(-np.pi, np.pi)
    sign = rng.choice([-1.0, 1.0])
    if name == "along-arc":
        return _cylindrical(1.0, phi0 + sign * np.radians(0.5) * k, z0_R)
    if name == "weave":
        period = rng.uniform(40.0, 80.0)
        rate = np.radians(rng.uniform(0.3, 0.7))
        rho = 1.0 + 0.05 * np.sin(2.0 * np.pi * k / period)
        return _cylindrical(rho, phi0 + sign * rate * k, z0_R)
    if name == "random-walk":
        speed_R = rng.uniform(0.003, 0.006)       # RMS speed per frame
        a = 0.95                                  # velocity correlation per frame (~20 frames)
        v = np.empty((frames, 3))
        v[0] = rng.normal(scale=speed_R / np.sqrt(3.0), size=3)
        kicks = rng.normal(scale=np.sqrt(1.0 - a * a) * speed_R / np.sqrt(3.0), size=(frames, 3))
        for i in range(1, frames):
            v[i] = a * v[i - 1] + kicks[i]
        start = _cylindrical(1.0, phi0, z0_R)
        C_can = start + np.concatenate([np.zeros((1, 3)), np.cumsum(v[1:], axis=0)])
        C_can[:, 2] = reflect(C_can[:, 2], *HEIGHTS_R)
        return C_can
    if name == "rest-leave":
        speed_R = rng.uniform(0.005, 0.01)
        half = frames // 2
        moved = np.maximum(k - (half - 1), 0.0)  # frames 0 .. half-1 still, then moving
        return _cylindrical(1.0 + sign * speed_R * moved, phi0, z0_R)
    if name == "radial-slow":
        speed_R = 0.01
        k_cross = (frames - 1) / 2.0 + rng.uniform(-0.5, 0.5)
        return _cylindrical(1.0 + sign * speed_R * (k - k_cross), phi0, z0_R)
    if name == "along-axis":
        speed_R = rng.uniform(0.005, 0.01)
        return _cylindrical(1.0, phi0, reflect(z0_R + sign * speed_R * k, *HEIGHTS_R))
    if name == "oblique-fast":
        speed_R = 0.06
        angle = np.radians(rng.uniform(30.0, 60.0))  # from radial
        rho = reflect(rng.uniform(0.6, 1.4) + sign * speed_R * np.cos(angle) * k, 0.6, 1.4)
        turn = rng.choice([-1.0, 1.0])
        rho_mid = 0.5 * (rho[1:] + rho[:-1])
        phi = phi0 + turn * np.concatenate(
            [[0.0], np.cumsum(speed_R * np.sin(angle) / rho_mid)])  # arc length / radius
        return _cylindrical(rho, phi, z0_R)
    raise ValueError(f"unknown motion {name!r}: use one of {', '.join(MOTIONS)}")


def random_layout(rng: np.random.Generator, min_chord_R: float = 0.25) -> np.ndarray:
    """Three control points (3, 3) on a circle in the world plane z = 0.

    The circumradius is 1-2 m, the centre within 1 m of the origin, and every chord at least
    ``min_chord_R`` times the radius.
    """
    radius_m = rng.uniform(1.0, 2.0)
    centre_m = np.append(rng.uniform(-1.0, 1.0, 2), 0.0)
    while True:
        ang = rng.uniform(-np.pi, np.pi, 3)
        unit = np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], axis=1)
        chords = np.linalg.norm(unit[[0, 1, 2]] - unit[[1, 2, 0]], axis=1)
        if chords.min() >= min_chord_R:
            return centre_m + radius_m * unit


def noisy_bearings(points_world, C_world, R_world_cam, sigma_rad: float,
                   rng: np.random.Generator) -> np.ndarray:
    """Unit bearings (..., 3, 3) with isotropic angular noise of ``sigma_rad`` per axis."""
    B = bearings(points_world, C_world, R_world_cam)
    if sigma_rad > 0:
        B = B + rng.normal(scale=sigma_rad, size=B.shape)
        B /= np.linalg.norm(B, axis=-1, keepdims=True)
    return B


# -- running -----------------------------------------------------------------------------------

def _split(total: int, parts: int) -> list[int]:
    """``total`` runs into ``parts`` groups as evenly as possible (no empty group)."""
    parts = max(1, min(parts, total))
    return [total // parts + (i < total % parts) for i in range(parts)]


def _reset(tracker, C0_world, V0_world):
    """Reset at C0_world, and with the velocity V0_world where given and the tracker takes one."""
    if V0_world is not None and "velocity_world" in inspect.signature(tracker.reset).parameters:
        tracker.reset(C0_world, velocity_world=V0_world)
    else:
        tracker.reset(C0_world)


def _track(name: str, points_world, C_true_world, B_cam, noise_rad=None,
           start_velocity: bool = False):
    """Track one layout's runs with method ``name`` (told the bearing noise ``noise_rad``,
    which only the filter uses, as a user sets it from the detector's pixel noise). With
    ``start_velocity`` a tracker whose reset takes a velocity is also given the true one of
    frame 0 (C[1] - C[0]).

    C_true_world (N, F, 3), B_cam (N, F, 3, 3). Returns C_est_world (N, F, 3) and the
    covariances (N, F, 3, 3) with NaN where a frame has none, or None when no frame has one.
    """
    from eval.methods import make_tracker, uses_truth

    N, F = C_true_world.shape[:2]
    C_est = np.full((N, F, 3), np.nan)
    cov = np.full((N, F, 3, 3), np.nan)
    any_cov = False
    trk = make_tracker(name, points_world, bearing_noise_rad=noise_rad)
    V0 = None
    if start_velocity and F > 1:
        V0 = C_true_world[:, 1] - C_true_world[:, 0]
    try:
        _reset(trk, C_true_world[:, 0], V0)
        trackers = None
    except Exception:  # noqa: BLE001 - a tracker without batches: one per run
        trackers = [make_tracker(name, points_world, bearing_noise_rad=noise_rad)
                    for _ in range(N)]
        for n, t in enumerate(trackers):
            _reset(t, C_true_world[n, 0], None if V0 is None else V0[n])
    truth = uses_truth(trk)
    for f in range(F):
        if trackers is None:
            kw = {"C_true_world": C_true_world[:, f]} if truth else {}
            est = trk.step(B_cam[:, f], **kw)
            C_est[:, f] = est.C_world
            if est.covariance is not None:
                cov[:, f] = est.covariance
                any_cov = True
        else:
            for n, t in enumerate(trackers):
                kw = {"C_true_world": C_true_world[n, f]} if truth else {}
                est = t.step(B_cam[n, f], **kw)
                C_est[n, f] = est.C_world
                if est.covariance is not None:
                    cov[n, f] = est.covariance
                    any_cov = True
    return C_est, (cov if any_cov else None)


def layout_runs(motion: str, sigma_rad: float, layout: int, n_runs: int, frames: int,
                seed: int):
    """The runs of one layout group as :func:`simulate_motion` draws them: the control points
    (3, 3), the true centres (n_runs, frames, 3), the orientations (n_runs, frames, 3, 3) and
    the noisy bearings (n_runs, frames, 3, 3). The layout depends on (seed, layout), the paths
    also on the motion, the noise also on the noise level."""
    m_idx = MOTIONS.index(motion)
    points_world = random_layout(np.random.default_rng([seed, 0, layout]))
    cyl = DangerCylinder(points_world)
    path_rng = np.random.default_rng([seed, 1, m_idx, layout])
    C_can = np.stack([motion_path(motion, path_rng, frames) for _ in range(n_runs)])
    C_true_world = cyl.to_world(C_can)
    R_world_cam = look_at(C_true_world, points_world.mean(axis=0), cyl.axis_world)
    noise_key = int(round(sigma_rad * 1e12))
    B_cam = noisy_bearings(points_world, C_true_world, R_world_cam, sigma_rad,
                           np.random.default_rng([seed, 2, m_idx, layout, noise_key]))
    return points_world, C_true_world, R_world_cam, B_cam


def simulate_motion(motion: str, methods, sigma_rad: float, runs: int, frames: int,
                    layouts: int, seed: int, progress=None, start_velocity: bool = False,
                    lost: list | None = None) -> dict:
    """Track ``runs`` runs of one motion at one noise level with every method.

    The layouts depend on the seed only (every motion uses the same ones), the paths on (seed,
    motion), the noise also on the noise level: every method and noise level sees the same
    paths, and every method the same noise. ``lost``, a list, gets one dict per run with a
    frame more than RUN_LOST_R off (:func:`lost_run`).

    Returns
    -------
    dict method -> (errors_R (runs, frames), mahalanobis_sq (runs, frames) with NaN where a
    frame has no covariance, or None when the method gives none).
    """
    per_method = {m: ([], []) for m in methods}
    for g, n_runs in enumerate(_split(runs, layouts)):
        points_world, C_true_world, R_world_cam, B_cam = layout_runs(motion, sigma_rad, g,
                                                                     n_runs, frames, seed)
        cyl = DangerCylinder(points_world)
        for method in methods:
            C_est, cov = _track(method, points_world, C_true_world, B_cam, sigma_rad,
                                start_velocity)
            errors = position_errors(C_est, C_true_world, cyl.radius)
            per_method[method][0].append(errors)
            if lost is not None:
                for n in np.nonzero(np.any(errors > RUN_LOST_R, axis=1))[0]:
                    lost.append(lost_run(points_world, C_true_world[n], R_world_cam[n],
                                         errors[n], sigma_rad) | dict(
                        noise_rad=sigma_rad, motion=motion, method=method, layout=g,
                        run=int(n)))
            if cov is not None:
                per_method[method][1].append(mahalanobis_sq(C_est - C_true_world, cov))
                # frames without a covariance stay NaN (not covered)
                per_method[method][1][-1][np.isnan(cov).any(axis=(-1, -2))] = np.nan
            else:
                per_method[method][1].append(None)
            if progress is not None:
                progress.update(1)
    out = {}
    for method, (errs, d2s) in per_method.items():
        e = np.concatenate(errs)
        if all(d is None for d in d2s):
            d2 = None
        else:
            d2 = np.concatenate([np.full(err.shape, np.nan) if d is None else d
                                 for err, d in zip(errs, d2s)])
        out[method] = (e, d2)
    return out


def benchmark_rows(methods=DEFAULT_METHODS, motions=MOTIONS, noise_rad=DEFAULT_NOISE_RAD,
                   runs: int = 50, frames: int = 200, layouts: int = 10, seed: int = 0,
                   progress: bool = False, start_velocity: bool = False,
                   lost: list | None = None) -> list[dict]:
    """The table as data: one dict per (noise, motion, method), then per (noise, method) over all
    motions. ``lost``, a list, gets the lost runs (:func:`simulate_motion`).

    Each row has ``noise_rad``, ``motion`` (``"all"`` for the pooled rows), ``method``,
    ``median_R``, ``p95_R``, ``frames_over_0.1R``, ``runs_over_0.5R`` and ``coverage95`` (None
    without covariance). A pooled row's ``runs_over_0.5R`` is the worst motion's share and
    ``worst_motion`` names it; its other numbers pool the frames of all motions.
    """
    methods, motions = list(methods), list(motions)
    for m in motions:
        if m not in MOTIONS:
            raise ValueError(f"unknown motion {m!r}: use one of {', '.join(MOTIONS)}")
    bar = None
    if progress:
        from tqdm import tqdm
        n_groups = len(_split(runs, layouts))
        bar = tqdm(total=len(noise_rad) * len(motions) * n_groups * len(methods),
                   desc="motions", unit="track", file=sys.stderr)
    rows = []
    try:
        for sigma in noise_rad:
            pooled = {m: ([], [], []) for m in methods}
            for motion in motions:
                if bar is not None:
                    bar.set_postfix_str(f"{motion} sigma={sigma:g}")
                res = simulate_motion(motion, methods, sigma, runs, frames, layouts, seed, bar,
                                      start_velocity, lost)
                for method in methods:
                    e, d2 = res[method]
                    row = {"noise_rad": sigma, "motion": motion, "method": method}
                    row.update(summarize(e, d2))
                    rows.append(row)
                    pooled[method][0].append(e)
                    pooled[method][1].append(np.full(e.shape, np.nan) if d2 is None else d2)
                    pooled[method][2].append((row["runs_over_0.5R"], motion))
            for method in methods:
                errs, d2s, shares = pooled[method]
                e = np.concatenate([x.ravel() for x in errs])
                d2 = np.concatenate([x.ravel() for x in d2s])
                worst_share, worst_motion = max(shares, key=lambda t: t[0])
                row = {"noise_rad": sigma, "motion": "all", "method": method,
                       "median_R": error_quantile(e, 0.5), "p95_R": error_quantile(e, 0.95),
                       "frames_over_0.1R": share_frames_over(e),
                       "runs_over_0.5R": worst_share, "worst_motion": worst_motion,
                       "coverage95": coverage(d2)}
                rows.append(row)
    finally:
        if bar is not None:
            bar.close()
    return rows


def format_table(rows) -> str:
    """The rows of :func:`benchmark_rows` as a fixed-width text table."""
    def num(x):
        if x is None:
            return "-"
        if not np.isfinite(x):
            return "inf"
        return f"{x:.2e}" if x < 1e-2 else f"{x:.3f}"

    def share(x):
        return "-" if x is None else f"{100.0 * x:.1f}%"

    head = (f"{'noise':>7}  {'motion':<13} {'method':<18} {'median R':>9} {'p95 R':>9} "
            f"{'>0.1R fr':>9} {'>0.5R run':>9} {'cov95':>7}  worst motion")
    lines = [head, "-" * len(head)]
    last = None
    for r in rows:
        key = (r["noise_rad"], r["motion"])
        if last is not None and key != last:
            lines.append("")
        last = key
        lines.append(f"{r['noise_rad']:7.0e}  {r['motion']:<13} {r['method']:<18} "
                     f"{num(r['median_R']):>9} {num(r['p95_R']):>9} "
                     f"{share(r['frames_over_0.1R']):>9} {share(r['runs_over_0.5R']):>9} "
                     f"{share(r['coverage95']):>7}  {r.get('worst_motion', '')}".rstrip())
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m eval.bench.motions", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=50, help="runs per motion (default 50)")
    parser.add_argument("--frames", type=int, default=200, help="frames per run (default 200)")
    parser.add_argument("--layouts", type=int, default=10,
                        help="control-point layouts the runs are split over; one batched "
                             "tracker per layout (default 10)")
    parser.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS),
                        help="method names of eval.methods (default: " + " ".join(DEFAULT_METHODS) + ")")
    parser.add_argument("--motions", nargs="+", default=list(MOTIONS), choices=MOTIONS,
                        metavar="MOTION", help="motions to run (default: all seven)")
    parser.add_argument("--noise", nargs="+", type=float, default=list(DEFAULT_NOISE_RAD),
                        help="bearing noise levels, rad per axis (default: 1e-5 5e-5)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--start-velocity", action="store_true",
                        help="also give the trackers that take one (rieck) the true velocity "
                             "of frame 0 at the reset: separates what a start on the cylinder "
                             "leaves to chance from what tracking loses")
    parser.add_argument("--lost", action="store_true",
                        help="after the table, list every run with a frame more than 0.5 R off: "
                             "its layout and run, the first frame more than 0.1 R off, and "
                             "there the distance to the mirror solution and the highest "
                             "cosine cost (chi-square) along the valley between the two; "
                             "below about 1 that frame does not separate them")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.frames < 1 or args.layouts < 1:
        parser.error("--runs, --frames and --layouts must be >= 1")
    from eval.methods import check_methods
    try:
        methods = check_methods(args.methods)
    except Exception as exc:  # noqa: BLE001 - a bad name is the user's to see
        parser.error(str(exc))
    t0 = time.perf_counter()
    lost = [] if args.lost else None
    rows = benchmark_rows(methods, args.motions, args.noise, args.runs, args.frames,
                          args.layouts, args.seed, progress=not args.no_progress,
                          start_velocity=args.start_velocity, lost=lost)
    start = ("started at the true position and velocity (trackers that take one)"
             if args.start_velocity else "started at the true position")
    print(f"{args.runs} runs x {args.frames} frames per motion over "
          f"{len(_split(args.runs, args.layouts))} layouts, seed {args.seed}, {start}; "
          f"errors in R; "
          f">0.1R fr = share of frames > 0.1 R off, >0.5R run = share of runs with a frame "
          f"> 0.5 R off (pooled rows: the worst motion's), cov95 = share of frames with "
          f"e^T S^-1 e <= {CHI2_3DOF_95}")
    print(format_table(rows))
    if lost is not None:
        print(f"\nRuns with a frame more than {RUN_LOST_R} R off ({len(lost)}): layout and run "
              f"as drawn (runs numbered within their layout), the first frame more than "
              f"{FRAME_OFF_R} R off, the largest error, and at that first frame the mirror "
              f"solution's distance and the valley's highest cosine cost between the two "
              f"(chi-square; below about 1 the frame does not separate them)")
        print(format_lost(lost))
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
