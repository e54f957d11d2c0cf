"""The ``p3p`` command line."""

from __future__ import annotations

import argparse
import sys

from track import TrackError


def _cmd_run(args) -> int:
    from .demo import format_table, run_demo

    print(f"Simulated crossing of the danger cylinder: {args.frames} frames, paper layout, "
          f"bearing noise {args.noise:g} rad")
    dist, results = run_demo(frames=args.frames, noise_rad=args.noise, seed=args.seed)
    print(format_table(dist, results))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="p3p",
        description="Study and validate P3P camera tracking near the danger cylinder.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    run = sub.add_parser(
        "run", help="the main job on a built-in default",
        description="Run the trackers on the built-in default: a camera path that crosses the "
                    "danger cylinder inwards and outwards and grazes it, over the paper's control "
                    "points, and print how each tracker did.")
    run.add_argument("--frames", type=int, default=300, help="frames on the path (default 300)")
    run.add_argument("--noise", type=float, default=0.0,
                     help="standard deviation of bearing noise in radians (default 0: exact)")
    run.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    run.set_defaults(func=_cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except TrackError as exc:
        print(f"p3p: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
