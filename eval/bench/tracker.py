"""Benchmark of Rieck's trackers against the peers, printed as tables.

    python -m eval.bench.tracker [--frames 3000] [--batch 100000] [--crossings 1000]

1. Time per frame from Python, on the same exact frames of the paper's layout (heights 1-4 R,
   camera looking at the tags): the state machine's step (``rieck-rules``, position and
   orientation) on each of its paths and the filter's (``rieck``) far from the cylinder and on
   it, beside cv2.solveP3P (P3P, AP3P) and poselib.p3p called once per frame.
2. The batched step at N tracks, of both: microseconds per track.
3. Crossings: share of random straight crossings on the true solution 20 frames after the
   crossing, per speed band, for the state machine, the paper's algorithm as printed, and
   basic-iteration alone.
4. Cameras moving along the cylinder (on it, or 0.02 R outside), with bearing noise, for the
   state machine: the cameras' median errors and the share of cameras the track loses at some
   frame (one of ``--crossings`` / 20 cameras per row). ``python -m eval.bench.motions``
   measures the filter on such motions and six others.
Timings are medians over frames, wall-clock, on whatever machine runs this: compare rows of one
run, not numbers across machines.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from track import DangerCylinder, RieckTracker, TrackerConfig
from track.testing import bearings, crossing_final_error, look_at, points_on_circle


def _frames(cyl, rng, n, distance_range):
    """n camera poses at heights 1-4 R with |rho - R| in distance_range (units of R)."""
    d = rng.uniform(*distance_range, n) * rng.choice([-1, 1], n)
    phi = rng.uniform(-np.pi, np.pi, n)
    h = rng.uniform(1, 4, n)
    C = cyl.to_world(np.stack([(1 + d) * np.cos(phi), (1 + d) * np.sin(phi), h], axis=1))
    return C, look_at(C, cyl.center_world, cyl.axis_world)


def _median_us(fn, items):
    ts = []
    for it in items:
        t0 = time.perf_counter()
        fn(it)
        ts.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(ts))


def time_per_frame(points, n_frames, rng):
    cyl = DangerCylinder(points)
    rows = []
    # Tracker paths: far from the cylinder (basic-iteration), on it (locked), leaving it (exit).
    C, R = _frames(cyl, rng, n_frames, (0.1, 1.0))
    B = bearings(points, C, R)
    trk = RieckTracker(points)

    def basic_step(i):
        trk.step(B[i])

    def reset_then(fn):
        def go(i):
            return fn(i)
        return go

    # Steady tracking: a slow orbit 0.5 R outside the cylinder, one step per frame.
    phi = np.linspace(0.0, 2.0, n_frames)
    Cp = cyl.to_world(np.stack([1.5 * np.cos(phi), 1.5 * np.sin(phi), 2.0 + 0.2 * np.sin(3 * phi)],
                               axis=1))
    Bp = bearings(points, Cp, look_at(Cp, cyl.center_world, cyl.axis_world))
    trk.reset(Cp[0])
    ts = []
    for i in range(1, n_frames):
        t0 = time.perf_counter()
        e = trk.step(Bp[i])
        ts.append(time.perf_counter() - t0)
        assert e.event == "basic"
    rows.append(("rieck-rules: basic-iteration step (tracking)", 1e6 * np.median(ts)))
    ts = []
    for i in range(n_frames):
        trk.reset(C[i] + 1e-3 * cyl.radius)
        t0 = time.perf_counter()
        trk.step(B[i])
        ts.append(time.perf_counter() - t0)
    rows.append(("rieck-rules: first step after a reset", 1e6 * np.median(ts)))

    Con, Ron = _frames(cyl, rng, n_frames, (0.0, 0.0))
    Bon = bearings(points, Con, Ron)
    ts = []
    for i in range(n_frames):
        trk.reset(Con[i] + 1e-4 * cyl.radius)
        trk.step(Bon[i])                               # enters the lock
        t0 = time.perf_counter()
        e = trk.step(Bon[i])                           # stays locked: lock + exit test
        ts.append(time.perf_counter() - t0)
    rows.append(("rieck-rules: locked step (lock + exit test)", 1e6 * np.median(ts)))

    Coff, Roff = _frames(cyl, rng, n_frames, (0.04, 0.06))
    Boff = bearings(points, Coff, Roff)
    ts, n_exit = [], 0
    for i in range(n_frames):
        Q = Coff[i] - cyl.signed_distance(Coff[i]) * _radial(cyl, Coff[i])
        trk.reset(Q)
        trk.step(bearings(points, Q, Roff[i]))         # locked at the foot point
        for _ in range(trk.config.exit_frames - 1):
            trk.step(Boff[i])                          # camera moved off: the lock holds
        t0 = time.perf_counter()
        e = trk.step(Boff[i])                          # ... and then leaves: exit-cylinder
        ts.append(time.perf_counter() - t0)
        n_exit += e.event == "exit"
    rows.append((f"rieck-rules: exit step ({n_exit}/{n_frames} exited)", 1e6 * np.median(ts)))

    basic_only = RieckTracker(points, TrackerConfig(lock=False))

    def basic_alone(i):
        basic_only.reset(C[i] + 1e-3 * cyl.radius)
        basic_only.step(B[i])
    rows.append(("rieck-basic step (incl. reset)", _median_us(basic_alone, range(n_frames))))

    import cv2

    obj = np.ascontiguousarray(points, dtype=np.float64)
    K = np.eye(3)
    img = [np.ascontiguousarray(B[i][:, :2] / B[i][:, 2:3]) for i in range(n_frames)]
    for name, flag in (("cv2.solveP3P SOLVEPNP_P3P", cv2.SOLVEPNP_P3P),
                       ("cv2.solveP3P SOLVEPNP_AP3P", cv2.SOLVEPNP_AP3P)):
        rows.append((name, _median_us(lambda i: cv2.solveP3P(obj, img[i], K, None, flags=flag),
                                      range(n_frames))))
    try:
        import poselib
    except ImportError:
        rows.append(("poselib.p3p (not installed)", float("nan")))
    else:
        Xs = [points] * n_frames
        rows.append(("poselib.p3p", _median_us(lambda i: poselib.p3p(B[i], Xs[i]),
                                               range(n_frames))))
    return rows


def time_filter(points, n_frames, rng):
    """The filter (method ``rieck``) per frame from Python: tracking far from the cylinder and
    on it, beside the rule-based tracker's steps in the table above."""
    from track.tracker.filter import FilterConfig, FilterTracker, MeasurementModel

    cyl = DangerCylinder(points)
    cfg = FilterConfig(measurement=MeasurementModel(bearing_noise_rad=1e-5))
    rows = []
    for label, rho in (("far from the cylinder (1.5 R)", 1.5), ("on the cylinder", 1.0)):
        phi = np.linspace(0.0, 1.0, n_frames)
        Cp = cyl.to_world(np.stack([rho * np.cos(phi), rho * np.sin(phi), 2.0 + 0 * phi], axis=1))
        Bp = bearings(points, Cp, look_at(Cp, cyl.center_world, cyl.axis_world))
        trk = FilterTracker(points, cfg, record=False)
        trk.reset(Cp[0])
        ts = []
        for i in range(1, n_frames):
            t0 = time.perf_counter()
            trk.step(Bp[i])
            ts.append(time.perf_counter() - t0)
        rows.append((f"rieck: filter step {label}", 1e6 * np.median(ts)))
    return rows


def time_filter_batch(points, n, rng, repeats=3):
    from track.tracker.filter import FilterConfig, FilterTracker, MeasurementModel

    cyl = DangerCylinder(points)
    C, R = _frames(cyl, rng, n, (0.0, 1.0))
    B = bearings(points, C, R)
    trk = FilterTracker(points, FilterConfig(measurement=MeasurementModel(bearing_noise_rad=1e-5)))
    ts = []
    for _ in range(repeats):
        trk.reset(C + 1e-3 * cyl.radius)
        t0 = time.perf_counter()
        trk.step(B)
        ts.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(ts)) / n


def _radial(cyl, C):
    d = C - cyl.center_world
    d = d - (d @ cyl.axis_world) * cyl.axis_world
    return d / np.linalg.norm(d)


def time_batch(points, n, rng):
    cyl = DangerCylinder(points)
    C, R = _frames(cyl, rng, n, (0.0, 1.0))
    B = bearings(points, C, R)
    trk = RieckTracker(points)
    ts = []
    for _ in range(7):
        trk.reset(C + 1e-3 * cyl.radius)
        t0 = time.perf_counter()
        trk.step(B)
        ts.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(ts)) / n


def crossing_success(points, n, speed_range, config, noise_rad=0.0, tolerance=1e-3):
    return np.mean([crossing_final_error(points, s, speed_range, config, noise_rad) < tolerance
                    for s in range(n)])


def along_cylinder(points, n, offset_R, noise_rad, config=None, frames=150):
    """Cameras moving along the cylinder (or ``offset_R`` outside it) at 0.3-1 deg per frame
    round it and up to 0.004 R per frame up or down, 1.5-3 R above the points' plane, looking
    at the points. Returns (median and 90th percentile of the tracks' median error in R, share
    of tracks with a frame more than 0.5 R off)."""
    cyl = DangerCylinder(points)
    medians, far = [], 0
    for seed in range(n):
        rng = np.random.default_rng(seed)
        phi0, z0 = rng.uniform(-np.pi, np.pi), rng.uniform(1.5, 3.0)
        w = np.radians(rng.uniform(0.3, 1.0)) * rng.choice([-1, 1])
        vz = rng.uniform(-0.004, 0.004)
        rho = 1.0 + offset_R * rng.choice([-1, 1])
        t = np.arange(frames)
        C = cyl.to_world(np.stack([rho * np.cos(phi0 + w * t), rho * np.sin(phi0 + w * t),
                                   z0 + vz * t], axis=1))
        B = np.stack([bearings(points, c, look_at(c, points.mean(axis=0))) for c in C])
        B = B + rng.normal(scale=noise_rad, size=B.shape)
        B /= np.linalg.norm(B, axis=-1, keepdims=True)
        trk = RieckTracker(points, config)
        trk.reset(C[0])
        e = np.array([np.linalg.norm(trk.step(b).C_world - c) for c, b in zip(C, B)])
        e /= cyl.radius
        medians.append(np.median(e))
        far += bool(e.max() > 0.5)
    return float(np.median(medians)), float(np.percentile(medians, 90)), far / n


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=3000, help="frames per timing row")
    parser.add_argument("--batch", type=int, default=100_000, help="tracks in the batched step")
    parser.add_argument("--crossings", type=int, default=1000, help="crossings per cell")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    points = points_on_circle(radius=2.0)

    print(f"Time per frame from Python (median of {args.frames} frames, paper layout)")
    print(f"{'method':<48} {'us/frame':>9}")
    for name, us in time_per_frame(points, args.frames, rng):
        print(f"{name:<48} {us:9.1f}")
    for name, us in time_filter(points, min(args.frames, 1000), rng):
        print(f"{name:<48} {us:9.1f}")
    print("paper (compiled Mathematica, 2.4 GHz): basic 22.48, rejected lock 47.19, lock entry "
          "23.36, exit 93.89 us")
    print()
    us = time_batch(points, args.batch, rng)
    print(f"Batched RieckTracker.step (rieck-rules), N = {args.batch:,}: {us:.3f} us per track")
    us = time_filter_batch(points, args.batch, rng)
    print(f"Batched FilterTracker.step (rieck), N = {args.batch:,}: {us:.3f} us per track")
    print()
    configs = [
        ("rieck-rules (motion exit selection)", TrackerConfig()),
        ("rieck-oracle (oracle exit selection)", TrackerConfig(exit_selection="oracle")),
        ("paper as printed (no prediction, COSTOL exit)", TrackerConfig.as_printed()),
        ("basic-iteration alone, with prediction", TrackerConfig(lock=False)),
        ("basic-iteration alone, as printed", TrackerConfig(lock=False, predict=False,
                                                             max_newton_step=None)),
    ]
    bands = [(0.01, 0.05), (0.05, 0.10)]
    noisy = [("rieck-rules", TrackerConfig()),
             ("paper as printed", TrackerConfig.as_printed()),
             ("basic-iteration alone, with prediction", TrackerConfig(lock=False))]
    print(f"On the true solution 20 frames after a straight crossing ({args.crossings} crossings "
          "per cell, exact bearings, heights 1-4 R)")
    print(f"{'tracker':<48}" + "".join(f" {f'{lo:.0%}-{hi:.0%} R/frame':>16}" for lo, hi in bands))
    for name, cfg in configs:
        cells = [crossing_success(points, args.crossings, b, cfg) for b in bands]
        print(f"{name:<48}" + "".join(f" {c:16.1%}" for c in cells))
    print()
    print(f"Within 0.05 R of the truth 20 frames after a crossing, bearing noise 5e-5 rad "
          f"({args.crossings} crossings per cell)")
    for name, cfg in noisy:
        cells = [crossing_success(points, args.crossings, b, cfg, 5e-5, 0.05) for b in bands]
        print(f"{name:<48}" + "".join(f" {c:16.1%}" for c in cells))
    print()
    n_along = max(1, args.crossings // 20)
    print(f"Moving along the cylinder ({n_along} cameras of 150 frames per row): median and "
          "90th percentile of the cameras' median error / R, cameras with a frame > 0.5 R off")
    print(f"{'path':<48} {'median':>8} {'p90':>8} {'> 0.5 R':>8}")
    for offset in (0.0, 0.02):
        for noise in (1e-5, 3e-5):
            med, p90, far = along_cylinder(points, n_along, offset, noise)
            print(f"{f'{offset:g} R off the cylinder, noise {noise:g} rad':<48} {med:8.4f} "
                  f"{p90:8.4f} {far:8.0%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
