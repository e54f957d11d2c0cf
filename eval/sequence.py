"""Reading a dataset folder's ground truth and control points (what ``p3p render`` wrote)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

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
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise EvalError(f"{path} line {n} is not JSON ({exc.msg}); the file is damaged, "
                                "rerun the stage that wrote it") from None
    return rows


def read_groundtruth(dataset_dir) -> GroundTruth:
    path = _need(Path(dataset_dir) / "frames.jsonl", "the per-frame ground truth")
    rows = read_jsonl(path)
    if not rows:
        raise EvalError(f"{path} has no frames")
    try:
        return GroundTruth(
            index=np.array([r["index"] for r in rows], dtype=int),
            timestamp=np.array([r["timestamp"] for r in rows], dtype=float),
            C_world=np.array([r["C_world"] for r in rows], dtype=float),
            R_world_cam=np.array([r["R_world_cam"] for r in rows], dtype=float),
            cylinder_distance=np.array([r["cylinder_distance"] for r in rows], dtype=float),
        )
    except (KeyError, ValueError, TypeError) as exc:
        raise EvalError(f"{path}: a frame record lacks or mangles a field ({exc}); expected "
                        "index, timestamp, R_world_cam, C_world, cylinder_distance") from None


def read_control_tags(dataset_dir) -> ControlTags:
    path = _need(Path(dataset_dir) / "tags.json", "the tags and their world positions")
    try:
        tags = json.loads(path.read_text())["tags"]
        by_cp = {int(t["control_point"]): t for t in tags if t.get("control_point")}
        ordered = [by_cp[1], by_cp[2], by_cp[3]]
        return ControlTags(
            ids=tuple(int(t["id"]) for t in ordered),
            sizes=tuple(float(t["size"]) for t in ordered),
            points_world=np.array([t["center_world"] for t in ordered], dtype=float),
            corners_world=np.array([t["corners_world"] for t in ordered], dtype=float),
        )
    except (KeyError, ValueError, TypeError, json.JSONDecodeError) as exc:
        raise EvalError(f"{path} does not name control points 1, 2 and 3 with their ids, sizes, "
                        f"centres and corners ({exc})") from None
