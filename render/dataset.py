"""Many sequences: each one is a self-contained :class:`RenderJob`, run in parallel processes.

A job names its scene (preset name or TOML path), its output folder and its settings, and
nothing else: it can be pickled and run anywhere that has the project installed, which is what a
distributed engine would need later. Jobs resume like single renders do.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

import scenes

from .errors import RenderError
from .files import atomic_write_json


@dataclass(frozen=True)
class RenderJob:
    scene: str
    out_dir: str
    frames: int | None = None
    quality: str = "clean"
    variant: str | None = None
    spp: int | None = None
    threads: int | None = None


def run_job(job: RenderJob, progress: bool = False) -> dict:
    """Render one job (in this process); returns a JSON-able summary."""
    from .sequence import render_sequence

    r = render_sequence(job.scene, job.out_dir, frames=job.frames, quality=job.quality,
                        variant=job.variant, spp=job.spp, threads=job.threads, progress=progress)
    return {"scene": job.scene, "out_dir": str(r.out_dir), "frames": r.frames,
            "rendered": r.rendered, "skipped": r.skipped, "variant": r.variant,
            "seconds": round(r.seconds, 3)}


def plan_jobs(scene_names, out_root, *, frames=None, quality="clean", variant=None, spp=None,
              jobs: int = 1) -> list[RenderJob]:
    """One job per scene, each into ``out_root/<scene name>`` (made unique); scenes are loaded
    here first so that a bad one fails before anything renders."""
    if not scene_names:
        raise RenderError("--scenes is empty: name one or more presets or TOML files")
    threads = max(1, (os.cpu_count() or 1) // max(1, jobs)) if jobs > 1 else None
    planned, used = [], set()
    for name in scene_names:
        scene = scenes.load(name)
        base = scene.name or Path(str(name)).stem
        folder, k = base, 2
        while folder in used:
            folder, k = f"{base}-{k}", k + 1
        used.add(folder)
        planned.append(RenderJob(str(name), str(Path(out_root) / folder), frames, quality,
                                 variant, spp, threads))
    return planned


def render_datasets(scene_names, out_root, *, jobs: int = 1, frames=None, quality="clean",
                    variant=None, spp=None, progress: bool = True) -> list[dict]:
    """Render several scenes into ``out_root``, ``jobs`` processes at a time.

    Writes ``out_root/datasets.json`` listing the sequences. Raises :class:`RenderError` after
    all jobs ran if any failed, naming each failed scene and its error.
    """
    if jobs < 1:
        raise RenderError(f"--jobs must be >= 1, got {jobs}")
    planned = plan_jobs(scene_names, out_root, frames=frames, quality=quality, variant=variant,
                        spp=spp, jobs=jobs)
    Path(out_root).mkdir(parents=True, exist_ok=True)
    results, failures = [None] * len(planned), []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(planned), unit="sequence", desc="datasets")
    try:
        if jobs == 1:
            for i, job in enumerate(planned):
                try:
                    results[i] = run_job(job, progress=progress)
                except (RenderError, scenes.SceneError) as exc:
                    failures.append(f"{job.scene}: {exc}")
                if bar is not None:
                    bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
                futures = {pool.submit(run_job, job): i for i, job in enumerate(planned)}
                for fut in as_completed(futures):
                    i = futures[fut]
                    try:
                        results[i] = fut.result()
                    except (RenderError, scenes.SceneError) as exc:
                        failures.append(f"{planned[i].scene}: {exc}")
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    atomic_write_json(Path(out_root) / "datasets.json",
                      {"sequences": [r for r in results if r is not None],
                       "jobs": [asdict(j) for j in planned], "failed": failures})
    if failures:
        raise RenderError(f"{len(failures)} of {len(planned)} sequences failed: "
                          + "; ".join(failures))
    return results
