"""TOML scene files -> :class:`scenes.model.Scene`, validated, with errors that name the field.

``load("paper-crossing")`` reads the preset ``scenes/presets/paper-crossing.toml``;
``load("my_scene.toml")`` (any path) reads a user's file with the same schema;
``load(dict)`` takes the already-parsed table. ``presets()`` lists the shipped presets.
The file's fields are :class:`scenes.schema.SceneFile` (documented in
``scenes/presets/README.md``); this module adds the checks that need the geometry.
"""

from __future__ import annotations

import copy
import math
import os
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from track import DangerCylinder, TrackError
from track.pose import look_at, looks_along_up

from . import trajectories as traj
from .errors import SceneError
from .fields import error_line
from .geometry import normalize, rotation_about_axis
from .model import Background, Camera, LayoutFrame, Scene, Sensor, Tag, Trajectory
from .schema import SceneFile

PRESET_DIR = Path(__file__).resolve().parent / "presets"


def presets() -> list[str]:
    """Names of the shipped presets (``scenes/presets/*.toml``)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load(scene: str | os.PathLike | dict) -> Scene:
    """Load a scene from a preset name, a TOML file path, or a parsed dict; validate it.

    A name is a path when it ends in ``.toml`` or holds a path separator, and a preset
    otherwise (so a folder or file named like a preset in the working directory does not hide
    the preset; write ``./default`` for it). Raises :class:`SceneError` naming the field that is
    missing, unknown or impossible, or saying why the file cannot be read.
    """
    if isinstance(scene, dict):
        return _build(copy.deepcopy(scene), source="<dict>", default_name="scene")
    text = str(scene)
    path = Path(text)
    if not (path.suffix == ".toml" or os.sep in text or "/" in text):
        candidate = PRESET_DIR / f"{text}.toml"
        if not candidate.exists():
            raise SceneError(f"no preset named {text!r}; presets are: {', '.join(presets())} "
                             "(or give a path to a .toml file, e.g. ./my_scene.toml)")
        path = candidate
    if path.is_dir():
        raise SceneError(f"scene {str(path)!r} is a folder; give a preset name or a .toml file")
    if not path.exists():
        raise SceneError(f"scene file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"scene file {str(path)!r} cannot be read as UTF-8 text: {exc}") from None
    source = f"preset {path.stem!r}" if path.parent == PRESET_DIR else str(path)
    return _build(data, source=source, default_name=path.stem)


# -- building ---------------------------------------------------------------------------------
def _build(data: dict, source: str, default_name: str) -> Scene:
    """Validate ``data`` (:class:`SceneFile`), then place the tags, sample the trajectory and
    check every frame's view; errors name the field."""
    try:
        m = SceneFile.model_validate(data)
    except ValidationError as exc:
        raise SceneError(f"{source}: {error_line(exc, SceneFile)}") from None

    def fail(field: str, problem: str):
        raise SceneError(f"{source}: {field}: {problem}")

    if m.name is None:
        m.name = default_name
    points, frame = _layout(m.layout, fail)
    tags = _tags(m.tags, points, frame, fail)
    camera = _camera(m.camera)
    bg = m.background
    background = Background(bg.ground, bg.ground_size_R, tuple(np.array(bg.ground_albedo)),
                            bg.checker_size_R, bg.light_height_R, bg.light_size_R,
                            bg.light_power, bg.ambient)
    background = _place_props(background, bg.props, tags, frame, m.seed)
    sensor = Sensor(m.sensor.noise_sigma, m.sensor.blur_subframes, m.sensor.shutter)
    look = m.look
    target = points.mean(axis=0) if look.target == "tags" else np.array(look.target)
    if look.up is None:
        look.up = frame.e_z.tolist()
    rng = np.random.default_rng(m.seed)
    pieces = []
    for i, seg in enumerate(m.trajectory):
        try:
            pieces.append(_segment(seg, rng))
        except traj.TooManyFrames as exc:
            fail(f"trajectory[{i}].{'frames' if seg.kind == 'random' else 'speed_R'}",
                 f"gives {exc.frames:.3g} frames; a scene has at most {traj.MAX_FRAMES} "
                 "(raise speed_R or shorten the path; for kind random, fewer frames)")
    cfg = m.model_dump(exclude_none=True)
    segments = cfg["trajectory"]

    # Concatenate segments, joining them by straight transits where they do not meet.
    xyh, seg_of = [], []
    for i, (piece, seg) in enumerate(zip(pieces, segments)):
        if xyh:
            prev = xyh[-1][-1]
            if np.linalg.norm(piece[0] - prev) > 1e-9:
                try:
                    link = traj.line(prev, piece[0], seg.get("speed_R", 0.01))
                except traj.TooManyFrames as exc:
                    fail(f"trajectory[{i}]", f"the transit to it from the previous segment "
                         f"gives {exc.frames:.3g} frames; a scene has at most "
                         f"{traj.MAX_FRAMES} (start it nearer where the last one ends)")
                xyh.append(link[1:-1])
                seg_of.append(np.full(len(link) - 2, -1))
            piece = piece[1:] if np.linalg.norm(piece[0] - prev) <= 1e-9 else piece
        xyh.append(piece)
        seg_of.append(np.full(len(piece), i))
    xyh = np.concatenate(xyh)
    if len(xyh) > traj.MAX_FRAMES:
        fail("trajectory", f"has {len(xyh)} frames in all; a scene has at most "
             f"{traj.MAX_FRAMES} (raise speed_R, or use fewer segments)")
    seg_of = np.concatenate(seg_of)
    C_world = frame.to_world(xyh)

    R_all = np.empty((len(C_world), 3, 3))
    up = normalize(np.array(look.up))
    for f, C in enumerate(C_world):
        if looks_along_up(C, target, up):
            fail(_seg_name(seg_of[f]), f"frame {f}: the camera looks along look.up "
                 "(straight down on the target); move it off the axis or set look.up")
        R_all[f] = look_at(C, target, up)
    if look.jitter_deg > 0:
        for f in range(len(R_all)):
            axis = rng.normal(size=3)
            R_all[f] = R_all[f] @ rotation_about_axis(
                axis, math.radians(rng.normal() * look.jitter_deg))
    timestamps = np.arange(len(C_world)) / m.fps
    trajectory = Trajectory(timestamps, C_world, R_all, seg_of)

    scene = Scene(name=m.name, description=m.description, seed=m.seed, fps=m.fps, tags=tags,
                  layout=frame, camera=camera, background=background, sensor=sensor,
                  segments=tuple(segments), trajectory=trajectory, config=cfg, source=source)
    _check_views(scene, min_tag_px=look.min_tag_px, margin_px=look.margin_px)
    return scene


def _place_props(bg: Background, n: int, tags, frame: LayoutFrame, seed: int) -> Background:
    """Put the ground below the tags and ``n`` boxes on it, 1.8 R to 3.5 R from the axis, where
    they cast shadows but cannot come between the tags and a camera inside rho < 1.8 R."""
    R = frame.radius_m
    lowest = min(float(t.center_world[2] - 0.5 * t.printed_size_m
                       * (abs(t.R_world_tag[2, 0]) + abs(t.R_world_tag[2, 1]))) for t in tags)
    ground_z = min(0.0, lowest - 0.002 * R)
    rng = np.random.default_rng([seed, 11])
    props = []
    for _ in range(n):
        rho, th = rng.uniform(1.8, 3.5), rng.uniform(0, 2 * math.pi)
        half = np.array([rng.uniform(0.06, 0.15), rng.uniform(0.06, 0.15), rng.uniform(0.08, 0.2)]) * R
        c = frame.to_world(np.array([rho * math.cos(th), rho * math.sin(th), 0.0]))
        c[2] = ground_z + half[2]
        props.append((c, half))
    return replace(bg, ground_z_m=ground_z, props=tuple(props))


def _seg_name(i: int) -> str:
    return f"trajectory[{i}]" if i >= 0 else "trajectory (transit between segments)"


def _layout(m, fail) -> tuple[np.ndarray, LayoutFrame]:
    if m.kind == "circle":
        phi = 2.0 * np.arctan(np.array(m.t)) if m.t is not None else np.radians(m.angles_deg)
        R = rotation_about_axis([1, 0, 0], math.radians(m.tilt_deg)) @ rotation_about_axis(
            [0, 0, 1], math.radians(m.yaw_deg))
        e_x, e_y, e_z = R[:, 0], R[:, 1], R[:, 2]
        points = np.array(m.center_m) + m.radius_m * (np.cos(phi)[:, None] * e_x
                                                      + np.sin(phi)[:, None] * e_y)
        field = "layout.t" if m.t is not None else "layout.angles_deg"
    else:
        points = np.array(m.points_m, dtype=float)
        field = "layout.points_m"
    try:
        cyl = DangerCylinder(points)
    except TrackError as exc:
        fail(field, f"impossible control points: {exc}")
    if m.kind == "points":
        e_z = -cyl.axis_world if m.flip_normal else cyl.axis_world
        e_x = normalize((points[0] - cyl.center_world) - ((points[0] - cyl.center_world) @ e_z) * e_z)
        e_y = np.cross(e_z, e_x)
    # (for a circle layout the face normal is the layout's own +z, tilted with it)
    sides = np.linalg.norm(points[[1, 2, 0]] - points[[2, 0, 1]], axis=1)
    min_angle = min(
        math.degrees(math.acos(np.clip(
            (sides[(j + 1) % 3] ** 2 + sides[(j + 2) % 3] ** 2 - sides[j] ** 2)
            / (2 * sides[(j + 1) % 3] * sides[(j + 2) % 3]), -1, 1)))
        for j in range(3))
    if min_angle < 2.0:
        fail(field, f"the control points are nearly collinear (smallest angle {min_angle:.2f} "
             "deg); P3P needs a proper triangle (all angles >= 2 deg)")
    frame = LayoutFrame(cyl.center_world.copy(), e_x, e_y, e_z, cyl.radius)
    return points, frame


def _tags(m, points: np.ndarray, frame: LayoutFrame, fail) -> tuple[Tag, Tag, Tag]:
    sizes = np.broadcast_to(np.array(m.size_m, dtype=float), (3,))
    rots = np.broadcast_to(np.array(m.rotation_deg, dtype=float), (3,))
    tags = []
    for j in range(3):
        Rn = rotation_about_axis(frame.e_z, math.radians(rots[j]))
        R_world_tag = Rn @ np.stack([frame.e_x, frame.e_y, frame.e_z], axis=1)
        tags.append(Tag(int(m.ids[j]), m.family, float(sizes[j]), j + 1, points[j].copy(),
                        R_world_tag))
    for a in range(3):
        for b in range(a + 1, 3):
            need = (tags[a].printed_size_m + tags[b].printed_size_m) / math.sqrt(2)
            gap = float(np.linalg.norm(points[a] - points[b]))
            if gap < need:
                fail("tags.size_m", f"tags {a + 1} and {b + 1} may overlap: their centres "
                     f"are {gap:.3f} m apart, the printed tags need {need:.3f} m; use smaller "
                     "tags or a larger layout")
    return tuple(tags)


def _camera(m) -> Camera:
    W, H = m.width, m.height
    if m.K is not None:
        fx, fy, cx, cy = m.K[0][0], m.K[1][1], m.K[0][2], m.K[1][2]
    else:
        fx = fy = (W / 2) / math.tan(math.radians(m.fov_x_deg) / 2)
        cx, cy = W / 2 - 0.5, H / 2 - 0.5
    dist = m.distortion.model_dump() if m.distortion is not None else None
    if dist is not None and not any(dist.values()):
        dist = None
    return Camera(W, H, float(fx), float(fy), float(cx), float(cy), dist)


def _segment(m, rng: np.random.Generator) -> np.ndarray:
    """Layout-frame positions (N, 3), units of R, of one validated trajectory segment."""
    if m.kind == "radial":
        return traj.radial(m.theta_deg, m.height_R, m.rho_from_R, m.rho_to_R, m.back, m.speed_R)
    if m.kind == "graze":
        return traj.graze(m.theta_deg, m.height_R, m.offset_R, m.half_length_R, m.speed_R)
    if m.kind == "orbit":
        return traj.helix(m.rho_R, m.theta_from_deg, m.theta_to_deg, m.height_R, m.height_R,
                          m.speed_R)
    if m.kind == "helix":
        return traj.helix(m.rho_R, m.theta_from_deg, m.theta_to_deg, m.height_from_R,
                          m.height_to_R, m.speed_R)
    if m.kind == "random":
        if m.frames > traj.MAX_FRAMES:
            raise traj.TooManyFrames(m.frames)
        return traj.random_near_cylinder(rng, m.frames, m.theta_deg, m.band_R, m.move_R,
                                         m.height_min_R, m.height_max_R)
    return traj.line(m.from_R, m.to_R, m.speed_R)


def _check_views(scene: Scene, *, min_tag_px: float, margin_px: float) -> None:
    """Every frame keeps the camera in front of the tags and all three tags in view and large."""
    cam, tr = scene.camera, scene.trajectory
    corners = np.stack([t.corners_world for t in scene.tags])  # (3, 4, 3)
    for f in range(len(tr)):
        R, C = tr.R_world_cam[f], tr.C_world[f]
        where = f"{_seg_name(int(tr.segment[f]))}, frame {f}"
        for tag in scene.tags:
            if (C - tag.center_world) @ tag.normal_world <= 0:
                raise SceneError(f"{scene.source}: {where}: the camera is behind tag "
                                 f"{tag.control_point} (id {tag.id}); keep heights > 0 on the "
                                 "tags' face side")
        uv, z = cam.project(corners.reshape(-1, 3), R, C)
        if np.any(z <= 1e-6):
            raise SceneError(f"{scene.source}: {where}: a tag is behind the camera; aim the "
                             "camera at the tags (look.target)")
        if np.any(scene.occluded(C, corners.reshape(-1, 3))):
            raise SceneError(f"{scene.source}: {where}: a prop on the ground hides a tag; set "
                             "background.props = 0 or keep the camera within 1.8 R of the axis")
        inside = cam.in_image(uv, margin_px)
        if not np.all(inside):
            j = int(np.nonzero(~inside)[0][0]) // 4
            raise SceneError(f"{scene.source}: {where}: tag {j + 1} (id {scene.tags[j].id}) is "
                             f"out of view (corner at {np.round(uv[~inside][0], 1).tolist()} px, "
                             f"image {cam.width} x {cam.height}, margin {margin_px} px); "
                             "widen camera.fov_x_deg, move the camera further away or shorten "
                             "the path")
        q = uv.reshape(3, 4, 2)
        edge = np.linalg.norm(q - np.roll(q, 1, axis=1), axis=2).min(axis=1)
        if np.any(edge < min_tag_px):
            j = int(np.argmin(edge))
            raise SceneError(f"{scene.source}: {where}: tag {j + 1} (id {scene.tags[j].id}) is "
                             f"only {edge[j]:.1f} px across (look.min_tag_px = {min_tag_px}); "
                             "use larger tags (tags.size_m), a narrower field of view or a "
                             "closer camera")
