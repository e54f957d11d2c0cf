"""``p3p dataset`` throughput: the same sweep of 8 short sequences on ``local`` and on ``ray``.

    python -m eval.bench.dataset [--frames 60] [--width 320] [--height 240] [--repeats 3]

The sweep is 2 scenes x 4 seeds (paper-crossing, equilateral-crossing), each sequence
``--frames`` frames at ``--width`` x ``--height``, clean quality, llvm_ad_rgb. Every run renders
into a fresh folder (nothing skipped), with 2 workers of 1 Dr.Jit thread each:

- ``local``: ``--jobs 2`` spawned processes (their start-up included);
- ``ray, local cluster started``: ``--engine ray`` without ``--address``, as from the shell:
  Ray's start and stop are included;
- ``ray, running cluster``: a Ray instance started before the clock (as ``--address auto`` on a
  cluster finds one); its worker processes' first imports are included.

Rows alternate (local, ray, ray, local, ...) ``--repeats`` times; the table gives the best run
(the least disturbed by other work on the machine) and the median. Overhead = (ray seconds -
local seconds) / local seconds, best against best and median against median. One sequence is rendered first, untimed,
so that Dr.Jit's kernel cache (~/.drjit) is warm for all. Wall-clock on whatever else the machine
is doing: compare the rows of one run.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import tempfile
import time
from pathlib import Path

SWEEP = """
scenes = ["paper-crossing", "equilateral-crossing"]
seeds = 4

[render]
frames = {frames}
variant = "llvm_ad_rgb"

[scene]
camera = {{ width = {width}, height = {height}, fov_x_deg = 70.0 }}
look = {{ min_tag_px = 2.0, margin_px = 1.0 }}

[trajectories]
crossing = [{{ kind = "radial", theta_deg = 90, height_R = 2.5, rho_from_R = 0.6, rho_to_R = 1.4, back = true, speed_R = 0.02 }}]
"""


def _run(sweep: Path, engine: str, workdir: Path, k: int) -> float:
    from render.dataset import render_dataset
    from render.sweep import expand_sweep

    root = workdir / f"{engine}-{k}"
    planned = expand_sweep(sweep, root)
    t0 = time.perf_counter()
    render_dataset(planned, root, engine="local" if engine == "local" else "ray", jobs=2,
                   progress=False)
    return time.perf_counter() - t0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per sequence (60)")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--repeats", type=int, default=3, help="runs of each row (3)")
    args = ap.parse_args(argv)
    from render.engines import LOOPBACK_ONLY

    os.environ.setdefault(LOOPBACK_ONLY, "0")  # Ray on 127.0.0.1 only (read at import)
    try:
        import ray
    except ImportError:
        raise SystemExit("the benchmark needs Ray: pip install '.[cluster]'") from None
    from render.engines import project_on_pythonpath
    from render.sequence import render_sequence
    from render.sweep import expand_sweep

    with tempfile.TemporaryDirectory(prefix="p3p-bench-dataset-") as tmp:
        workdir = Path(tmp)
        sweep = workdir / "sweep.toml"
        sweep.write_text(SWEEP.format(frames=args.frames, width=args.width, height=args.height))
        planned = expand_sweep(sweep, workdir / "warm")
        assert len(planned) == 8
        render_sequence(planned[0].job.scene, workdir / "warm", frames=2, threads=1,
                        variant="llvm_ad_rgb", progress=False)  # warm the kernel cache
        rows = {"local (2 processes)": [], "ray, local cluster started": [],
                "ray, running cluster": []}
        for k in range(args.repeats):
            rows["local (2 processes)"].append(_run(sweep, "local", workdir, k))
            rows["ray, local cluster started"].append(_run(sweep, "ray-start", workdir, k))
            with project_on_pythonpath():
                ray.init(address="local", num_cpus=2, include_dashboard=False,
                         log_to_driver=False, logging_level=logging.WARNING)
            time.sleep(2)  # as a running cluster would be: its first workers started
            try:
                rows["ray, running cluster"].append(_run(sweep, "ray-running", workdir, k))
            finally:
                ray.shutdown()

        t0 = time.perf_counter()
        with project_on_pythonpath():
            ray.init(address="local", num_cpus=2, include_dashboard=False,
                     log_to_driver=False, logging_level=logging.WARNING)
        ray.shutdown()
        start_stop_s = time.perf_counter() - t0

    base_best = min(rows["local (2 processes)"])
    base_median = statistics.median(rows["local (2 processes)"])
    load = os.getloadavg()[0]
    print(f"p3p dataset: 8 sequences x {args.frames} frames at {args.width} x {args.height}, "
          f"clean, llvm_ad_rgb, 2 workers x 1 thread; best and median of {args.repeats} runs "
          f"(load average {load:.2f} on {os.cpu_count()} cores)\n")
    print(f"{'engine':28s} {'best s':>7s} {'seq/min':>8s} {'overhead':>9s} {'median s':>9s} "
          f"{'overhead':>9s}   runs (s)")
    for name, ts in rows.items():
        best, med = min(ts), statistics.median(ts)
        local = name.startswith("local")
        o_best = "" if local else f"{100 * (best - base_best) / base_best:+.0f} %"
        o_med = "" if local else f"{100 * (med - base_median) / base_median:+.0f} %"
        print(f"{name:28s} {best:7.2f} {8 * 60 / best:8.1f} {o_best:>9s} {med:9.2f} "
              f"{o_med:>9s}   " + " ".join(f"{x:.2f}" for x in ts))
    print(f"\nstarting and stopping a local Ray instance alone: {start_stop_s:.2f} s (paid once "
          "per command, not per sequence)")


if __name__ == "__main__":
    main()
