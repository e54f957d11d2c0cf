"""Reading a dataset folder's ground truth and control points (what ``p3p render`` wrote)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from detect.frame import frame_index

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


def numbers(value, shape: tuple, field: str) -> np.ndarray:
    """``value`` as a finite float array of ``shape``; ValueError naming ``field`` otherwise."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        a = None
    if a is None or a.shape != shape or not np.all(np.isfinite(a)):
        want = " x ".join(map(str, shape)) or "one"
        raise ValueError(f"{field} must be {want} finite number(s), got {value!r:.80}")
    return a


def check_frame_record(rec, path: Path, n: int) -> dict:
    """One line of ``frames.jsonl``, checked: index (int), timestamp, C_world (3),
    R_world_cam (3 x 3) and cylinder_distance finite, image a string, tags an object of
    {"center_px" (2), "corners_px" (4 x 2), "visible"}. :class:`EvalError` names the line and
    field."""
    try:
        if not isinstance(rec.get("index"), int) or isinstance(rec["index"], bool):
            raise ValueError(f"index must be an integer, got {rec.get('index')!r:.40}")
        frame_index(rec["index"])   # and one that fits the frame arrays
        numbers(rec.get("timestamp"), (), "timestamp")
        numbers(rec.get("C_world"), (3,), "C_world")
        numbers(rec.get("R_world_cam"), (3, 3), "R_world_cam")
        numbers(rec.get("cylinder_distance"), (), "cylinder_distance")
        if not isinstance(rec.get("image"), str):
            raise ValueError(f"image must be a path (string), got {rec.get('image')!r:.40}")
        tags = rec.get("tags")
        if not isinstance(tags, dict):
            raise ValueError(f"tags must be an object {{id: {{...}}}}, got {tags!r:.40}")
        for tid, t in tags.items():
            if not isinstance(t, dict):
                raise ValueError(f"tags[{tid}] must be an object, got {t!r:.40}")
            numbers(t.get("center_px"), (2,), f"tags[{tid}].center_px")
            numbers(t.get("corners_px"), (4, 2), f"tags[{tid}].corners_px")
            if not isinstance(t.get("visible"), bool):
                raise ValueError(f"tags[{tid}].visible must be true or false")
    except ValueError as exc:
        raise EvalError(f"{path} line {n}: {exc}; expected the record p3p render writes "
                        "(rerun it)") from None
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
    """The ``tags`` list of ``tags.json``, each an object with an integer id."""
    path = _need(Path(dataset_dir) / "tags.json", "the tags and their world positions")
    obj = read_json(path, '{"tags": [{"id", "family", "size", "control_point", '
                          '"center_world", "corners_world"}, ...]}')
    tags = obj.get("tags") if isinstance(obj, dict) else None
    if not isinstance(tags, list) or not all(isinstance(t, dict) for t in tags) or not tags:
        raise EvalError(f'{path}: expected {{"tags": [{{"id", "family", "size", '
                        '"control_point", "center_world", "corners_world"}, ...]}')
    return tags


def read_control_tags(dataset_dir) -> ControlTags:
    path = Path(dataset_dir) / "tags.json"
    tags = read_tag_records(dataset_dir)
    try:
        by_cp = {}
        for t in tags:
            cp = t.get("control_point")
            if cp is None:
                continue
            if cp not in (1, 2, 3) or isinstance(cp, bool) or cp in by_cp:
                raise ValueError(f"control_point {cp!r:.20} is not 1, 2 or 3 once each")
            by_cp[cp] = t
        ordered = [by_cp[1], by_cp[2], by_cp[3]]
        for t in ordered:
            if not isinstance(t.get("id"), int) or isinstance(t["id"], bool):
                raise ValueError(f"id {t.get('id')!r:.20} is not an integer")
        return ControlTags(
            ids=tuple(int(t["id"]) for t in ordered),
            sizes=tuple(float(numbers(t.get("size"), (), "size")) for t in ordered),
            points_world=np.array([numbers(t.get("center_world"), (3,), "center_world")
                                   for t in ordered]),
            corners_world=np.array([numbers(t.get("corners_world"), (4, 3), "corners_world")
                                    for t in ordered]),
        )
    except (KeyError, ValueError, TypeError) as exc:
        raise EvalError(f"{path} does not name control points 1, 2 and 3 with their ids, sizes, "
                        f"centres and corners ({exc})") from None
