"""``p3p run``: render, detect, track, evaluate and record one scene, end to end.

Each stage writes files the next one reads (see the README's dataset section), so any stage can
be rerun alone with its own command; ``run`` only chains them and times them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from .errors import EvalError

DEFAULT_SCENE = "default"
DEFAULT_OUT = Path("runs")


@dataclass
class RunResult:
    out_dir: Path
    seconds: dict = field(default_factory=dict)
    report: Path | None = None
    metrics: Path | None = None
    recording: Path | None = None
    evaluation: object | None = None
    pictures: object | None = None


def evaluate_and_report(dataset_dir, methods=None, screenshots: bool = True):
    """``p3p eval``: metrics.json, report.md and plots, and with ``screenshots`` the report's
    pictures of DIR/run.rrd in the headless viewer (:func:`eval.report.take_viewer_pictures`:
    or why there are none); returns (Evaluation, metrics, report, pictures or None)."""
    from track import DangerCylinder

    from .metrics import evaluate, write_metrics
    from .report import take_viewer_pictures, write_report
    from .sequence import read_control_tags

    ev = evaluate(dataset_dir, methods)
    cyl = DangerCylinder(read_control_tags(dataset_dir).points_world)
    metrics = write_metrics(dataset_dir, ev)
    pictures = take_viewer_pictures(dataset_dir, ev) if screenshots else None
    return ev, metrics, write_report(dataset_dir, ev, cyl, pictures=pictures), pictures


def run(scene=DEFAULT_SCENE, out_dir=None, methods=None, *, frames=None, quality="clean",
        init="tag", progress=True, record=True, smooth=True, screenshots=True,
        images="video") -> RunResult:
    """Render, detect, track, (with ``record``) log and evaluate ``scene`` into ``out_dir``.

    With ``smooth`` (the default), methods whose tracker has ``smooth()`` are also evaluated
    and shown as ``<method>+smooth`` (see :func:`eval.tracking.track_sequence`). With
    ``screenshots`` (and ``record``) the report shows the recording in the headless viewer;
    ``images`` is how the recording stores the frames (``video``, ``jpeg`` or ``png``; see
    :mod:`eval.rerun_images`).
    """
    import render
    from detect import DetectError, detect_sequence

    from .methods import DEFAULT_METHODS, check_methods
    from .tracking import track_sequence

    methods = check_methods(list(methods or DEFAULT_METHODS))  # fail before any rendering
    if hasattr(scene, "trajectory"):  # a loaded scenes.Scene
        name = scene.name or "scene"
    else:
        name = Path(str(scene)).stem if str(scene).endswith(".toml") else str(scene)
    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT / name
    res = RunResult(out)

    t = time.perf_counter()
    render.render_sequence(scene, out, frames=frames, quality=quality, progress=progress)
    res.seconds["render"] = time.perf_counter() - t

    t = time.perf_counter()
    try:
        detect_sequence(out, progress=progress)
    except DetectError as exc:
        raise EvalError(str(exc)) from None
    res.seconds["detect"] = time.perf_counter() - t

    started = None
    if record:                    # the recording's frames are encoded while tracking runs
        from .rerun_log import log_sequence, start_images

        started = start_images(out, images)
    try:
        t = time.perf_counter()
        methods = track_sequence(out, methods, init=init, progress=progress, smooth=smooth)
        res.seconds["track"] = time.perf_counter() - t

        if record:
            t = time.perf_counter()
            res.recording = log_sequence(out, methods=methods, progress=progress,
                                         images=images, started=started)
            res.seconds["log"] = time.perf_counter() - t
    finally:
        if started is not None:
            started.close()

    t = time.perf_counter()
    res.evaluation, res.metrics, res.report, res.pictures = evaluate_and_report(
        out, methods, screenshots=screenshots and record)
    res.seconds["eval"] = time.perf_counter() - t
    return res


def summary_table(ev) -> str:
    """The table ``p3p run`` and ``p3p eval`` print."""
    R = ev.radius
    head = (f"{'method':<16} {'pos median':>11} {'pos p95':>9} {'rot med':>8} {'<0.01R med':>11} "
            f"{'ghosts':>7} {'locked':>7} {'lost':>5} {'cov95':>6}")
    lines = [head, "-" * len(head)]
    def coverage(share):
        return "-" if share is None else f"{100 * share:.0f}%"

    for name, m in ev.metrics["methods"].items():
        near = m["by_cylinder_distance"]["within_0.01R"]["position_error_median"]

        def f(v, scale=1 / R):
            return "n/a" if v is None else f"{v * scale:.2e}"
        lines.append(f"{name:<16} {f(m['position_error_median']):>11} "
                     f"{f(m['position_error_p95']):>9} {f(m['rotation_error_median_deg'], 1):>8} "
                     f"{f(near):>11} {m['ghost_events']:>7d} {m['frames_locked']:>7d} "
                     f"{m['frames_lost']:>5d} {coverage(m.get('covariance_coverage_95')):>6}")
    lines.append("position errors in units of R (the danger cylinder's radius); rotation in "
                 "degrees; cov95: share of frames inside the 95 % covariance ellipsoid")
    return "\n".join(lines)
