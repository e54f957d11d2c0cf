"""``DIR/report.md`` and its plots from an :class:`eval.metrics.Evaluation`.

The plots take their colours from :mod:`eval.palette`, as the rerun recording does: the ground
truth magenta, each method its own colour. The report also shows the recording in the real rerun
viewer (headless) at three moments chosen from the camera's distance to the cylinder
(:func:`viewer_moments`); where the viewer cannot run, it says why instead.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import palette
from .metrics import (BANDS, CHI2_3DOF_95, SAME_SOLUTION_R, WEAK_SPLIT_R, ghost_events,
                      weak_direction_split)
from .tracking import SMOOTH_SUFFIX

PLOTS = "plots"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _crossings(distance_R) -> np.ndarray:
    """Frames where the camera crosses the danger cylinder."""
    s = np.where(np.asarray(distance_R) >= 0, 1, -1)
    return np.nonzero(s[1:] != s[:-1])[0] + 1


def plot_error_by_frame(ev, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 4.5))
    frames = np.arange(len(ev.gt))
    near = np.abs(ev.distance_R) <= 0.05
    ax.fill_between(frames, 0, 1, where=near, transform=ax.get_xaxis_transform(),
                    color="0.9", label="within 0.05 R of the cylinder")
    for k in _crossings(ev.distance_R):
        ax.axvline(k, color="0.5", lw=0.8, ls="--")
    for t in THRESHOLDS_R:
        ax.axhline(t, color=palette.mpl(palette.THRESHOLD), lw=0.8)
    colours = palette.method_colours(ev.errors)
    for name, e in ev.errors.items():
        err = np.maximum(e.position / ev.radius, 1e-12)
        ax.semilogy(frames, err, lw=1.2, label=name, color=palette.mpl(colours[name]))
        lost = np.nonzero(e.lost)[0]
        if lost.size:
            ax.plot(lost, np.full(lost.size, 1.0), "x", ms=4, color=palette.mpl(colours[name]))
    ax.set_xlabel("frame (dashed: the camera crosses the danger cylinder; grey lines: 0.01 R "
                  "and 0.1 R)")
    ax.set_ylabel("position error / R")
    ax.set_title("Position error per frame")
    ax.legend(fontsize=8, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_error_by_distance(ev, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    d = np.maximum(np.abs(ev.distance_R), 1e-5)
    colours = palette.method_colours(ev.errors)
    for name, e in ev.errors.items():
        ax.loglog(d, np.maximum(e.position / ev.radius, 1e-12), ".", ms=3, label=name,
                  color=palette.mpl(colours[name]))
    for _, lo, _ in BANDS[1:]:
        ax.axvline(lo, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("|distance to the danger cylinder| / R")
    ax.set_ylabel("position error / R")
    ax.set_title("Error against distance to the cylinder")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_trajectories(ev, cylinder, path: Path) -> Path:
    """Seen from above: coordinates in the control points' plane (canonical x, y times R)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    t = np.linspace(0, 2 * np.pi, 361)
    R = cylinder.radius
    ax.plot(R * np.cos(t), R * np.sin(t), color="k", lw=1, label="danger cylinder")
    P = cylinder.to_canonical(cylinder.points_world) * R
    ax.plot(P[:, 0], P[:, 1], "ks", ms=7)
    for j, p in enumerate(P):
        ax.annotate(f"P{j + 1}", p[:2], textcoords="offset points", xytext=(5, 5))
    g = cylinder.to_canonical(ev.gt.C_world) * R
    colours = palette.method_colours(ev.errors)
    for name, e in ev.errors.items():
        c = cylinder.to_canonical(e.C_world) * R
        ax.plot(c[:, 0], c[:, 1], lw=1, label=name, color=palette.mpl(colours[name]))
    ax.plot(g[:, 0], g[:, 1], color=palette.mpl(palette.GROUND_TRUTH), lw=3.0, zorder=5,
            label="ground truth")
    ax.set_aspect("equal")
    ax.set_xlabel("x in the tags' plane (world units)")
    ax.set_ylabel("y in the tags' plane (world units)")
    ax.set_title("Trajectories seen from above")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- the viewer's pictures -----------------------------------------------------------------------
#: The band the viewer's pictures are chosen from (in R).
NEAR_R = 0.05
#: Lines drawn in the error plot (in R), as in the recording's.
THRESHOLDS_R = (0.01, 0.1)
VIEWER_SIZE = (1600, 1000)


@dataclass(frozen=True)
class Moment:
    key: str          # file name part: plots/viewer_<key>.png
    caption: str
    frame: int        # row of the sequence (0-based)


def viewer_moments(distance_R, near_R: float = NEAR_R) -> list[Moment]:
    """Three moments of the first stretch of frames within ``near_R`` of the cylinder: its first
    frame (entering the band), the frame nearest the cylinder, and its last frame (leaving it).
    Empty when the camera never comes that near."""
    d = np.asarray(distance_R, float)
    inside = np.abs(d) <= near_R
    if not inside.any():
        return []
    a = int(np.argmax(inside))
    b = a + int(np.argmin(inside[a:])) - 1 if not inside[a:].all() else len(d) - 1
    on = a + int(np.argmin(np.abs(d[a:b + 1])))
    return [Moment("enter", f"entering the {near_R:g} R band (frame {a}, d = {d[a]:+.4f} R)", a),
            Moment("on", f"on the cylinder (frame {on}, d = {d[on]:+.4f} R)", on),
            Moment("leave", f"leaving the band (frame {b}, d = {d[b]:+.4f} R)", b)]


@dataclass
class ViewerPictures:
    """The report's viewer screenshots: (moment, path) pairs, or why there are none."""

    shots: list = field(default_factory=list)
    reason: str | None = None
    load_s: float | None = None
    screenshot_s: list = field(default_factory=list)


def take_viewer_pictures(dataset_dir, ev, size=VIEWER_SIZE, viewer=None) -> ViewerPictures:
    """Screenshots of ``dataset_dir/run.rrd`` in the headless rerun viewer at
    :func:`viewer_moments`, saved as ``plots/viewer_<moment>.png``; a reason instead where there
    is no recording, no moment or no viewer. ``viewer``: a running :class:`HeadlessViewer` to
    use (default: one started for these pictures)."""
    from .errors import EvalError
    from .viewer import HeadlessViewer, headless_unavailable, recording_path

    root = Path(dataset_dir)
    rrd = recording_path(root)
    if not rrd.is_file():
        return ViewerPictures(reason=f"there is no recording {rrd.name} yet: write it with "
                                     f"p3p log {root}, then rerun p3p eval {root}")
    moments = viewer_moments(ev.distance_R)
    if not moments:
        return ViewerPictures(reason=f"the camera never comes within {NEAR_R:g} R of the "
                                     "cylinder")
    reason = None if viewer is not None else headless_unavailable()
    if reason:
        return ViewerPictures(reason=f"the headless viewer cannot run here: {reason}")
    (root / PLOTS).mkdir(exist_ok=True)
    pictures = ViewerPictures()
    try:
        with (contextlib.nullcontext(viewer) if viewer is not None
              else HeadlessViewer(size)) as v:
            pictures.load_s = v.open(rrd)
            for m in moments:
                t0 = time.perf_counter()
                v.show_frame(int(ev.gt.index[m.frame]))
                png = v.screenshot()
                pictures.screenshot_s.append(time.perf_counter() - t0)
                path = root / PLOTS / f"viewer_{m.key}.png"
                path.write_bytes(png)
                pictures.shots.append((m, path))
    except EvalError as exc:
        return ViewerPictures(reason=str(exc))
    return pictures


def _viewer_section(root: Path, pictures: ViewerPictures | None) -> list[str]:
    lines = ["", "## In the rerun viewer", ""]
    if pictures is None:
        return lines + ["Not taken (--no-screenshots). `p3p view DIR --screenshot OUT.png "
                        "--frame N` takes one."]
    if pictures.reason:
        return lines + [f"No pictures: {pictures.reason}."]
    lines.append("The recording (`run.rrd`) in the real rerun viewer, headless: the scene "
                 "(ground truth magenta, each method in its colour, the weak direction in "
                 "yellow near the cylinder, 95 % ellipsoids and other hypotheses where a "
                 "method has them), the image with the detections, the errors on a log scale, "
                 "the distance to the cylinder, the lock state and the trackers' events.")
    for m, path in pictures.shots:
        lines += ["", f"**{m.caption[0].upper() + m.caption[1:]}**", "",
                  f"![viewer, {m.caption}]({path.relative_to(root).as_posix()})"]
    return lines


def _fmt(v, scale=1.0, digits=3):
    return "n/a" if v is None else f"{v * scale:.{digits}g}"


def _coverage(share) -> str:
    """A covariance coverage as a percentage; "-" for a method without a covariance."""
    return "-" if share is None else f"{100 * share:.1f} %"


def _method_notes(names) -> list[str]:
    """A legend for the coverage column and for the methods' suffixes, for those present."""
    from track.baselines import MAX_JUMP
    from track.solvers import METHODS

    notes = [f"The 95 % covariance coverage is the share of the frames a method answered with a "
             f"covariance on which the true position lies inside its 95 % ellipsoid "
             f"(e^T Sigma^-1 e <= {CHI2_3DOF_95:g}): 95 % for a calibrated covariance, less "
             "for an overconfident one; \"-\" for methods without one."]
    bases = [n.removesuffix(SMOOTH_SUFFIX) for n in names]
    if any(n.endswith(SMOOTH_SUFFIX) for n in names):
        notes.append(f"`{SMOOTH_SUFFIX}` is the method's fixed-interval smoother over each stretch "
                     "of frames between re-initialisations: each estimate also uses the frames "
                     "after it, so it is not available while tracking; frames the method lost "
                     "stay lost.")
    if any(n in METHODS or n.endswith(("+cv", "+hold")) for n in bases):
        notes.append("An algebraic method takes one of the frame's solutions: the one nearest the "
                     "previous estimate, every frame, as the paper does; with `+cv` the one "
                     "nearest a constant-velocity prediction. Near the cylinder, bearing noise "
                     "turns the true double root complex and the solver returns only the far "
                     "solutions, so these methods jump away for a frame or follow a far branch.")
    if any(n.endswith("+hold") for n in bases):
        notes.append(f"`+hold` keeps the previous position instead when the nearest solution is "
                     f"more than {MAX_JUMP:g} R away; such a frame counts as lost, and medians "
                     "leave lost frames out.")
    return ["", " ".join(notes)] if notes else []


def write_report(dataset_dir, ev, cylinder, title: str | None = None,
                 pictures: ViewerPictures | None = None) -> Path:
    """Write ``DIR/report.md`` with its plots; ``pictures`` are the viewer's screenshots
    (:func:`take_viewer_pictures`), or None where they were not asked for."""
    from render.files import atomic_write_text

    root = Path(dataset_dir)
    (root / PLOTS).mkdir(exist_ok=True)
    plots = [plot_error_by_frame(ev, root / PLOTS / "error_by_frame.png"),
             plot_error_by_distance(ev, root / PLOTS / "error_by_distance.png"),
             plot_trajectories(ev, cylinder, root / PLOTS / "trajectories.png")]
    R = ev.radius
    lines = [f"# {title or 'Tracking report'}: {root.name}", "",
             f"{len(ev.gt)} frames; danger-cylinder radius R = {R:.4g} (world units). "
             "Errors are in world units (metres) and, in brackets, in units of R.", "",
             "| method | position median | position p95 | rotation median (deg) | ghost events "
             "| frames on ghost | locked | lost | 95 % covariance coverage |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, m in ev.metrics["methods"].items():
        pm, pp = m["position_error_median"], m["position_error_p95"]
        lines.append(f"| {name} | {_fmt(pm)} ({_fmt(pm, 1 / R)} R) | {_fmt(pp)} ({_fmt(pp, 1 / R)} R)"
                     f" | {_fmt(m['rotation_error_median_deg'])} | {m['ghost_events']} | "
                     f"{m['frames_on_ghost']} | {m['frames_locked']} | {m['frames_lost']} | "
                     f"{_coverage(m.get('covariance_coverage_95'))} |")
    lines += _method_notes(ev.metrics["methods"])
    lines += ["", "## By distance to the danger cylinder", "",
              "Median position error in units of R (frames lost in brackets).", "",
              "| method | " + " | ".join(k for k, _, _ in BANDS) + " |",
              "|---|" + "---|" * len(BANDS)]
    first = next(iter(ev.metrics["methods"].values()))
    lines.append("| frames | " + " | ".join(str(first["by_cylinder_distance"][k]["frames"])
                                             for k, _, _ in BANDS) + " |")
    for name, m in ev.metrics["methods"].items():
        cells = [f"{_fmt(m['by_cylinder_distance'][k]['position_error_median'], 1 / R)} "
                 f"({m['by_cylinder_distance'][k]['frames_lost']})" for k, _, _ in BANDS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "## Near the cylinder: the weak direction", "",
              f"Frames within {WEAK_SPLIT_R:g} R of the cylinder. On the cylinder the cosines of "
              "the bearings do not change, to first order, when the camera moves along one "
              "direction u (the null vector of their Jacobian), so a frame fixes the camera along "
              "u only to about the square root of the bearing noise. \"Along u\" is the median "
              "share |e . u| / |e| of the error that lies along u; \"error / distance\" the "
              "median error over the camera's distance from the cylinder (frames at least "
              "0.001 R off). A point locked onto the cylinder is off by about |d| / |u . n| "
              "along u (n the cylinder's normal).", "",
              "| method | frames | along u | error / distance |", "|---|---|---|---|"]
    for name, e in ev.errors.items():
        sp = weak_direction_split(e, ev.gt.C_world, ev.distance_R, cylinder)
        lines.append(f"| {name} | {sp['frames']} | {_fmt(sp['along_weak_median'])} | "
                     f"{_fmt(sp['error_over_distance_median'])} |")
    lines += ["", "## Ghost events", "",
              "A ghost event is a run of 3 or more frames in which the estimate is nearer another "
              "of the frame's mathematical solutions than the true one, by more than "
              f"{SAME_SOLUTION_R:g} R (solutions within {SAME_SOLUTION_R:g} R of the true one "
              "count as the true one: at the cylinder the two merge; the margin keeps an "
              "estimate between the two, such as a point locked onto the cylinder, from "
              "counting).", ""]
    any_ghost = False
    for name, e in ev.errors.items():
        for a, b in ghost_events(e.on_ghost):
            any_ghost = True
            lines.append(f"- {name}: frames {a}-{b - 1} "
                         f"(camera {ev.distance_R[a]:+.3f} R to {ev.distance_R[b - 1]:+.3f} R "
                         "from the cylinder)")
    if not any_ghost:
        lines.append("None.")
    lines += ["", "## Plots", ""]
    for p in plots:
        lines.append(f"![{p.stem}]({PLOTS}/{p.name})")
        lines.append("")
    lines += _viewer_section(root, pictures)
    path = root / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n", fsync=False)
    return path
