"""One sequence to render, self-contained: it can be pickled and run wherever the project is
installed (a worker process, a Ray task)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import scenes

from .mitsuba_scene import DEFAULT_QUALITY
from .sequence import render_sequence


@dataclass(frozen=True)
class RenderJob:
    """A scene (preset name, TOML path, or the scene table itself), where to write it, and the
    settings of :func:`render.render_sequence`."""

    scene: str | dict
    out_dir: str
    frames: int | None = None
    quality: str = DEFAULT_QUALITY
    variant: str | None = None
    spp: int | None = None
    threads: int | None = None
    source: str | None = None  # where a scene table came from (metadata.json's scene_source)


def run_job(job: RenderJob, progress: bool = False) -> dict:
    """Render one job (in this process); returns a JSON-able summary."""
    scene = job.scene
    if isinstance(scene, dict):
        scene = scenes.load(scene)
        if job.source:
            scene = dataclasses.replace(scene, source=job.source)
    r = render_sequence(scene, job.out_dir, frames=job.frames, quality=job.quality,
                        variant=job.variant, spp=job.spp, threads=job.threads, progress=progress)
    return {"scene": job.source or job.scene, "out_dir": str(r.out_dir), "frames": r.frames,
            "rendered": r.rendered, "skipped": r.skipped, "variant": r.variant,
            "seconds": round(r.seconds, 3)}
