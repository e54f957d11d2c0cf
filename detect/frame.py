"""One frame's detections and its status for the tracker.

A frame is *usable* for P3P when each of the three control-point tags was seen exactly once.
Everything else is reported, never raised: ``missing_ids`` (expected tags not seen: out of view,
occluded, failed to decode), ``unexpected_ids`` (ids the scene does not name: foreign tags or
false decodes), ``duplicate_ids`` (an id seen more than once, which makes its centre ambiguous;
it is then left out of ``tags``). Unusable frames let a tracker coast or re-initialise.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .bearings import control_point_bearings, cosines_from_bearings
from .camera import Camera
from .detection import TagDetection
from .schema import DetectionsLine, read_record


@dataclass(eq=False)
class FrameDetections:
    """Detections of one frame, as one line of ``detections.jsonl``.

    Attributes
    ----------
    index : int
        Frame index (from ``frames.jsonl``, or the image's rank in the folder).
    image : str
        Image path relative to the dataset folder.
    tags : dict[int, TagDetection]
        Every id seen exactly once, expected or not.
    missing_ids, unexpected_ids, duplicate_ids : list[int]
        Sorted; see the module docstring.
    usable : bool
        All three control tags seen exactly once.
    reason : str or None
        Why the frame could not be searched at all (an unreadable or wrong-sized image); such a
        frame has no tags and is not usable. Written to the file only when set.
    control_ids : tuple[int, int, int] or None
        Ids of P1, P2, P3 (not written to the file; known from ``tags.json``).
    """

    index: int
    image: str
    tags: dict[int, TagDetection]
    missing_ids: list[int] = field(default_factory=list)
    unexpected_ids: list[int] = field(default_factory=list)
    duplicate_ids: list[int] = field(default_factory=list)
    usable: bool = False
    control_ids: tuple[int, int, int] | None = None
    reason: str | None = None

    def to_json(self) -> dict:
        """The frame's line of ``detections.jsonl``."""
        out = {
            "index": int(self.index),
            "image": str(self.image),
            "tags": {str(i): self.tags[i].to_json() for i in sorted(self.tags)},
            "missing_ids": [int(i) for i in self.missing_ids],
            "unexpected_ids": [int(i) for i in self.unexpected_ids],
            "duplicate_ids": [int(i) for i in self.duplicate_ids],
            "usable": bool(self.usable),
        }
        if self.reason is not None:
            out["reason"] = str(self.reason)
        return out

    @classmethod
    def from_json(cls, obj: dict, *, family: str = "tag36h11",
                  control_ids: Sequence[int] | None = None) -> "FrameDetections":
        """A line of ``detections.jsonl`` read through :class:`detect.schema.DetectionsLine`
        (its defaults for the id lists); ValueError in one line naming the field otherwise."""
        line = read_record(DetectionsLine, obj)
        tags = {}
        for k, t in line.tags.items():
            try:
                tag_id = int(k)
            except ValueError:
                raise ValueError(f"tags: key {k!r:.40} is not a tag id (an integer)") from None
            tags[tag_id] = TagDetection(tag_id, family, np.asarray(t.center_px, float),
                                        np.asarray(t.corners_px, float), t.decision_margin,
                                        t.hamming)
        return cls(index=line.index, image=line.image, tags=tags, missing_ids=line.missing_ids,
                   unexpected_ids=line.unexpected_ids, duplicate_ids=line.duplicate_ids,
                   usable=line.usable,
                   control_ids=tuple(control_ids) if control_ids is not None else None,
                   reason=line.reason)

    def bearings_cam(self, camera: Camera) -> np.ndarray | None:
        """(3, 3) unit bearings of P1, P2, P3 (rows), or None when the frame is not usable."""
        if not self.usable or self.control_ids is None:
            return None
        return control_point_bearings({i: d.center_px for i, d in self.tags.items()},
                                      self.control_ids, camera)

    def cosines(self, camera: Camera) -> np.ndarray | None:
        """(c1, c2, c3) = (b2.b3, b3.b1, b1.b2), or None when the frame is not usable."""
        b = self.bearings_cam(camera)
        return None if b is None else cosines_from_bearings(b)


def classify_frame(index: int, image: str, detections: Sequence[TagDetection],
                   control_ids: Sequence[int] | None,
                   known_ids: Sequence[int] | None = None) -> FrameDetections:
    """Sort one frame's detections into tags, missing, unexpected and duplicate ids.

    ``control_ids``: the ids of P1, P2, P3, or None when nothing is known of the scene (a
    user's own images without ``tags.json``); the frame is then usable when exactly three
    distinct ids were seen, which become P1, P2, P3 in increasing id order. ``known_ids``: all
    ids the scene names (default: the control ids); others are unexpected.
    """
    counts = Counter(d.tag_id for d in detections)
    duplicates = sorted(i for i, n in counts.items() if n > 1)
    tags = {d.tag_id: d for d in detections if counts[d.tag_id] == 1}
    if control_ids is None:
        seen = sorted(counts)
        usable = not duplicates and len(seen) == 3
        return FrameDetections(int(index), image, tags, [], [], duplicates, usable,
                               tuple(seen) if usable else None)
    control_ids = tuple(int(i) for i in control_ids)
    known = set(control_ids) | set(int(i) for i in (known_ids or ()))
    missing = sorted(i for i in known if i not in counts)
    unexpected = sorted(i for i in counts if i not in known)
    usable = all(counts.get(i, 0) == 1 for i in control_ids)
    return FrameDetections(int(index), image, tags, missing, unexpected, duplicates, usable,
                           control_ids)
