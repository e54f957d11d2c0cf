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
    p.add_argument("--preset", choices=["tuned", "library"], default="tuned",
                   help="tuned (default: faster quad search, then the tag's pattern aligned; "
                        "the most accurate) or the library's own defaults")
    p.add_argument("--decimate", type=float, default=None,
                   help="apriltag: quad_decimate (1 = full resolution; tuned: 1.5)")
    p.add_argument("--blur", type=float, default=None,
                   help="apriltag: quad_sigma, Gaussian blur in pixels of the image quads are "
                        "searched in (tuned: 0.6)")
    p.add_argument("--subpixel", choices=["none", "edges", "template"], default=None,
                   help="apriltag: after libapriltag, refit the outer edges or align the whole "
                        "tag pattern (tuned: template)")
    p.add_argument("--no-refine-edges", action="store_true",
                   help="apriltag: do not snap quad edges to image gradients")
    p.add_argument("--threads", type=int, default=None, help="apriltag: worker threads")
    p.add_argument("--regions", action="store_true",
                   help="search each frame only around the previous frame's tags (faster; the "
                        "whole frame is scanned when a tag is lost and every --full-every frames)")
    p.add_argument("--full-every", type=int, default=30, metavar="N",
                   help="with --regions, scan the whole frame at least every N frames (30)")
    p.add_argument("--output", default=None, help="where to write (default DIR/detections.jsonl)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_detect)


def _run_detect(args) -> int:
    from detect import DetectError, detect_sequence, read_detections

    apriltag_only = {"decimate": args.decimate, "blur": args.blur, "threads": args.threads,
                     "refine_edges": False if args.no_refine_edges else None,
                     "subpixel": args.subpixel}
    options = {k: v for k, v in apriltag_only.items() if v is not None}
    if options and args.backend != "apriltag":
        print("p3p detect: --decimate, --blur, --no-refine-edges, --subpixel and --threads "
              "apply to the apriltag backend only", file=sys.stderr)
        return 2
    try:
        out = detect_sequence(args.dir, backend=args.backend, options=options,
                              preset=args.preset, regions=args.regions,
                              full_every=args.full_every, progress=not args.no_progress,
                              output=args.output)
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
