"""The ``p3p`` command line."""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="p3p",
        description="Study and validate P3P camera tracking near the danger cylinder.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    add_detect_command(sub)
    return parser


def add_detect_command(sub) -> None:
    """``p3p detect DIR``: tag centres of every frame to ``DIR/detections.jsonl``."""
    p = sub.add_parser(
        "detect", help="detect AprilTags in a dataset folder and write DIR/detections.jsonl",
        description="Detect the AprilTags of every frame of DIR (a folder from p3p render, or "
                    "your own images with a camera.json) and write DIR/detections.jsonl: per "
                    "frame, each tag's centre and corners in OpenCV's pixel convention, the "
                    "missing, unexpected and duplicated ids, and whether the frame is usable.")
    p.add_argument("dir", metavar="DIR", help="dataset folder (camera.json, images/, and "
                   "optionally tags.json and frames.jsonl)")
    p.add_argument("--backend", choices=["apriltag", "aruco"], default="apriltag",
                   help="upstream libapriltag (default) or OpenCV's aruco")
    p.add_argument("--decimate", type=float, default=None,
                   help="apriltag: quad_decimate (default 2.0; 1 = full resolution)")
    p.add_argument("--no-refine-edges", action="store_true",
                   help="apriltag: do not snap quad edges to image gradients")
    p.add_argument("--threads", type=int, default=None, help="apriltag: worker threads")
    p.add_argument("--output", default=None, help="where to write (default DIR/detections.jsonl)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_detect)


def _run_detect(args) -> int:
    from detect import DetectError, detect_sequence, read_detections

    options = {}
    if args.backend == "apriltag":
        if args.decimate is not None:
            options["decimate"] = args.decimate
        if args.no_refine_edges:
            options["refine_edges"] = False
        if args.threads is not None:
            options["threads"] = args.threads
    elif args.decimate is not None or args.no_refine_edges or args.threads is not None:
        print("p3p detect: --decimate, --no-refine-edges and --threads apply to the apriltag "
              "backend only", file=sys.stderr)
        return 2
    try:
        out = detect_sequence(args.dir, backend=args.backend, options=options,
                              progress=not args.no_progress, output=args.output)
        frames = read_detections(args.dir, out)
    except DetectError as exc:
        print(f"p3p detect: {exc}", file=sys.stderr)
        return 2
    usable = sum(f.usable for f in frames)
    print(f"wrote {out}: {len(frames)} frames, {usable} usable, {len(frames) - usable} not")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
