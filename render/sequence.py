"""Render a scene's sequence into a dataset folder, resumably.

    DIR/metadata.json    scene as loaded, seed, package versions, Mitsuba variant, the host that
                         rendered, settings
    DIR/camera.json      width, height, K, distortion, pixel-centre convention
    DIR/tags.json        per tag: id, family, size, control point, centre and corners (world)
    DIR/groundtruth.txt  TUM: timestamp tx ty tz qx qy qz qw (camera-to-world)
    DIR/frames.jsonl     per frame: pose, projected centres and corners, visibility, distance
    DIR/images/000000.png ...  8-bit grey, linear

All ground truth is known before rendering, so the text files are written first (atomically);
then every image that is not on disk yet is rendered and written atomically. An interrupted run
leaves complete images only; running it again renders the missing ones. ``metadata.json`` says
``"complete": true`` once every image is there. Each frame's random numbers (Monte Carlo seed,
sensor noise) depend only on the scene's seed and the frame, so a resumed render gives the same
images as an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import scenes
from scenes import Scene

from .errors import RenderError
from .files import atomic_write_bytes, atomic_write_json, atomic_write_text, remove_stale_temporaries
from .groundtruth import camera_record, frame_record, tags_record, tum_line
from .lock import LOCK_NAME, folder_lock
from .mitsuba_scene import DEFAULT_QUALITY, QUALITIES
from .schema import Metadata, read_record
from .sensor import add_noise, apply_distortion, distortion_maps, to_gray_uint8

FORMAT_VERSION = 1
DATASET_FILES = ("metadata.json", "camera.json", "tags.json", "groundtruth.txt", "frames.jsonl")


@dataclass
class RenderResult:
    out_dir: Path
    frames: int
    rendered: int
    skipped: int
    variant: str | None
    seconds: float
    first_frame_s: float | None = None
    per_frame_s: list = field(default_factory=list)


def image_name(position: int) -> str:
    return f"images/{position:06d}.png"


def frame_seed(scene_seed: int, frame: int, sub: int = 0) -> int:
    """A 31-bit seed for one (sub-)frame, from the scene's seed and the trajectory frame."""
    h = hashlib.sha256(f"{scene_seed}:{frame}:{sub}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


def _versions() -> dict:
    out = {"python": platform.python_version()}
    for mod in ("numpy", "mitsuba", "drjit", "cv2", "tqdm"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # pragma: no cover
            out[mod] = None
    try:
        from importlib.metadata import version

        out["p3p-danger"] = version("p3p-danger")
    except Exception:
        out["p3p-danger"] = None
    return out


def _job(scene: Scene, indices: np.ndarray, quality: str, spp: int, frames_arg) -> dict:
    """What determines the images: a rerun with the same job resumes, a different one refuses."""
    return {"format_version": FORMAT_VERSION, "scene": scene.config, "quality": quality,
            "spp": spp, "frames": frames_arg, "trajectory_frames": indices.tolist()}


def _fingerprint(job: dict) -> str:
    return hashlib.sha256(json.dumps(job, sort_keys=True).encode()).hexdigest()[:16]


def _plan(scene: Scene, frames, quality: str, spp: int):
    indices = scene.frame_indices(frames)
    if frames is not None and frames >= len(scene.trajectory):
        frames = None  # all of them: the same job as leaving --frames out
    job = _job(scene, indices, quality, spp, frames)
    return indices, job, _fingerprint(job)


def render_fingerprint(scene: Scene, *, frames: int | None = None,
                       quality: str = DEFAULT_QUALITY, spp: int | None = None) -> str:
    """The ``fingerprint`` that :func:`render_sequence` writes to ``metadata.json`` for these
    settings: equal fingerprints mean equal images, so a folder holding it complete is done."""
    if quality not in QUALITIES:
        raise RenderError(f"--quality {quality!r} is unknown; use one of {', '.join(QUALITIES)}")
    return _plan(scene, frames, quality, int(spp or QUALITIES[quality]["spp"]))[2]


def completed_render(out_dir: str | os.PathLike, fingerprint: str) -> dict | None:
    """``out_dir``'s metadata when it holds the complete render ``fingerprint`` (every image on
    disk), else None: a partial, different or missing render."""
    out_dir = Path(out_dir)
    meta = _read_meta(out_dir)
    if meta is None or not meta.complete or meta.fingerprint != fingerprint:
        return None
    if not all((out_dir / image_name(i)).exists() for i in range(meta.frames)):
        return None
    return meta.record()


def _encode_png(img_u8: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", img_u8, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:  # pragma: no cover
        raise RenderError("PNG encoding failed")
    return buf.tobytes()


def _prepare(out_dir: Path, job: dict, fingerprint: str, overwrite: bool) -> None:
    meta_path = out_dir / "metadata.json"
    if out_dir.exists() and not out_dir.is_dir():
        raise RenderError(f"--out {out_dir} exists and is not a folder")
    if meta_path.exists():
        try:
            old = read_metadata(meta_path)
        except RenderError as exc:
            raise RenderError(f"{exc}; use another --out or --overwrite") from None
        if old.fingerprint != fingerprint:
            if not overwrite:
                diffs = [k for k in job if old.job.record().get(k) != job[k]]
                raise RenderError(f"{out_dir} holds a different render (differs in: "
                                  f"{', '.join(diffs) or 'format'}); use another --out, or "
                                  "--overwrite to replace it")
            _clear(out_dir)
    elif out_dir.is_dir() and any(out_dir.iterdir()):
        if not overwrite and any(out_dir.iterdir()):
            known = set(DATASET_FILES) | {"images", LOCK_NAME}
            stray = [p.name for p in out_dir.iterdir() if p.name not in known]
            images = out_dir / "images"
            if stray or (images.is_dir() and any(images.iterdir())) or images.is_file():
                raise RenderError(f"{out_dir} is not empty and holds no dataset "
                                  f"(found {', '.join(sorted(p.name for p in out_dir.iterdir())[:5])}); "
                                  "use an empty or new --out folder, or --overwrite")
        if overwrite:
            _clear(out_dir)
    (out_dir / "images").mkdir(parents=True, exist_ok=True)


def _clear(out_dir: Path) -> None:
    """Remove what a render writes (and nothing else)."""
    for name in DATASET_FILES:
        (out_dir / name).unlink(missing_ok=True)
    images = out_dir / "images"
    if images.is_dir():
        for p in images.iterdir():
            if p.suffix == ".png" or (p.name.startswith(".") and ".tmp-" in p.name):
                p.unlink()


def render_sequence(scene: Scene | str | os.PathLike, out_dir: str | os.PathLike, *,
                    frames: int | None = None, quality: str = DEFAULT_QUALITY,
                    variant: str | None = None, spp: int | None = None,
                    progress: bool = True, overwrite: bool = False,
                    threads: int | None = None) -> RenderResult:
    """Render ``scene`` (a :class:`Scene`, preset name or TOML path) into the dataset ``out_dir``.

    Parameters
    ----------
    frames : render this many frames spread evenly over the trajectory (first and last
        included); all of them when None.
    quality : ``"clean"`` (noise-free albedo, fast) or ``"shaded"`` (light, shadows, Monte Carlo).
    variant : Mitsuba variant; chosen automatically when None (see :mod:`render.variant`).
    spp : samples per pixel (default: 4 for clean, 16 for shaded), split over blur sub-frames.
    overwrite : replace a different render found in ``out_dir`` instead of refusing.
    threads : Dr.Jit worker threads (default: all cores).

    Returns a :class:`RenderResult`. Raises :class:`RenderError` (or :class:`scenes.SceneError`
    for a bad scene) with a message that says what to change, also when another process is
    writing into ``out_dir`` (:mod:`render.lock`).
    """
    with folder_lock(out_dir, "p3p render", RenderError):
        return _render_sequence(scene, out_dir, frames=frames, quality=quality,
                                variant=variant, spp=spp, progress=progress,
                                overwrite=overwrite, threads=threads)


def _after_frame(position: int) -> None:
    """Called after each image is written, with its position (tests replace this to interrupt
    a render)."""


def _render_sequence(scene, out_dir, *, frames, quality, variant, spp, progress, overwrite,
                     threads) -> RenderResult:
    t_start = time.perf_counter()
    if not isinstance(scene, Scene):
        scene = scenes.load(scene)
    if quality not in QUALITIES:
        raise RenderError(f"--quality {quality!r} is unknown; use one of {', '.join(QUALITIES)}")
    if frames is not None and (not isinstance(frames, (int, np.integer)) or frames < 1):
        raise RenderError(f"--frames must be a positive integer, got {frames!r}")
    spp = int(spp or QUALITIES[quality]["spp"])
    if spp < 1:
        raise RenderError(f"--spp must be >= 1, got {spp}")
    out_dir = Path(out_dir)
    indices, job, fingerprint = _plan(scene, frames, quality, spp)
    # what an interrupted write left (before the folder is judged: a run stopped while it wrote
    # the first metadata.json leaves only that temporary and an empty images/)
    remove_stale_temporaries(out_dir)
    remove_stale_temporaries(out_dir / "images")
    _prepare(out_dir, job, fingerprint, overwrite)

    meta = _read_meta(out_dir)
    same = meta is not None and meta.fingerprint == fingerprint
    variants_used = list(meta.variants_used) if same else []
    metadata = {"format_version": FORMAT_VERSION, "fingerprint": fingerprint, "complete": False,
                "scene_name": scene.name, "scene_source": scene.source, "seed": scene.seed,
                "frames": len(indices), "quality": quality, "spp": spp,
                "variants_used": variants_used, "versions": _versions(), "job": job,
                "scene": scene.config}
    todo = [i for i in range(len(indices)) if not (out_dir / image_name(i)).exists()]
    if not todo and same and meta.complete:
        return RenderResult(out_dir, len(indices), 0, len(indices), None,
                            time.perf_counter() - t_start)
    if not todo and same and "variant" in meta.model_fields_set:
        # every image is there but the run stopped before it said so: the variant that
        # rendered them stays on record, as in an uninterrupted run's metadata
        metadata["variant"] = meta.variant
        metadata["variant_reason"] = meta.variant_reason
        metadata["node"] = meta.node
    # metadata first: a folder with metadata.json is a dataset this function may resume
    atomic_write_json(out_dir / "metadata.json", Metadata(**metadata).record())
    tr = scene.trajectory
    atomic_write_json(out_dir / "camera.json", camera_record(scene))
    atomic_write_json(out_dir / "tags.json", tags_record(scene))
    atomic_write_text(out_dir / "groundtruth.txt",
                      "".join(tum_line(tr.timestamps[f], tr.R_world_cam[f], tr.C_world[f]) + "\n"
                                for f in indices))
    atomic_write_text(out_dir / "frames.jsonl", "".join(
        json.dumps(frame_record(scene, i, int(f), image_name(i))) + "\n"
        for i, f in enumerate(indices)))

    # (with no image to render, the variant is the one that rendered those on disk)
    result = RenderResult(out_dir, len(indices), 0, len(indices) - len(todo),
                          metadata.get("variant"), 0.0)
    if todo:
        from .mitsuba_scene import MitsubaRenderer
        from .variant import set_variant

        choice = set_variant(variant)
        if threads:
            import drjit as dr

            dr.set_thread_count(int(threads))
        result.variant = choice.name
        if choice.name not in variants_used:
            variants_used.append(choice.name)
        metadata["variant"] = choice.name
        metadata["variant_reason"] = choice.reason
        metadata["node"] = socket.gethostname()  # the host that rendered (the last images)
        metadata["variants_used"] = variants_used
        atomic_write_json(out_dir / "metadata.json", Metadata(**metadata).record())

        renderer = MitsubaRenderer(scene, quality, spp=spp)
        maps = distortion_maps(scene.camera)
        bar = _progress(progress, total=len(indices), initial=len(indices) - len(todo),
                        desc=f"render {scene.name}")
        try:
            for i in todo:
                t0 = time.perf_counter()
                img = render_frame(scene, renderer, int(indices[i]), spp=spp, maps=maps)
                atomic_write_bytes(out_dir / image_name(i), _encode_png(img))
                dt = time.perf_counter() - t0
                if result.first_frame_s is None:
                    result.first_frame_s = dt
                result.per_frame_s.append(dt)
                result.rendered += 1
                if bar is not None:
                    bar.update(1)
                _after_frame(i)
        finally:
            if bar is not None:
                bar.close()
    missing = [i for i in range(len(indices)) if not (out_dir / image_name(i)).exists()]
    if missing:  # pragma: no cover - only if files vanish while we run
        raise RenderError(f"{len(missing)} images are missing after rendering (first "
                          f"{image_name(missing[0])}); run again to resume")
    metadata["complete"] = True
    metadata["render_seconds"] = time.perf_counter() - t_start
    atomic_write_json(out_dir / "metadata.json", Metadata(**metadata).record())
    result.seconds = time.perf_counter() - t_start
    return result


def render_frame(scene: Scene, renderer, frame: int, *, spp: int, maps=None) -> np.ndarray:
    """One trajectory frame as the 8-bit grey image the dataset stores (effects applied)."""
    sen = scene.sensor
    tr = scene.trajectory
    n = sen.blur_subframes
    if n == 1:
        img = renderer.render(tr.R_world_cam[frame], tr.C_world[frame],
                              seed=frame_seed(scene.seed, frame), spp=spp)[..., :3]
    else:  # motion blur: average sub-frames spread over the exposure, centred on the frame time
        t = tr.timestamps[frame]
        exposure = sen.shutter / scene.fps
        sub_spp = max(1, spp // n)
        acc = None
        for s in range(n):
            R, C = tr.pose_at(t + exposure * ((s + 0.5) / n - 0.5))
            part = renderer.render(R, C, seed=frame_seed(scene.seed, frame, s + 1), spp=sub_spp)[..., :3]
            acc = part if acc is None else acc + part
        img = acc / n
    img = img @ np.full(3, 1.0 / 3.0, np.float32)  # grey (faster than mean(axis=2))
    img = apply_distortion(img, maps)
    img = add_noise(img, sen.noise_sigma, np.random.default_rng([scene.seed, frame, 99]))
    return to_gray_uint8(img)


def read_metadata(path: Path) -> Metadata:
    """``metadata.json`` (:class:`render.schema.Metadata`); :class:`RenderError` in one line
    naming the file and the field when it cannot be read or is not one."""
    try:
        obj = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RenderError(f"{path} is unreadable ({exc})") from None
    try:
        return read_record(Metadata, obj)
    except ValueError as exc:
        raise RenderError(f"{path}: {exc}") from None


def _read_meta(out_dir: Path) -> Metadata | None:
    """The folder's metadata, or None when there is none or it cannot be read."""
    try:
        return read_metadata(out_dir / "metadata.json")
    except RenderError:
        return None


def _progress(enabled: bool, **kw):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(unit="frame", dynamic_ncols=True, **kw)
