"""Algebraic P3P benchmark: every solver on the same problems.

    python -m eval.bench.solvers                  # 100,000 PoseLib-style problems
    python -m eval.bench.solvers --n 10000 --degenerate 500

First table: PoseLib's benchmark problems (:func:`track.testing.poselib_problems`).
Gao & Chen runs batched (one call for all N) compiled, as ``solve_p3p`` runs it
(:mod:`track.solvers.gao_chen_kernel`; the rows the kernel flags, none of these
problems today, take Grunert's solver); Grunert runs batched in numpy; both also run per
problem from Python. ``poselib.p3p`` and
``cv2.solveP3P`` (P3P, AP3P) are called once per problem. Time per problem is the median of
``--passes`` passes divided by N (per-problem calls: one pass over ``--scalar`` problems);
"solver us" is the batched solver alone, on inputs already checked (the rest of "us/problem"
is ``check_problem``). "found" is PoseLib's test, ||R - Rgt||_F + ||t - tgt|| < 1e-6;
"> 1e-6" counts returned solutions whose largest bearing error exceeds 1e-6 rad; "median" is
the median over problems of the best solution's ||R - Rgt||_F + ||t - tgt||.

Second table: ground truth found per degenerate family and on the danger cylinder.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from track.testing import DEGENERATE_FAMILIES, danger_cylinder_problems, \
    degenerate_problems, ground_truth_found, poselib_problems
from track.solvers import solve_p3p
from track.solvers.checks import check_problem
from track.solvers.front import _solve
from track.solvers.gao_chen_kernel import solve_batch

ALGEBRAIC = ("gao-chen", "grunert")
PEERS = ("poselib", "opencv-p3p", "opencv-ap3p")


def pose_errors(sol, prob):
    Rcw = np.swapaxes(sol.R_world_cam, -1, -2)
    t = -np.einsum("nkij,nkj->nki", Rcw, sol.C_world)
    err = np.linalg.norm(Rcw - prob.R_cam_world[:, None], axis=(-1, -2)) + \
        np.linalg.norm(t - prob.t_cam[:, None], axis=-1)
    return np.where(sol.valid, err, np.inf).min(axis=1)


def time_batched(method, prob, passes):
    """(solutions, seconds per problem with the input checks, without them)."""
    total, solver = [], []
    for _ in range(passes):
        t0 = time.perf_counter()
        B, P, _ = check_problem(prob.bearings, prob.points_world)
        t1 = time.perf_counter()
        with np.errstate(all="ignore"):
            sol = _solve(method, B, P, True)
        t2 = time.perf_counter()
        total.append(t2 - t0)
        solver.append(t2 - t1)
    n = len(prob)
    return sol, np.median(total) / n, np.median(solver) / n


def time_per_problem(method, prob, m):
    t0 = time.perf_counter()
    for i in range(m):
        solve_p3p(prob.bearings[i], prob.points_world[i], method=method)
    return (time.perf_counter() - t0) / m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="random problems (default 100000)")
    ap.add_argument("--scalar", type=int, default=5000,
                    help="problems timed one call each for the per-problem rows")
    ap.add_argument("--passes", type=int, default=5, help="batched passes (median)")
    ap.add_argument("--degenerate", type=int, default=1000, help="problems per family")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    prob = poselib_problems(args.n, seed=args.seed)
    rows = []
    for m in ALGEBRAIC:
        sol, t_b, t_solver = time_batched(m, prob, args.passes)
        rows.append((f"{m} (batched)", t_b, t_solver, sol))
        t_s = time_per_problem(m, prob, min(args.scalar, args.n))
        rows.append((f"{m} (per problem)", t_s, None, sol))
    for m in PEERS:
        t0 = time.perf_counter()
        sol = solve_peer_timed(m, prob)
        rows.append((f"{m} (per problem)", (time.perf_counter() - t0) / args.n, None, sol))

    print(f"P3P solvers on {args.n} PoseLib benchmark problems (FOV 75 deg, depths 0.1-10, "
          f"t in [-1, 1]^3), seed {args.seed}")
    print(f"{'method':28s} {'us/problem':>10s} {'solver us':>9s} {'found':>9s} {'missed':>7s} "
          f"{'> 1e-6':>7s} {'median err':>11s} {'sols/prob':>9s}")
    for name, t, solver, sol in rows:
        found = ground_truth_found(sol, prob)
        bad = int(np.sum(sol.valid & (sol.error > 1e-6)))
        err = pose_errors(sol, prob)
        print(f"{name:28s} {t * 1e6:10.2f} "
              f"{'' if solver is None else f'{solver * 1e6:9.2f}':>9s} "
              f"{100 * found.mean():8.4f}% {int((~found).sum()):7d} {bad:7d} "
              f"{np.median(err):11.2e} {sol.count.mean():9.3f}")
    B, P, _ = check_problem(prob.bearings, prob.points_world)
    full = solve_batch(B, P)[1]
    print(f"gao-chen compiled: {int(full.sum())} of {args.n} problems took the fallback (grunert)")

    if args.degenerate:
        methods = ALGEBRAIC + PEERS
        print()
        print(f"Ground truth found (%) on {args.degenerate} problems per family "
              "(Gao & Chen's special conditions exact; cameras face the points)")
        print(f"{'family':16s}" + "".join(f"{m:>13s}" for m in methods))
        fams = [(f, lambda f=f: degenerate_problems(f, args.degenerate, seed=args.seed + 1))
                for f in DEGENERATE_FAMILIES]
        fams += [(f"cylinder +{off:g} R",
                  lambda off=off: danger_cylinder_problems(args.degenerate, args.seed + 2, off))
                 for off in (0.0, 1e-6, 1e-3)]
        for name, make in fams:
            p = make()
            line = f"{name:16s}"
            for m in methods:
                s = solve_p3p(p.bearings, p.points_world, method=m)
                line += f"{100 * ground_truth_found(s, p).mean():13.1f}"
            print(line)
        print("(cylinder rows: cameras exactly on / 1e-6 R / 1e-3 R outside the danger cylinder,"
              " heights 1-4 R, ground truth within 1e-6)")
    return 0


def solve_peer_timed(method, prob):
    return solve_p3p(prob.bearings, prob.points_world, method=method)


if __name__ == "__main__":
    raise SystemExit(main())
