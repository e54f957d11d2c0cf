"""The ``p3p`` command line."""

from __future__ import annotations

import argparse
import sys

from track import TrackError

from .cli_log import add_log_commands, image_options, images_choice
from .cli_simulate import add_simulate_command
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
              screenshots=not args.no_screenshots, images=images_choice(args))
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
    image_options(run)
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
