"""The ``p3p`` command line."""

from __future__ import annotations

import argparse
import sys

from track import TrackError

from .errors import EvalError


def _cmd_demo(args) -> int:
    from .demo import format_table, run_demo

    print(f"Simulated crossing of the danger cylinder: {args.frames} frames, paper layout, "
          f"bearing noise {args.noise:g} rad")
    dist, results = run_demo(frames=args.frames, noise_rad=args.noise, seed=args.seed)
    print(format_table(dist, results))
    return 0


def _cmd_run(args) -> int:
    from .pipeline import run, summary_table

    res = run(args.scene, args.out, args.methods, frames=args.frames, quality=args.quality,
              init=args.init, progress=not args.no_progress, smooth=args.smooth,
              screenshots=not args.no_screenshots, images=_images(args))
    print(summary_table(res.evaluation))
    print()
    print("time per stage: " + ", ".join(f"{k} {v:.1f} s" for k, v in res.seconds.items())
          + f"; total {sum(res.seconds.values()):.1f} s")
    print(f"report:    {res.report}")
    print(f"metrics:   {res.metrics}")
    if res.recording:
        print(f"recording: {res.recording}  (open it with: p3p view {res.out_dir}; without a "
              f"display: p3p view {res.out_dir} --screenshot OUT.png, or --web)")
    _print_pictures(res.pictures)
    return 0


def _print_pictures(pictures) -> None:
    if pictures is None:
        return
    if pictures.reason:
        print(f"viewer pictures: none ({pictures.reason})")
        return
    per_picture = ", ".join(f"{s:.1f}" for s in pictures.screenshot_s)
    print(f"viewer pictures: {len(pictures.shots)} in the report (the viewer loaded the "
          f"recording in {pictures.load_s:.1f} s; {per_picture} s per picture)")


def _cmd_track(args) -> int:
    from .tracking import track_sequence

    names = track_sequence(args.dir, args.methods, init=args.init, progress=not args.no_progress,
                           smooth=args.smooth)
    print(f"wrote {len(names)} estimate files to {args.dir}/estimates/: {', '.join(names)}")
    return 0


def _cmd_eval(args) -> int:
    from .pipeline import evaluate_and_report, summary_table

    ev, metrics, report, pictures = evaluate_and_report(args.dir, args.methods,
                                                        screenshots=not args.no_screenshots)
    print(summary_table(ev))
    print(f"report:  {report}\nmetrics: {metrics}")
    _print_pictures(pictures)
    return 0


def add_pipeline_commands(sub) -> None:
    """``p3p run``, ``p3p track``, ``p3p eval`` and ``p3p demo``."""
    from .methods import DEFAULT_METHODS, builtin_methods
    from .tracking import INITS

    methods_help = ("tracking methods: " + ", ".join(builtin_methods())
                    + ", or module:Class for your own tracker (default: "
                    + " ".join(DEFAULT_METHODS) + ")")
    smooth_help = ("also write METHOD+smooth for every method whose tracker has smooth(): its "
                   "fixed-interval smoother over each stretch of frames between "
                   "re-initialisations (it uses later frames too); frames the method lost stay "
                   "lost, methods without smooth() are unaffected")
    run = sub.add_parser(
        "run", help="the main job: render, detect, track, evaluate and record a scene",
        description="Render a scene with Mitsuba, detect its AprilTags, run the tracking methods "
                    "side by side, evaluate them against the ground truth and write a report, "
                    "metrics and a rerun recording. With no arguments: the built-in default (the "
                    "paper's control points; a radial crossing of the danger cylinder both ways "
                    "and a grazing pass; 640x480, about 300 frames) into runs/default.")
    run.add_argument("--scene", default="default", metavar="PRESET_OR_FILE",
                     help="a preset (see p3p scenes) or a scene TOML file (default: default)")
    run.add_argument("--out", default=None, metavar="DIR",
                     help="output folder (default: runs/<scene name>)")
    run.add_argument("--methods", nargs="+", default=None, metavar="METHOD", help=methods_help)
    run.add_argument("--frames", type=int, default=None, metavar="N",
                     help="render N frames spread over the trajectory (default: all)")
    run.add_argument("--quality", choices=("clean", "shaded"), default="clean",
                     help="clean (fast, noise-free albedo) or shaded (light, Monte Carlo)")
    run.add_argument("--init", choices=INITS, default="tag",
                     help="initial pose: tag (one tag's corners pick the algebraic solution; "
                          "default) or gt (ground truth)")
    run.add_argument("--smooth", action=argparse.BooleanOptionalAction, default=True,
                     help=smooth_help + " (default: on; --no-smooth turns it off)")
    run.add_argument("--no-screenshots", action="store_true",
                     help="leave the viewer's pictures out of the report (by default the "
                          "recording is shown in the headless rerun viewer entering, on and "
                          "leaving the cylinder's 0.05 R band)")
    _image_options(run)
    run.add_argument("--no-progress", action="store_true",
                     help="no progress output (when stderr is not a terminal, progress is "
                          "one line per stage at most every 10 %%)")
    run.set_defaults(func=_cmd_run)

    p = sub.add_parser("track", help="run tracking methods on a dataset's detections",
                       description="Run the methods side by side on DIR/detections.jsonl and "
                                   "write DIR/estimates/<method>.txt (TUM) and .jsonl (with "
                                   "--smooth also <method>+smooth for trackers that smooth).")
    p.add_argument("dir", metavar="DIR", help="dataset folder (after p3p render and p3p detect)")
    p.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS), metavar="METHOD",
                   help=methods_help)
    p.add_argument("--init", choices=INITS, default="tag", help="initial pose: tag or gt")
    p.add_argument("--smooth", action="store_true", help=smooth_help + " (default: off)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_track)

    p = sub.add_parser("eval", help="evaluate a dataset's estimates: metrics, report, plots",
                       description="Compare DIR/estimates/* with the ground truth and write "
                                   "DIR/metrics.json, DIR/report.md and DIR/plots/*.png; the "
                                   "report shows DIR/run.rrd (p3p log) in the headless rerun "
                                   "viewer entering, on and leaving the cylinder's 0.05 R band, "
                                   "or says why it cannot.")
    p.add_argument("dir", metavar="DIR", help="dataset folder (after p3p track)")
    p.add_argument("--methods", nargs="+", default=None, metavar="METHOD",
                   help="evaluate only these (default: every method with estimates)")
    p.add_argument("--no-screenshots", action="store_true",
                   help="leave the viewer's pictures out of the report")
    p.set_defaults(func=_cmd_eval)

    demo = sub.add_parser(
        "demo", help="the trackers on a simulated crossing, without rendering",
        description="Run the tracker configurations on a simulated camera path that crosses "
                    "the danger cylinder inwards and outwards and grazes it, over the paper's "
                    "control points (exact or noisy bearings), and print how each did.")
    demo.add_argument("--frames", type=int, default=300, help="frames on the path (default 300)")
    demo.add_argument("--noise", type=float, default=0.0,
                      help="standard deviation of bearing noise in radians (default 0: exact)")
    demo.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    demo.set_defaults(func=_cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="p3p",
        description="Study and validate P3P camera tracking near the danger cylinder.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    add_pipeline_commands(sub)
    add_render_commands(sub)
    add_detect_command(sub)
    add_log_commands(sub)
    add_simulate_command(sub)
    return parser


# -- p3p render / p3p dataset: thin wrappers over render.render_sequence / render_datasets ------
def add_render_commands(sub) -> None:
    """Register ``p3p render`` (one sequence) and ``p3p dataset`` (many, in parallel)."""
    def settings(quality_default):  # a fresh parent per command: they share no defaults
        common = argparse.ArgumentParser(add_help=False)
        common.add_argument("--frames", type=int, default=None, metavar="N",
                            help="render N frames spread evenly over the trajectory "
                                 "(default: all)")
        common.add_argument("--quality", choices=("clean", "shaded"), default=quality_default,
                            help="clean: noise-free albedo (fast; the default); shaded: light, "
                                 "shadows, Monte Carlo")
        common.add_argument("--variant", default=None,
                            help="Mitsuba variant (default: cuda_ad_rgb on a GPU, else "
                                 "llvm_ad_rgb, else scalar_rgb)")
        common.add_argument("--spp", type=int, default=None,
                            help="samples per pixel (default: 4 clean, 16 shaded)")
        common.add_argument("--no-progress", action="store_true", help="no progress bar")
        return common

    common = settings("clean")
    p = sub.add_parser("render", parents=[common],
                       help="render one scene into a dataset folder (resumes an interrupted run)")
    p.add_argument("--scene", required=True, metavar="PRESET_OR_FILE",
                   help="a preset name (see p3p scenes) or a scene TOML file")
    p.add_argument("--out", required=True, metavar="DIR", help="dataset folder")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a different render found in DIR")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser(
        "dataset", parents=[settings(None)],
        help="render many sequences into ROOT/<id>, in parallel processes or on a Ray cluster",
        description="Render several scenes (each into ROOT/<scene name>) or a sweep file's "
                    "sequences (each into ROOT/<sequence id>; see render/README.md). Sequences "
                    "complete on disk are skipped and partial ones resumed, so rerunning the "
                    "same command finishes an interrupted run; a failed sequence is retried, "
                    "then reported while the others go on. ROOT/manifest.jsonl has one line per "
                    "sequence (status, frames, seconds, node).")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--scenes", nargs="+", metavar="PRESET_OR_FILE")
    what.add_argument("--sweep", metavar="SWEEP.toml",
                      help="a sweep file: scenes x trajectories x seeds (its [render] settings "
                           "are overridden by --frames, --quality, --spp, --variant)")
    p.add_argument("--out", required=True, metavar="ROOT")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: processes on this machine (default); ray: one Ray task per "
                        "sequence (pip install '.[cluster]')")
    p.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                   help="ray: join this running cluster (default: start a local one for the "
                        "run); ROOT must be on a filesystem every node shares")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="sequences at a time (default: 1 local; ray: cluster CPUs / "
                        "--cpus-per-task)")
    p.add_argument("--cpus-per-task", type=int, default=1, metavar="C",
                   help="ray: CPUs each task reserves and Dr.Jit threads it uses (default 1); "
                        "a task also reserves one GPU with --variant cuda_ad_rgb")
    p.add_argument("--retries", type=int, default=2, metavar="K",
                   help="run a failed sequence again up to K times (default 2)")
    p.set_defaults(func=_cmd_dataset)

    p = sub.add_parser("scenes", help="list the scene presets")
    p.set_defaults(func=_cmd_scenes)


def _cmd_render(args) -> int:
    import render

    r = render.render_sequence(args.scene, args.out, frames=args.frames, quality=args.quality,
                               variant=args.variant, spp=args.spp,
                               progress=not args.no_progress, overwrite=args.overwrite)
    print(f"{r.out_dir}: {r.frames} frames ({r.rendered} rendered, {r.skipped} already there)"
          + (f", variant {r.variant}" if r.variant else ""))
    return 0


def _cmd_dataset(args) -> int:
    import render
    from render.dataset import render_dataset
    from render.sweep import expand_sweep

    engine = dict(engine=args.engine, jobs=args.jobs, address=args.address,
                  cpus_per_task=args.cpus_per_task, retries=args.retries,
                  progress=not args.no_progress)
    if args.scenes:
        results = render.render_datasets(args.scenes, args.out, frames=args.frames,
                                         quality=args.quality or "clean", variant=args.variant,
                                         spp=args.spp, **engine)
        for r in results:
            print(f"{r['out_dir']}: {r['frames']} frames ({r['rendered']} rendered)")
        return 0
    planned = expand_sweep(args.sweep, args.out, frames=args.frames, quality=args.quality,
                           variant=args.variant, spp=args.spp)
    run = render_dataset(planned, args.out, **engine)
    print(f"{run.root}: {len(run.records)} sequences ({run.rendered} rendered, {run.skipped} "
          f"already complete, {run.retried} retries) in {run.seconds:.1f} s; manifest "
          f"{run.root / 'manifest.jsonl'}")
    return 0


def _cmd_scenes(args) -> int:
    import scenes

    for name in scenes.presets():
        s = scenes.load(name)
        print(f"{name:24s} {len(s.trajectory):5d} frames  {s.description}")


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
    from detect import detect_sequence, read_detections

    apriltag_only = {"decimate": args.decimate, "blur": args.blur, "threads": args.threads,
                     "refine_edges": False if args.no_refine_edges else None,
                     "subpixel": args.subpixel}
    options = {k: v for k, v in apriltag_only.items() if v is not None}
    if options and args.backend != "apriltag":
        print("p3p detect: --decimate, --blur, --no-refine-edges, --subpixel and --threads "
              "apply to the apriltag backend only", file=sys.stderr)
        return 2
    out = detect_sequence(args.dir, backend=args.backend, options=options,
                          preset=args.preset, regions=args.regions,
                          full_every=args.full_every, progress=not args.no_progress,
                          output=args.output)
    frames = read_detections(args.dir, out)
    usable = sum(f.usable for f in frames)
    unreadable = sum(f.reason is not None for f in frames)
    extra = f" ({unreadable} with an image that could not be read)" if unreadable else ""
    print(f"wrote {out}: {len(frames)} frames, {usable} usable, {len(frames) - usable} not"
          + extra)
    return 0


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
    _image_options(p)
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


def _image_options(p) -> None:
    from .rerun_images import ENCODINGS

    p.add_argument("--images", choices=ENCODINGS, default="video",
                   help="how the recording stores the rendered frames: video (AV1, the "
                        "smallest; JPEG where AV1 cannot encode them), jpeg, or png (the files "
                        "on disk, lossless; default video)")
    p.add_argument("--lossless", action="store_true", help="the same as --images png")


def _images(args) -> str:
    return "png" if args.lossless else args.images


def _cmd_log(args) -> int:
    from .rerun_log import log_sequence

    out = log_sequence(args.dir, args.out, args.methods, progress=not args.no_progress,
                       images=_images(args), jpeg_quality=args.jpeg_quality,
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


def main(argv: list[str] | None = None) -> int:
    """Run one command. Every project error type becomes one line on stderr and exit code 2,
    here and only here; unexpected exceptions keep their traceback."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from detect import DetectError
    from render import RenderError
    from scenes import SceneError

    from .progress import lines_when_piped

    try:
        with lines_when_piped():
            return int(args.func(args) or 0)
    except (TrackError, EvalError, SceneError, RenderError, DetectError) as exc:
        print(f"p3p {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BaseException as exc:
        if not _interrupted(exc):
            raise
        print(f"p3p {args.command}: interrupted; finished work is kept, rerun the same command "
              "to continue", file=sys.stderr)
        return 130


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` is Ctrl-C, also as the cause of another error: Dr.Jit turns a
    KeyboardInterrupt inside a frozen function or a custom operation (Mitsuba's render) into a
    RuntimeError raised from it."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__
    return False


if __name__ == "__main__":
    sys.exit(main())
