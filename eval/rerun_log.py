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
    /world/camera/gt/image                    its pinhole (RDF) and the rendered image (JPEG)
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
    /plots/lock                               the lock state, one lane per method (see LANE)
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
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from . import palette
from .errors import EvalError
from .metrics import CHI2_3DOF_95
from .sequence import read_control_tags, read_groundtruth, read_jsonl
from .tracking import ESTIMATES, read_estimates

RRD_NAME = "run.rrd"
APPLICATION_ID = "p3p danger cylinder"
OPENCV_TO_RERUN_PX = 0.5     # rerun's pixel (0, 0) spans [0, 1]; OpenCV's is centred on 0

#: JPEG quality of the recording's images (``--lossless`` keeps the PNG files instead).
JPEG_QUALITY = 30
#: Frames per image chunk: the viewer streams the images in pieces of about this many.
IMAGE_CHUNK_FRAMES = 64

#: The error plots draw log10 of the error, floored here (in R, and in degrees).
ERROR_FLOOR_R = 1e-5
ROTATION_FLOOR_DEG = 1e-4
#: The error plot's threshold lines, in R.
THRESHOLDS_R = (0.01, 0.1)
#: The distance plot's band and the frames the weak direction is drawn on, in R.
NEAR_R = 0.05
#: The lock-state plot: method k of n sits on lane n - 1 - k, raised by LANE["locked"] while
#: locked and lowered by LANE["lost"] where it has no pose.
LANE = {"unlocked": 0.0, "locked": 0.6, "lost": -0.3}

CYLINDER_CIRCLES = 5
CYLINDER_LINES = 12
CIRCLE_SEGMENTS = 96

GT_LINE_PT = 3.0             # line widths (radii) in UI points, whatever the scene's scale
METHOD_LINE_PT = 1.5
WEAK_LENGTH_R = 0.3          # the weak direction's arrows, each way
HYPOTHESIS_ALPHA = 110
ELLIPSOID_ALPHA = 200


def method_path(method: str, *rest: str) -> str:
    """``/world/methods/<method>/...`` with the method's name escaped as one path part."""
    return "/".join(["/world/methods", rr.escape_entity_path_part(method), *rest])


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
def _rows(records: list[dict | None], key: str, shape: tuple) -> np.ndarray:
    """(F, *shape) of each record's ``key``; NaN where a record, or its value, is missing, of
    the wrong shape or not finite."""
    out = np.full((len(records), *shape), np.nan)
    for k, r in enumerate(records):
        v = None if r is None else r.get(key)
        if v is not None:
            try:
                a = np.asarray(v, float)
            except (TypeError, ValueError):
                continue
            if a.shape == shape:
                out[k] = a
    out[~np.isfinite(out).reshape(len(records), -1).all(axis=1)] = np.nan
    return out


def positions(records: list[dict | None]) -> np.ndarray:
    """(F, 3) estimated optical centres; NaN rows where there is no (finite) position."""
    return _rows(records, "C_world", (3,))


def position_errors(records: list[dict | None], C_world_true: np.ndarray) -> np.ndarray:
    """(F,) distance between estimated and true optical centres; NaN where there is no pose."""
    return np.linalg.norm(positions(records) - np.asarray(C_world_true, float), axis=1)


def rotation_errors_deg(records: list[dict | None], R_world_cam_true: np.ndarray) -> np.ndarray:
    """(F,) angle of R_est^T R_true in degrees; NaN where there is no pose."""
    R = _rows(records, "R_world_cam", (3, 3))
    trace = np.einsum("kji,kji->k", R, np.asarray(R_world_cam_true, float))  # tr(R^T R_true)
    return np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))


def log10_floored(values, floor: float) -> np.ndarray:
    """log10 of ``values``, at least log10(``floor``) (an exact answer stays on the plot)."""
    return np.log10(np.maximum(np.asarray(values, float), floor))


def lock_states(records: list[dict | None]) -> list[str]:
    """Per frame: ``"locked"``, ``"unlocked"`` or ``"lost"`` (no record or no position)."""
    lost = np.isnan(positions(records)[:, 0])
    return ["lost" if lost[k] else "locked" if r.get("state") == "locked" else "unlocked"
            for k, r in enumerate(records)]


def lock_lane(states: list[str], lane: int) -> np.ndarray:
    """(F,) the lock-state plot's values on ``lane``: lane + LANE[state]."""
    return np.array([lane + LANE[s] for s in states])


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
    """The 95 % ellipsoid of a (3, 3) world-frame position covariance (or a batch (N, 3, 3)):
    (3,) half sizes sqrt(CHI2_3DOF_95 * eigenvalues) along the eigenvectors, and the (4,)
    quaternion (x, y, z, w) that turns the world axes onto those eigenvectors (a right-handed
    frame); (N, 3) and (N, 4) for a batch."""
    cov_world = np.asarray(cov_world, float)
    w, V_world_ell = np.linalg.eigh(0.5 * (cov_world + np.swapaxes(cov_world, -1, -2)))
    flip = np.linalg.det(V_world_ell) < 0
    V_world_ell[..., :, 2] *= np.where(flip, -1.0, 1.0)[..., None]
    half = np.sqrt(CHI2_3DOF_95 * np.maximum(w, 0.0))
    if V_world_ell.ndim == 2:
        return half, quaternion_xyzw(V_world_ell)
    return half, np.array([quaternion_xyzw(V) for V in V_world_ell]).reshape(-1, 4)


def weak_directions_world(C_world: np.ndarray, points_world) -> np.ndarray:
    """(F, 3) unit weak direction u (:func:`track.cosines.weak_direction`) at each camera centre,
    in world coordinates (its sign is arbitrary)."""
    from track import DangerCylinder
    from track.cosines import weak_direction

    cyl = DangerCylinder(points_world)
    X = cyl.to_canonical(np.asarray(C_world, float))
    u_can = np.stack(weak_direction(X[:, 0], X[:, 1], X[:, 2], cyl.canonical)[:3], axis=1)
    return u_can @ cyl.R_can_world      # rows: R_can_world^T u_can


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


def path_segments(C_world: np.ndarray) -> list[np.ndarray | None]:
    """Per frame k, the (2, 3) segment from frame k-1's position to frame k's, or None where
    either is missing (NaN): drawn up to the cursor, they are the path so far, broken where
    the method lost the frame."""
    C = np.asarray(C_world, float)
    ok = ~np.isnan(C[:, 0])
    return [None] + [np.stack([C[k - 1], C[k]]) if ok[k - 1] and ok[k] else None
                     for k in range(1, len(C))]


def _to_rerun_px(points_px) -> np.ndarray:
    return np.asarray(points_px, float) + OPENCV_TO_RERUN_PX


# -- where the 3D view's eye goes --------------------------------------------------------------
@dataclass(frozen=True)
class Eye:
    """The 3D view's initial eye: ``position`` looking at ``look_target``, ``up`` up (world)."""

    position: tuple[float, float, float]
    look_target: tuple[float, float, float]
    up: tuple[float, float, float]


def scene_eye(points_world, up_world, elevation_deg: float = 30.0,
              fov_y_deg: float = 55.0) -> Eye:
    """An eye that frames ``points_world`` (N, 3; the tags and the camera path).

    It looks at the centre of their bounding box, from the side across the points' longest
    horizontal extent (so the path runs across the picture), ``elevation_deg`` above the plane
    normal to ``up_world``, from as far as a view of ``fov_y_deg`` needs to hold the points,
    with a margin.
    """
    P = np.asarray(points_world, float)
    up = np.asarray(up_world, float)
    up = up / np.linalg.norm(up)
    lo, hi = P.min(axis=0), P.max(axis=0)
    centre = 0.5 * (lo + hi)
    flat = (P - centre) - np.outer((P - centre) @ up, up)
    # look along the horizontal direction of least spread
    _, _, Vt = np.linalg.svd(flat - flat.mean(axis=0), full_matrices=True)
    across = Vt[0] - (Vt[0] @ up) * up
    across /= max(np.linalg.norm(across), 1e-12)
    along = np.cross(up, across)
    if along @ (P.mean(axis=0) - centre) < 0:   # a fixed side: the one the points lean to
        along = -along
    el = np.radians(elevation_deg)
    direction = np.cos(el) * along + np.sin(el) * up
    # the distance at which every point lies within the view's half angle (with 15 % margin)
    right = np.cross(direction, up)
    right /= np.linalg.norm(right)
    screen_up = np.cross(right, direction)
    d = P - centre
    depth = d @ direction
    half = np.tan(np.radians(fov_y_deg) / 2.0) / 1.15
    need = np.maximum(np.abs(d @ screen_up), np.abs(d @ right) / 1.4) / half + depth
    distance = max(float(need.max()), 1e-9)
    position = centre + distance * direction
    return Eye(tuple(map(float, position)), tuple(map(float, centre)), tuple(map(float, up)))


def legend_positions(eye: Eye, points_world, count: int) -> np.ndarray:
    """(count, 3) points for the 3D legend: a column on the scene's left as the eye sees it,
    from its top down."""
    P = np.asarray(points_world, float)
    target, up = np.asarray(eye.look_target), np.asarray(eye.up)
    forward = target - np.asarray(eye.position)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    d = P - target
    left = float((d @ right).min())
    top, bottom = float((d @ up).max()), float((d @ up).min())
    step = (top - bottom) / max(count + 2, 8)
    start = target + (left - 0.25 * (top - bottom)) * right + top * up
    return start - np.arange(count)[:, None] * step * up


# -- the blueprint ----------------------------------------------------------------------------
def _so_far():
    """From the first frame up to the time cursor: for paths drawn one segment per frame."""
    return rr.VisibleTimeRange("frame", start=rr.TimeRangeBoundary.infinite(),
                               end=rr.TimeRangeBoundary.cursor_relative())


def blueprint(methods=(), eye: Eye | None = None):
    """The layout: the scene in 3D beside the image, the error plots (log10), the distance to
    the cylinder, the lock state and the trackers' events."""
    paths = ["/world/trajectory/gt"] + [method_path(m, "trajectory") for m in methods]
    eye_controls = None if eye is None else rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital, position=eye.position, look_target=eye.look_target,
        eye_up=eye.up)
    scene = rrb.Spatial3DView(name="scene (magenta: ground truth)", origin="/world",
                              eye_controls=eye_controls,
                              overrides={p: _so_far() for p in paths})
    error = rrb.TimeSeriesView(
        name="position error: log10(e / R); lines at 0.01 R and 0.1 R", origin="/plots/error",
        contents=["$origin/**", "/plots/thresholds/**"],
        axis_y=rrb.ScalarAxis(range=(np.log10(ERROR_FLOOR_R), 0.6)),
        plot_legend=rrb.PlotLegend(corner="RightBottom"))
    rotation = rrb.TimeSeriesView(name="rotation error: log10(deg)",
                                  origin="/plots/rotation_error",
                                  axis_y=rrb.ScalarAxis(range=(np.log10(ROTATION_FLOOR_DEG), 2.5)),
                                  plot_legend=rrb.PlotLegend(visible=False))
    distance = rrb.TimeSeriesView(
        name=f"signed distance to the cylinder / R (lines at +-{NEAR_R:g} R)",
        origin="/plots/cylinder_distance", contents=["$origin", "/plots/band/**"],
        plot_legend=rrb.PlotLegend(visible=False))
    lock = rrb.TimeSeriesView(
        name="lock state: a lane per method, top to bottom as in the scene's legend (up: locked, "
             "down: lost)", origin="/plots/lock", plot_legend=rrb.PlotLegend(visible=False))
    events = rrb.TextLogView(name="tracker events", origin="/events", columns=rrb.TextLogColumns(
        timeline_columns=[rrb.components.TimelineColumn("frame")],
        text_log_columns=[rrb.components.TextLogColumn("Body")]))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(scene, rrb.Horizontal(lock, events, column_shares=[3, 2]),
                         row_shares=[3, 1]),
            rrb.Vertical(rrb.Spatial2DView(name="image (orange: detected, green: true)",
                                           origin="/world/camera/gt/image"),
                         error, rotation, distance, row_shares=[4, 5, 2, 2]),
            column_shares=[5, 4],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
    )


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


def _image_bytes(path: Path, lossless: bool, quality: int) -> tuple[bytes, str]:
    """The frame's image as sent: the PNG file itself (lossless), or JPEG-encoded."""
    import cv2

    data = path.read_bytes()
    if lossless:
        return data, "image/png"
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise EvalError(f"{path} is not a readable image; rerun p3p render into "
                        f"{path.parent.parent}")
    if img.dtype != np.uint8:
        img = (img.astype(np.float64) * (255.0 / np.iinfo(img.dtype).max)).round().astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return buf.tobytes(), "image/jpeg"


def _log_images(rec, frames: _Frames, encoding: list, bar) -> None:
    """Send the images, in pieces of IMAGE_CHUNK_FRAMES, as their encodings (futures of
    :func:`_image_bytes`) finish."""
    for a in range(0, len(encoding), IMAGE_CHUNK_FRAMES):
        encoded = [f.result() for f in encoding[a:a + IMAGE_CHUNK_FRAMES]]
        frames.send(rec, "/world/camera/gt/image",
                    rr.EncodedImage.columns(blob=[b for b, _ in encoded],
                                            media_type=[m for _, m in encoded]),
                    where=np.arange(a, a + len(encoded)))
        bar.update(len(encoded))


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


def log_sequence(dataset_dir, rrd_path=None, methods=None, *, progress: bool = True,
                 lossless: bool = False, jpeg_quality: int = JPEG_QUALITY) -> Path:
    """Write the recording of the sequence in ``dataset_dir`` and return its path.

    Parameters
    ----------
    dataset_dir : a folder from ``p3p render`` (camera.json, tags.json, frames.jsonl, images/),
        optionally with ``detections.jsonl`` (``p3p detect``) and ``estimates/`` (``p3p track``).
    rrd_path : where to write (default ``dataset_dir/run.rrd``); replaced atomically.
    methods : the methods to show; default every method with estimates on disk.
    progress : report progress over the images (:mod:`eval.progress`).
    lossless : keep the images as the PNG files on disk instead of JPEG-encoding them.
    jpeg_quality : the JPEG quality, 1-100.

    Raises :class:`EvalError` for a missing or damaged input, naming the file and the fix.
    """
    from .progress import progress_bar

    if not 1 <= int(jpeg_quality) <= 100:
        raise EvalError(f"the JPEG quality must be 1 to 100, got {jpeg_quality}")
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

    image_paths = []
    for k, row in enumerate(frames_rows):
        image = root / row.get("image", f"images/{int(gt.index[k]):06d}.png")
        if not image.is_file():
            raise EvalError(f"{image} is missing (frame {int(gt.index[k])}); rerun p3p "
                            f"render into {root} to complete the dataset")
        image_paths.append(image)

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
    pool = ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)))
    encoding = [pool.submit(_image_bytes, p, lossless, int(jpeg_quality)) for p in image_paths]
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
            _log_images(rec, frames, encoding, bar)
        rec.flush()
        rec.disconnect()
        os.replace(tmp, out)
    finally:
        for f in encoding:
            f.cancel()
        pool.shutdown(wait=True)
        if tmp.exists():
            rec.disconnect()
            tmp.unlink()
    return out
