"""TOML scene files -> :class:`scenes.model.Scene`, validated, with errors that name the field.

``load("paper-crossing")`` reads the preset ``scenes/presets/paper-crossing.toml``;
``load("my_scene.toml")`` (any path) reads a user's file with the same schema;
``load(dict)`` takes the already-parsed table. ``presets()`` lists the shipped presets.
The schema is documented in ``scenes/presets/README.md``.
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from track import DangerCylinder, TrackError

from . import trajectories as traj
from .errors import SceneError
from .geometry import look_at_R_world_cam, normalize, rotation_about_axis
from .model import (TAG_FAMILIES, Background, Camera, LayoutFrame, Scene, Sensor, Tag,
                    Trajectory)

PRESET_DIR = Path(__file__).resolve().parent / "presets"

_REQUIRED = object()

#: The most boxes a scene's ground may hold (each is checked against every frame's view).
MAX_PROPS = 1000

# Largest id of each family (number of codes - 1).
_FAMILY_SIZE = {"tag16h5": 30, "tag25h9": 35, "tag36h10": 2320, "tag36h11": 587}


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


# -- field access with errors that name the field ---------------------------------------------
class _Table:
    """A TOML table being read: every key must be used, each read names its field on error."""

    def __init__(self, data: Any, path: str, source: str):
        self.source = source
        self.path = path
        if data is None:
            data = {}
        if not isinstance(data, dict):
            self.fail(path, f"must be a table, got {type(data).__name__}")
        self.data = data
        self.used: set[str] = set()
        self.out: dict[str, Any] = {}

    def fail(self, field: str, problem: str):
        raise SceneError(f"{self.source}: {field}: {problem}")

    def name(self, key: str) -> str:
        if not re.fullmatch(r"[A-Za-z0-9_-]+", str(key)):
            key = json.dumps(str(key))  # as TOML quotes it: a key such as "\n" stays one line
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, kind: str, default=_REQUIRED, *, check=None, why: str = ""):
        self.used.add(key)
        field = self.name(key)
        if key not in self.data:
            if default is _REQUIRED:
                self.fail(field, f"is missing{': ' + why if why else ''}")
            value = default
        else:
            value = self._convert(field, self.data[key], kind)
        if value is not None and check is not None:
            ok, want = check(value)
            if not ok:
                self.fail(field, f"= {self.data.get(key, value)!r} is impossible: {want}")
        self.out[key] = value.tolist() if isinstance(value, np.ndarray) else value
        return value

    def _convert(self, field: str, v, kind: str):
        def bad(want):
            self.fail(field, f"= {v!r} is not {want}")
        if kind == "float":
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                bad("a finite number")
            return float(v)
        if kind == "int":
            if isinstance(v, bool) or not isinstance(v, int):
                bad("an integer")
            return int(v)
        if kind == "bool":
            if not isinstance(v, bool):
                bad("true or false")
            return v
        if kind == "str":
            if not isinstance(v, str):
                bad("a string")
            return v
        if kind.startswith("floats"):  # floats3, floats2, floats
            n = int(kind[6:]) if kind[6:] else None
            if not isinstance(v, list) or (n is not None and len(v) != n) or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                    for x in v):
                bad(f"a list of {n or 'some'} finite numbers")
            return np.array(v, dtype=float)
        if kind == "ints3":
            if not isinstance(v, list) or len(v) != 3 or not all(
                    isinstance(x, int) and not isinstance(x, bool) for x in v):
                bad("a list of 3 integers")
            return [int(x) for x in v]
        if kind == "mat3":
            if not (isinstance(v, list) and len(v) == 3 and all(
                    isinstance(r, list) and len(r) == 3 and all(
                        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                        for x in r) for r in v)):
                bad("a 3 x 3 list of finite numbers")
            return np.array(v, dtype=float)
        raise AssertionError(kind)

    def table(self, key: str, required: bool = False) -> "_Table":
        self.used.add(key)
        if required and key not in self.data:
            self.fail(self.name(key), "is missing (a table)")
        return _Table(self.data.get(key), self.name(key), self.source)

    def done(self, allowed_extra: tuple[str, ...] = ()):
        unknown = [k for k in self.data if k not in self.used and k not in allowed_extra]
        if unknown:
            known = sorted(self.used | set(allowed_extra))
            where = self.path or "the top level"
            self.fail(self.name(unknown[0]), f"unknown key in {where}; known keys are: "
                      f"{', '.join(known)}")
        return self.out


def _positive(v):
    return (v > 0, "must be > 0")


def _nonneg(v):
    return (v >= 0, "must be >= 0")


# -- building ---------------------------------------------------------------------------------
def _build(data: dict, source: str, default_name: str) -> Scene:
    top = _Table(data, "", source)
    cfg: dict[str, Any] = {}
    name = top.get("name", "str", default_name)
    description = top.get("description", "str", "")
    seed = top.get("seed", "int", 0, check=_nonneg)
    fps = top.get("fps", "float", 30.0, check=_positive)

    layout_t = top.table("layout", required=True)
    points, frame = _layout(layout_t)
    cfg["layout"] = layout_t.done()

    tags_t = top.table("tags")
    tags = _tags(tags_t, points, frame)
    cfg["tags"] = tags_t.done()

    cam_t = top.table("camera")
    camera = _camera(cam_t, source)
    cfg["camera"] = cam_t.out

    bg_t = top.table("background")
    background = Background(
        ground=bg_t.get("ground", "str", "checker",
                        check=lambda v: (v in ("checker", "noise", "plain"),
                                         "use 'checker', 'noise' or 'plain'")),
        ground_size_R=bg_t.get("ground_size_R", "float", 16.0, check=_positive),
        ground_albedo=tuple(bg_t.get("ground_albedo", "floats2", np.array([0.25, 0.55]),
                                     check=lambda v: (bool(np.all((v >= 0) & (v <= 1))),
                                                      "albedos lie in [0, 1]"))),
        checker_size_R=bg_t.get("checker_size_R", "float", 0.25, check=_positive),
        light_height_R=bg_t.get("light_height_R", "float", 6.0, check=_positive),
        light_size_R=bg_t.get("light_size_R", "float", 8.0, check=_positive),
        light_power=bg_t.get("light_power", "float", 0.8, check=_nonneg),
        ambient=bg_t.get("ambient", "float", 0.0, check=_nonneg),
    )
    n_props = bg_t.get("props", "int", 6, check=lambda v: (
        0 <= v <= MAX_PROPS, f"give 0 to {MAX_PROPS} boxes on the ground"))
    background = _place_props(background, n_props, tags, frame, seed)
    cfg["background"] = bg_t.done()

    sen_t = top.table("sensor")
    sensor = Sensor(
        noise_sigma=sen_t.get("noise_sigma", "float", 0.0, check=_nonneg),
        blur_subframes=sen_t.get("blur_subframes", "int", 1, check=lambda v: (v >= 1, "must be >= 1")),
        shutter=sen_t.get("shutter", "float", 0.5,
                          check=lambda v: (0 < v <= 1, "a fraction of the frame interval in (0, 1]")),
    )
    cfg["sensor"] = sen_t.done()

    look_t = top.table("look")
    target_raw = look_t.data.get("target", "tags")
    look_t.used.add("target")
    if isinstance(target_raw, str):
        if target_raw != "tags":
            look_t.fail("look.target", f"= {target_raw!r}: use \"tags\" (their centroid) or [x, y, z]")
        target = points.mean(axis=0)
        look_t.out["target"] = "tags"
    else:
        target = look_t._convert("look.target", target_raw, "floats3")
        look_t.out["target"] = target.tolist()
    up = look_t.get("up", "floats3", frame.e_z.copy(),
                    check=lambda v: (np.linalg.norm(v) > 0, "a non-zero vector"))
    jitter_deg = look_t.get("jitter_deg", "float", 0.0, check=_nonneg)
    min_tag_px = look_t.get("min_tag_px", "float", 14.0, check=_nonneg)
    margin_px = look_t.get("margin_px", "float", 4.0, check=_nonneg)
    cfg["look"] = look_t.done()

    top.used.add("trajectory")
    segs_raw = data.get("trajectory")
    if segs_raw is None:
        top.fail("trajectory", "is missing: give one or more [[trajectory]] tables")
    if isinstance(segs_raw, dict):
        segs_raw = [segs_raw]
    if not isinstance(segs_raw, list) or not segs_raw:
        top.fail("trajectory", "must be one or more [[trajectory]] tables")
    rng = np.random.default_rng(seed)
    segments, pieces = [], []
    for i, raw in enumerate(segs_raw):
        st = _Table(raw, f"trajectory[{i}]", source)
        try:
            pieces.append(_segment(st, rng))
        except traj.TooManyFrames as exc:
            st.fail(st.name("speed_R" if "speed_R" in st.data or "frames" not in st.data
                            else "frames"),
                    f"gives {exc.frames:.3g} frames; a scene has at most {traj.MAX_FRAMES} "
                    "(raise speed_R or shorten the path; for kind random, fewer frames)")
        segments.append(st.done())
    cfg["trajectory"] = segments
    top.done()

    # Concatenate segments, joining them by straight transits where they do not meet.
    xyh, seg_of = [], []
    for i, (piece, seg) in enumerate(zip(pieces, segments)):
        if xyh:
            prev = xyh[-1][-1]
            if np.linalg.norm(piece[0] - prev) > 1e-9:
                try:
                    link = traj.line(prev, piece[0], seg["speed_R"] if "speed_R" in seg else 0.01)
                except traj.TooManyFrames as exc:
                    top.fail(f"trajectory[{i}]", f"the transit to it from the previous segment "
                             f"gives {exc.frames:.3g} frames; a scene has at most "
                             f"{traj.MAX_FRAMES} (start it nearer where the last one ends)")
                xyh.append(link[1:-1])
                seg_of.append(np.full(len(link) - 2, -1))
            piece = piece[1:] if np.linalg.norm(piece[0] - prev) <= 1e-9 else piece
        xyh.append(piece)
        seg_of.append(np.full(len(piece), i))
    xyh = np.concatenate(xyh)
    if len(xyh) > traj.MAX_FRAMES:
        top.fail("trajectory", f"has {len(xyh)} frames in all; a scene has at most "
                 f"{traj.MAX_FRAMES} (raise speed_R, or use fewer segments)")
    seg_of = np.concatenate(seg_of)
    C_world = frame.to_world(xyh)

    R_all = np.empty((len(C_world), 3, 3))
    up = normalize(up)
    for f, C in enumerate(C_world):
        R = look_at_R_world_cam(C, target, up)
        if R is None:
            top.fail(_seg_name(seg_of[f]), f"frame {f}: the camera looks along look.up "
                     "(straight down on the target); move it off the axis or set look.up")
        R_all[f] = R
    if jitter_deg > 0:
        for f in range(len(R_all)):
            axis = rng.normal(size=3)
            R_all[f] = R_all[f] @ rotation_about_axis(axis, math.radians(rng.normal() * jitter_deg))
    timestamps = np.arange(len(C_world)) / fps
    trajectory = Trajectory(timestamps, C_world, R_all, seg_of)

    cfg = {"name": name, "description": description, "seed": seed, "fps": fps, **cfg}
    scene = Scene(name=name, description=description, seed=seed, fps=fps, tags=tags,
                  layout=frame, camera=camera, background=background, sensor=sensor,
                  segments=tuple(segments), trajectory=trajectory, config=cfg, source=source)
    _check_views(scene, min_tag_px=min_tag_px, margin_px=margin_px)
    return scene


def _place_props(bg: Background, n: int, tags, frame: LayoutFrame, seed: int) -> Background:
    """Put the ground below the tags and ``n`` boxes on it, 1.8 R to 3.5 R from the axis, where
    they cast shadows but cannot come between the tags and a camera inside rho < 1.8 R."""
    from dataclasses import replace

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


def _layout(t: _Table) -> tuple[np.ndarray, LayoutFrame]:
    kind = t.get("kind", "str", "circle", check=lambda v: (v in ("circle", "points"),
                                                          "use 'circle' or 'points'"))
    if kind == "circle":
        radius = t.get("radius_m", "float", 1.0, check=_positive)
        center = t.get("center_m", "floats3", np.zeros(3))
        tilt = math.radians(t.get("tilt_deg", "float", 0.0,
                                  check=lambda v: (abs(v) < 90, "the tilt is in (-90, 90) degrees")))
        yaw = math.radians(t.get("yaw_deg", "float", 0.0))
        if t.has("t") == t.has("angles_deg"):
            t.fail(t.name("t"), "give exactly one of layout.t (t_j = tan(phi_j / 2), Rieck "
                   "section 5.3) or layout.angles_deg (the points' polar angles phi_j)")
        if t.has("t"):
            tt = t.get("t", "floats3")
            phi = 2.0 * np.arctan(tt)
        else:
            phi = np.radians(t.get("angles_deg", "floats3"))
        Rz = rotation_about_axis([0, 0, 1], yaw)
        Rx = rotation_about_axis([1, 0, 0], tilt)
        R = Rx @ Rz
        e_x, e_y, e_z = R[:, 0], R[:, 1], R[:, 2]
        points = center + radius * (np.cos(phi)[:, None] * e_x + np.sin(phi)[:, None] * e_y)
        field = t.name("t" if t.has("t") else "angles_deg")
    else:
        points = t.get("points_m", "mat3")
        flip = t.get("flip_normal", "bool", False)
        field = t.name("points_m")
    try:
        cyl = DangerCylinder(points)
    except TrackError as exc:
        t.fail(field, f"impossible control points: {exc}")
    if kind == "points":
        e_z = -cyl.axis_world if flip else cyl.axis_world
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
        t.fail(field, f"the control points are nearly collinear (smallest angle {min_angle:.2f} "
               "deg); P3P needs a proper triangle (all angles >= 2 deg)")
    frame = LayoutFrame(cyl.center_world.copy(), e_x, e_y, e_z, cyl.radius)
    return points, frame


def _tags(t: _Table, points: np.ndarray, frame: LayoutFrame) -> tuple[Tag, Tag, Tag]:
    family = t.get("family", "str", "tag36h11",
                   check=lambda v: (v in TAG_FAMILIES, f"families are {', '.join(TAG_FAMILIES)}"))
    ids = t.get("ids", "ints3", [0, 1, 2],
                check=lambda v: (len(set(v)) == 3 and all(0 <= i <= _FAMILY_SIZE[family] for i in v),
                                 f"three distinct ids in 0..{_FAMILY_SIZE[family]} for {family}"))
    size_raw = t.data.get("size_m", 0.2)
    sizes = np.broadcast_to(t.get("size_m", "float" if not isinstance(size_raw, list) else "floats3",
                                  0.2, check=lambda v: (bool(np.all(np.asarray(v) > 0)),
                                                        "tag sizes are > 0 (metres, black square)")),
                            (3,)).astype(float)
    rot_raw = t.data.get("rotation_deg", 0.0)
    rots = np.broadcast_to(t.get("rotation_deg", "float" if not isinstance(rot_raw, list) else "floats3",
                                 0.0), (3,)).astype(float)
    tags = []
    for j in range(3):
        Rn = rotation_about_axis(frame.e_z, math.radians(rots[j]))
        R_world_tag = Rn @ np.stack([frame.e_x, frame.e_y, frame.e_z], axis=1)
        tags.append(Tag(int(ids[j]), family, float(sizes[j]), j + 1, points[j].copy(), R_world_tag))
    for a in range(3):
        for b in range(a + 1, 3):
            need = (tags[a].printed_size_m + tags[b].printed_size_m) / math.sqrt(2)
            gap = float(np.linalg.norm(points[a] - points[b]))
            if gap < need:
                t.fail(t.name("size_m"), f"tags {a + 1} and {b + 1} may overlap: their centres "
                       f"are {gap:.3f} m apart, the printed tags need {need:.3f} m; use smaller "
                       "tags or a larger layout")
    return tuple(tags)


def _camera(t: _Table, source: str) -> Camera:
    W = t.get("width", "int", 640, check=_positive)
    H = t.get("height", "int", 480, check=_positive)
    if t.has("K") and t.has("fov_x_deg"):
        t.fail(t.name("K"), "give camera.K or camera.fov_x_deg, not both")
    if t.has("K"):
        K = t.get("K", "mat3")
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        if not (K[0, 1] == 0 and K[1, 0] == 0 and np.allclose(K[2], [0, 0, 1]) and fx > 0 and fy > 0):
            t.fail(t.name("K"), f"= {K.tolist()} is not [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] "
                   "with fx, fy > 0")
        if abs(fx - fy) > 1e-9 * fx:
            t.fail(t.name("K"), f"fx = {fx} and fy = {fy} differ; the renderer has square pixels "
                   "(set fy = fx)")
        if not (-0.5 < cx < W - 0.5 and -0.5 < cy < H - 0.5):
            t.fail(t.name("K"), f"principal point ({cx}, {cy}) lies outside the {W} x {H} image "
                   "(OpenCV's pixel convention: the centre is (width/2 - 0.5, height/2 - 0.5))")
    else:
        fov = t.get("fov_x_deg", "float", 60.0,
                    check=lambda v: (0.5 < v < 170, "a horizontal field of view in (0.5, 170) deg"))
        fx = fy = (W / 2) / math.tan(math.radians(fov) / 2)
        cx, cy = W / 2 - 0.5, H / 2 - 0.5
    dist = None
    if t.has("distortion"):
        d = t.table("distortion")
        dist = {k: d.get(k, "float", 0.0) for k in ("k1", "k2", "p1", "p2", "k3")}
        t.out["distortion"] = d.done()
        if not any(dist.values()):
            dist = None
    t.done()
    return Camera(W, H, float(fx), float(fy), float(cx), float(cy), dist)


_SEGMENT_FIELDS = {
    "radial": {"theta_deg": 0.0, "height_R": 2.0, "rho_from_R": 0.7, "rho_to_R": 1.3,
               "back": True, "speed_R": 0.01},
    "graze": {"theta_deg": 0.0, "height_R": 2.0, "offset_R": 0.0, "half_length_R": 0.8,
              "speed_R": 0.01},
    "orbit": {"rho_R": 1.0, "theta_from_deg": 0.0, "theta_to_deg": 90.0, "height_R": 2.0,
              "speed_R": 0.01},
    "helix": {"rho_R": 1.0, "theta_from_deg": 0.0, "theta_to_deg": 360.0, "height_from_R": 1.5,
              "height_to_R": 3.0, "speed_R": 0.01},
    "random": {"frames": _REQUIRED, "theta_deg": 0.0, "band_R": 0.04, "move_R": 0.1,
               "height_min_R": 1.0, "height_max_R": 4.0},
    "line": {"from_R": _REQUIRED, "to_R": _REQUIRED, "speed_R": 0.01},
}

_KIND_OF = {"back": "bool", "frames": "int", "from_R": "floats3", "to_R": "floats3"}
_POSITIVE = {"speed_R", "rho_R", "half_length_R", "band_R", "move_R", "frames"}


def _segment(t: _Table, rng: np.random.Generator) -> np.ndarray:
    kind = t.get("kind", "str", check=lambda v: (v in _SEGMENT_FIELDS,
                                                 f"kinds are {', '.join(_SEGMENT_FIELDS)}"),
                 why=f"one of {', '.join(_SEGMENT_FIELDS)}")
    t.get("name", "str", kind)
    p = {}
    for key, default in _SEGMENT_FIELDS[kind].items():
        p[key] = t.get(key, _KIND_OF.get(key, "float"), default,
                       check=_positive if key in _POSITIVE else None)
    if kind in ("radial", "orbit", "graze") and p["height_R"] <= 0:
        t.fail(t.name("height_R"), f"= {p['height_R']} is impossible: the camera must be in front "
               "of the tags (height_R > 0)")
    if kind == "radial":
        if p["rho_from_R"] < 0 or p["rho_to_R"] < 0:
            t.fail(t.name("rho_from_R"), "radii are >= 0")
        return traj.radial(p["theta_deg"], p["height_R"], p["rho_from_R"], p["rho_to_R"],
                           p["back"], p["speed_R"])
    if kind == "graze":
        return traj.graze(p["theta_deg"], p["height_R"], p["offset_R"], p["half_length_R"],
                          p["speed_R"])
    if kind == "orbit":
        return traj.helix(p["rho_R"], p["theta_from_deg"], p["theta_to_deg"], p["height_R"],
                          p["height_R"], p["speed_R"])
    if kind == "helix":
        return traj.helix(p["rho_R"], p["theta_from_deg"], p["theta_to_deg"], p["height_from_R"],
                          p["height_to_R"], p["speed_R"])
    if kind == "random":
        if not 0 < p["height_min_R"] <= p["height_max_R"]:
            t.fail(t.name("height_min_R"), "need 0 < height_min_R <= height_max_R")
        if p["frames"] > traj.MAX_FRAMES:
            raise traj.TooManyFrames(p["frames"])
        return traj.random_near_cylinder(rng, p["frames"], p["theta_deg"], p["band_R"],
                                         p["move_R"], p["height_min_R"], p["height_max_R"])
    return traj.line(p["from_R"], p["to_R"], p["speed_R"])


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
