"""Reading a dataset folder's ground truth and control points (what ``p3p render`` wrote).

``frames.jsonl`` is read through :class:`FrameTruth`, ``tags.json`` through :class:`TagsRefs`
and :class:`ControlTagInput`: the fields eval needs of :mod:`render.schema`'s records (and of
``detect.synthetic``'s), unknown keys ignored; errors are one line naming file and field.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from detect.schema import ControlPoint
from render.schema import read_record
from scenes import fields
from scenes.fields import check_type, integer

from .errors import EvalError


@dataclass(frozen=True)
class GroundTruth:
    """Per-frame ground truth of a sequence: (F,) index and timestamp, (F, 3) C_world,
    (F, 3, 3) R_world_cam, (F,) signed distance to the danger cylinder (world units)."""

    index: np.ndarray
    timestamp: np.ndarray
    C_world: np.ndarray
    R_world_cam: np.ndarray
    cylinder_distance: np.ndarray

    def __len__(self) -> int:
        return len(self.index)


@dataclass(frozen=True)
class ControlTags:
    """The three control tags in the order P1, P2, P3: ids, sizes, centres (3, 3) and corners
    (3, 4, 3) in world coordinates (corners in the dataset's order)."""

    ids: tuple[int, int, int]
    sizes: tuple[float, float, float]
    points_world: np.ndarray
    corners_world: np.ndarray


def _need(path: Path, what: str) -> Path:
    if not path.is_file():
        raise EvalError(f"{path} is missing: {what} (is {path.parent} a dataset folder written "
                        "by p3p render?)")
    return path


def read_jsonl(path: Path) -> list[dict]:
    """The records of a jsonl file; :class:`EvalError` names a line that is not a JSON object."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise EvalError(f"{path} cannot be read as UTF-8 text ({exc}); rerun the stage that "
                        "wrote it") from None
    rows = []
    for n, line in enumerate(lines, 1):
        if line.strip():
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                raise EvalError(f"{path} line {n} is not JSON ({exc.msg}); the file is damaged, "
                                "rerun the stage that wrote it") from None
            if not isinstance(row, dict):
                raise EvalError(f"{path} line {n} is a JSON {type(row).__name__}, not an object "
                                "{...}; the file is damaged, rerun the stage that wrote it")
            rows.append(row)
    return rows


def read_json(path: Path, what: str):
    """A JSON file's content; :class:`EvalError` when it cannot be read or parsed."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise EvalError(f"{path} is not readable JSON ({exc}); expected {what}") from None


# -- what eval reads of frames.jsonl and tags.json (render.schema's records, or
# detect.synthetic's, which leave out segment, trajectory_frame, cylinder, ...) ----------------
class _Input(BaseModel):
    model_config = ConfigDict(extra="ignore")


FrameIndex = integer(check_type("a frame index is a whole number from 0 to 2^63 - 1",
                                lambda v: not isinstance(v, int) or 0 <= v < 2 ** 63,
                                "impossible"), ge=0, lt=2 ** 63)
Corners = Annotated[list[list[float]], check_type(
    "a 4 x 2 list of finite numbers", lambda v: isinstance(v, list) and len(v) == 4
    and all(map(fields.numbers(2), v)))]
CornersWorld = Annotated[list[list[float]], check_type(
    "a 4 x 3 list of finite numbers", lambda v: isinstance(v, list) and len(v) == 4
    and all(map(fields.numbers(3), v)))]


class TagProjectionInput(_Input):
    """A tag's exact projection in a frame, pixels (OpenCV's convention)."""

    center_px: fields.Vec2 = Field(description="[u, v], pixels")
    corners_px: Corners = Field(description="4 x [u, v], pixels, in tags.json's corner order")
    visible: fields.Bool = Field(description="true or false")


class FrameTruth(_Input):
    """What eval reads of a line of ``frames.jsonl``: index, time, pose, cylinder distance,
    image and tag projections."""

    index: FrameIndex = Field(description="the frame's index, an integer")
    timestamp: fields.Num = Field(description="seconds")
    C_world: fields.Vec3 = Field(description="[x, y, z], the camera centre, world units")
    R_world_cam: fields.Mat3 = Field(description="3 x 3 rotation, camera to world")
    cylinder_distance: fields.Num = Field(description="signed distance to the danger "
                                          "cylinder, world units")
    image: fields.Str = Field(description="the image's path relative to the dataset folder")
    tags: dict[str, TagProjectionInput] = Field(description="by tag id: center_px, "
                                                "corners_px, visible")


class TagRef(_Input):
    """A tag of ``tags.json`` as eval first reads it: an object, maybe a control point."""

    control_point: ControlPoint | None = None


class TagsRefs(_Input):
    tags: Annotated[list[TagRef], Field(min_length=1), check_type(
        "a list of one or more tags", lambda v: isinstance(v, list) and v != [], "must")]


class ControlTagInput(_Input):
    """What eval reads of a control tag of ``tags.json``; world units."""

    id: fields.Int = Field(description="the tag's id, an integer")
    size: fields.Positive = Field(description="edge of the black square, world units")
    control_point: ControlPoint
    center_world: fields.Vec3 = Field(description="[x, y, z], the tag's centre")
    corners_world: CornersWorld = Field(description="4 x [x, y, z], in tags.json's "
                                        "corner order")


FRAME_HINT = "expected the record p3p render writes (rerun it)"
TAGS_FORMAT = ('{"tags": [{"id", "family", "size", "control_point", "center_world", '
               '"corners_world"}, ...]}')
TAGS_HINT = f"expected {TAGS_FORMAT}"


def check_frame_record(rec, path: Path, n: int) -> dict:
    """One line of ``frames.jsonl`` checked as :class:`FrameTruth` (unknown keys kept, not
    checked); :class:`EvalError` in one line naming the file, line and field."""
    try:
        read_record(FrameTruth, rec)
    except ValueError as exc:
        raise EvalError(f"{path} line {n}: {exc}; {FRAME_HINT}") from None
    return rec


def read_frame_records(dataset_dir) -> list[dict]:
    """The checked records of ``frames.jsonl`` (see :func:`check_frame_record`)."""
    path = _need(Path(dataset_dir) / "frames.jsonl", "the per-frame ground truth")
    rows = read_jsonl(path)
    if not rows:
        raise EvalError(f"{path} has no frames")
    return [check_frame_record(r, path, n) for n, r in enumerate(rows, 1)]


def read_groundtruth(dataset_dir) -> GroundTruth:
    rows = read_frame_records(dataset_dir)
    return GroundTruth(
        index=np.array([r["index"] for r in rows], dtype=int),
        timestamp=np.array([r["timestamp"] for r in rows], dtype=float),
        C_world=np.array([r["C_world"] for r in rows], dtype=float),
        R_world_cam=np.array([r["R_world_cam"] for r in rows], dtype=float),
        cylinder_distance=np.array([r["cylinder_distance"] for r in rows], dtype=float),
    )


def read_tag_records(dataset_dir) -> list[dict]:
    """The ``tags`` list of ``tags.json`` (:class:`TagsRefs`: objects, control points 1, 2, 3
    or none)."""
    path = _need(Path(dataset_dir) / "tags.json", "the tags and their world positions")
    obj = read_json(path, TAGS_FORMAT)
    try:
        read_record(TagsRefs, obj)
    except ValueError as exc:
        raise EvalError(f"{path}: {exc}; {TAGS_HINT}") from None
    return obj["tags"]


def read_control_tags(dataset_dir) -> ControlTags:
    """P1, P2, P3: the tags whose control_point is 1, 2, 3 (once each), read as
    :class:`ControlTagInput`."""
    path = Path(dataset_dir) / "tags.json"
    tags = read_tag_records(dataset_dir)
    where = {}
    for k, t in enumerate(tags):
        cp = t.get("control_point")
        if cp in where:
            raise EvalError(f"{path}: tags[{k}].control_point: = {cp} is given to "
                            f"tags[{where[cp]}] too; each of 1, 2, 3 names one tag")
        if cp is not None:
            where[cp] = k
    missing = [cp for cp in (1, 2, 3) if cp not in where]
    if missing:
        raise EvalError(f"{path}: no tag has control_point {' or '.join(map(str, missing))}; "
                        f"P3P needs control points 1, 2 and 3; {TAGS_HINT}")
    ordered = []
    for cp in (1, 2, 3):
        try:
            ordered.append(read_record(ControlTagInput, tags[where[cp]]))
        except ValueError as exc:
            raise EvalError(f"{path}: tags[{where[cp]}].{exc}; {TAGS_HINT}") from None
    return ControlTags(
        ids=tuple(t.id for t in ordered), sizes=tuple(t.size for t in ordered),
        points_world=np.array([t.center_world for t in ordered], float),
        corners_world=np.array([t.corners_world for t in ordered], float))
