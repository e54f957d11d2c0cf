"""``p3p log`` and ``p3p view``: the rerun recording, written and shown."""

from __future__ import annotations

from .errors import EvalError


# -- p3p log / p3p view: thin wrappers over eval.rerun_log and eval.viewer -------------------
def add_log_commands(sub) -> None:
    """Register ``p3p log DIR`` (write the rerun recording) and ``p3p view DIR`` (open it)."""
    from .rerun_images import JPEG_QUALITY, VIDEO_CRF

    p = sub.add_parser(
        "log", help="write the rerun recording DIR/run.rrd",
        description="Write DIR/run.rrd, a rerun recording of the sequence: the tags, the danger "
                    "cylinder, the ground-truth camera (magenta) with its images, the detections, "
                    "every method's estimated camera and path in its colour (the same as in the "
                    "report's plots), the 95 % ellipsoids and other hypotheses of the methods "
                    "that have them, the weak direction near the cylinder, the errors on a log "
                    "scale, the lock state and the trackers' events, with a layout for them.")
    p.add_argument("dir", metavar="DIR", help="dataset folder (after p3p render; detections "
                   "and estimates are shown when p3p detect and p3p track have run)")
    p.add_argument("--out", default=None, metavar="FILE", help="where to write "
                   "(default DIR/run.rrd)")
    p.add_argument("--methods", nargs="+", default=None, metavar="METHOD",
                   help="methods to show (default: every method in DIR/estimates)")
    image_options(p)
    p.add_argument("--jpeg-quality", type=int, default=JPEG_QUALITY, metavar="Q",
                   help=f"--images jpeg: the JPEG quality, 1-100 (default {JPEG_QUALITY})")
    p.add_argument("--video-crf", type=int, default=VIDEO_CRF, metavar="CRF",
                   help=f"--images video: AV1's constant rate factor, 0-63, lower is better "
                        f"and larger (default {VIDEO_CRF})")
    p.add_argument("--no-progress", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_log)

    p = sub.add_parser(
        "view", help="open DIR/run.rrd in the rerun viewer, in a browser, or as a picture",
        description="Open DIR/run.rrd (or a .rrd file) in the rerun viewer shipped with "
                    "rerun-sdk. Without options it opens a window and needs a display. On a "
                    "machine without one: --screenshot OUT.png runs the real viewer headless "
                    "(on the CPU through Mesa's software Vulkan driver, package "
                    "mesa-vulkan-drivers, when there is no GPU) and saves a picture; --web "
                    "serves rerun's web viewer on a local port (forward it with ssh -L).")
    p.add_argument("dir", metavar="DIR", help="dataset folder holding run.rrd, or a .rrd file")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--screenshot", default=None, metavar="OUT.png",
                     help="save a picture of the viewer to OUT.png instead of opening a window")
    how.add_argument("--web", action="store_true",
                     help="serve rerun's web viewer at http://127.0.0.1:PORT until Ctrl-C")
    p.add_argument("--frame", type=int, default=None, metavar="N",
                   help="--screenshot: the frame to show (default: the last)")
    p.add_argument("--view", default=None, metavar="NAME",
                   help="--screenshot: only this view, by the start of its name (scene, image, "
                        "position error, rotation error, signed distance, lock state, tracker "
                        "events; default: the whole viewer)")
    p.add_argument("--size", default="1600x1000", metavar="WxH",
                   help="--screenshot: the viewer's window size in pixels (default 1600x1000)")
    p.add_argument("--port", type=int, default=None, metavar="PORT",
                   help="--web: the port (default 9090)")
    p.set_defaults(func=_cmd_view)


def image_options(p) -> None:
    from .rerun_images import ENCODINGS

    p.add_argument("--images", choices=ENCODINGS, default="video",
                   help="how the recording stores the rendered frames: video (AV1, the "
                        "smallest; JPEG where AV1 cannot encode them), jpeg, or png (the files "
                        "on disk, lossless; default video)")
    p.add_argument("--lossless", action="store_true", help="the same as --images png")


def images_choice(args) -> str:
    return "png" if args.lossless else args.images


def _cmd_log(args) -> int:
    from .rerun_log import log_sequence

    out = log_sequence(args.dir, args.out, args.methods, progress=not args.no_progress,
                       images=images_choice(args), jpeg_quality=args.jpeg_quality,
                       video_crf=args.video_crf)
    print(f"wrote {out}")
    return 0


def _cmd_view(args) -> int:
    from . import viewer

    given = [f"--{k}" for k in ("frame", "view") if getattr(args, k) is not None]
    if args.size != "1600x1000":
        given.append("--size")
    if given and not args.screenshot:
        raise EvalError(f"{' and '.join(given)} go with --screenshot OUT.png")
    if args.port is not None and not args.web:
        raise EvalError("--port goes with --web")
    if args.screenshot:
        shot = viewer.save_screenshot(args.dir, args.screenshot, frame=args.frame,
                                      view=args.view, size=viewer.parse_size(args.size))
        print(f"wrote {shot['path']} (frame {shot['frame']}; the viewer loaded the recording in "
              f"{shot['load_s']:.1f} s, the picture took {shot['screenshot_s']:.1f} s)")
        return 0
    if args.web:
        port = viewer.WEB_PORT if args.port is None else args.port
        if not 1 <= port <= 65535:
            raise EvalError(f"--port must be 1 to 65535, got {port}")
        return viewer.serve_web(args.dir, port)
    return viewer.view_recording(args.dir)
