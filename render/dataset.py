"""Many sequences: each one is a self-contained :class:`RenderJob`, run by an engine.

A job (:mod:`render.job`) names its scene, its output folder and its settings, and nothing
else: it can be pickled and run anywhere that has the project installed. :func:`render_dataset`
runs planned sequences (:mod:`render.sweep`) on an engine
(:mod:`render.engines`: ``local`` processes or ``ray`` tasks), skips those complete on disk,
resumes partial ones, retries failed ones a bounded number of times and keeps
``ROOT/manifest.jsonl`` (:mod:`render.manifest`) up to date. :func:`render_datasets` is the
``--scenes`` form that also writes ``ROOT/datasets.json``.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from .errors import RenderError
from .files import TMP_MARK, atomic_write_json, remove_stale_temporaries
from .job import RenderJob, run_job
from .lock import folder_lock
from .mitsuba_scene import DEFAULT_QUALITY
from .schema import ManifestRecord
from .sweep import plan_scenes

INJECTED_FAILURE = "injected failure (test hook)"


def run_task(job: RenderJob, inject_failure: bool = False) -> dict:
    """What an engine runs for one sequence (a worker process or a Ray task): :func:`run_job`
    plus the node it ran on. ``inject_failure`` (tests only) fails this attempt up front."""
    if inject_failure:
        raise RenderError(INJECTED_FAILURE)
    out = run_job(job)
    out["node"] = socket.gethostname()
    return out


def plan_jobs(scene_names, out_root, *, frames=None, quality=DEFAULT_QUALITY, variant=None,
              spp=None, jobs: int = 1) -> list[RenderJob]:
    """One job per scene, each into ``out_root/<scene name>`` (made unique); scenes are loaded
    here first so that a bad one fails before anything renders (see
    :func:`render.sweep.plan_scenes`, which this is the jobs of)."""
    threads = max(1, (os.cpu_count() or 1) // max(1, jobs)) if jobs > 1 else None
    return [p.job for p in plan_scenes(scene_names, out_root, frames=frames, quality=quality,
                                       variant=variant, spp=spp, threads=threads)]


@dataclass
class DatasetRun:
    """What :func:`render_dataset` did: the manifest records of this dataset's sequences."""

    root: Path
    records: list[dict]
    rendered: int    # sequences rendered (in full or the rest of a partial one) by this run
    skipped: int     # found complete on disk
    retried: int     # attempts repeated after a failure
    seconds: float

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.records if r["status"] != "done"]


def check_output_root(root) -> Path:
    """Create ``root`` when missing; raise :class:`RenderError` when it is a file or not
    writable from here."""
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise RenderError(f"--out {root} is a file; give a folder (created when missing)")
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = root / f".write-check{TMP_MARK}{os.getpid()}"  # a temporary: see below
        probe.write_bytes(b"")
        probe.unlink(missing_ok=True)
    except OSError as exc:
        raise RenderError(f"--out {root} cannot be written here ({exc.strerror or exc}); give "
                          "a folder this user can write") from None
    return root


def render_dataset(planned, root, *, engine: str = "local", jobs: int | None = None,
                   address: str | None = None, cpus_per_task: int = 1, retries: int = 2,
                   progress: bool = True) -> DatasetRun:
    """Render the planned sequences (:mod:`render.sweep`) into ``root/<id>/`` on ``engine``.

    Parameters
    ----------
    engine : ``"local"`` (``jobs`` worker processes; in this process when ``jobs`` is 1) or
        ``"ray"`` (one Ray task per sequence on the cluster at ``address``, ``"auto"`` or
        ``HOST:PORT``; a local cluster started here when None). See :mod:`render.engines`.
    jobs : sequences at a time (default: 1 for local, the cluster's CPUs / ``cpus_per_task``
        for ray).
    cpus_per_task : CPUs each Ray task reserves; Dr.Jit's threads in the task are capped to it.
    retries : a failed sequence is run again up to this many times, then recorded ``failed``
        while the others go on.

    A sequence whose folder holds its complete render (same fingerprint, every image) is
    skipped; a partial one is resumed. ``root/manifest.jsonl`` gets one line per sequence as it
    finishes. Raises :class:`RenderError` after all ran if any failed, naming each.

    The run holds ``root``'s write lock (:mod:`render.lock`): a second ``render_dataset`` (or
    ``p3p dataset``) into the same root is refused with :class:`RenderError` naming the holder.
    """
    t_start = time.perf_counter()
    if retries < 0:
        raise RenderError(f"--retries must be >= 0, got {retries}")
    if jobs is not None and jobs < 1:
        raise RenderError(f"--jobs must be >= 1, got {jobs}")
    planned = list(planned)
    if not planned:
        raise RenderError("no sequences to render")
    ids = [p.id for p in planned]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise RenderError(f"two sequences have the id {dup!r}")
    root = check_output_root(root)
    with folder_lock(root, "p3p dataset", RenderError):   # one writer per dataset root
        return _render_dataset(planned, root, ids, t_start, engine=engine, jobs=jobs,
                               address=address, cpus_per_task=cpus_per_task, retries=retries,
                               progress=progress)


def _fails_first_attempt(sequence_id: str) -> bool:
    """Whether the first attempt of a sequence is made to fail: never (tests replace this to
    exercise the retries)."""
    return False


def _after_sequence(finished: int) -> None:
    """Called each time a sequence is recorded, with how many have finished (tests replace this
    to interrupt a run)."""


def _render_dataset(planned, root, ids, t_start, *, engine, jobs, address, cpus_per_task,
                    retries, progress) -> DatasetRun:
    from .engines import make_engine
    from .manifest import Manifest
    from .sequence import completed_render

    remove_stale_temporaries(root)  # what a killed run was writing (the lock is ours)
    manifest = Manifest(root, ids)

    def record(p, status, *, error=None, result=None, attempts=0, seconds=None, node=None):
        result = result or {}
        return ManifestRecord(
            id=p.id, out_dir=os.path.relpath(p.job.out_dir, root), scene=p.source,
            scene_sha256=p.scene_sha256, seed=p.seed, status=status, error=error,
            frames=result.get("frames"), rendered=result.get("rendered", 0),
            seconds=round(seconds if seconds is not None else result.get("seconds", 0.0), 3),
            node=result.get("node", node), attempts=attempts, variant=result.get("variant"),
            fingerprint=p.fingerprint).record()

    todo, skipped, changed = [], 0, False
    for p in planned:
        meta = completed_render(p.job.out_dir, p.fingerprint)
        if meta is None:
            todo.append(p)
            if (manifest.get(p.id) or {}).get("status") == "done":
                del manifest.records[p.id]  # no longer complete on disk: it is redone
                changed = True
            continue
        skipped += 1
        _remove_stale_lock(p.job.out_dir)
        old = manifest.get(p.id)
        if not (old and old.get("status") == "done" and old.get("fingerprint") == p.fingerprint
                and old.get("scene_sha256") == p.scene_sha256):
            # complete on disk but not (or not so) in the manifest: a run stopped in between
            manifest.records[p.id] = record(
                p, "done", result={"frames": meta.get("frames"), "rendered": 0,
                                   "variant": meta.get("variant"), "node": meta.get("node")},
                seconds=meta.get("render_seconds", 0.0))
            changed = True
    if changed:
        manifest.write()

    run = DatasetRun(root, [], 0, skipped, 0, 0.0)
    bar = None
    if todo:
        eng = make_engine(engine, jobs=jobs, address=address, cpus_per_task=cpus_per_task,
                          variant=planned[0].job.variant)
        queue = [(p, 1) for p in todo]
        inflight: dict = {}  # handle -> (planned, attempt, start time)
        n_done = n_failed = 0

        def show(bar, running):
            if bar is not None:
                bar.set_postfix_str(f"done {skipped + n_done}, failed {n_failed}, "
                                    f"running {running}", refresh=True)

        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(planned), initial=skipped, unit="seq", desc="dataset",
                       dynamic_ncols=True)
        try:
            eng.check_root(root)
            while queue or inflight:
                while queue and len(inflight) < eng.slots:
                    p, attempt = queue.pop(0)
                    # absolute: a worker's working folder need not be this one
                    job = dataclasses.replace(p.job, threads=eng.threads,
                                              out_dir=os.path.abspath(p.job.out_dir))
                    h = eng.submit(run_task, job, attempt == 1 and _fails_first_attempt(p.id))
                    inflight[h] = (p, attempt, time.perf_counter())
                show(bar, len(inflight))
                for h, ok, value in eng.wait(list(inflight), timeout=0.5):
                    p, attempt, t0 = inflight.pop(h)
                    if ok:
                        manifest.set(record(p, "done", result=value, attempts=attempt))
                        n_done += 1
                    elif attempt <= retries:
                        run.retried += 1
                        queue.append((p, attempt + 1))
                        continue
                    else:
                        error, node = value
                        manifest.set(record(p, "failed", error=error, attempts=attempt,
                                            seconds=time.perf_counter() - t0, node=node))
                        n_failed += 1
                    if bar is not None:
                        bar.update(1)
                        show(bar, len(inflight))
                    _after_sequence(n_done + n_failed)
        except BaseException:
            eng.cancel(list(inflight))
            raise
        finally:
            if bar is not None:
                show(bar, 0)
                bar.close()
            eng.close()
        run.rendered = n_done
    run.records = [manifest.get(p.id) for p in planned]
    run.seconds = time.perf_counter() - t_start
    failed = run.failed
    if failed:
        raise RenderError(f"{len(failed)} of {len(planned)} sequences failed: "
                          + "; ".join(f"{r['id']}: {r['error']}" for r in failed)
                          + f" (see {manifest.path}; rerun the same command to retry them)")
    return run


def _remove_stale_lock(folder) -> None:
    """A complete sequence whose writer was killed before it let go of its folder keeps a
    stale lock: take it over and let go (a live writer's lock is left to it)."""
    from .lock import LOCK_NAME

    if (Path(folder) / LOCK_NAME).exists():
        try:
            with folder_lock(folder, "p3p dataset", RenderError):
                pass
        except RenderError:
            pass


def render_datasets(scene_names, out_root, *, jobs: int = 1, frames=None,
                    quality=DEFAULT_QUALITY, variant=None, spp=None, progress: bool = True,
                    engine: str = "local", address: str | None = None, cpus_per_task: int = 1,
                    retries: int = 2) -> list[dict]:
    """Render several scenes into ``out_root/<scene name>``, ``jobs`` at a time (see
    :func:`render_dataset` for the engines, skipping, retries and the manifest).

    Writes ``out_root/datasets.json`` listing the sequences. Raises :class:`RenderError` after
    all jobs ran if any failed, naming each failed scene and its error.
    """
    if jobs is not None and jobs < 1:
        raise RenderError(f"--jobs must be >= 1, got {jobs}")
    planned = plan_scenes(scene_names, out_root, frames=frames, quality=quality,
                          variant=variant, spp=spp)
    root = check_output_root(out_root)
    with folder_lock(root, "p3p dataset", RenderError):   # datasets.json too
        return _render_datasets(planned, out_root, engine=engine, jobs=jobs, address=address,
                                cpus_per_task=cpus_per_task, retries=retries, progress=progress)


def _render_datasets(planned, out_root, **engine) -> list[dict]:
    error = None
    try:
        run = render_dataset(planned, out_root, **engine)
        records = run.records
    except RenderError as exc:
        from .manifest import Manifest

        if not (Path(out_root) / "manifest.jsonl").exists():
            raise
        error = exc
        m = Manifest(out_root, [p.id for p in planned])
        records = [m.get(p.id) for p in planned]
    results = [{"scene": p.source, "out_dir": p.job.out_dir, "frames": r.get("frames"),
                "rendered": r.get("rendered"), "variant": r.get("variant"),
                "seconds": r.get("seconds"), "node": r.get("node")}
               for p, r in zip(planned, records) if r and r.get("status") == "done"]
    failures = [f"{r['id']}: {r.get('error')}" for r in records
                if r and r.get("status") != "done"]
    atomic_write_json(Path(out_root) / "datasets.json",
                      {"sequences": results, "jobs": [asdict(p.job) for p in planned],
                       "failed": failures})
    if error is not None:
        raise error
    return results
