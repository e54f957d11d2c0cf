"""Sweep files: one TOML file that expands into many sequences, each with its own seed and id.

    # every scene x every trajectory x 3 seeds: ROOT/<id>/ for 3 x 2 x 3 = 18 sequences
    scenes = ["paper-crossing", "equilateral-crossing", "my_scene.toml"]  # or "presets": all
    seeds = 3              # seeds per scene and trajectory (derived from `seed`), or a list
    seed = 0               # base of the derived seeds (default 0)

    [render]               # settings of every sequence (command-line options override them)
    frames = 8
    quality = "clean"      # or "shaded"
    spp = 4
    variant = "llvm_ad_rgb"

    [scene]                # tables merged into every scene, key by key (here: small images)
    camera = { width = 320, height = 240, fov_x_deg = 70.0 }

    [trajectories]         # named trajectories replacing each scene's own (one or more segments)
    crossing = [{ kind = "radial", theta_deg = 90, height_R = 2.5, rho_from_R = 1.35, rho_to_R = 0.65 }]
    graze = [{ kind = "graze", theta_deg = 100, height_R = 2.5, half_length_R = 0.5 }]

A sequence's id is ``<scene name>[-<trajectory>]-<k>`` (k = 000, 001, ... over the seeds); its
seed is the k-th of ``seeds`` when that is a list, else derived from (``seed``, scene name,
trajectory, k) by SHA-256, so it does not change when other scenes or seeds are added. Scene
files are read relative to the sweep file. Every sequence's scene is loaded and validated when
the sweep is expanded, before anything renders.
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

import scenes
from scenes.fields import error_line

from .errors import RenderError
from .job import RenderJob
from .mitsuba_scene import DEFAULT_QUALITY, QUALITIES
from .schema import SweepFile
from .sequence import render_fingerprint

#: The most sequences one sweep may expand into.
MAX_SEQUENCES = 10_000


@dataclass(frozen=True)
class PlannedSequence:
    """One sequence of a dataset: what to render (``job``) and what the manifest records."""

    id: str
    job: RenderJob
    seed: int
    source: str          # the scene's preset name or file
    scene_sha256: str    # of the scene as loaded (defaults filled in, the sweep's changes made)
    fingerprint: str     # render_sequence's fingerprint of these settings (see metadata.json)


def scene_sha256(config: dict) -> str:
    """SHA-256 of a scene as loaded (``Scene.config``, the ``scene`` of metadata.json)."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()


def derived_seed(base: int, scene_name: str, trajectory: str, k: int) -> int:
    """A 31-bit seed that depends only on these four (not on the sweep's other entries)."""
    h = hashlib.sha256(f"{base}:{scene_name}:{trajectory}:{k}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


def _safe_id(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._") or "scene"


def _scene_table(name: str, base_dir: Path | None) -> tuple[dict, str]:
    """The parsed TOML of a preset or file, and the path it was read from."""
    text = str(name)
    path = Path(text)
    if base_dir is not None and not path.is_absolute() and (base_dir / path).exists():
        path = base_dir / path
    if not path.exists():
        if path.suffix == ".toml" or "/" in text:
            raise RenderError(f"scene file {text!r} does not exist (relative paths are read "
                              f"from the sweep file's folder {base_dir})")
        path = scenes.PRESET_DIR / f"{text}.toml"
        if not path.exists():
            raise RenderError(f"no preset named {text!r} and no such file; presets are: "
                              f"{', '.join(scenes.presets())} (or give a path to a .toml file)")
    where = f"preset {path.stem!r}" if path.parent == scenes.PRESET_DIR else str(path)
    if path.is_dir():
        raise RenderError(f"scene {text!r} is a folder; give a preset name or a .toml file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8")), where
    except tomllib.TOMLDecodeError as exc:
        raise RenderError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RenderError(f"scene file {str(path)!r} cannot be read as UTF-8 text "
                          f"({exc})") from None


def _merge(base: dict, changes: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _settings(frames, quality, spp, variant) -> tuple:
    if frames is not None and (isinstance(frames, bool) or not isinstance(frames, int)
                               or frames < 1):
        raise RenderError(f"frames must be a positive integer, got {frames!r}")
    if not isinstance(quality, str) or quality not in QUALITIES:
        raise RenderError(f"quality {quality!r} is unknown; use one of {', '.join(QUALITIES)}")
    if spp is not None and (isinstance(spp, bool) or not isinstance(spp, int) or spp < 1):
        raise RenderError(f"spp must be a positive integer, got {spp!r}")
    if variant is not None and not isinstance(variant, str):
        raise RenderError(f"variant must be a string such as 'llvm_ad_rgb', got {variant!r}")
    return frames, quality, spp, variant


def _plan_one(seq_id, scene_spec, source, out_root, frames, quality, spp, variant, threads):
    """``scene_spec``: a preset name or file (``--scenes``) or a scene table (sweeps)."""
    scene = scenes.load(scene_spec)  # SceneError names the field, before anything renders
    job = RenderJob(scene_spec, str(Path(out_root) / seq_id), frames, quality, variant, spp,
                    threads, source)
    return PlannedSequence(seq_id, job, int(scene.seed), source, scene_sha256(scene.config),
                           render_fingerprint(scene, frames=frames, quality=quality, spp=spp))


def plan_scenes(scene_names, out_root, *, frames=None, quality=DEFAULT_QUALITY, variant=None,
                spp=None, threads=None) -> list[PlannedSequence]:
    """``--scenes A B ...``: one sequence per scene, its id the scene's name (made unique as
    ``NAME-2``, ...), its seed the scene's own."""
    if not scene_names:
        raise RenderError("--scenes is empty: name one or more presets or TOML files")
    frames, quality, spp, variant = _settings(frames, quality or DEFAULT_QUALITY, spp, variant)
    planned, used = [], set()
    for name in scene_names:
        base = _safe_id(scenes.load(name).name or Path(str(name)).stem)
        seq_id, k = base, 2
        while seq_id in used:
            seq_id, k = f"{base}-{k}", k + 1
        used.add(seq_id)
        planned.append(_plan_one(seq_id, str(name), str(name), out_root, frames, quality, spp,
                                 variant, threads))
    return planned


def load_sweep(path) -> SweepFile:
    """Parse and check a sweep file (:class:`render.schema.SweepFile`; unknown keys are
    errors), with ``scenes = "presets"`` expanded into the preset names."""
    path = Path(path)
    if not path.is_file():
        raise RenderError(f"sweep file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise RenderError(f"sweep {path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RenderError(f"sweep {path} cannot be read as UTF-8 text ({exc}); a sweep is a "
                          "TOML file") from None

    try:
        sweep = SweepFile.model_validate(data)
    except ValidationError as exc:
        raise RenderError(f"sweep {path}: {error_line(exc, SweepFile)}") from None
    if sweep.scenes == "presets":
        sweep.scenes = scenes.presets()
    return sweep


def expand_sweep(path, out_root, *, frames=None, quality=None, variant=None, spp=None,
                 threads=None) -> list[PlannedSequence]:
    """Every sequence of the sweep file ``path``, into ``out_root/<id>/``, in a fixed order
    (scenes, then trajectories, then seeds). Keyword settings given (not None) override the
    sweep's ``[render]`` table. Raises :class:`RenderError` (or :class:`scenes.SceneError` for
    a scene the sweep makes impossible) naming what is wrong."""
    path = Path(path)
    sweep = load_sweep(path)
    r = sweep.render
    settings = _settings(frames if frames is not None else r.frames, quality or r.quality,
                         spp if spp is not None else r.spp, variant or r.variant)
    seed_list = sweep.seeds if isinstance(sweep.seeds, list) else None
    n_seeds = len(seed_list) if seed_list is not None else sweep.seeds
    if sweep.trajectories is not None:
        traj_items = [(str(k), v) for k, v in sweep.trajectories.items()]
    else:
        traj_items = [(None, None)]
    counts = f"{len(sweep.scenes)} scenes x {len(traj_items)} trajectories x {n_seeds} seeds"
    if not sweep.scenes or not traj_items or n_seeds == 0:
        raise RenderError(f"sweep {path} expands into zero sequences ({counts}); list at least "
                          "one scene, one trajectory (or leave [trajectories] out) and one seed")
    total = len(sweep.scenes) * len(traj_items) * n_seeds
    if total > MAX_SEQUENCES:
        raise RenderError(f"sweep {path} expands into {total} sequences ({counts}); a sweep has "
                          f"at most {MAX_SEQUENCES}: split it into several sweeps")
    planned, ids, names = [], set(), {}
    for source in sweep.scenes:
        table, where = _scene_table(source, path.parent)
        table = _merge(table, sweep.scene)
        scene_name = (table["name"] if isinstance(table.get("name"), str)
                      else Path(str(source)).stem)
        if scene_name in names:
            raise RenderError(f"sweep {path}: scenes {names[scene_name]!r} and {source!r} are "
                              f"both named {scene_name!r}; give the scene files distinct names")
        names[scene_name] = source
        for traj_name, segments in traj_items:
            for k in range(n_seeds):
                seed = (seed_list[k] if seed_list is not None
                        else derived_seed(sweep.seed, scene_name, traj_name or "", k))
                seq_id = _safe_id("-".join(p for p in (scene_name, traj_name) if p)) + f"-{k:03d}"
                if seq_id in ids:
                    raise RenderError(f"sweep {path}: two sequences get the id {seq_id!r}; "
                                      "rename a scene or trajectory")
                ids.add(seq_id)
                t = dict(table, name=scene_name, seed=seed)
                if segments is not None:
                    t["trajectory"] = copy.deepcopy(segments)
                try:
                    planned.append(_plan_one(seq_id, t, f"{where} (sweep {path.name})",
                                             out_root, *settings, threads))
                except scenes.SceneError as exc:
                    raise RenderError(f"sweep {path}: sequence {seq_id} (scene {source!r}"
                                      f"{', trajectory ' + traj_name if traj_name else ''}) is "
                                      f"impossible: {str(exc).removeprefix('<dict>: ')}") from None
    return planned
