"""The files of ``render/`` as typed models: the sweep TOML it reads and the dataset it writes.

:class:`SweepFile` is ``render.sweep``'s input. :class:`CameraFile` (``camera.json``),
:class:`TagsFile` (``tags.json``), :class:`FrameRecord` (a line of ``frames.jsonl``),
:class:`Metadata` (``metadata.json``) and :class:`ManifestRecord` (a line of
``ROOT/manifest.jsonl``) are what the writers build each record through, so the files hold
exactly these fields; readers validate through them with :func:`read_record`, which ignores
keys the model does not know. ``python -m render.write_schemas`` writes the JSON Schemas,
checked in under ``render/schemas/``. Units and frames: see ``render/README.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from scenes.fields import Str, Table, check_type, error_line, integer

from .mitsuba_scene import DEFAULT_QUALITY, QUALITIES

SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"


# -- the sweep file ---------------------------------------------------------------------------
def _quality(v):
    if not isinstance(v, str) or v not in QUALITIES:
        raise PydanticCustomError("unknown_value", "{want}", {"want": ", ".join(QUALITIES)})
    return v


class RenderSettings(Table):
    """``[render]``: settings of every sequence; the command line's options override them."""

    frames: integer(ge=1) | None = Field(None, description="frames per sequence; all if left out")
    quality: Annotated[Literal[tuple(QUALITIES)], BeforeValidator(_quality)] = DEFAULT_QUALITY
    spp: integer(ge=1) | None = Field(None, description="samples per pixel; the quality's own "
                                      "if left out")
    variant: Str | None = Field(None, description="Mitsuba variant, e.g. llvm_ad_rgb; chosen "
                                "per machine if left out")


def _is_seeds(v) -> bool:
    def ok(s):
        return isinstance(s, int) and not isinstance(s, bool) and s >= 0
    return ok(v) or (isinstance(v, list) and all(map(ok, v)))


Segments = Annotated[list[dict[str, Any]], Field(min_length=1), check_type(
    'one or more segment tables, e.g. [{ kind = "radial", ... }]',
    lambda v: isinstance(v, dict) or (isinstance(v, list) and v != []
                                       and all(isinstance(s, dict) for s in v)), "must"),
    BeforeValidator(lambda v: [v] if isinstance(v, dict) else v)]


class SweepFile(Table):
    """A sweep: every scene x every trajectory x every seed, each sequence its own folder."""

    name: Str = ""
    description: Str = ""
    scenes: Annotated[Union[Literal["presets"], list[str]], check_type(
        'a list of preset names or files, or "presets" for every shipped preset',
        lambda v: v == "presets" or (isinstance(v, list) and all(isinstance(s, str) for s in v)),
        "must")] = Field(description='list presets or scene files, e.g. scenes = '
                         '["paper-crossing"]')
    seeds: Annotated[Union[integer(ge=0), list[integer(ge=0)]], check_type(
        "give a count (seeds = 3) or a list of seeds >= 0 (seeds = [1, 2, 3])", _is_seeds,
        "use")] = Field(1, description="per scene and trajectory: a count (derived seeds) or "
                        "the seeds themselves")
    seed: integer(ge=0) = Field(0, description="base of the derived seeds")
    render: RenderSettings = Field(default_factory=RenderSettings)
    scene: Annotated[dict[str, Any], check_type("a table ([scene])", lambda v: isinstance(
        v, dict), "must")] = Field(default_factory=dict, description="tables merged into every "
                                   "scene, key by key (any key of the scene file)")
    trajectories: Annotated[dict[str, Segments], check_type(
        "a table ([trajectories])", lambda v: isinstance(v, dict), "must")] | None = Field(
        None, description="named trajectories replacing each scene's own")


# -- the dataset files ------------------------------------------------------------------------
READ = {"read": True}  # validation context of a reader: unknown keys are ignored


class Record(BaseModel):
    """A record the renderer writes: its fields in file order, nothing else. Read with
    ``context=READ``, keys the model does not know (a newer or foreign writer's) are ignored."""

    model_config = ConfigDict(extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data, info):
        if info.context is READ and isinstance(data, dict):
            return {k: v for k, v in data.items() if k in cls.model_fields}
        return data

    def record(self) -> dict:
        """The JSON object as written (fields never set are left out)."""
        return self.model_dump(exclude_unset=True)


def read_record(model: type[BaseModel], data) -> BaseModel:
    """``data`` (parsed JSON) validated as ``model``, unknown keys ignored; ValueError with
    one line ``field: what is wrong and what would be right`` (:func:`scenes.fields.error_line`)."""
    try:
        return model.model_validate(data, context=READ)
    except ValidationError as exc:
        raise ValueError(error_line(exc, model)) from None


Vec2 = Annotated[list[float], Field(min_length=2, max_length=2)]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]


class DistortionRecord(Record):
    model: Literal["opencv"]
    k1: float
    k2: float
    p1: float
    p2: float
    k3: float
    coefficients: Annotated[list[float], Field(min_length=5, max_length=5)] = Field(
        description="(k1, k2, p1, p2, k3) as OpenCV takes them")


class CameraFile(Record):
    """``camera.json``: pinhole intrinsics in OpenCV's pixel convention."""

    width: int
    height: int
    K: Mat3 = Field(description="[[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels")
    distortion: DistortionRecord | None
    pixel_center: Literal["integer"] = Field(description="pixel (0, 0)'s centre is at (0, 0)")
    fov_x_deg: float
    convention: str


class CylinderRecord(Record):
    center_world: Vec3
    axis_world: Vec3
    radius: float


class TagRecord(Record):
    id: int
    family: str
    size: float = Field(description="edge of the black square, metres")
    control_point: Literal[1, 2, 3]
    center_world: Vec3
    corners_world: Annotated[list[Vec3], Field(min_length=4, max_length=4)] = Field(
        description="libapriltag's order: bottom-left, bottom-right, top-right, top-left")
    normal_world: Vec3
    printed_size: float = Field(description="edge of the whole printed tag, white border "
                                "included, metres")


class TagsFile(Record):
    """``tags.json``: the three tags (control points P1, P2, P3) and the danger cylinder."""

    corner_order: str
    radius_m: float
    cylinder: CylinderRecord
    tags: Annotated[list[TagRecord], Field(min_length=3, max_length=3)]


class TagProjection(Record):
    center_px: Vec2
    corners_px: Annotated[list[Vec2], Field(min_length=4, max_length=4)]
    visible: bool = Field(description="on the tag's face side, in front, in the image, not "
                          "hidden by a prop")


class FrameRecord(Record):
    """One line of ``frames.jsonl``: a frame's exact pose and tag projections."""

    index: int = Field(description="the image's position in the dataset")
    timestamp: float = Field(description="seconds")
    R_world_cam: Mat3
    C_world: Vec3
    tags: dict[str, TagProjection] = Field(description="by tag id")
    cylinder_distance: float = Field(description="signed, world units, negative inside")
    cylinder_distance_R: float
    trajectory_frame: int
    segment: str = Field(description='the trajectory segment\'s name, or "transit"')
    image: str = Field(description="path relative to the dataset folder")


class RenderJobRecord(Record):
    """What determines the images: equal jobs give equal images."""

    format_version: int
    scene: dict[str, Any]
    quality: str
    spp: int
    frames: int | None
    trajectory_frames: list[int]


class Metadata(Record):
    """``metadata.json``; ``variant``, ``variant_reason`` and ``node`` once an image was
    rendered, ``render_seconds`` once complete."""

    format_version: int = Field(description="bumped when a field of the dataset files "
                                "changes; readers read the older versions too")
    fingerprint: str = Field(description="of the job: equal fingerprints, equal images")
    complete: bool = Field(description="every image is on disk")
    scene_name: str
    scene_source: str
    seed: int
    frames: int
    quality: str
    spp: int
    variants_used: list[str]
    versions: dict[str, str | None]
    job: RenderJobRecord
    scene: dict[str, Any] = Field(description="the scene as loaded, defaults filled in "
                                  "(scenes/schemas/scene.schema.json)")
    variant: str | None = None
    variant_reason: str | None = None
    node: str | None = Field(None, description="the host that rendered the last images")
    render_seconds: float | None = None


class ManifestLine(BaseModel):
    """What the manifest's reader keeps of a line: a JSON object with a string ``id``; its other
    keys are kept as written (a line of another writer, or one cut short)."""

    model_config = ConfigDict(extra="allow")

    id: Str


class ManifestRecord(Record, ManifestLine):
    """One line of ``ROOT/manifest.jsonl``: a sequence of a dataset, done or failed."""

    model_config = ConfigDict(extra="forbid")

    out_dir: str = Field(description="relative to ROOT")
    scene: str = Field(description="preset or file")
    scene_sha256: str = Field(description="of the scene as loaded (metadata.json's scene)")
    seed: int
    status: Literal["done", "failed"]
    error: str | None
    frames: int | None
    rendered: int = Field(description="images the last run rendered")
    seconds: float
    node: str | None
    attempts: int
    variant: str | None
    fingerprint: str


FILES = {"sweep.schema.json": (SweepFile, "p3p sweep file (TOML)"),
         "camera.schema.json": (CameraFile, "camera.json"),
         "tags.schema.json": (TagsFile, "tags.json"),
         "frames.schema.json": (FrameRecord, "a line of frames.jsonl"),
         "metadata.schema.json": (Metadata, "metadata.json"),
         "manifest.schema.json": (ManifestRecord, "a line of ROOT/manifest.jsonl")}


def json_schemas() -> dict[str, dict]:
    """File name -> JSON Schema of each file this package reads or writes."""
    out = {}
    for name, (model, title) in FILES.items():
        schema = model.model_json_schema()
        schema["title"] = title
        out[name] = schema
    return out
