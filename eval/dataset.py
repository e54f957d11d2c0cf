"""A Python view of a dataset folder, for code that consumes the data directly.

    ds = eval.Dataset("runs/default")
    len(ds); frame = ds[10]; frame.image (loaded on first use); frame.C_world, frame.R_world_cam
    for frame in ds: ...
    traj = ds.trajectory()        # arrays over all frames

Only the per-frame records (small JSON lines) are read up front; images are read from disk when
``frame.image`` is first touched, and nothing is cached beyond the frame object itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .errors import EvalError


@dataclass(frozen=True)
class Trajectory:
    """Ground truth over all frames: (F,) index and timestamp, (F, 3) C_world,
    (F, 3, 3) R_world_cam, (F,) signed distance to the danger cylinder."""

    index: np.ndarray
    timestamp: np.ndarray
    C_world: np.ndarray
    R_world_cam: np.ndarray
    cylinder_distance: np.ndarray


class Frame:
    """One frame: ground truth, intrinsics, tag projections, and detections if present."""

    def __init__(self, dataset: "Dataset", position: int, record: dict, detection: dict | None):
        self._dataset = dataset
        self.position = position
        self.record = record
        self.detection = detection

    index = property(lambda self: int(self.record["index"]))
    timestamp = property(lambda self: float(self.record["timestamp"]))
    C_world = property(lambda self: np.asarray(self.record["C_world"], float))
    R_world_cam = property(lambda self: np.asarray(self.record["R_world_cam"], float))
    cylinder_distance = property(lambda self: float(self.record["cylinder_distance"]))
    image_path = property(lambda self: self._dataset.root / self.record["image"])

    @property
    def K(self) -> np.ndarray:
        return self._dataset.K

    @property
    def tag_projections(self) -> dict[int, dict]:
        """Per tag id: exact ``center_px`` (2,), ``corners_px`` (4, 2) and ``visible``."""
        return {int(k): {"center_px": np.asarray(v["center_px"], float),
                         "corners_px": np.asarray(v["corners_px"], float),
                         "visible": bool(v["visible"])}
                for k, v in self.record["tags"].items()}

    @cached_property
    def image(self) -> np.ndarray:
        """The rendered image (H, W) or (H, W, 3), uint8, read from disk on first use."""
        import cv2

        img = cv2.imread(str(self.image_path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise EvalError(f"cannot read image {self.image_path}")
        return img

    @property
    def bearings_cam(self) -> np.ndarray | None:
        """(3, 3) unit bearings of P1, P2, P3 from the detections, or None (no detections, or
        the frame was not usable, or its detection record holds a centre that is not finite)."""
        if self.detection is None:
            return None
        from detect import DetectError, FrameDetections

        fd = FrameDetections.from_json(self.detection, family=self._dataset.family,
                                       control_ids=self._dataset.control_ids)
        try:
            return fd.bearings_cam(self._dataset.camera)
        except DetectError:  # a centre that is not finite: the frame cannot be used
            return None

    def __repr__(self) -> str:
        return (f"Frame(index={self.index}, timestamp={self.timestamp:.3f}, "
                f"cylinder_distance={self.cylinder_distance:+.4f})")


class Dataset:
    """A dataset folder written by ``p3p render`` (and optionally ``p3p detect``)."""

    def __init__(self, root):
        self.root = Path(root)
        if not self.root.is_dir():
            raise EvalError(f"dataset folder {self.root} does not exist")
        for name in ("frames.jsonl", "camera.json", "tags.json"):
            if not (self.root / name).is_file():
                raise EvalError(f"{self.root / name} is missing; a dataset folder holds "
                                "camera.json, tags.json, frames.jsonl and images/ (p3p render)")
        from detect import Camera, DetectError, FrameDetections

        from .sequence import (read_control_tags, read_frame_records, read_json, read_jsonl,
                               read_tag_records)

        self._records = read_frame_records(self.root)
        self.camera_json = read_json(self.root / "camera.json", "the camera (p3p render's "
                                     "camera.json)")
        try:
            self.camera = Camera.from_dict(self.camera_json)
        except DetectError as exc:
            raise EvalError(f"{self.root / 'camera.json'}: {exc}") from None
        self.K = np.asarray(self.camera_json["K"], float)
        self.tags_json = {"tags": read_tag_records(self.root)}
        self._control = read_control_tags(self.root)
        family = self.tags_json["tags"][0].get("family", "tag36h11")
        if not isinstance(family, str):
            raise EvalError(f"{self.root / 'tags.json'}: tags[0].family must be a tag family "
                            f"name such as 'tag36h11', got {family!r:.40}")
        self._family = family
        det = self.root / "detections.jsonl"
        self._detections = None
        if det.is_file():
            by_index = {}
            for n, r in enumerate(read_jsonl(det), 1):
                try:  # the same check as p3p track's reader
                    FrameDetections.from_json(r, family=family)
                except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
                    raise EvalError(f"{det} line {n} is not a detections record: "
                                    f"{type(exc).__name__}: {exc}") from None
                by_index[int(r["index"])] = r
            self._detections = [by_index.get(int(r["index"])) for r in self._records]

    @property
    def control_ids(self) -> tuple[int, int, int]:
        return self._control.ids

    @property
    def family(self) -> str:
        return self._family

    @property
    def points_world(self) -> np.ndarray:
        """(3, 3) control points P1, P2, P3 (tag centres)."""
        return self._control.points_world.copy()

    @property
    def has_detections(self) -> bool:
        return self._detections is not None

    def __len__(self) -> int:
        return len(self._records)

    def __getitem__(self, i: int) -> Frame:
        if not isinstance(i, (int, np.integer)):
            raise TypeError(f"frames are indexed by position (int), got {type(i).__name__}")
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"frame {i} is out of range: the dataset has {n} frames "
                             f"(0 to {n - 1})")
        i = int(i) % n
        det = self._detections[i] if self._detections is not None else None
        return Frame(self, i, self._records[i], det)

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def trajectory(self) -> Trajectory:
        r = self._records
        return Trajectory(
            index=np.array([x["index"] for x in r], int),
            timestamp=np.array([x["timestamp"] for x in r], float),
            C_world=np.array([x["C_world"] for x in r], float),
            R_world_cam=np.array([x["R_world_cam"] for x in r], float),
            cylinder_distance=np.array([x["cylinder_distance"] for x in r], float),
        )

    def __repr__(self) -> str:
        return (f"Dataset({str(self.root)!r}, frames={len(self)}, "
                f"detections={'yes' if self.has_detections else 'no'})")
