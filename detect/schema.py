"""``detections.jsonl`` as a typed model: one :class:`DetectionsLine` per frame.

:func:`detect.detect_sequence` writes each line through the model, so the file holds exactly
these fields; ``python -m detect.write_schemas`` writes the JSON Schema, checked in as
``detect/schemas/detections.schema.json``. Pixels in OpenCV's convention (pixel (0, 0)'s centre
at (0, 0)), corners in :data:`detect.detection.CORNER_ORDER`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"

Pixel = Annotated[list[float], Field(min_length=2, max_length=2)]


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid")


class TagDetectionRecord(_Record):
    """One tag seen once in the frame."""

    center_px: Pixel = Field(description="[u, v]; may be non-finite (the frame's flags say so)")
    corners_px: Annotated[list[Pixel], Field(min_length=4, max_length=4)]
    decision_margin: float
    hamming: int = Field(description="bits corrected in decoding")


class DetectionsLine(_Record):
    """One frame's detections."""

    index: int = Field(ge=0, description="frame index (frames.jsonl's, or the image's rank)")
    image: str = Field(description="path relative to the dataset folder")
    tags: dict[str, TagDetectionRecord] = Field(description="by tag id: every id seen once")
    missing_ids: list[int] = Field(description="expected ids not seen, sorted")
    unexpected_ids: list[int] = Field(description="ids the scene does not name, sorted")
    duplicate_ids: list[int] = Field(description="ids seen more than once (left out of tags)")
    usable: bool = Field(description="each of P1, P2, P3 seen exactly once")
    reason: str | None = Field(None, description="only on a frame whose image could not be read "
                               "or has the wrong size")

    def record(self) -> dict:
        """The JSON object as written (``reason`` only when set)."""
        return self.model_dump(exclude_unset=True)


def json_schemas() -> dict[str, dict]:
    """File name -> JSON Schema of each file this package writes."""
    schema = DetectionsLine.model_json_schema()
    schema["title"] = "a line of detections.jsonl"
    return {"detections.schema.json": schema}
