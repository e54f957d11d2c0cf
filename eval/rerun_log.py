"""``p3p log DIR``: a sequence, its detections and every method's estimates as a rerun recording.

All of the project's rerun logging lives here. The recording, ``DIR/run.rrd``, carries its own
blueprint (a 3D view of the scene, the image with its overlays, and the time series), and two
timelines: ``frame`` (the frame index) and ``time`` (the frame's timestamp, in seconds).

Entity paths mirror the scene::

    /world                                    world frame, right-handed, z up
    /world/tags/<id>                          a tag's outline (its corners), labelled
    /world/tags/<id>/centre                   its centre; control points labelled P1, P2, P3
    /world/cylinder                           the danger cylinder: circles and vertical lines
    /world/camera/gt                          ground-truth pose (camera to world) per frame
    /world/camera/gt/image                    its pinhole (RDF) and the rendered image
    /world/camera/gt/image/detections/centres detected tag centres (labelled by id)
    /world/camera/gt/image/detections/corners detected tag outlines
    /world/camera/gt/image/groundtruth/centres projected ground truth of the visible tags
    /world/camera/gt/image/groundtruth/corners
    /world/trajectory/gt                      the ground-truth path so far
    /world/methods/<method>/camera            a method's estimated pose (cleared when lost)
    /world/methods/<method>/camera/frustum    its pinhole, in the method's colour
    /world/methods/<method>/trajectory        its path so far, broken where it was lost
    /world/methods/<method>/covariance        the 95 % ellipsoid of its position, for methods
                                              that give a covariance (cleared without one)
    /plots/error/<method>                     position error (world units), frames with a pose
    /plots/rotation_error/<method>            rotation error (degrees)
    /plots/cylinder_distance                  the camera's signed distance to the cylinder
    /plots/locked/<method>                    1 while the tracker is locked onto the cylinder, else 0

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
import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .errors import EvalError
from .sequence import read_control_tags, read_groundtruth, read_jsonl
from .metrics import CHI2_3DOF_95
from .tracking import ESTIMATES, read_estimates

RRD_NAME = "run.rrd"
APPLICATION_ID = "p3p danger cylinder"
OPENCV_TO_RERUN_PX = 0.5     # rerun's pixel (0, 0) spans [0, 1]; OpenCV's is centred on 0

GT_COLOUR = (235, 235, 235)
DETECTION_COLOUR = (255, 200, 0)
PROJECTION_COLOUR = (0, 220, 120)
TAG_COLOUR = (120, 170, 255)
CYLINDER_COLOUR = (255, 80, 80, 160)
METHOD_COLOURS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40),
                  (148, 103, 189), (140, 86, 75), (227, 119, 194), (188, 189, 34),
                  (23, 190, 207), (127, 127, 127))

CYLINDER_CIRCLES = 5
CYLINDER_LINES = 12
CIRCLE_SEGMENTS = 96


def method_colour(k: int) -> tuple[int, int, int]:
    return METHOD_COLOURS[k % len(METHOD_COLOURS)]


def method_path(method: str, *rest: str) -> str:
    """``/world/methods/<method>/...`` with the method's name escaped as one path part."""
    return "/".join(["/world/methods", rr.escape_entity_path_part(method), *rest])


def plot_path(series: str, method: str) -> str:
    return f"/plots/{series}/{rr.escape_entity_path_part(method)}"


# -- reading what the earlier stages wrote ------------------------------------------------------
def _read_camera(root: Path) -> dict:
    path = root / "camera.json"
    if not path.is_file():
        raise EvalError(f"{path} is missing: the camera's size and intrinsics (is {root} a "
                        "dataset folder written by p3p render?)")
    try:
        cam = json.loads(path.read_text())
        K = np.asarray(cam["K"], float)
        width, height = int(cam["width"]), int(cam["height"])
    except (KeyError, ValueError, TypeError, json.JSONDecodeError) as exc:
        raise EvalError(f"{path} needs width, height and a 3x3 K ({exc})") from None
    if K.shape != (3, 3):
        raise EvalError(f"{path}: K must be 3x3, got shape {K.shape}")
    return {"K": K, "width": width, "height": height, "distortion": cam.get("distortion")}


def _read_tags_and_cylinder(root: Path) -> tuple[list[dict], dict]:
    path = root / "tags.json"
    read_control_tags(root)          # the same checks as every other stage
    data = json.loads(path.read_text())
    try:
        cyl = data["cylinder"]
        cylinder = {"center_world": np.asarray(cyl["center_world"], float),
                    "axis_world": np.asarray(cyl["axis_world"], float),
                    "radius": float(cyl["radius"])}
    except (KeyError, ValueError, TypeError) as exc:
        raise EvalError(f"{path} needs a cylinder with center_world, axis_world and radius "
                        f"({exc})") from None
    return data["tags"], cylinder


def _methods_on_disk(root: Path) -> list[str]:
    d = root / ESTIMATES
    if not d.is_dir():
        return []
    return sorted(p.stem.replace("__", ":") for p in d.glob("*.jsonl"))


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


# -- per-frame quantities ---------------------------------------------------------------------
def position_errors(records: list[dict | None], C_world_true: np.ndarray) -> np.ndarray:
    """(F,) distance between estimated and true optical centres; NaN where there is no pose."""
    err = np.full(len(records), np.nan)
    for k, r in enumerate(records):
        if r is not None and r.get("C_world") is not None:
            err[k] = np.linalg.norm(np.asarray(r["C_world"], float) - C_world_true[k])
    return err


def rotation_errors_deg(records: list[dict | None], R_world_cam_true: np.ndarray) -> np.ndarray:
    """(F,) angle of R_est^T R_true in degrees; NaN where there is no pose."""
    err = np.full(len(records), np.nan)
    for k, r in enumerate(records):
        if r is not None and r.get("R_world_cam") is not None:
            dR = np.asarray(r["R_world_cam"], float).T @ R_world_cam_true[k]
            err[k] = np.degrees(np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)))
    return err


def locked_flags(records: list[dict | None]) -> np.ndarray:
    """(F,) 1.0 where the tracker reports ``locked``, else 0.0 (unlocked, lost or no record)."""
    return np.array([1.0 if r is not None and r.get("state") == "locked" else 0.0
                     for r in records])


def quaternion_xyzw(R) -> np.ndarray:
    """(4,) unit quaternion (x, y, z, w) of a (3, 3) rotation matrix (Bar-Itzhack: the
    eigenvector of the largest eigenvalue of a symmetric 4 x 4 matrix built from R)."""
    R = np.asarray(R, float)
    K = np.array([
        [R[0, 0] - R[1, 1] - R[2, 2], R[1, 0] + R[0, 1], R[2, 0] + R[0, 2], R[2, 1] - R[1, 2]],
        [R[1, 0] + R[0, 1], R[1, 1] - R[0, 0] - R[2, 2], R[2, 1] + R[1, 2], R[0, 2] - R[2, 0]],
        [R[2, 0] + R[0, 2], R[2, 1] + R[1, 2], R[2, 2] - R[0, 0] - R[1, 1], R[1, 0] - R[0, 1]],
        [R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], R[0, 0] + R[1, 1] + R[2, 2]],
    ]) / 3.0
    q = np.linalg.eigh(K)[1][:, -1]
    return q if q[3] >= 0 else -q


def ellipsoid_95(cov_world) -> tuple[np.ndarray, np.ndarray]:
    """The 95 % ellipsoid of a (3, 3) world-frame position covariance: (3,) half sizes
    sqrt(CHI2_3DOF_95 * eigenvalues) along the eigenvectors, and the (4,) quaternion (x, y, z,
    w) that turns the world axes onto those eigenvectors (a right-handed frame)."""
    cov_world = np.asarray(cov_world, float)
    w, V_world_ell = np.linalg.eigh(0.5 * (cov_world + cov_world.T))
    if np.linalg.det(V_world_ell) < 0:
        V_world_ell[:, 2] *= -1.0
    return np.sqrt(CHI2_3DOF_95 * np.maximum(w, 0.0)), quaternion_xyzw(V_world_ell)


def _log_ellipsoid(rec, path: str, record: dict | None, colour) -> None:
    """The 95 % ellipsoid of ``record``'s position at its C_world, or a clear without one."""
    cov = None if record is None or record.get("C_world") is None else record.get("covariance")
    if cov is None or not np.all(np.isfinite(cov)):
        rec.log(path, rr.Clear(recursive=False))
        return
    half_sizes, q_xyzw = ellipsoid_95(cov)
    rec.log(path, rr.Ellipsoids3D(half_sizes=[half_sizes], centers=[record["C_world"]],
                                  quaternions=[rr.Quaternion(xyzw=q_xyzw)], colors=[colour]))


def cylinder_wireframe(center_world, axis_world, radius: float, s_from: float, s_to: float,
                       circles: int = CYLINDER_CIRCLES, lines: int = CYLINDER_LINES) -> list:
    """Line strips of the cylinder between heights ``s_from`` and ``s_to`` along its axis:
    ``circles`` circles and ``lines`` vertical lines, each an (N, 3) array in world units."""
    a = np.asarray(axis_world, float)
    a = a / np.linalg.norm(a)
    c = np.asarray(center_world, float)
    u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    phi = np.linspace(0.0, 2.0 * np.pi, CIRCLE_SEGMENTS + 1)
    ring = radius * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
    strips = [c + s * a + ring for s in np.linspace(s_from, s_to, circles)]
    for p in np.linspace(0.0, 2.0 * np.pi, lines, endpoint=False):
        foot = c + radius * (np.cos(p) * u + np.sin(p) * v)
        strips.append(np.stack([foot + s_from * a, foot + s_to * a]))
    return strips


def _path_strips(C_world: np.ndarray, upto: int) -> list[np.ndarray]:
    """The rows 0..upto of (F, 3) ``C_world`` as strips, broken at NaN rows."""
    strips, current = [], []
    for C in C_world[: upto + 1]:
        if np.isnan(C[0]):
            if len(current) > 1:
                strips.append(np.array(current))
            current = []
        else:
            current.append(C)
    if len(current) > 1:
        strips.append(np.array(current))
    return strips


def _to_rerun_px(points_px) -> np.ndarray:
    return np.asarray(points_px, float) + OPENCV_TO_RERUN_PX


# -- the recording ----------------------------------------------------------------------------
def blueprint():
    """The layout: the scene in 3D beside the image and the time series."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="scene", origin="/world"),
            rrb.Vertical(
                rrb.Spatial2DView(name="image", origin="/world/camera/gt/image"),
                rrb.Tabs(rrb.TimeSeriesView(name="position error", origin="/plots/error"),
                         rrb.TimeSeriesView(name="rotation error (deg)",
                                            origin="/plots/rotation_error")),
                rrb.TimeSeriesView(name="distance to the cylinder",
                                   origin="/plots/cylinder_distance"),
                rrb.TimeSeriesView(name="locked", origin="/plots/locked"),
                row_shares=[3, 2, 1, 1],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def _log_static_scene(rec, tags: list[dict], cylinder: dict, s_range: tuple[float, float],
                      camera: dict, methods: list[str]) -> None:
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for t in tags:
        tid, cp = int(t["id"]), t.get("control_point")
        label = f"P{cp} (tag {tid})" if cp else f"tag {tid}"
        corners = np.asarray(t["corners_world"], float)
        rec.log(f"/world/tags/{tid}",
                rr.LineStrips3D([np.vstack([corners, corners[:1]])], colors=[TAG_COLOUR],
                                labels=[label], show_labels=False), static=True)
        rec.log(f"/world/tags/{tid}/centre",
                rr.Points3D([t["center_world"]], colors=[TAG_COLOUR], labels=[label],
                            radii=[0.02 * cylinder["radius"]]), static=True)
    rec.log("/world/cylinder",
            rr.LineStrips3D(cylinder_wireframe(cylinder["center_world"], cylinder["axis_world"],
                                               cylinder["radius"], *s_range),
                            colors=[CYLINDER_COLOUR], radii=[0.004 * cylinder["radius"]]),
            static=True)
    rec.log("/world/camera/gt/image", _pinhole(camera, GT_COLOUR, cylinder["radius"]),
            static=True)
    rec.log("/plots/cylinder_distance",
            rr.SeriesLines(colors=[GT_COLOUR], names=["signed distance to the cylinder (world units)"]),
            static=True)
    for k, m in enumerate(methods):
        colour = [method_colour(k)]
        rec.log(plot_path("error", m), rr.SeriesLines(colors=colour, names=[m]), static=True)
        rec.log(plot_path("rotation_error", m), rr.SeriesLines(colors=colour, names=[m]),
                static=True)
        rec.log(plot_path("locked", m),
                rr.SeriesLines(colors=colour, names=[m], interpolation_mode="StepAfter"),
                static=True)


def _pinhole(camera: dict, colour, radius: float):
    K = camera["K"].copy()
    K[0, 2] += OPENCV_TO_RERUN_PX
    K[1, 2] += OPENCV_TO_RERUN_PX
    return rr.Pinhole(image_from_camera=K, resolution=[camera["width"], camera["height"]],
                      camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.3 * radius,
                      color=colour)


def _log_overlays(rec, base: str, tags_px: dict, colour, keep=lambda t: True) -> None:
    """Centres (labelled by id) and closed outlines of ``tags_px`` ({id: {center_px,
    corners_px, ...}}) under ``base``; an empty frame clears what the last frame showed."""
    ids = [i for i, t in tags_px.items() if keep(t)]
    centres = [_to_rerun_px(tags_px[i]["center_px"]) for i in ids]
    outlines = []
    for i in ids:
        c = _to_rerun_px(tags_px[i]["corners_px"])
        outlines.append(np.vstack([c, c[:1]]))
    rec.log(f"{base}/centres", rr.Points2D(np.reshape(centres, (-1, 2)), colors=[colour],
                                          labels=[str(i) for i in ids], radii=[2.0]))
    rec.log(f"{base}/corners", rr.LineStrips2D(outlines, colors=[colour], radii=[0.75]))


def _log_series(rec, path: str, frame: np.ndarray, time_s: np.ndarray, values: np.ndarray):
    """A scalar series as columns, at the frames where it is defined (not NaN)."""
    ok = ~np.isnan(values)
    if not ok.any():
        return
    rec.send_columns(path,
                     indexes=[rr.TimeColumn("frame", sequence=frame[ok]),
                              rr.TimeColumn("time", duration=time_s[ok])],
                     columns=rr.Scalars.columns(scalars=values[ok]))


def log_sequence(dataset_dir, rrd_path=None, methods=None, *, progress: bool = True) -> Path:
    """Write the recording of the sequence in ``dataset_dir`` and return its path.

    Parameters
    ----------
    dataset_dir : a folder from ``p3p render`` (camera.json, tags.json, frames.jsonl, images/),
        optionally with ``detections.jsonl`` (``p3p detect``) and ``estimates/`` (``p3p track``).
    rrd_path : where to write (default ``dataset_dir/run.rrd``); replaced atomically.
    methods : the methods to show; default every method with estimates on disk.
    progress : show a progress bar over the frames.

    Raises :class:`EvalError` for a missing or damaged input, naming the file and the fix.
    """
    from tqdm import tqdm

    root = Path(dataset_dir)
    if not root.is_dir():
        raise EvalError(f"dataset folder {root} does not exist; write one with p3p render")
    camera = _read_camera(root)
    gt = read_groundtruth(root)
    tags, cylinder = _read_tags_and_cylinder(root)
    frames = read_jsonl(root / "frames.jsonl")
    detections = _detections_by_index(root)
    methods = _methods_on_disk(root) if methods is None else list(methods)
    estimates = {m: _estimates_on_frames(root, m, gt.index) for m in methods}
    errors = {m: position_errors(estimates[m], gt.C_world) for m in methods}
    with_covariance = {m for m in methods
                       if any(r is not None and r.get("covariance") is not None
                              for r in estimates[m])}
    C_est = {m: np.array([np.asarray(r["C_world"], float)
                          if r is not None and r.get("C_world") is not None
                          else np.full(3, np.nan) for r in estimates[m]]) for m in methods}

    # The wireframe spans the tags and the true camera path along the axis, with a margin
    # (not the estimates: one diverging method would stretch it out of sight).
    a = cylinder["axis_world"] / np.linalg.norm(cylinder["axis_world"])
    pts = np.vstack([[t["center_world"] for t in tags], gt.C_world])
    s = (pts - cylinder["center_world"]) @ a
    margin = 0.1 * max(float(s.max() - s.min()), cylinder["radius"])
    s_range = (min(float(s.min()), 0.0) - margin, float(s.max()) + margin)

    out = Path(rrd_path) if rrd_path is not None else root / RRD_NAME
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    rec = rr.RecordingStream(APPLICATION_ID)
    try:
        rec.save(tmp, default_blueprint=blueprint())
        rec.send_recording_name(root.resolve().name)
        _log_static_scene(rec, tags, cylinder, s_range, camera, methods)

        for k in tqdm(range(len(gt)), desc="log", unit="frame", disable=not progress):
            row = frames[k]
            rec.set_time("frame", sequence=int(gt.index[k]))
            rec.set_time("time", duration=float(gt.timestamp[k]))
            rec.log("/world/camera/gt", rr.Transform3D(translation=gt.C_world[k],
                                                       mat3x3=gt.R_world_cam[k]))
            image = root / row.get("image", f"images/{int(gt.index[k]):06d}.png")
            if not image.is_file():
                raise EvalError(f"{image} is missing (frame {int(gt.index[k])}); rerun p3p "
                                f"render into {root} to complete the dataset")
            rec.log("/world/camera/gt/image", rr.EncodedImage(path=image))
            _log_overlays(rec, "/world/camera/gt/image/groundtruth", row.get("tags", {}),
                          PROJECTION_COLOUR, keep=lambda t: t.get("visible", True))
            if detections:
                det = detections.get(int(gt.index[k]), {})
                _log_overlays(rec, "/world/camera/gt/image/detections", det.get("tags", {}),
                              DETECTION_COLOUR)
            rec.log("/world/trajectory/gt",
                    rr.LineStrips3D(_path_strips(gt.C_world, k), colors=[GT_COLOUR]))
            for j, m in enumerate(methods):
                r = estimates[m][k]
                if r is None or r.get("C_world") is None:
                    rec.log(method_path(m, "camera"), rr.Clear(recursive=True))
                else:
                    rec.log(method_path(m, "camera"),
                            rr.Transform3D(translation=r["C_world"], mat3x3=r["R_world_cam"]))
                    rec.log(method_path(m, "camera", "frustum"),
                            _pinhole(camera, method_colour(j), cylinder["radius"]))
                rec.log(method_path(m, "trajectory"),
                        rr.LineStrips3D(_path_strips(C_est[m], k), colors=[method_colour(j)]))
                if m in with_covariance:
                    _log_ellipsoid(rec, method_path(m, "covariance"), r, method_colour(j))

        _log_series(rec, "/plots/cylinder_distance", gt.index, gt.timestamp,
                    gt.cylinder_distance)
        for m in methods:
            _log_series(rec, plot_path("error", m), gt.index, gt.timestamp, errors[m])
            _log_series(rec, plot_path("rotation_error", m), gt.index, gt.timestamp,
                        rotation_errors_deg(estimates[m], gt.R_world_cam))
            _log_series(rec, plot_path("locked", m), gt.index, gt.timestamp,
                        locked_flags(estimates[m]))
        rec.flush()
        rec.disconnect()
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            rec.disconnect()
            tmp.unlink()
    return out


# -- the viewer ---------------------------------------------------------------------------------
def recording_path(target) -> Path:
    """``target`` itself when it is a .rrd file, else ``target/run.rrd``."""
    p = Path(target)
    return p if p.suffix == ".rrd" else p / RRD_NAME


def display_available() -> bool:
    """Whether a window can be opened: on Linux, an X11 or Wayland display must be set."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def viewer_command(rrd: Path) -> list[str]:
    """The rerun viewer shipped with the installed rerun-sdk, opening ``rrd``."""
    return [sys.executable, "-m", "rerun", str(rrd)]


def view_recording(target) -> int:
    """Open ``target`` (a dataset folder or a .rrd) in the rerun viewer and wait for it to close.

    Raises :class:`EvalError` when there is no recording yet or no display to open it on.
    """
    import subprocess

    rrd = recording_path(target)
    if not rrd.is_file():
        raise EvalError(f"{rrd} does not exist; write it with p3p log {rrd.parent}")
    if not display_available():
        raise EvalError(f"no display here (DISPLAY and WAYLAND_DISPLAY are unset); copy {rrd} "
                        "to a machine with a screen and open it there with: rerun run.rrd")
    return subprocess.call(viewer_command(rrd))
