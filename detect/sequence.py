"""A dataset folder in, ``detections.jsonl`` out.

Reads (see issue 4's formats, written by ``p3p render``):

- ``DIR/camera.json`` (required): :mod:`detect.camera`.
- ``DIR/tags.json`` (optional, :class:`detect.schema.TagsInput`): ``{"tags": [{"id", "family",
  "size", "control_point": 1|2|3, ...}]}``. Tags with ``control_point`` 1, 2, 3 are P1, P2, P3
  (without that key, the first three in the list). Without the file, every tag36h11 tag is
  detected and nothing is expected.
- ``DIR/frames.jsonl`` (optional, :class:`detect.schema.FrameInput`): per frame ``index`` and
  ``image`` (relative path); without it, the images in ``DIR/images/`` (or ``DIR`` itself) in
  name order, indexed 0, 1, ...

Writes ``DIR/detections.jsonl`` atomically, one line per frame
(:class:`detect.schema.DetectionsLine`)::

    {"index": int, "image": str,
     "tags": {"<id>": {"center_px": [u, v], "corners_px": [[u, v] x 4],
                       "decision_margin": float, "hamming": int}},
     "missing_ids": [...], "unexpected_ids": [...], "duplicate_ids": [...], "usable": bool,
     "reason": str}  # reason: only on a frame whose image could not be read or has the wrong size

in OpenCV's pixel convention, corners in :data:`detect.detection.CORNER_ORDER`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from .bearings import distort_normalized
from .camera import Camera
from .detector import make_detector, preset_options
from .errors import DetectError
from .frame import FrameDetections, classify_frame
from .image import read_gray_image
from .roi import RoiDetector
from .schema import DetectionsLine, FrameInput, TagsInput, read_record

DETECTIONS_FILE = "detections.jsonl"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm")


@dataclass(frozen=True)
class TagSpec:
    """A tag the scene names: id, family, side of the black square (m), control point or None."""

    tag_id: int
    family: str
    size: float | None
    control_point: int | None


@dataclass(frozen=True)
class Dataset:
    """What detection needs from a dataset folder."""

    root: Path
    camera: Camera
    tags: tuple[TagSpec, ...]
    frames: tuple[tuple[int, str], ...]  # (index, image path relative to root)

    @property
    def control_ids(self) -> tuple[int, int, int] | None:
        """Ids of P1, P2, P3, or None when the folder has no ``tags.json``."""
        if not self.tags:
            return None
        by_cp = {t.control_point: t.tag_id for t in self.tags if t.control_point}
        return (by_cp[1], by_cp[2], by_cp[3])

    @property
    def families(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(t.family for t in self.tags)) or ("tag36h11",)


def read_dataset(dataset_dir) -> Dataset:
    """Read camera, tags and the frame list of a folder; :class:`DetectError` names what is wrong."""
    root = Path(dataset_dir)
    if not root.is_dir():
        raise DetectError(f"dataset folder {root} does not exist; expected a folder with "
                          "camera.json and images/ (as written by p3p render)")
    camera = Camera.from_json(root / "camera.json")
    tags = _read_tags(root / "tags.json")
    frames = _read_frames(root)
    return Dataset(root, camera, tags, frames)


def _read_tags(path: Path) -> tuple[TagSpec, ...]:
    if not path.exists():
        return ()
    try:
        obj = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DetectError(f"{path} is not readable JSON: {exc}") from None
    try:
        tags = read_record(TagsInput, {"tags": obj} if isinstance(obj, list) else obj).tags
    except ValueError as exc:
        raise DetectError(f"{path}: {exc}") from None
    specs = [TagSpec(t.id, t.family, t.size, t.control_point) for t in tags]
    if all(s.control_point is None for s in specs):
        if len(specs) < 3:
            raise DetectError(f"{path}: names {len(specs)} tag(s); P3P needs three control "
                              "points")
        specs = [TagSpec(s.tag_id, s.family, s.size, k + 1 if k < 3 else None)
                 for k, s in enumerate(specs)]
    cps = sorted(s.control_point for s in specs if s.control_point)
    if cps != [1, 2, 3]:
        raise DetectError(f"{path}: control_point values must be 1, 2 and 3 once each, got {cps}")
    ids = [s.tag_id for s in specs]
    if len(set(ids)) != len(ids):
        raise DetectError(f"{path}: tag ids must be distinct, got {ids}")
    return tuple(specs)


def _read_frames(root: Path) -> tuple[tuple[int, str], ...]:
    path = root / "frames.jsonl"
    if path.exists():
        frames = []
        try:
            lines = path.read_text().splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise DetectError(f"{path} is not readable: {exc}") from None
        for n, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                f = read_record(FrameInput, json.loads(line))
            except json.JSONDecodeError as exc:
                raise DetectError(f"{path} line {n} is not JSON ({exc.msg}): "
                                  f"{line[:80]!r}") from None
            except ValueError as exc:
                raise DetectError(f"{path} line {n}: {exc}") from None
            frames.append((f.index, f.image or f"images/{f.index:06d}.png"))
        if not frames:
            raise DetectError(f"{path} lists no frames")
        return tuple(frames)
    folder = root / "images" if (root / "images").is_dir() else root
    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise DetectError(f"no images in {folder}: expected {root}/images/000000.png ... "
                          f"(or a frames.jsonl naming them)")
    return tuple((k, str(p.relative_to(root))) for k, p in enumerate(images))


class Rectifier:
    """Detect in the undistorted (pinhole) image and map the results back into the camera's.

    Under lens distortion a tag's edges are curved, so quad fits bend its corners and its
    diagonals no longer meet at the image of its centre. Resampling the frame onto the pinhole
    image plane of the same K (bilinear) restores straight edges and the homography; corners and
    centre found there are mapped back through the distortion model, so ``center_px`` is the
    exact distorted image of the centre when the pinhole detection is exact.
    """

    def __init__(self, camera: Camera):
        self.camera = camera
        v, u = np.mgrid[0:camera.height, 0:camera.width].astype(float)
        uv = np.stack([u, v], axis=-1).reshape(-1, 2)
        xy = (np.column_stack([uv, np.ones(len(uv))]) @ np.linalg.inv(camera.K).T)[:, :2]
        src = distort_normalized(xy, camera).reshape(camera.height, camera.width, 2)
        self.map_x = src[..., 0].astype(np.float32)
        self.map_y = src[..., 1].astype(np.float32)
        self._K_inv = np.linalg.inv(camera.K)

    def to_image(self, pinhole_px) -> np.ndarray:
        """(..., 2) pixels of the pinhole image -> (..., 2) pixels of the camera's image."""
        p = np.asarray(pinhole_px, float)
        xy = (np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1) @ self._K_inv.T)
        return distort_normalized(xy[..., :2], self.camera)

    def detect(self, image, detectors) -> list:
        pinhole = cv2.remap(image, self.map_x, self.map_y, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        found = []
        for det in detectors:
            for d in det.detect(pinhole):
                found.append(replace(d, center_px=self.to_image(d.center_px),
                                     corners_px=self.to_image(d.corners_px)))
        return found


def detect_frames(dataset: Dataset, *, backend: str = "apriltag", options: dict | None = None,
                  preset: str = "tuned", regions: bool = False, full_every: int = 30,
                  progress: bool = False):
    """Yield :class:`FrameDetections` for each frame of ``dataset``, in order.

    Per-frame problems are statuses: tags missing, duplicated or foreign, and an image that
    cannot be read or whose size is not the camera's (a frame with no tags, not usable, its
    ``reason`` saying what was wrong). With lens
    distortion, tags are detected in the undistorted image (see :class:`Rectifier`). With
    ``regions``, frames after the first are searched around the previous frame's tags only
    (see :class:`detect.roi.RoiDetector`; the whole frame at least every ``full_every``).
    """
    opts = {**preset_options(backend, preset), **(options or {})}
    detectors = [make_detector(backend, family, **opts) for family in dataset.families]
    if regions:
        detectors = [RoiDetector(detectors, dataset.control_ids, full_every=full_every)]
    control_ids = dataset.control_ids
    known = [t.tag_id for t in dataset.tags]
    frames = dataset.frames
    if progress:
        from tqdm import tqdm
        frames = tqdm(frames, desc="detect", unit="frame", dynamic_ncols=True)
    cam = dataset.camera
    rectifier = None  # made for the first image of the camera's size (not for a camera.json
    for index, rel in frames:  # whose size no image has, which may be too large to map)
        try:
            image = read_gray_image(dataset.root / rel)
            if image.shape != (cam.height, cam.width):
                raise DetectError(f"{dataset.root / rel} is {image.shape[1]}x{image.shape[0]} "
                                  f"but camera.json says {cam.width}x{cam.height}")
        except DetectError as exc:
            frame = classify_frame(index, rel, [], control_ids, known)
            frame.reason = str(exc)
            yield frame
            continue
        if cam.has_distortion:
            rectifier = rectifier or Rectifier(cam)
            found = rectifier.detect(image, detectors)
        else:
            found = [d for det in detectors for d in det.detect(image)]
        if len(dataset.families) > 1:
            # Weak families (tag16h5 above all) decode false tags inside other families' tags:
            # of the scene's other families, keep only the tags the scene names.
            wanted = {(t.family, t.tag_id) for t in dataset.tags}
            found = [d for d in found if (d.family, d.tag_id) in wanted
                     or d.family == dataset.families[0]]
        yield classify_frame(index, rel, found, control_ids, known)


def detect_sequence(dataset_dir, *, backend: str = "apriltag", options: dict | None = None,
                    preset: str = "tuned", regions: bool = False, full_every: int = 30,
                    progress: bool = True, output=None) -> Path:
    """Detect tags in every frame of a dataset folder and write ``detections.jsonl``.

    Parameters
    ----------
    dataset_dir : path
        A folder from ``p3p render``, or a user's folder of images with a ``camera.json``.
    backend : str
        ``"apriltag"`` (default) or ``"aruco"``.
    options : dict
        Backend options over the preset's (e.g. ``{"decimate": 3.0, "subpixel": "edges"}``).
    preset : str
        ``"tuned"`` (default) or ``"library"`` (see :data:`detect.detector.PRESETS`).
    regions : bool
        Search each frame only around the previous frame's tags (faster; foreign or duplicated
        tags away from the control tags are then seen on whole-frame scans only, at least every
        ``full_every`` frames and whenever a control tag is lost).
    progress : bool
        Show a progress bar on stderr.
    output : path, optional
        Where to write; default ``dataset_dir/detections.jsonl``.

    Returns the path written. The file appears only when every frame is done (written to a
    temporary file, then renamed). A frame whose image cannot be read is recorded as not usable
    with its ``reason``; when no frame's image can be read, :class:`DetectError` names the first.
    """
    from render.lock import folder_lock

    dataset = read_dataset(dataset_dir)
    out = Path(output) if output is not None else dataset.root / DETECTIONS_FILE
    with folder_lock(out.parent, "p3p detect", DetectError):
        return _write_detections(dataset, out, backend=backend, options=options, preset=preset,
                                 regions=regions, full_every=full_every, progress=progress)


def _write_detections(dataset, out, **kw) -> Path:
    tmp = out.with_name(out.name + ".tmp")
    try:
        n, failed = 0, []
        with open(tmp, "w") as f:
            for frame in detect_frames(dataset, **kw):
                n += 1
                if frame.reason is not None:
                    failed.append(frame.reason)
                line = DetectionsLine(**frame.to_json()).record()
                f.write(json.dumps(line, separators=(",", ":")) + "\n")
        if n and len(failed) == n:
            raise DetectError(f"no frame's image could be read: {failed[0]}")
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return out


def read_detections(dataset_dir, path=None) -> list[FrameDetections]:
    """Read ``detections.jsonl`` back, with each frame's control ids from ``tags.json``."""
    root = Path(dataset_dir)
    path = Path(path) if path is not None else root / DETECTIONS_FILE
    if not path.is_file():
        raise DetectError(f"{path} does not exist; run p3p detect {root} first")
    tags = _read_tags(root / "tags.json")
    control = None
    if tags:
        by_cp = {t.control_point: t.tag_id for t in tags if t.control_point}
        control = (by_cp[1], by_cp[2], by_cp[3])
    family = tags[0].family if tags else "tag36h11"
    frames = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DetectError(f"{path} cannot be read as UTF-8 text ({exc}); rerun p3p "
                          "detect") from None
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
            frame = FrameDetections.from_json(obj, family=family, control_ids=control)
        except json.JSONDecodeError as exc:
            raise DetectError(f"{path} line {n} is not a detections record: not JSON "
                              f"({exc.msg}); rerun p3p detect") from None
        except (ValueError, TypeError) as exc:
            raise DetectError(f"{path} line {n} is not a detections record: {exc}; rerun p3p "
                              "detect") from None
        if control is None and frame.usable:
            frame.control_ids = tuple(sorted(frame.tags))
        frames.append(frame)
    return frames


def sequence_bearings(dataset_dir, frames: Sequence[FrameDetections] | None = None):
    """Bearings of P1, P2, P3 for every frame: ``(index (N,), bearings_cam (N, 3, 3), usable (N,))``.

    Unusable frames have NaN bearings. Reads ``detections.jsonl`` unless ``frames`` is given.
    """
    camera = Camera.from_json(Path(dataset_dir) / "camera.json")
    frames = read_detections(dataset_dir) if frames is None else frames
    index = np.array([f.index for f in frames], dtype=int)
    usable = np.array([f.usable for f in frames], dtype=bool)
    bearings = np.full((len(frames), 3, 3), np.nan)
    for k, f in enumerate(frames):
        b = f.bearings_cam(camera)
        if b is not None:
            bearings[k] = b
    return index, bearings, usable
