"""Rendered crossings of every preset: rieck against the algebraic methods near the cylinder.

    python -m eval.bench.presets [--out ROOT] [--frames N] [--presets A B ...]

For each scene preset: render, detect, track (rieck and the algebraic baselines) and evaluate,
then print per preset the median position error (in R) within 0.01 R of the cylinder and beyond
0.1 R, frames lost, and the ratio of rieck's near-cylinder median to the best algebraic
method's (target: at most 1/5, with no frame lost; beyond 0.1 R: matching the best).

Two diagnostics of rieck within 0.01 R explain its error there (see
:func:`eval.metrics.weak_direction_split`): "along u", the median share of the error that lies
along the weak direction, and "e / |d|", the median error over the camera's distance from the
cylinder.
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
    from eval.metrics import weak_direction_split
    from eval.pipeline import run
    from eval.sequence import read_control_tags
    from track import DangerCylinder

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
        split = weak_direction_split(ev.errors["rieck"], ev.gt.C_world, ev.distance_R,
                                     DangerCylinder(read_control_tags(args.out / name).points_world),
                                     max_distance_R=0.01)
        along, per_d = (float("nan") if split[k] is None else split[k]
                        for k in ("along_weak_median", "error_over_distance_median"))
        print(f"{name:<22} {len(ev.gt):6d} {int(near.sum()):6d} | {r_near:8.2e} {a_near:8.2e} "
              f"{r_near / a_near if a_near else float('nan'):6.2f} {lost_r:4d}/{lost_a:<4d} "
              f"{along:7.2f} {per_d:7.2f} | "
              f"{med('rieck', far):11.2e} {med(best_far, far):8.2e} | "
              f"{med('grunert-lock', near):12.2e} {time.perf_counter() - t:5.0f}")
    print("errors: median position error / R; ratio = rieck / best algebraic within 0.01 R; "
          "lost r/a: frames lost within 0.01 R by rieck / by that algebraic method")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
