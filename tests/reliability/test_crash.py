"""Crash safety: render, detect, track and the local dataset engine killed with SIGKILL at
random points; the rerun finishes with the files of an uninterrupted run, byte for byte (run
statistics such as seconds aside), with no partial, duplicated or left-over record or file.

The default suite kills each stage once at a random file operation, and at the points where a
rerun once went wrong; ``-m slow`` runs chains of up to four kills (a random file operation,
then random moments of the resumed runs), kills at every kind of file operation each stage
does, and kills ``p3p dataset --jobs 2``. Set ``P3P_CRASH_SEED`` to draw other points."""

import os
import random

import pytest

from .crash import (DATASET_ARGS, DETECT_ARGS, RENDER_ARGS, TINY_SCENE, TINY_SWEEP, TRACK_ARGS,
                    KillPoint, assert_same_files, copy_dataset, crash_and_resume, draw_plan,
                    run_stage)
from .killer import MODES

SEED = int(os.environ.get("P3P_CRASH_SEED", "17"))
ARGS = {"render": RENDER_ARGS, "detect": DETECT_ARGS, "track": TRACK_ARGS,
        "dataset": DATASET_ARGS}


def start_from(inputs, stage, workdir):
    """A work folder holding what the stage starts from: the scene files, and the previous
    stage's output for detect and track."""
    before = {"detect": "render", "track": "detect"}.get(stage)
    if before is None:
        workdir.mkdir(parents=True)
        (workdir / "tiny.toml").write_text(TINY_SCENE)
        (workdir / "sweep.toml").write_text(TINY_SWEEP)
    else:
        copy_dataset(inputs[before] / "ds", workdir)


def uninterrupted(inputs, stage, workdir, args=None):
    """The stage run once without a kill, now (so on the code the killed runs use): its
    folder, and its file operations to draw kill points from."""
    start_from(inputs, stage, workdir)
    run = run_stage(workdir, args or ARGS[stage])
    assert run.returncode == 0, f"uninterrupted {stage} failed: {run.stderr}"
    assert run.events, f"{stage} wrote nothing under ds/"
    return workdir / "ds", run


def crash_test(inputs, stage, tmp_path, plan, expected, args=None):
    work = tmp_path / stage
    start_from(inputs, stage, work)
    outcome, final = crash_and_resume(work, args or ARGS[stage], plan)
    context = f"{stage} killed at " + ", ".join(map(str, plan))
    assert final.returncode == 0, f"{context}: the rerun failed: {final.stderr}"
    assert_same_files(expected, work / "ds", context)
    return outcome


@pytest.fixture(scope="module")
def references(inputs, tmp_path_factory):
    """Each stage run once uninterrupted for the module's default tests (made when first
    asked for; render, detect and track are the session's inputs): {stage: (folder, Run)}."""
    cache = {stage: (inputs[stage] / "ds", run) for stage, run in inputs["runs"].items()}

    def get(stage):
        if stage not in cache:
            cache[stage] = uninterrupted(inputs, stage, tmp_path_factory.mktemp(stage) / "work")
        return cache[stage]
    return get


@pytest.mark.parametrize("stage", list(ARGS))
def test_a_stage_killed_at_a_random_point_resumes_to_the_files_of_an_uninterrupted_run(
        inputs, references, stage, tmp_path):
    expected, reference = references(stage)
    rng = random.Random(f"{SEED}:{stage}")
    outcome = crash_test(inputs, stage, tmp_path, draw_plan(reference, rng, 1), expected)
    assert outcome.killed == [True]  # a kill point at an event is always reached


def _last(kind, suffix):
    return lambda events: [e for e in events if e.kind == kind and e.path.endswith(suffix)][-1]


def _first(kind, part):
    return lambda events: next(e for e in events if e.kind == kind and part in e.path)


def _last_in(kind, part):
    return lambda events: [e for e in events if e.kind == kind and part in e.path][-1]


# Kill points where a rerun once went wrong (each fixed in the stage's code).
ONCE_BROKEN = {
    # (the lock's record cut short, which refused every later writer: tests/render/test_lock.py)
    # every image there, metadata.json not yet complete: the rerun dropped the variant
    "render stopped before its last metadata": ("render", _last("replace", "metadata.json"),
                                                "before"),
    # a sequence complete, its lock not yet let go, its manifest line not yet written: the
    # rerun recorded no node, and left the stale lock in the sequence's folder
    "dataset stopped before a manifest line": ("dataset", _first("unlink", "/.p3p.lock"),
                                               "before"),
    # a sequence's images all there, its metadata not yet complete: the manifest lost the variant
    "dataset stopped before a sequence's last metadata": (
        "dataset", _last_in("open", "tiny-000/.metadata.json"), "before"),
    # an estimate's temporary written: it stayed in estimates/ after the rerun
    "track stopped in a temporary": ("track", _first("open", "estimates/."), "after"),
}


@pytest.mark.parametrize("case", list(ONCE_BROKEN))
def test_the_kill_points_that_once_broke_a_rerun(inputs, references, case, tmp_path):
    stage, pick, when = ONCE_BROKEN[case]
    expected, reference = references(stage)
    point = KillPoint(event=pick(reference.events).n, when=when)
    outcome = crash_test(inputs, stage, tmp_path, [point], expected)
    assert outcome.killed == [True]


@pytest.mark.slow
@pytest.mark.parametrize("chain", range(6))
@pytest.mark.parametrize("stage", list(ARGS))
def test_more_kill_chains(inputs, stage, chain, tmp_path):
    expected, reference = uninterrupted(inputs, stage, tmp_path / "uninterrupted")
    rng = random.Random(f"{SEED}:{stage}:{chain}")
    crash_test(inputs, stage, tmp_path, draw_plan(reference, rng, rng.randint(1, 4)), expected)


@pytest.mark.slow
@pytest.mark.parametrize("stage", list(ARGS))
def test_every_kind_of_file_operation_is_a_safe_kill_point(inputs, stage, tmp_path):
    """For each kind of operation the stage does on each kind of file (its first, a middle and
    its last occurrence), a kill before, after and in the middle of it."""
    expected, reference = uninterrupted(inputs, stage, tmp_path / "uninterrupted")
    groups: dict = {}
    for e in reference.events:
        groups.setdefault((e.kind, _file_kind(e.path)), []).append(e)
    points = []
    for (kind, _), group in sorted(groups.items()):
        for e in {group[0].n: group[0], group[len(group) // 2].n: group[len(group) // 2],
                  group[-1].n: group[-1]}.values():
            points += [KillPoint(event=e.n, when=w) for w in MODES[kind]]
    for k, point in enumerate(points):
        if stage == "track" and k:  # the trackers' output is made anew next to each kill, so
            # that a tracker edited while this long test runs is not taken for a crash bug
            expected, _ = uninterrupted(inputs, stage, tmp_path / f"uninterrupted-{k}")
        outcome = crash_test(inputs, stage, tmp_path / str(k), [point], expected)
        assert outcome.killed == [True]


@pytest.mark.slow
@pytest.mark.parametrize("chain", range(4))
def test_the_local_engine_with_worker_processes_killed(inputs, chain, tmp_path):
    """p3p dataset --jobs 2 killed (the driver alone, as kill -9 of the command does) at random
    moments: its workers end with it, so the rerun finds no sequence held by an orphan."""
    args = DATASET_ARGS + ["--jobs", "2"]
    expected, reference = uninterrupted(inputs, "dataset", tmp_path / "uninterrupted", args)
    rng = random.Random(f"{SEED}:jobs:{chain}")
    plan = [KillPoint(delay=rng.uniform(0.0, reference.span)) for _ in range(rng.randint(1, 3))]
    crash_test(inputs, "dataset", tmp_path, plan, expected, args)


def _file_kind(path: str) -> str:
    """images/000003.png -> images/*.png; estimates/rieck.jsonl -> estimates/*.jsonl."""
    head, _, name = path.rpartition("/")
    if head.startswith("images") or head.startswith("estimates") or "/images" in head:
        return f"{head.split('/')[0]}/*{os.path.splitext(name)[1]}"
    return path
