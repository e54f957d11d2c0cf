"""``p3p log DIR``: a sequence, its detections and every method's estimates as a rerun recording.

All of the project's rerun logging lives here (opening the recording: :mod:`eval.viewer`). The
recording, ``DIR/run.rrd``, carries its own blueprint (the scene in 3D, framed on the tags and the
camera path; the image with its overlays; the errors on a log scale, the distance to the cylinder,
the lock state and the trackers' events) and two timelines: ``frame`` (the frame index) and
``time`` (the frame's timestamp, in seconds). Colours come from :mod:`eval.palette`, as in the
report's plots: the ground truth is magenta everywhere.

Entity paths mirror the scene::

    /world                                    world frame, right-handed, z up
    /world/tags                               the tags' outlines (their corners), labelled
    /world/tags/centres                       their centres, labelled P1, P2, P3 (tag id)
    /world/cylinder                           the danger cylinder: circles and vertical lines
    /world/legend                             a legend: the ground truth and each method, labelled
    /world/camera/gt                          ground-truth pose (camera to world) per frame
    /world/camera/gt/image                    its pinhole (RDF) and the rendered images (AV1
                                              video; or JPEG or PNG, :mod:`eval.rerun_images`)
    /world/camera/gt/image/detections/centres detected tag centres (labelled by id)
    /world/camera/gt/image/detections/corners detected tag outlines
    /world/camera/gt/image/groundtruth/centres projected ground truth of the visible tags
    /world/camera/gt/image/groundtruth/corners
    /world/trajectory/gt                      the ground-truth path: one segment per frame, the
                                              3D view shows those up to the time cursor
    /world/weak_direction                     +-u at the true camera while within 0.05 R of the
                                              cylinder (u: the cosines' weak direction)
    /world/methods/<method>/camera            a method's estimated pose and its pinhole (a frustum
                                              in the method's colour); cleared when lost
    /world/methods/<method>/trajectory        its path, one segment per frame, broken where lost
    /world/methods/<method>/covariance        the 95 % ellipsoid of its position, for methods
                                              that give a covariance (empty without one)
    /world/methods/<method>/hypotheses        its other hypotheses, faint points (methods that
                                              keep several)
    /plots/error                              log10(position error / R): one series per method,
                                              in the order of the methods (NaN: no pose)
    /plots/rotation_error                     log10(rotation error / deg), the same way
    /plots/thresholds                         the 0.01 R and 0.1 R lines of the error plot
    /plots/cylinder_distance                  the camera's signed distance to the cylinder / R
    /plots/band                               the +-0.05 R lines drawn around it
    /plots/lock                               the lock state, one lane per method (see
                                              eval.rerun_values.LANE)
    /events                                   each method's tracker event when it changes

Every per-frame quantity is sent as columns (``rr.send_columns``: one chunk per entity), and a
frame without a value is an empty batch at that frame, so the viewer shows nothing there; the
methods' series share one entity per plot, one instance each (their names and colours static).

Pixel coordinates: the dataset uses OpenCV's convention (the centre of pixel (0, 0) at (0, 0));
rerun draws pixel (0, 0) over [0, 1] x [0, 1]. Every pixel position, and the pinhole's principal
point, is shifted by half a pixel on the way in, so overlays, projections and the image agree
(the viewer draws an image of W x H pixels from (0, 0) to (W, H)).
Lens distortion, when the camera has any, is not modelled by rerun's pinhole: the image and the
2D overlays are shown as recorded, the frustum as if undistorted.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import rerun as rr

from . import palette
from .errors import EvalError
from .rerun_images import JPEG_QUALITY, VIDEO_CRF, ImageSender
from .rerun_layout import (ERROR_FLOOR_R, NEAR_R, ROTATION_FLOOR_DEG, blueprint,
                           cylinder_wireframe, legend_positions, method_path, scene_eye)
from .rerun_values import (OPENCV_TO_RERUN_PX, _rows, _to_rerun_px, ellipsoid_95, lock_lane,
                           lock_states, log10_floored, path_segments, position_errors,
                           positions, rotation_errors_deg, weak_directions_world)
from .sequence import read_control_tags, read_groundtruth, read_jsonl
from .tracking import ESTIMATES, read_estimates, run_order

RRD_NAME = "run.rrd"
APPLICATION_ID = "p3p danger cylinder"


#: The error plot's threshold lines, in R.
THRESHOLDS_R = (0.01, 0.1)

GT_LINE_PT = 3.0             # line widths (radii) in UI points, whatever the scene's scale
METHOD_LINE_PT = 1.5
WEAK_LENGTH_R = 0.3          # the weak direction's arrows, each way
HYPOTHESIS_ALPHA = 110
ELLIPSOID_ALPHA = 200


# -- reading what the earlier stages wrote ------------------------------------------------------
def _read_camera(root: Path) -> dict:
    """``camera.json`` as :class:`detect.Camera` reads it: K (OpenCV's pixel centres) and size."""
    from detect import Camera, DetectError

    path = root / "camera.json"
    if not path.is_file():
        raise EvalError(f"{path} is missing: the camera's size and intrinsics (is {root} a "
                        "dataset folder written by p3p render?)")
    try:
        cam = Camera.from_json(path)
    except DetectError as exc:
        raise EvalError(str(exc)) from None
    return {"K": np.asarray(cam.K, float), "width": cam.width, "height": cam.height}


def _read_tags_and_cylinder(root: Path) -> tuple[list[dict], dict]:
    from render.schema import CylinderRecord, read_record

    path = root / "tags.json"
    read_control_tags(root)          # the same checks as every other stage
    data = json.loads(path.read_text())
    try:
        cyl = read_record(CylinderRecord, data.get("cylinder"))
    except ValueError as exc:  # the field inside the cylinder, or the cylinder itself
        msg = str(exc).removeprefix("the top level")
        raise EvalError(f"{path}: cylinder{'' if msg != str(exc) else '.'}{msg}") from None
    cylinder = {"center_world": np.asarray(cyl.center_world, float),
                "axis_world": np.asarray(cyl.axis_world, float), "radius": cyl.radius}
    return data["tags"], cylinder


def _methods_on_disk(root: Path) -> list[str]:
    d = root / ESTIMATES
    if not d.is_dir():
        return []
    return run_order(p.stem.replace("__", ":") for p in d.glob("*.jsonl"))


def _detections_by_index(root: Path) -> dict[int, dict]:
    path = root / "detections.jsonl"
    if not path.is_file():
        return {}
    return {int(r["index"]): r for r in read_jsonl(path)}


def _estimates_on_frames(root: Path, method: str, index: np.ndarray) -> list[dict | None]:
    """The method's records aligned with the ground truth's frames (None where it has none)."""
    by_index = {int(r["index"]): r for r in read_estimates(root, method)}
    unknown = set(by_index) - set(int(i) for i in index)
    if unknown:
        raise EvalError(f"estimates of {method} name frames {sorted(unknown)[:5]} that "
                        f"frames.jsonl does not have; rerun p3p track {root} --methods {method}")
    return [by_index.get(int(i)) for i in index]


# -- logging ------------------------------------------------------------------------------------
class _Frames:
    """The two timelines of a subset of the frames, for ``send_columns``."""

    def __init__(self, index: np.ndarray, time_s: np.ndarray):
        self.index, self.time_s = np.asarray(index), np.asarray(time_s, float)

    def send(self, rec, path: str, columns, where=None) -> None:
        sel = slice(None) if where is None else np.asarray(where)
        rec.send_columns(path, indexes=[rr.TimeColumn("frame", sequence=self.index[sel]),
                                        rr.TimeColumn("time", duration=self.time_s[sel])],
                         columns=columns)


def _batches(items: list[list]) -> tuple[list, np.ndarray]:
    """Flatten per-frame lists into one list and the lengths ``partition`` needs."""
    return [x for row in items for x in row], np.array([len(row) for row in items], int)


def _log_static_scene(rec, tags: list[dict], cylinder: dict, s_range: tuple[float, float],
                      camera: dict, legend: dict, legend_at: np.ndarray) -> None:
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    labels, outlines = [], []
    for t in tags:
        cp = t.get("control_point")
        labels.append(f"P{cp} (tag {int(t['id'])})" if cp else f"tag {int(t['id'])}")
        corners = np.asarray(t["corners_world"], float)
        outlines.append(np.vstack([corners, corners[:1]]))
    rec.log("/world/tags", rr.LineStrips3D(outlines, colors=[palette.TAGS], labels=labels,
                                           show_labels=False,
                                           radii=[rr.Radius.ui_points(1.5)]), static=True)
    rec.log("/world/tags/centres",
            rr.Points3D([t["center_world"] for t in tags], colors=[palette.TAGS], labels=labels,
                        radii=[0.02 * cylinder["radius"]]), static=True)
    rec.log("/world/cylinder",
            rr.LineStrips3D(cylinder_wireframe(cylinder["center_world"], cylinder["axis_world"],
                                               cylinder["radius"], *s_range),
                            colors=[palette.CYLINDER], radii=[rr.Radius.ui_points(0.75)]),
            static=True)
    names = list(legend)
    rec.log("/world/legend",
            rr.Points3D(legend_at, colors=[legend[n] for n in names], labels=names,
                        show_labels=True,
                        radii=[rr.Radius.ui_points(6.0)]), static=True)
    rec.log("/world/camera/gt/image", _pinhole(camera, palette.GROUND_TRUTH, cylinder["radius"]),
            static=True)


def _pinhole(camera: dict, colour, radius: float):
    return rr.Pinhole(image_from_camera=_K_rerun(camera), resolution=[camera["width"],
                                                                      camera["height"]],
                      camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.3 * radius,
                      color=colour)


def _K_rerun(camera: dict) -> np.ndarray:
    K = camera["K"].copy()
    K[0, 2] += OPENCV_TO_RERUN_PX
    K[1, 2] += OPENCV_TO_RERUN_PX
    return K


def _log_overlays(rec, frames: _Frames, base: str, per_frame: list[dict], colour,
                  radius_px: float, line_px: float, draw_order: float) -> None:
    """Centres (labelled by id) and closed outlines of each frame's tags ({id: {center_px,
    corners_px}}) under ``base``; a frame without tags shows none. Where the two agree both
    show: the true outline is drawn thick under the detected one, the detected centre as a
    disc under the true one."""
    ids = [list(t) for t in per_frame]
    n = np.array([len(row) for row in ids], int)
    flat = [t[i] for t, row in zip(per_frame, ids) for i in row]
    centres = _to_rerun_px([f["center_px"] for f in flat]).reshape(-1, 2)
    corners = _to_rerun_px([f["corners_px"] for f in flat]).reshape(-1, 4, 2)
    outlines = np.concatenate([corners, corners[:, :1]], axis=1)      # closed: (k, 5, 2)
    labels = [str(i) for row in ids for i in row]
    k = len(labels)
    frames.send(rec, f"{base}/centres",
                rr.Points2D.columns(positions=centres, labels=labels,
                                    colors=[colour] * k, radii=[radius_px] * k,
                                    draw_order=[draw_order + 10.0] * k).partition(n))
    frames.send(rec, f"{base}/corners",
                rr.LineStrips2D.columns(strips=outlines, colors=[colour] * k,
                                        radii=[line_px] * k,
                                        draw_order=[50.0 - draw_order] * k).partition(n))


def _log_path(rec, frames: _Frames, path: str, C_world: np.ndarray, colour, width_pt) -> None:
    segs = path_segments(C_world)
    n = np.array([s is not None for s in segs], int)
    strips = np.array([s for s in segs if s is not None]).reshape(-1, 2, 3)
    k = len(strips)
    frames.send(rec, path, rr.LineStrips3D.columns(
        strips=strips, colors=[colour] * k, radii=[rr.Radius.ui_points(width_pt)] * k
    ).partition(n))


def _log_plot(rec, frames: _Frames, path: str, values: np.ndarray, colours, names,
              step: bool = False, widths=None) -> None:
    """Series side by side on one entity: (F, M) ``values``, one series per column (NaN where a
    series has no value: a gap), styled once (static)."""
    values = np.asarray(values, float).reshape(len(frames.index), -1)
    M = values.shape[1]
    rec.log(path, rr.SeriesLines(colors=list(colours), names=list(names),
                                 widths=list(widths or [1.5] * M),
                                 **({"interpolation_mode": ["StepAfter"] * M} if step else {})),
            static=True)
    frames.send(rec, path, rr.Scalars.columns(scalars=values.ravel()).partition([M] * len(values)))


def _log_levels(rec, frames: _Frames, path: str, levels: dict[str, float]) -> None:
    """Horizontal lines ({name: value}) over the whole sequence (its first and last frame)."""
    ends = np.array([0, len(frames.index) - 1])
    rec.log(path, rr.SeriesLines(colors=[palette.THRESHOLD] * len(levels), names=list(levels),
                                 widths=[1.0] * len(levels)), static=True)
    _Frames(frames.index[ends], frames.time_s[ends]).send(
        rec, path, rr.Scalars.columns(scalars=np.tile(list(levels.values()), 2)).partition(
            [len(levels)] * 2))


def _log_method(rec, frames: _Frames, m: str, records: list[dict | None], colour, camera,
                radius: float) -> None:
    """A method's camera (pose and frustum, cleared where lost), path, 95 % ellipsoids and
    other hypotheses."""
    C = positions(records)
    R = _rows(records, "R_world_cam", (3, 3))
    posed = ~np.isnan(C[:, 0]) & ~np.isnan(R[:, 0, 0])
    n = int(posed.sum())
    if n:
        frames.send(rec, method_path(m, "camera"), [
            *rr.Transform3D.columns(translation=C[posed], mat3x3=R[posed]),
            *rr.Pinhole.columns(image_from_camera=[_K_rerun(camera)] * n,
                                resolution=[[camera["width"], camera["height"]]] * n,
                                camera_xyz=[rr.ViewCoordinates.RDF] * n,
                                image_plane_distance=[0.3 * radius] * n, color=[colour] * n)],
            where=posed)
    if (~posed).any():
        frames.send(rec, method_path(m, "camera"),
                    rr.Clear.columns(is_recursive=[False] * int((~posed).sum())), where=~posed)
    _log_path(rec, frames, method_path(m, "trajectory"), C, colour, METHOD_LINE_PT)

    cov = _rows(records, "covariance", (3, 3))
    with_cov = ~np.isnan(cov[:, 0, 0]) & ~np.isnan(C[:, 0])
    if with_cov.any():
        half, q_xyzw = ellipsoid_95(cov[with_cov])
        k = len(half)
        frames.send(rec, method_path(m, "covariance"), rr.Ellipsoids3D.columns(
            centers=C[with_cov], half_sizes=half, quaternions=q_xyzw,
            colors=[palette.with_alpha(colour, ELLIPSOID_ALPHA)] * k,
            line_radii=[rr.Radius.ui_points(1.0)] * k,
            fill_mode=["MajorWireframe"] * k).partition(with_cov.astype(int)))

    hyps = [[h for h in (r or {}).get("hypotheses") or []
             if np.all(np.isfinite(np.asarray(h.get("C_world", [np.nan]), float)))
             and np.shape(h.get("C_world")) == (3,)] for r in records]
    if any(hyps):
        flat, lengths = _batches(hyps)
        w = np.clip(np.array([float(h.get("weight", 0.0)) for h in flat]), 0.0, 1.0)
        k = len(flat)
        frames.send(rec, method_path(m, "hypotheses"), rr.Points3D.columns(
            positions=np.array([h["C_world"] for h in flat], float),
            radii=[rr.Radius.ui_points(float(r)) for r in 2.0 + 4.0 * np.sqrt(w)],
            colors=[palette.with_alpha(colour, HYPOTHESIS_ALPHA)] * k,
            labels=[f"{m}: hypothesis, weight {x:.2g}" for x in w],
            show_labels=[False] * k).partition(lengths))


def _log_events(rec, frames: _Frames, estimates: dict, colours: dict) -> None:
    """Each method's tracker event and lock state at the first frame and whenever they
    change."""
    rows = []
    for m, records in estimates.items():
        last = None
        for k, (r, state) in enumerate(zip(records, lock_states(records))):
            if state == "lost":
                event = "no estimate" if r is None else str(r.get("reason") or "no position")
                text = f"{m}: lost ({event})"
            else:
                event = str(r.get("event") or "-")
                text = f"{m}: {event} ({state})"
            if (event, state) != last:
                rows.append((k, text, "WARN" if state == "lost" else "INFO", colours[m]))
                last = (event, state)
    if not rows:
        return
    rows.sort(key=lambda row: row[0])
    frames.send(rec, "/events", rr.TextLog.columns(text=[row[1] for row in rows],
                                                  level=[row[2] for row in rows],
                                                  color=[row[3] for row in rows]),
                where=np.array([row[0] for row in rows]))


def _log_weak_direction(rec, frames: _Frames, C_world, distance_R, points_world,
                        radius: float) -> None:
    """+-u at the true camera on the frames within NEAR_R of the cylinder."""
    near = np.abs(distance_R) <= NEAR_R
    if not near.any():
        return
    u = weak_directions_world(C_world[near], points_world) * (WEAK_LENGTH_R * radius)
    k = int(near.sum())
    frames.send(rec, "/world/weak_direction", rr.Arrows3D.columns(
        origins=np.repeat(C_world[near], 2, axis=0),
        vectors=np.stack([u, -u], axis=1).reshape(-1, 3),
        colors=[palette.WEAK_DIRECTION] * (2 * k), radii=[rr.Radius.ui_points(2.0)] * (2 * k),
        labels=["weak direction u", ""] * k, show_labels=[True, False] * k
    ).partition(np.where(near, 2, 0)))


def _image_paths(root: Path, frames_rows: list[dict], index) -> list[Path]:
    paths = []
    for k, row in enumerate(frames_rows):
        image = root / row.get("image", f"images/{int(index[k]):06d}.png")
        if not image.is_file():
            raise EvalError(f"{image} is missing (frame {int(index[k])}); rerun p3p "
                            f"render into {root} to complete the dataset")
        paths.append(image)
    return paths


def start_images(dataset_dir, images: str = "video") -> ImageSender:
    """Begin encoding a rendered sequence's frames on worker threads, for a later
    :func:`log_sequence` (``started=``)."""
    root = Path(dataset_dir)
    gt = read_groundtruth(root)
    rows = read_jsonl(root / "frames.jsonl")[: len(gt)]
    return ImageSender(_image_paths(root, rows, gt.index), images)


def log_sequence(dataset_dir, rrd_path=None, methods=None, *, progress: bool = True,
                 images: str = "video", lossless: bool = False,
                 jpeg_quality: int = JPEG_QUALITY, video_crf: int = VIDEO_CRF,
                 started: ImageSender | None = None) -> Path:
    """Write the recording of the sequence in ``dataset_dir`` and return its path.

    Parameters
    ----------
    dataset_dir : a folder from ``p3p render`` (camera.json, tags.json, frames.jsonl, images/),
        optionally with ``detections.jsonl`` (``p3p detect``) and ``estimates/`` (``p3p track``).
    rrd_path : where to write (default ``dataset_dir/run.rrd``); replaced atomically.
    methods : the methods to show; default every method with estimates on disk.
    progress : report progress over the images (:mod:`eval.progress`).
    images : how the frames are sent: ``video`` (AV1; JPEG where AV1 cannot encode them),
        ``jpeg`` or ``png`` (the files on disk, lossless).
    lossless : the same as ``images="png"``.
    jpeg_quality : the JPEG quality, 1-100.
    video_crf : AV1's constant rate factor, 0-63 (lower: better and larger).
    started : the frames' encoding begun earlier by :func:`start_images` (``p3p run`` starts
        it after rendering, so it runs beside tracking); the image options are then its own.

    Raises :class:`EvalError` for a missing or damaged input, naming the file and the fix.
    """
    from .progress import progress_bar

    root = Path(dataset_dir)
    if not root.is_dir():
        raise EvalError(f"dataset folder {root} does not exist; write one with p3p render")
    camera = _read_camera(root)
    gt = read_groundtruth(root)
    tags, cylinder = _read_tags_and_cylinder(root)
    frames_rows = read_jsonl(root / "frames.jsonl")[: len(gt)]
    detections = _detections_by_index(root)
    methods = _methods_on_disk(root) if methods is None else list(methods)
    estimates = {m: _estimates_on_frames(root, m, gt.index) for m in methods}
    colours = palette.method_colours(methods)
    R = cylinder["radius"]

    image_paths = _image_paths(root, frames_rows, gt.index)

    # The wireframe spans the tags and the true camera path along the axis, with a margin
    # (not the estimates: one diverging method would stretch it out of sight); so does the eye.
    a = cylinder["axis_world"] / np.linalg.norm(cylinder["axis_world"])
    pts = np.vstack([np.array([c for t in tags for c in t["corners_world"]], float),
                     gt.C_world])
    s = (pts - cylinder["center_world"]) @ a
    margin = 0.1 * max(float(s.max() - s.min()), R)
    s_range = (min(float(s.min()), 0.0) - margin, float(s.max()) + margin)
    legend = {"ground truth": palette.GROUND_TRUTH, **colours}
    eye = scene_eye(pts, a)

    out = Path(rrd_path) if rrd_path is not None else root / RRD_NAME
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    rec = rr.RecordingStream(APPLICATION_ID)
    frames = _Frames(gt.index, gt.timestamp)
    # the images are decoded and encoded on other threads while the rest is logged
    if started is not None and started.paths != image_paths:
        started.close()
        started = None                  # begun on other frames: encode these instead
    sender = started or ImageSender(image_paths, "png" if lossless else images, jpeg_quality,
                                    video_crf)
    try:
        rec.save(tmp, default_blueprint=blueprint(methods, eye))
        rec.send_recording_name(root.resolve().name)
        _log_static_scene(rec, tags, cylinder, s_range, camera, legend,
                          legend_positions(eye, pts, len(legend)))
        frames.send(rec, "/world/camera/gt",
                    rr.Transform3D.columns(translation=gt.C_world, mat3x3=gt.R_world_cam))
        _log_overlays(rec, frames, "/world/camera/gt/image/groundtruth",
                      [{i: t for i, t in row.get("tags", {}).items() if t.get("visible", True)}
                       for row in frames_rows], palette.PROJECTIONS, 1.5, 1.8, 30.0)
        if detections:
            _log_overlays(rec, frames, "/world/camera/gt/image/detections",
                          [detections.get(int(i), {}).get("tags", {}) for i in gt.index],
                          palette.DETECTIONS, 3.5, 0.9, 20.0)
        _log_path(rec, frames, "/world/trajectory/gt", gt.C_world, palette.GROUND_TRUTH,
                  GT_LINE_PT)
        distance_R = np.asarray(gt.cylinder_distance, float) / R
        _log_weak_direction(rec, frames, gt.C_world, distance_R,
                            read_control_tags(root).points_world, R)
        for m in methods:
            _log_method(rec, frames, m, estimates[m], colours[m], camera, R)

        _log_plot(rec, frames, "/plots/cylinder_distance", distance_R, [palette.GROUND_TRUTH],
                  ["signed distance to the cylinder / R"], widths=[2.5])
        _log_levels(rec, frames, "/plots/band", {f"+{NEAR_R:g} R": NEAR_R,
                                                 f"-{NEAR_R:g} R": -NEAR_R})
        _log_levels(rec, frames, "/plots/thresholds",
                    {f"{t:g} R": float(np.log10(t)) for t in THRESHOLDS_R})
        if methods:
            cols = [colours[m] for m in methods]
            _log_plot(rec, frames, "/plots/error", np.stack(
                [log10_floored(position_errors(estimates[m], gt.C_world) / R, ERROR_FLOOR_R)
                 for m in methods], axis=1), cols, methods)
            _log_plot(rec, frames, "/plots/rotation_error", np.stack(
                [log10_floored(rotation_errors_deg(estimates[m], gt.R_world_cam),
                               ROTATION_FLOOR_DEG) for m in methods], axis=1), cols, methods)
            _log_plot(rec, frames, "/plots/lock", np.stack(
                [lock_lane(lock_states(estimates[m]), len(methods) - 1 - j)
                 for j, m in enumerate(methods)], axis=1), cols, methods, step=True)
            _log_events(rec, frames, estimates, colours)
        with progress_bar(len(image_paths), "log", "frame", enabled=progress) as bar:
            sender.send(rec, frames, "/world/camera/gt/image", bar)
        rec.flush()
        rec.disconnect()
        os.replace(tmp, out)
    finally:
        sender.close()
        if tmp.exists():
            rec.disconnect()
            tmp.unlink()
    return out
