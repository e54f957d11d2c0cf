"""Rendered crossings of every preset: rieck against the algebraic methods near the cylinder.

    python -m eval.bench.presets [--out ROOT] [--frames N] [--presets A B ...]

For each scene preset: render, detect, track (rieck and the algebraic baselines) and evaluate,
then print per preset the median position error (in R) within 0.01 R of the cylinder and beyond
0.1 R, frames lost, and the ratio of rieck's near-cylinder median to the best algebraic
method's (target: at most 1/5, with no frame lost; beyond 0.1 R: matching the best).

Two diagnostics of rieck within 0.01 R explain its error there: "along u", the median share
|e . u| / |e| of the error e that lies along the weak direction u at the true position
(:func:`track.cosines.weak_direction`, where one frame's cosines pin the camera down only at
second order), and "e / |d|", the median of the error over the camera's distance from the
cylinder, over the frames at least 0.001 R from it (a point locked onto the cylinder is off by
about |d| / |u . n| along u, n the cylinder's normal).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ALGEBRAIC = ("grunert", "grunert+cv", "gao-chen", "gao-chen+cv", "opencv-p3p", "opencv-ap3p",
             "poselib")
LOCKING = ("grunert-lock",)


def main(argv=None) -> int:
    import scenes
    from eval.pipeline import run

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/presets"))
    parser.add_argument("--frames", type=int, default=None, help="frames per preset (all)")
    parser.add_argument("--presets", nargs="+", default=None)
    args = parser.parse_args(argv)
    names = args.presets or scenes.presets()
    methods = ["rieck", "rieck-basic", *LOCKING, *ALGEBRAIC]
    print(f"{'preset':<22} {'frames':>6} {'<0.01R':>6} | {'rieck':>8} {'best alg':>8} "
          f"{'ratio':>6} {'lost r/a':>9} {'along u':>7} {'e / |d|':>7} | {'>0.1R rieck':>11} "
          f"{'best alg':>8} | {'grunert-lock':>12} {'s':>5}")
    for name in names:
        t = time.perf_counter()
        res = run(name, args.out / name, methods, frames=args.frames, progress=False,
                  record=False)
        ev = res.evaluation
        d = np.abs(ev.distance_R)
        near, far = d < 0.01, d >= 0.1

        def med(m, mask):
            v = ev.errors[m].position[mask] / ev.radius
            v = v[~np.isnan(v)]
            return float(np.median(v)) if v.size else float("nan")
        best_near = min(ALGEBRAIC, key=lambda m: med(m, near) if near.any() else 0)
        best_far = min(ALGEBRAIC, key=lambda m: med(m, far) if far.any() else 0)
        r_near, a_near = med("rieck", near), med(best_near, near)
        lost_r = int(ev.errors["rieck"].lost[near].sum())
        lost_a = int(ev.errors[best_near].lost[near].sum())
        along, per_d = weak_share(ev, near, args.out / name)
        print(f"{name:<22} {len(ev.gt):6d} {int(near.sum()):6d} | {r_near:8.2e} {a_near:8.2e} "
              f"{r_near / a_near if a_near else float('nan'):6.2f} {lost_r:4d}/{lost_a:<4d} "
              f"{along:7.2f} {per_d:7.2f} | "
              f"{med('rieck', far):11.2e} {med(best_far, far):8.2e} | "
              f"{med('grunert-lock', near):12.2e} {time.perf_counter() - t:5.0f}")
    print("errors: median position error / R; ratio = rieck / best algebraic within 0.01 R; "
          "lost r/a: frames lost within 0.01 R by rieck / by that algebraic method")
    return 0


def weak_share(ev, mask, dataset_dir, method="rieck"):
    """Medians over the masked frames of |e . u| / |e| and |e| / |d| for the method's error e."""
    from eval.sequence import read_control_tags
    from track import DangerCylinder
    from track.cosines import weak_direction

    e = ev.errors[method]
    ok = mask & ~np.isnan(e.position)
    if not ok.any():
        return float("nan"), float("nan")
    cyl = DangerCylinder(read_control_tags(dataset_dir).points_world)
    X = cyl.to_canonical(ev.gt.C_world[ok])
    err = (cyl.R_can_world @ (e.C_world[ok] - ev.gt.C_world[ok]).T).T / cyl.radius
    u = np.stack(weak_direction(X[:, 0], X[:, 1], X[:, 2], cyl.canonical)[:3], axis=1)
    along = np.abs(np.sum(err * u, axis=1)) / np.linalg.norm(err, axis=1)
    d = np.abs(ev.distance_R[ok])
    off = d >= 1e-3  # frames on the cylinder itself say nothing about the ratio
    per_d = np.linalg.norm(err[off], axis=1) / d[off]
    return float(np.median(along)), float(np.median(per_d)) if off.any() else float("nan")


if __name__ == "__main__":
    raise SystemExit(main())
