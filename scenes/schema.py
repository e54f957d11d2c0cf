"""The scene TOML file as typed models: every key, its type, default and bounds, stated once.

:func:`scenes.load` validates a table with :class:`SceneFile` and builds the
:class:`scenes.model.Scene` from it. ``python -m scenes.write_schemas`` writes the JSON
Schema, checked in as ``scenes/schemas/scene.schema.json``. Units: see
``scenes/presets/README.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import BeforeValidator, Discriminator, Field, Tag, model_validator
from pydantic_core import PydanticCustomError

from .fields import (Bool, Ints3, Mat3, NonNeg, Num, NumOr3, Positive, Str, Table, Vec2,
                     Vec3, check_bound, check_type, fail, integer, number, numbers)
from .model import TAG_FAMILIES

#: The most boxes a scene's ground may hold (each is checked against every frame's view).
MAX_PROPS = 1000
#: Largest id of each family (number of codes - 1).
FAMILY_SIZE = {"tag16h5": 30, "tag25h9": 35, "tag36h10": 2320, "tag36h11": 587}
SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"


# -- [layout] ---------------------------------------------------------------------------------
class CircleLayout(Table):
    """Three points on a circle: P_j at polar angle phi_j of the layout frame."""

    kind: Literal["circle"] = "circle"
    radius_m: Positive = Field(1.0, description="the circle's radius")
    center_m: Vec3 = Field([0.0, 0.0, 0.0], description="the circle's centre, world")
    tilt_deg: number(check_bound("the tilt is in (-90, 90) degrees", lambda v: abs(v) < 90),
                     gt=-90, lt=90) = Field(0.0, description="the circle's plane tilted "
                                            "about world x")
    yaw_deg: Num = Field(0.0, description="rotation about the plane's normal")
    t: Vec3 | None = Field(None, description="t_j = tan(phi_j / 2) (Rieck section 5.3: "
                           "[4.3, -4.0, -0.3]); give t or angles_deg")
    angles_deg: Vec3 | None = Field(None, description="the points' polar angles phi_j; give "
                                    "t or angles_deg")

    @model_validator(mode="after")
    def _one_of(self):
        if (self.t is None) == (self.angles_deg is None):
            fail("t", "give exactly one of layout.t (t_j = tan(phi_j / 2), Rieck section 5.3) "
                 "or layout.angles_deg (the points' polar angles phi_j)")
        return self


class PointsLayout(Table):
    """Three world points; the face normal is (P2 - P1) x (P3 - P1), or its opposite."""

    kind: Literal["points"]
    points_m: Mat3 = Field(description="P1, P2, P3: three world points")
    flip_normal: Bool = Field(False, description="face normal -(P2 - P1) x (P3 - P1)")


def _layout_kind(v):
    return v.get("kind", "circle") if isinstance(v, dict) else getattr(v, "kind", None)


Layout = Annotated[Union[Annotated[CircleLayout, Tag("circle")],
                         Annotated[PointsLayout, Tag("points")]], Discriminator(_layout_kind)]


# -- [tags], [camera], [background], [sensor], [look] ----------------------------------------
class Tags(Table):
    """The three AprilTags, one centred on each control point."""

    family: Literal[tuple(TAG_FAMILIES)] = "tag36h11"
    ids: Ints3 = Field([0, 1, 2], description="one per control point P1, P2, P3")
    size_m: NumOr3 = Field(0.2, description="edge of the black square, metres; one or one "
                           "per tag")
    rotation_deg: NumOr3 = Field(0.0, description="each tag's rotation about its normal; "
                                 "one or one per tag")

    @model_validator(mode="after")
    def _ids(self):
        n = FAMILY_SIZE[self.family]
        if len(set(self.ids)) != 3 or not all(0 <= i <= n for i in self.ids):
            fail("ids", f"= {self.ids!r} is impossible: three distinct ids in 0..{n} for "
                 f"{self.family}")
        sizes = self.size_m if isinstance(self.size_m, list) else [self.size_m]
        if not all(s > 0 for s in sizes):
            fail("size_m", f"= {self.size_m!r} is impossible: tag sizes are > 0 (metres, "
                 "black square)")
        return self


class Distortion(Table):
    """OpenCV's radial-tangential model, applied after rendering and to every projection."""

    k1: Num = 0.0
    k2: Num = 0.0
    p1: Num = 0.0
    p2: Num = 0.0
    k3: Num = 0.0


class CameraTable(Table):
    """A pinhole camera with square pixels, OpenCV's pixel convention."""

    width: integer(gt=0) = Field(640, description="pixels")
    height: integer(gt=0) = Field(480, description="pixels")
    K: Mat3 | None = Field(None, description="[[fx, 0, cx], [0, fy, cy], [0, 0, 1]], fx = fy; "
                           "instead of fov_x_deg")
    fov_x_deg: number(check_bound("a horizontal field of view in (0.5, 170) deg",
                                  lambda v: 0.5 < v < 170), gt=0.5, lt=170) | None = Field(
        None, description="horizontal field of view; 60 when K is not given")
    distortion: Distortion | None = None

    @model_validator(mode="after")
    def _intrinsics(self):
        if self.K is None:
            if self.fov_x_deg is None:
                self.fov_x_deg = 60.0
            return self
        if self.fov_x_deg is not None:
            fail("K", "give camera.K or camera.fov_x_deg, not both")
        K = self.K
        fx, fy, cx, cy = K[0][0], K[1][1], K[0][2], K[1][2]
        if not (K[0][1] == 0 and K[1][0] == 0 and all(abs(a - b) <= 1e-8 + 1e-5 * abs(b)
                                                      for a, b in zip(K[2], [0, 0, 1]))
                and fx > 0 and fy > 0):
            fail("K", f"= {K} is not [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        if abs(fx - fy) > 1e-9 * fx:
            fail("K", f"fx = {fx} and fy = {fy} differ; the renderer has square pixels "
                 "(set fy = fx)")
        W, H = self.width, self.height
        if not (-0.5 < cx < W - 0.5 and -0.5 < cy < H - 0.5):
            fail("K", f"principal point ({cx}, {cy}) lies outside the {W} x {H} image "
                 "(OpenCV's pixel convention: the centre is (width/2 - 0.5, height/2 - 0.5))")
        return self


class BackgroundTable(Table):
    """Ground texture, props and (quality ``shaded``) the lighting; lengths in units of R."""

    ground: Literal["checker", "noise", "plain"] = Field("checker", description="texture")
    ground_size_R: Positive = Field(16.0, description="side of the square ground")
    ground_albedo: Annotated[Vec2, check_type(
        "albedos lie in [0, 1]", lambda v: not numbers(2)(v) or all(0 <= x <= 1 for x in v),
        "impossible")] = Field([0.25, 0.55], description="darkest and lightest albedo")
    checker_size_R: Positive = Field(0.25, description="side of a checker square (and the "
                                     "noise's blotch scale)")
    light_height_R: Positive = Field(6.0, description="shaded: the square area light's height")
    light_size_R: Positive = Field(8.0, description="shaded: the area light's side")
    light_power: NonNeg = Field(0.8, description="shaded: white at the layout's centre "
                                "comes out at light_power")
    ambient: NonNeg = Field(0.0, description="shaded: constant environment radiance")
    props: integer(check_bound(f"give 0 to {MAX_PROPS} boxes on the ground",
                               lambda v: 0 <= v <= MAX_PROPS), ge=0, le=MAX_PROPS) = Field(
        6, description="boxes on the ground 1.8 R to 3.5 R from the axis (shadows in shaded)")


class SensorTable(Table):
    """Effects applied after rendering: Gaussian noise, motion blur by sub-frame averaging."""

    noise_sigma: NonNeg = Field(0.0, description="standard deviation, fraction of full scale")
    blur_subframes: integer(ge=1) = Field(1, description="motion blur: sub-frames averaged")
    shutter: number(check_bound("a fraction of the frame interval in (0, 1]",
                                lambda v: 0 < v <= 1), gt=0, le=1) = Field(
        0.5, description="exposure, fraction of the frame interval centred on the frame time")


def _target(v):
    if isinstance(v, str) and v != "tags":
        raise PydanticCustomError("use", "{want}",
                                  {"want": 'use "tags" (their centroid) or [x, y, z]'})
    if not isinstance(v, str) and not numbers(3)(v):
        raise PydanticCustomError("wrong_type", "{want}", {"want": "a list of 3 finite numbers"})
    return v


class LookTable(Table):
    """Where the camera looks, and the checks every frame must pass."""

    target: Annotated[Union[Literal["tags"], list[float]], BeforeValidator(_target)] = Field(
        "tags", description='"tags" (their centroid) or a world point [x, y, z]')
    up: Annotated[Vec3, check_type("a non-zero vector", lambda v: not numbers(3)(v) or any(v),
                                 "impossible")] | None = \
        Field(None, description="world direction shown upwards; default the layout's normal")
    jitter_deg: NonNeg = Field(0.0, description="random rotation of each frame's look-at")
    min_tag_px: NonNeg = Field(14.0, description="smallest tag edge in every image")
    margin_px: NonNeg = Field(4.0, description="distance of every corner from the image border")


# -- [[trajectory]] ---------------------------------------------------------------------------
Speed = Annotated[Positive, Field(description="largest step between frames, units of R")]


class _Segment(Table):
    @model_validator(mode="after")
    def _checks(self):
        if self.name is None:
            self.name = self.kind
        if getattr(self, "height_R", 1.0) <= 0:
            fail("height_R", f"= {self.height_R} is impossible: the camera must be in front "
                 "of the tags (height_R > 0)")
        return self


class Radial(_Segment):
    """Along the ray at theta_deg, from rho_from_R to rho_to_R from the axis (and back)."""

    kind: Literal["radial"]
    name: Str | None = Field(None, description="label written to frames.jsonl; default the kind")
    theta_deg: Num = 0.0
    height_R: Num = 2.0
    rho_from_R: Num = 0.7
    rho_to_R: Num = 1.3
    back: Bool = True
    speed_R: Speed = 0.01

    @model_validator(mode="after")
    def _radii(self):
        if self.rho_from_R < 0 or self.rho_to_R < 0:
            fail("rho_from_R", "radii are >= 0")
        return self


class Graze(_Segment):
    """A tangent pass at theta_deg; the closest approach is 1 + offset_R from the axis."""

    kind: Literal["graze"]
    name: Str | None = Field(None, description="label written to frames.jsonl; default the kind")
    theta_deg: Num = 0.0
    height_R: Num = 2.0
    offset_R: Num = 0.0
    half_length_R: Positive = 0.8
    speed_R: Speed = 0.01


class Orbit(_Segment):
    """An arc at rho_R from the axis, from theta_from_deg to theta_to_deg."""

    kind: Literal["orbit"]
    name: Str | None = Field(None, description="label written to frames.jsonl; default the kind")
    rho_R: Positive = 1.0
    theta_from_deg: Num = 0.0
    theta_to_deg: Num = 90.0
    height_R: Num = 2.0
    speed_R: Speed = 0.01


class Helix(_Segment):
    """An orbit rising from height_from_R to height_to_R."""

    kind: Literal["helix"]
    name: Str | None = Field(None, description="label written to frames.jsonl; default the kind")
    rho_R: Positive = 1.0
    theta_from_deg: Num = 0.0
    theta_to_deg: Num = 360.0
    height_from_R: Num = 1.5
    height_to_R: Num = 3.0
    speed_R: Speed = 0.01


class Random(_Segment):
    """Rieck's section 5.3 near-cylinder moves as a walk of ``frames`` frames."""

    kind: Literal["random"]
    name: Str | None = Field(None, description="label written to frames.jsonl; default the kind")
    frames: integer(gt=0)
    theta_deg: Num = 0.0
    band_R: Positive = 0.04
    move_R: Positive = 0.1
    height_min_R: Num = 1.0
    height_max_R: Num = 4.0

    @model_validator(mode="after")
    def _heights(self):
        if not 0 < self.height_min_R <= self.height_max_R:
            fail("height_min_R", "need 0 < height_min_R <= height_max_R")
        return self


class Line(_Segment):
    """A straight line in the layout's Cartesian (x, y, h)."""

    kind: Literal["line"]
    name: Str | None = Field(None, description="label written to frames.jsonl; default the kind")
    from_R: Vec3 = Field(description="layout Cartesian (x, y, h), units of R")
    to_R: Vec3
    speed_R: Speed = 0.01


Segment = Annotated[Union[Radial, Graze, Orbit, Helix, Random, Line], Discriminator("kind")]


def _segments(v):
    v = [v] if isinstance(v, dict) else v
    if not isinstance(v, list) or not v:
        raise PydanticCustomError("wrong_type", "{want}",
                                  {"want": "one or more [[trajectory]] tables"})
    return v


class SceneFile(Table):
    """A scene: three tags on a layout, a camera, a background, a sensor and a trajectory."""

    name: Str | None = Field(None, description="default: the file's name")
    description: Str = ""
    seed: integer(ge=0) = Field(0, description="seeds random trajectories, look-at jitter, "
                                "ground texture, props, Monte Carlo and sensor noise")
    fps: Positive = Field(30.0, description="frame rate: timestamps = frame / fps")
    layout: Layout = Field(description="a table: the control points P1, P2, P3 (tag centres)")
    tags: Tags = Field(default_factory=Tags)
    camera: CameraTable = Field(default_factory=CameraTable)
    background: BackgroundTable = Field(default_factory=BackgroundTable)
    sensor: SensorTable = Field(default_factory=SensorTable)
    look: LookTable = Field(default_factory=LookTable)
    trajectory: Annotated[list[Segment], BeforeValidator(_segments)] = Field(
        description="give one or more [[trajectory]] tables: segments, joined by straight "
        "transits where they do not meet")


def json_schemas() -> dict[str, dict]:
    """File name -> JSON Schema of each file this package reads."""
    schema = SceneFile.model_json_schema()
    schema["title"] = "p3p scene file (TOML)"
    return {"scene.schema.json": schema}
