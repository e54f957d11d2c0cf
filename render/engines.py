"""Where a dataset's sequences run: ``local`` worker processes or ``ray`` tasks.

An engine runs :func:`render.dataset.run_task` on :class:`render.dataset.RenderJob` s, a few at a
time (``slots``), and reports each outcome; :func:`render.dataset.render_dataset` does the rest
(skipping, retries, the manifest, the progress bar). Both engines run the same function on the
same jobs, so they write the same images.

``local``: ``jobs`` processes (spawned) on this machine, each rendering with
``cpu_count // jobs`` Dr.Jit threads; in this process when ``jobs`` is 1. A worker ends when the
process that started it ends, also when that one is killed (:func:`die_with_parent`).

``ray``: one Ray task per sequence. ``address=None`` starts a Ray instance on this machine for
the run (``jobs`` x ``cpus_per_task`` CPUs, no dashboard, listening on 127.0.0.1 only) and stops
it afterwards; ``"auto"``
or ``"HOST:PORT"`` joins a running cluster (``ray start --head`` on one node, ``ray start
--address HEAD:6379`` on the others). Each task reserves ``cpus_per_task`` CPUs, and one GPU when
the variant is ``cuda_ad_rgb`` (so those tasks go to GPU nodes), and caps Dr.Jit's thread pool to
its CPUs so that tasks do not oversubscribe a node. On a cluster:

- every node needs this project and its dependencies installed (``pip install .[cluster]``),
  the same versions as the driver's (a task imports ``render`` there);
- the output root must be one shared filesystem mounted at the same path on every node (NFS,
  CephFS, Lustre, ...): tasks write ``ROOT/<id>/`` where they run. Before submitting anything
  the engine writes a token file into ROOT and runs a probe on every alive node that must see it
  and write next to it; a node that cannot is an error that names it. Scene files need not be
  shared: a job carries its scene table.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
from concurrent.futures.process import BrokenProcessPool
import os
import socket
import sys
import uuid
from pathlib import Path

from .errors import RenderError

ENGINES = ("local", "ray")
RAY_MISSING = ("--engine ray needs Ray, which is not installed: pip install 'p3p-danger[cluster]' "
               "(or pip install ray), or use --engine local")
PROJECT_ROOT = Path(__file__).resolve().parent.parent  # holds render/, scenes/, ...


def make_engine(name: str, *, jobs: int | None = None, address: str | None = None,
                cpus_per_task: int = 1, variant: str | None = None):
    if name not in ENGINES:
        raise RenderError(f"--engine {name!r} is unknown; use one of {', '.join(ENGINES)}")
    if cpus_per_task < 1:
        raise RenderError(f"--cpus-per-task must be >= 1, got {cpus_per_task}")
    if name == "local":
        if address is not None:
            raise RenderError("--address is for --engine ray; leave it out with --engine local")
        return LocalEngine(jobs or 1)
    return RayEngine(address=address, jobs=jobs, cpus_per_task=cpus_per_task,
                     gpu=variant == "cuda_ad_rgb")


def _error_text(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class LocalEngine:
    """``jobs`` spawned processes on this machine (this process when ``jobs`` is 1)."""

    def __init__(self, jobs: int):
        self.slots = jobs
        self.threads = max(1, (os.cpu_count() or 1) // jobs) if jobs > 1 else None
        self._pool = None

    def check_root(self, root) -> None:
        """Workers are on this machine: the driver's check of ``root`` holds for them."""

    def submit(self, fn, *args):
        if self.slots == 1:
            fut = cf.Future()
            try:
                fut.set_result(fn(*args))
            except Exception as exc:  # KeyboardInterrupt goes on up
                fut.set_exception(exc)
            return fut
        if self._pool is None:
            from multiprocessing import get_context

            with capped_native_threads(self.threads):  # the workers start with these
                self._pool = cf.ProcessPoolExecutor(max_workers=self.slots,
                                                    mp_context=get_context("spawn"),
                                                    initializer=die_with_parent,
                                                    initargs=(os.getpid(),))
                # start every worker now, while the environment holds the caps
                try:
                    for f in [self._pool.submit(os.getpid) for _ in range(self.slots)]:
                        f.result()
                except BrokenProcessPool as exc:
                    self._pool = None
                    raise RenderError(f"the local worker processes did not start ({exc}); "
                                      "a script that calls this must guard its top level with "
                                      "if __name__ == '__main__'") from None
        return self._pool.submit(fn, *args)

    def wait(self, handles, timeout: float):
        """[(handle, True, result) or (handle, False, (error text, node))] of those finished."""
        done, _ = cf.wait(handles, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        out = []
        for fut in done:
            exc = fut.exception()
            if exc is None:
                out.append((fut, True, fut.result()))
            else:
                if isinstance(exc, BrokenProcessPool):
                    self._pool = None  # a worker died: the next submit starts a fresh pool
                out.append((fut, False, (_error_text(exc), socket.gethostname())))
        return out

    def cancel(self, handles) -> None:
        for fut in handles:
            fut.cancel()
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def die_with_parent(parent_pid: int) -> None:
    """In a local worker: end this process when the driver that started it ends, however it
    ends (SIGKILL included), so that no orphan goes on writing a sequence (and holding its lock)
    that a rerun of the driver would then find busy. Linux: the kernel's parent-death signal;
    elsewhere a thread that watches the parent."""
    import signal
    import threading
    import time

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0:  # 1: PR_SET_PDEATHSIG
            if os.getppid() != parent_pid:  # the driver ended before the signal was set
                os._exit(1)
            return
    except (OSError, AttributeError):
        pass

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(0.2)
        os._exit(1)
    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


NATIVE_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _environment(**values):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def capped_native_threads(n: int):
    """While worker processes start: BLAS and OpenMP pools of ``n`` threads in them (what Ray
    does for its tasks), so that numpy in N workers does not run N x cores threads."""
    return _environment(**{k: str(n) for k in NATIVE_THREAD_VARIABLES})


@contextlib.contextmanager
def project_on_pythonpath():
    """PYTHONPATH with this checkout first while a local Ray instance starts: its processes
    inherit it, so workers (started ahead, before any task) import this ``render`` even when the
    project is not installed."""
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(PROJECT_ROOT), old) if p)
    try:
        yield
    finally:
        if old is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = old


LOOPBACK_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def _import_ray(loopback_only: bool = False):
    """``import ray``; with ``loopback_only`` (a Ray instance for this machine alone) and Ray
    not imported yet, Ray's processes advertise and listen on 127.0.0.1 only: Ray reads
    ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` at import, as on macOS, where a single-machine
    instance is the default."""
    if loopback_only and "ray" not in sys.modules:
        os.environ.setdefault(LOOPBACK_ONLY, "0")
    try:
        import ray
    except ImportError:
        raise RenderError(RAY_MISSING) from None
    return ray


def probe_root(token_path: str) -> tuple[str, str | None]:
    """Runs on a node: (host name, None) when ``token_path`` is there and a file can be written
    beside it, else (host name, what went wrong)."""
    host = socket.gethostname()
    token = Path(token_path)
    if not token.exists():
        return host, f"{token.parent} is not this node's view of the driver's folder"
    probe = token.with_name(f"{token.name}-{host}-{os.getpid()}")
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        return host, f"cannot write in {token.parent} ({exc.strerror or exc})"
    return host, None


class RayEngine:
    """One Ray task per sequence on a running cluster (``address``) or on a local one."""

    def __init__(self, *, address: str | None, jobs: int | None, cpus_per_task: int,
                 gpu: bool):
        import logging

        ray = _import_ray(loopback_only=address is None)
        self.ray = ray
        self.cpus = int(cpus_per_task)
        self.gpus = 1 if gpu else 0
        self.threads = self.cpus  # Dr.Jit's thread pool in a task: its CPU share
        self.started = False
        if not ray.is_initialized():
            kw = dict(include_dashboard=False, log_to_driver=False,
                      logging_level=logging.WARNING)
            if address is None:  # a local instance for this run
                with project_on_pythonpath():
                    # "local": a new instance, never one that `ray start` left running here
                    ray.init(address="local", num_cpus=(jobs or os.cpu_count() or 1) * self.cpus,
                             **kw)
            else:
                try:
                    ray.init(address=address, **kw)
                except (ConnectionError, RuntimeError, ValueError) as exc:
                    raise RenderError(f"--address {address}: cannot join a Ray cluster there "
                                      f"({_error_text(exc)}); start one with `ray start "
                                      "--head`, or leave --address out to start a local "
                                      "one") from None
            self.started = True
        total = ray.cluster_resources()
        if self.gpus and total.get("GPU", 0) < 1:
            self.close()
            raise RenderError("--variant cuda_ad_rgb needs a GPU per task and the Ray cluster "
                              "has none; use llvm_ad_rgb or add GPU nodes")
        if total.get("CPU", 0) < self.cpus:
            self.close()
            raise RenderError(f"--cpus-per-task {self.cpus}: the Ray cluster has only "
                              f"{total.get('CPU', 0):g} CPUs")
        self.slots = jobs or max(1, int(total.get("CPU", 1) // self.cpus))
        self._remote = {}

    def _fn(self, fn, **options):
        key = (fn, tuple(sorted(options.items())))
        if key not in self._remote:
            self._remote[key] = self.ray.remote(fn).options(**options)
        return self._remote[key]

    def check_root(self, root) -> None:
        """Every alive node must see ``root`` (the driver's token file in it) and write there."""
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        ray = self.ray
        token = Path(root).resolve() / f".reach-check-{uuid.uuid4().hex[:12]}"
        token.write_bytes(b"")
        try:
            refs = [self._fn(probe_root, num_cpus=0, max_retries=0,
                             scheduling_strategy=NodeAffinitySchedulingStrategy(
                                 n["NodeID"], soft=False)).remote(str(token))
                    for n in ray.nodes() if n.get("Alive")]
            ready, missing = ray.wait(refs, num_returns=len(refs), timeout=120)
            bad = [f"{host}: {why}" for host, why in ray.get(ready) if why]
        finally:
            token.unlink(missing_ok=True)
        if bad:
            raise RenderError(f"--out {root} is not reachable from every Ray node ("
                              + "; ".join(bad) + "); the output root must be a shared "
                              "filesystem mounted at the same path on every node")
        if missing:
            raise RenderError(f"--out {root}: {len(missing)} Ray node(s) did not answer the "
                              "check that they can write there within 120 s")

    def submit(self, fn, *args):
        return self._fn(fn, num_cpus=self.cpus, num_gpus=self.gpus, max_retries=0).remote(*args)

    def wait(self, handles, timeout: float):
        ray = self.ray
        if not handles:
            return []
        ready, rest = ray.wait(handles, num_returns=1, timeout=timeout)
        if ready and rest:
            more, _ = ray.wait(rest, num_returns=len(rest), timeout=0)
            ready += more
        out = []
        for ref in ready:
            try:
                out.append((ref, True, ray.get(ref)))
            except ray.exceptions.RayTaskError as exc:
                cause = getattr(exc, "cause", None) or exc
                out.append((ref, False, (_error_text(cause), getattr(exc, "ip", None))))
            except ray.exceptions.RayError as exc:  # worker died, node lost, cancelled
                out.append((ref, False, (_error_text(exc), None)))
        return out

    def cancel(self, handles) -> None:
        for ref in handles:
            try:
                self.ray.cancel(ref, force=True)
            except Exception:  # pragma: no cover - already finished or gone
                pass

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()
            self.started = False
