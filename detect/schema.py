"""The files ``detect/`` reads and writes, as typed models.

:class:`DetectionsLine` is one line of ``detections.jsonl``: :func:`detect.detect_sequence`
writes each line through it, :func:`detect.read_detections` reads through it. The input models
(:class:`CameraInput`, :class:`TagsInput`, :class:`FrameInput`) say what detection needs of
``camera.json``, ``tags.json`` and ``frames.jsonl``: ``p3p render``'s files or a user's own,
unknown keys ignored. ``python -m detect.write_schemas`` writes the JSON Schemas, checked in
under ``detect/schemas/``. Pixels in OpenCV's convention (pixel (0, 0)'s centre at (0, 0)),
corners in :data:`detect.detection.CORNER_ORDER`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field

from render.schema import Record, read_record  # noqa: F401  (read_record: for the readers)
from scenes.fields import Mat3, Num, Str, check_type, integer

SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"

Pixel = Annotated[list[float], Field(min_length=2, max_length=2)]
FrameIndex = integer(ge=0, lt=2 ** 63)


class TagDetectionRecord(Record):
    """One tag seen once in the frame."""

    center_px: Pixel = Field(description="[u, v]; may be non-finite (the frame's flags say so)")
    corners_px: Annotated[list[Pixel], Field(min_length=4, max_length=4)]
    decision_margin: float
    hamming: int = Field(description="bits corrected in decoding")


class DetectionsLine(Record):
    """One frame's detections. The id lists may be left out (files of older versions): []."""

    index: FrameIndex = Field(description="frame index (frames.jsonl's, or the image's rank)")
    image: str = Field(description="path relative to the dataset folder")
    tags: dict[str, TagDetectionRecord] = Field(description="by tag id: every id seen once")
    missing_ids: list[int] = Field(default_factory=list,
                                   description="expected ids not seen, sorted")
    unexpected_ids: list[int] = Field(default_factory=list,
                                      description="ids the scene does not name, sorted")
    duplicate_ids: list[int] = Field(default_factory=list,
                                     description="ids seen more than once (left out of tags)")
    usable: bool = Field(description="each of P1, P2, P3 seen exactly once")
    reason: str | None = Field(None, description="only on a frame whose image could not be read "
                               "or has the wrong size")


# -- what detection reads ---------------------------------------------------------------------
class _Input(BaseModel):
    model_config = ConfigDict(extra="ignore")


PIXEL_CENTERS = {"integer": "OpenCV: pixel centres at i", "half": "centres at i + 0.5"}
Distortion = Annotated[Union[None, list[Any], dict[str, Any]], check_type(
    'null, OpenCV\'s coefficients [k1, k2, p1, p2, k3] or an object like {"model": "opencv", '
    '"coefficients": [k1, k2, p1, p2, k3]}',
    lambda v: v is None or isinstance(v, (list, dict)), "must")]


class CameraInput(_Input):
    """``camera.json`` (:class:`render.schema.CameraFile`, or a user's own): ``distortion`` may
    be left out (none), a list of OpenCV's coefficients, or an object with ``model`` (opencv,
    fisheye or an alias) and ``coefficients`` or the coefficients by name (k1, k2, ...)."""

    width: integer(gt=0) = Field(description="image width, pixels")
    height: integer(gt=0) = Field(description="image height, pixels")
    K: Mat3 = Field(description="[[fx, s, cx], [0, fy, cy], [0, 0, 1]], pixels")
    distortion: Distortion = None
    pixel_center: Annotated[Literal[tuple(PIXEL_CENTERS)], check_type(
        ", ".join(f'"{k}" ({v})' for k, v in PIXEL_CENTERS.items()),
        lambda v: isinstance(v, str) and v in PIXEL_CENTERS, "unknown_value")] = Field(
        "integer", description="a half K is shifted by -0.5 on load")


#: A tag's ``control_point`` in ``tags.json``: 1, 2 or 3 (P1, P2, P3).
ControlPoint = Annotated[Literal[1, 2, 3], check_type(
    "use 1, 2 or 3", lambda v: v in (1, 2, 3) and not isinstance(v, bool), "impossible")]


class TagInput(_Input):
    """A tag of ``tags.json``; without any ``control_point``, the first three are P1, P2, P3."""

    id: integer()
    family: Str = "tag36h11"
    size: Num | None = Field(None, description="edge of the black square, metres")
    control_point: ControlPoint | None = None


class TagsInput(_Input):
    """``tags.json`` (:class:`render.schema.TagsFile`, or a user's own; a bare list of tags
    is read as ``{"tags": [...]}``)."""

    tags: Annotated[list[TagInput], Field(min_length=1)]


class FrameInput(_Input):
    """A line of ``frames.jsonl`` (:class:`render.schema.FrameRecord`, or a user's own)."""

    index: FrameIndex
    image: Str | None = Field(None, description="relative path; images/<index:06d>.png if "
                              "left out")


def json_schemas() -> dict[str, dict]:
    """File name -> JSON Schema of each file this package writes."""
    schema = DetectionsLine.model_json_schema()
    schema["title"] = "a line of detections.jsonl"
    return {"detections.schema.json": schema}
