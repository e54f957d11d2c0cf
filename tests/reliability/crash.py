"""The crash harness: run a stage as a subprocess, SIGKILL it at chosen or random points, rerun
it, and compare what it left with an uninterrupted run's files.

A *kill point* is either an event of :mod:`tests.reliability.killer` (a file operation of the
stage, with ``before``, ``after`` or ``mid`` write) or a moment: a delay after the stage's first
file operation, drawn within the time an uninterrupted run spends writing.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .killer import MODES

KILLER = Path(__file__).with_name("killer.py")
PROJECT = Path(__file__).resolve().parents[2]

#: A scene that renders in about a second: the paper's layout, large tags, 320 x 240, no props.
TINY_SCENE = """
name = "tiny"
seed = 2
layout = { kind = "circle", radius_m = 1.0, t = [4.3, -4.0, -0.3] }
tags = { family = "tag36h11", ids = [0, 1, 2], size_m = 0.5 }
camera = { width = 320, height = 240, fov_x_deg = 70.0 }
look = { min_tag_px = 2.0, margin_px = 1.0 }
background = { props = 0 }

[[trajectory]]
kind = "radial"
theta_deg = 90
height_R = 2.5
rho_from_R = 0.7
rho_to_R = 1.3
back = false
speed_R = 0.05
"""

#: Two sequences of the tiny scene (two seeds), five frames each.
TINY_SWEEP = """
scenes = ["tiny.toml"]
seeds = 2

[render]
frames = 5
spp = 1
"""

RENDER_ARGS = ["render", "--scene", "tiny.toml", "--out", "ds", "--frames", "8", "--spp", "1",
               "--no-progress"]
DETECT_ARGS = ["detect", "ds", "--no-progress"]
TRACK_ARGS = ["track", "ds", "--methods", "rieck", "grunert", "--smooth", "--no-progress"]
DATASET_ARGS = ["dataset", "--sweep", "sweep.toml", "--out", "ds", "--no-progress"]

#: Run statistics, not results: how long the run took and how much of it this run did. They
#: are compared after blanking; every other byte must be equal.
RUN_STATISTICS = {"metadata.json": ("render_seconds",),
                  "manifest.jsonl": ("seconds", "rendered", "attempts"),
                  "datasets.json": ("seconds", "rendered")}
#: The key that must not repeat within a jsonl file.
RECORD_KEY = {"manifest.jsonl": "id"}


@dataclass
class Event:
    n: int
    kind: str
    t: float
    path: str


@dataclass
class Run:
    returncode: int
    stderr: str
    events: list[Event]

    @property
    def span(self) -> float:
        """Seconds from the first file operation to the last."""
        return self.events[-1].t - self.events[0].t if self.events else 0.0


@dataclass
class KillPoint:
    event: int | None = None     # kill at this event of the killer's log ...
    when: str | None = None      # ... before / after / mid
    delay: float | None = None   # ... or this many seconds after the first event

    def __str__(self) -> str:
        if self.event is not None:
            return f"event {self.event} ({self.when})"
        return f"{self.delay:.3f} s after the first file operation"


@dataclass
class Outcome:
    plan: list[KillPoint]
    killed: list[bool] = field(default_factory=list)   # whether each point was reached

    @property
    def kills(self) -> int:
        return sum(self.killed)


def run_stage(workdir: Path, args: list[str], point: KillPoint | None = None,
              timeout: float = 180.0) -> Run:
    """One ``p3p`` command in ``workdir`` through the killer, its events under ``workdir/ds``."""
    log = workdir / f".events-{time.monotonic_ns()}.log"
    cmd = [sys.executable, str(KILLER), str(workdir / "ds"), str(log)]
    if point is not None and point.event is not None:
        cmd.append(f"{point.event}:{point.when}")
    cmd += ["--", *args]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(PROJECT), os.environ.get("PYTHONPATH")) if p))
    proc = subprocess.Popen(cmd, cwd=workdir, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    if point is not None and point.delay is not None:
        deadline = time.monotonic() + timeout
        while proc.poll() is None and not _events(log) and time.monotonic() < deadline:
            time.sleep(0.002)
        time.sleep(point.delay)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
    try:
        _, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    events = _events(log)
    log.unlink(missing_ok=True)
    return Run(proc.returncode, stderr, events)


def _events(log: Path) -> list[Event]:
    if not log.exists():
        return []
    out = []
    for line in log.read_text().splitlines():
        parts = line.split(" ", 3)
        if len(parts) == 4:  # a line the kill cut short is left out
            out.append(Event(int(parts[0]), parts[1], float(parts[2]), parts[3]))
    return out


def draw_plan(reference: Run, rng: random.Random, kills: int) -> list[KillPoint]:
    """``kills`` kill points: the first at a random event of the uninterrupted run (the first
    run of a chain repeats its operations exactly, so the point is always reached), the others
    at random moments of the resumed runs."""
    e = rng.choice(reference.events)
    plan = [KillPoint(event=e.n, when=rng.choice(MODES[e.kind]))]
    for _ in range(kills - 1):
        plan.append(KillPoint(delay=rng.uniform(0.0, max(reference.span, 0.05))))
    return plan


def crash_and_resume(workdir: Path, args: list[str], plan: list[KillPoint]) -> tuple[Outcome, Run]:
    """Run the stage under each kill point in turn, then once more uninterrupted."""
    outcome = Outcome(plan)
    for point in plan:
        r = run_stage(workdir, args, point)
        if r.returncode == -signal.SIGKILL:
            outcome.killed.append(True)
            continue
        # only a moment can come after the run finished; an event is always reached
        assert point.event is None, (f"kill point {point} was not reached: {r.returncode}, "
                                     f"{r.stderr}")
        assert r.returncode == 0, f"run under {point} failed: {r.stderr}"
        outcome.killed.append(False)
    final = run_stage(workdir, args)
    return outcome, final


def copy_dataset(src: Path, workdir: Path) -> None:
    workdir.mkdir(parents=True, exist_ok=True)
    for name in ("tiny.toml", "sweep.toml"):
        if (src.parent / name).exists():
            shutil.copy(src.parent / name, workdir / name)
    if src.exists():
        shutil.copytree(src, workdir / "ds")


# -- comparing what a run left ------------------------------------------------------------------
def files(root: Path) -> dict[str, Path]:
    return {str(p.relative_to(root)): p for p in sorted(root.rglob("*")) if p.is_file()}


def _blank(obj, keys):
    if isinstance(obj, dict):
        return {k: ("<run statistic>" if k in keys else _blank(v, keys)) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_blank(v, keys) for v in obj]
    return obj


def comparable(path: Path) -> bytes:
    """The file's bytes; for a file with run statistics, its records with those blanked."""
    data = path.read_bytes()
    keys = RUN_STATISTICS.get(path.name)
    if keys is None:
        return data
    if path.suffix == ".jsonl":
        return b"".join(json.dumps(_blank(json.loads(line), keys)).encode() + b"\n"
                        for line in data.splitlines())
    return json.dumps(_blank(json.loads(data), keys)).encode()


def check_jsonl(path: Path) -> None:
    """Every line complete (newline-terminated JSON object) and no record twice."""
    data = path.read_bytes()
    assert data == b"" or data.endswith(b"\n"), f"{path}: the last line is cut short"
    key = RECORD_KEY.get(path.name, "index")
    seen = set()
    for n, line in enumerate(data.splitlines(), 1):
        rec = json.loads(line)  # a truncated line fails here
        assert isinstance(rec, dict), f"{path} line {n} is not an object"
        assert rec[key] not in seen, f"{path} line {n}: {key} {rec[key]!r} is there twice"
        seen.add(rec[key])


def assert_same_files(reference: Path, got: Path, context: str) -> None:
    ref, out = files(reference), files(got)
    extra, missing = sorted(set(out) - set(ref)), sorted(set(ref) - set(out))
    assert not extra and not missing, (f"{context}: files left over {extra}, files missing "
                                       f"{missing}")
    for rel, path in out.items():
        if path.suffix == ".jsonl":
            check_jsonl(path)
        assert comparable(path) == comparable(ref[rel]), f"{context}: {rel} differs"
