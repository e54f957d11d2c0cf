"""Rendered crossings of every preset: rieck against the algebraic methods near the cylinder.

    python -m eval.bench.presets [--out ROOT] [--frames N] [--presets A B ...]

For each scene preset: render, detect, track (rieck and the algebraic baselines) and evaluate,
then print per preset the median position error (in R) within 0.01 R of the cylinder and beyond
0.1 R, frames lost, and the ratio of rieck's near-cylinder median to the best algebraic
method's (target: at most 1/5, with no frame lost; beyond 0.1 R: matching the best).

The algebraic methods are compared in two groups. The methods as named (``<solver>``,
``<solver>+cv``) take the nearest solution every frame, as the paper does; near the cylinder,
where noise turns the true double root complex, they jump to a far solution. The ``+hold``
variants keep the previous position on such a frame instead, which makes it a lost frame. For
them the table gives two medians: over the frames they answered (lost frames left out), and
over every frame with a lost frame counted as a failure (an infinite error; "inf" when half or
more are lost).

A second table puts the trackers side by side within 0.01 R of the cylinder: the rule-based
state machine (``rieck-rules``), the filter (``rieck``) and its offline smoother
(``rieck+smooth``), with the filter's and the smoother's 95 % covariance coverage.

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
HOLD = tuple(f"{m}+hold" for m in ALGEBRAIC)
LOCKING = ("grunert-lock",)


def _fmt(v):
    return "inf" if v == np.inf else ("-" if not np.isfinite(v) else f"{v:.2e}")


def _ratio(a, b):
    if not np.isfinite(a):
        return "-"
    if b == np.inf:
        return "0"
    return "-" if not (np.isfinite(b) and b > 0) else f"{a / b:.2f}"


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
    parser.add_argument("--quality", default="clean", help="render quality (clean or shaded)")
    args = parser.parse_args(argv)
    names = args.presets or scenes.presets()
    methods = ["rieck", "rieck-rules", "rieck-basic", *LOCKING, *ALGEBRAIC, *HOLD]
    cols = ["preset", "frames", "<0.01R", "rieck", "best alg", "ratio", "best +hold", "lost r/h",
            "ratio", "+hold, lost=fail", "ratio", "along u", "e / |d|", ">0.1R rieck", "best alg",
            "best +hold", "grunert-lock", "s"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    whole = []  # rieck over the whole run, per preset
    trackers = []  # the trackers side by side near the cylinder
    for name in names:
        t = time.perf_counter()
        res = run(name, args.out / name, methods, frames=args.frames, quality=args.quality,
                  progress=False, record=False)
        ev = res.evaluation
        d = np.abs(ev.distance_R)
        near, far = d < 0.01, d >= 0.1

        def med(m, mask, lost_fails=False):
            e = ev.errors[m]
            v = e.position[mask] / ev.radius
            if lost_fails:
                v = np.where(e.lost[mask], np.inf, v)
            v = v[~np.isnan(v)]
            return float(np.median(v)) if v.size else float("nan")

        def best(group, mask, **kw):
            if not mask.any():
                return group[0]
            return min(group, key=lambda m: (np.nan_to_num(med(m, mask, **kw), nan=np.inf)))
        alg_near, hold_near = best(ALGEBRAIC, near), best(HOLD, near)
        hold_fail = best(HOLD, near, lost_fails=True)
        r_near = med("rieck", near)
        a_near, h_near = med(alg_near, near), med(hold_near, near)
        hf_near = med(hold_fail, near, lost_fails=True)
        lost_r = int(ev.errors["rieck"].lost[near].sum())
        lost_h = int(ev.errors[hold_near].lost[near].sum())
        split = weak_direction_split(ev.errors["rieck"], ev.gt.C_world, ev.distance_R,
                                     DangerCylinder(read_control_tags(args.out / name).points_world),
                                     max_distance_R=0.01)
        along, per_d = (float("nan") if split[k] is None else split[k]
                        for k in ("along_weak_median", "error_over_distance_median"))
        row = [name, str(len(ev.gt)), str(int(near.sum())), _fmt(r_near), _fmt(a_near),
               _ratio(r_near, a_near), _fmt(h_near), f"{lost_r} / {lost_h}",
               _ratio(r_near, h_near), _fmt(hf_near), _ratio(r_near, hf_near),
               f"{along:.2f}", f"{per_d:.2f}", _fmt(med("rieck", far)),
               _fmt(med(best(ALGEBRAIC, far), far)), _fmt(med(best(HOLD, far), far)),
               _fmt(med("grunert-lock", near)), f"{time.perf_counter() - t:.0f}"]
        print("| " + " | ".join(row) + " |", flush=True)
        m = ev.metrics["methods"]
        trackers.append([name, str(int(near.sum())), _fmt(med("rieck-rules", near)),
                         _fmt(r_near), _fmt(med("rieck+smooth", near)),
                         _ratio(med("rieck+smooth", near), r_near),
                         _ratio(r_near, med("rieck-rules", near)),
                         *(f"{m[k]['covariance_coverage_95']:.1%}"
                           if m[k].get("covariance_coverage_95") is not None else "-"
                           for k in ("rieck", "rieck+smooth")),
                         *(str(m[k]["ghost_events"]) for k in ("rieck-rules", "rieck",
                                                                "rieck+smooth"))])
        e = ev.errors["rieck"]
        p = e.position / ev.radius
        whole.append([name, str(ev.metrics["methods"]["rieck"]["ghost_events"]),
                      str(int(np.sum(p > 0.1))), f"{np.nanpercentile(p, 95):.3f}",
                      f"{np.nanmax(p):.3f}", str(int(e.lost.sum()))])
    print("errors: median position error / R; ratio: rieck over the column before; best alg: "
          "the best of the methods as named (the nearest solution every frame); best +hold: the "
          "best guarded variant over the frames it answered; lost r/h: frames lost within "
          "0.01 R by rieck / by that variant; lost=fail: lost frames counted as failures; "
          "along u, e / |d|: rieck's error near the cylinder along the weak direction and over "
          "the distance to the cylinder; s: seconds for the preset")
    print()
    print("The trackers within 0.01 R of the cylinder (median position error / R)")
    print("| preset | frames | rieck-rules | rieck | rieck+smooth | smooth / rieck | "
          "rieck / rules | cov95 rieck | cov95 smooth | ghosts rules / rieck / smooth |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for row in trackers:
        print("| " + " | ".join(row[:9]) + " | " + " / ".join(row[9:]) + " |")
    print()
    print("rieck over the whole run (position error / R)")
    print("| preset | ghost events | frames > 0.1 R | p95 | worst | lost |")
    print("|---|---|---|---|---|---|")
    for row in whole:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
