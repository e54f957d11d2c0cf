"""``p3p simulate``: the paper's simulations (section 5.3-5.5, Figures 5-9)."""

from __future__ import annotations

from .errors import EvalError


def add_simulate_command(sub) -> None:
    """``p3p simulate``: the paper's simulations (Rieck, sections 5.3-5.4) beside its numbers."""
    p = sub.add_parser(
        "simulate", help="reproduce the paper's simulations (Figures 5-9, section 5.4's numbers)",
        description="Reproduce the simulations of Rieck's sections 5.3 and 5.4 without rendering: "
                    "random previous estimates and cameras within 0.04 R of the danger cylinder "
                    "(moves within 0.1 R, heights 1-4 R, exact bearings), one or two tracker "
                    "iterations with the paper's parameters (CLOSE = 0.03, COSTOL = 1e-6, "
                    "JCLIP = 1e-50), and Grunert's method with and without locking (moves within "
                    "0.5 R). Prints a table of our numbers beside the paper's (the paper gives "
                    "some only as figures) and the wall time; with --out, writes "
                    "DIR/simulate.json, PNG plots of Figures 5-9 and the Grunert comparison, "
                    "for the paper's algorithm and our default tracker, and each plot's series "
                    "as CSV beside it. Section 5.4's six numbers depend on choices the "
                    "paper's text leaves open (the lock point's Z', its frame and refinement, "
                    "what COSTOL bounds, the sampling, what is averaged, Grunert with "
                    "locking): they are computed under the default reading, the one that "
                    "reproduces all six within 15 % (Z' from the first two laws of cosines, "
                    "one refinement step, COSTOL bounding the largest cosine difference, "
                    "Grunert-with-locking's error over its locked trials), or under --reading. "
                    "With --readings, runs them under every reading instead and prints one "
                    "row per reading.",
        epilog="The paper used 500,000 trials (the default); distances and errors are in units "
               "of the control points' circumradius R. --readings prints the default reading, "
               "each switch changed alone, and the --top closest readings (a cell within 15 % "
               "of the paper's number is marked *); with --out it writes every reading to "
               "DIR/readings.csv.")
    p.add_argument("--trials", type=int, default=500_000, metavar="N",
                   help="random trials of each experiment (default 500000, as in the paper)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="random seed; the same seed gives the same numbers (default 0)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write DIR/simulate.json, the figures (PNG) and their series (CSV) "
                        "here; with --readings, DIR/readings.csv")
    p.add_argument("--readings", action="store_true",
                   help="run section 5.4's six numbers under every combination of the paper's "
                        "open choices (a few minutes at 500000 trials) and print the readings "
                        "table and the sweep's time")
    p.add_argument("--reading", default="", metavar="SWITCH=LEVEL,...",
                   help="section 5.4's numbers under another reading: switches changed from "
                        "the default, e.g. 'z=least-squares,refine=0,bounds=squares,"
                        "grunert_errors_over=all' for the baseline (the choices made before the "
                        "readings were swept; the switches: z, frame, "
                        "refine, bounds, move, heights, previous_band, rates_over, errors_over, "
                        "statistic, grunert_near, grunert_errors_over, grunert_costol; "
                        "--readings lists their levels)")
    p.add_argument("--top", type=int, default=20, metavar="K",
                   help="with --readings: show the K closest readings besides the default and "
                        "the single-switch variants (default 20; 0 shows none)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_simulate)


def _run_simulate(args) -> int:
    from pathlib import Path

    from .simulate import (format_readings, format_table, parse_reading, readings_shown,
                           reading_of, simulate, simulate_readings, write_readings_csv)

    reading = parse_reading(args.reading)  # EvalError: one line from main()
    if args.readings and args.reading:
        raise EvalError("--reading picks one reading and --readings runs them all: give one")
    if args.top < 0:
        raise EvalError(f"--top must be 0 or more closest readings to show, got {args.top}")
    if args.readings:
        sweep = simulate_readings(trials=args.trials, seed=args.seed,
                                  progress=not args.no_progress)  # EvalError: one line
        print("switches (first level: the baseline):")
        for name, levels in sweep["switches"].items():
            print(f"  {name}: {', '.join(map(str, levels))}")
        print()
        print(format_readings(sweep, readings_shown(sweep, args.top)))
        best = sweep["best"]
        print(f"\n{len(sweep['values'])} readings, {sweep['trials']} trials (seed "
              f"{sweep['seed']}): sweep {sweep['seconds']:.1f} s; closest reading "
              f"({int(sweep['hits'][best])}/6 within 15 %): {reading_of(sweep, best).label()}")
        if args.out:
            out = Path(args.out)
            try:
                out.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise EvalError(f"cannot create the output folder {out}: {exc}") from None
            print(f"wrote {write_readings_csv(sweep, out / 'readings.csv')}")
        return 0
    res = simulate(trials=args.trials, seed=args.seed, out_dir=args.out,
                   progress=not args.no_progress, reading=reading)  # EvalError: one line
    print(format_table(res["rows"]))
    print(f"\nsection 5.4's numbers under the reading: {res['reading']}")
    t = res["timing"]
    print(f"\n{res['trials']} trials (seed {res['seed']}): simulation {t['simulation']:.2f} s"
          + (f", plots {t['plots']:.2f} s" if args.out else "")
          + f" (load average {t['load_average']:.2f} on {t['cpus']} cores)")
    if args.out:
        files = res["files"] + res["series_files"]
        print(f"wrote {len(files)} files to {args.out}: "
              + ", ".join(Path(f).name for f in files))
    return 0
