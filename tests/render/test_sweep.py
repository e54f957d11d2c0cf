"""Sweeps and ``p3p dataset`` on the local and Ray engines: ids, seeds, manifest, retries,
resumption, and the same images whichever engine rendered them."""

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import scenes
from eval.cli import main
from render import RenderError
import render.dataset
from render.dataset import render_dataset
from render.manifest import read_manifest
from render.sweep import expand_sweep

FRAMES = 3
SMALL_SWEEP = f"""
name = "small"
scenes = ["paper-crossing", "equilateral-crossing"]
seeds = 2

[render]
frames = {FRAMES}
variant = "llvm_ad_rgb"

[scene]
camera = {{ width = 160, height = 120, fov_x_deg = 70.0 }}
look = {{ min_tag_px = 2.0, margin_px = 1.0 }}

[trajectories]
crossing = [{{ kind = "radial", theta_deg = 90, height_R = 2.5, rho_from_R = 0.7, rho_to_R = 1.3, back = false, speed_R = 0.1 }}]
"""
IDS = ["paper-crossing-crossing-000", "paper-crossing-crossing-001",
       "equilateral-crossing-crossing-000", "equilateral-crossing-crossing-001"]


@pytest.fixture
def sweep(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL_SWEEP)
    return path


@pytest.fixture(scope="module")
def ray_cluster():
    """A Ray instance on this machine for the module's tests: 2 CPUs, no dashboard, listening
    on loopback only. The engines find it running and use it."""
    from render.engines import LOOPBACK_ONLY, project_on_pythonpath

    if "ray" not in sys.modules:
        os.environ.setdefault(LOOPBACK_ONLY, "0")  # read by Ray at import
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install '.[cluster]')")

    with project_on_pythonpath():  # the workers import this checkout
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def images(folder: Path) -> dict:
    import cv2

    return {p.name: cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            for p in sorted((folder / "images").glob("*.png"))}


def assert_complete(root: Path, ids=IDS):
    records = read_manifest(root)
    assert [r["id"] for r in records] == ids  # one line per sequence, in the sweep's order
    for r in records:
        assert r["status"] == "done" and r["error"] is None and r["frames"] == FRAMES
        meta = json.loads((root / r["out_dir"] / "metadata.json").read_text())
        assert meta["complete"] and meta["fingerprint"] == r["fingerprint"]
        assert len(images(root / r["out_dir"])) == FRAMES
    return records


# -- sweep files ------------------------------------------------------------------------------
def test_a_sweep_expands_into_sequences_with_deterministic_ids_and_seeds(sweep, tmp_path):
    planned = expand_sweep(sweep, tmp_path / "root")
    assert [p.id for p in planned] == IDS
    assert [p.id for p in expand_sweep(sweep, tmp_path / "root")] == IDS
    assert [p.seed for p in planned] == [p.seed for p in expand_sweep(sweep, tmp_path / "x")]
    assert len({p.seed for p in planned}) == 4  # each sequence its own seed
    assert len({p.scene_sha256 for p in planned}) == 4
    assert all(p.job.out_dir == str(tmp_path / "root" / p.id) for p in planned)
    assert all(p.job.scene["camera"]["width"] == 160 and p.job.frames == FRAMES for p in planned)
    # a derived seed does not move when the sweep grows
    sweep.write_text(SMALL_SWEEP.replace("seeds = 2", "seeds = 3"))
    bigger = {p.id: p.seed for p in expand_sweep(sweep, tmp_path / "root")}
    assert len(bigger) == 6 and all(bigger[p.id] == p.seed for p in planned)
    # explicit seeds are used as given; the command line's settings override [render]
    sweep.write_text(SMALL_SWEEP.replace("seeds = 2", "seeds = [5, 9]"))
    planned = expand_sweep(sweep, tmp_path / "root", frames=2)
    assert [p.seed for p in planned] == [5, 9, 5, 9] and planned[0].job.frames == 2
    # every preset layout x the sweep's trajectories x its seeds
    sweep.write_text(SMALL_SWEEP.replace('["paper-crossing", "equilateral-crossing"]', '"presets"'))
    assert len(expand_sweep(sweep, tmp_path / "root")) == 2 * len(scenes.presets())


@pytest.mark.parametrize("change, words", [
    (("seeds = 2", "seeds = 2\ncolour = 3"), "colour: unknown key in the top level; known keys are: description, name, render"),
    (("frames = 3", "frames = 3\nfps = 3"), "render.fps: unknown key in render; known keys are: frames, quality, spp, variant"),
    (("seeds = 2", "seeds = 0"), "zero sequences"),
    (('scenes = ["paper-crossing", "equilateral-crossing"]', "scenes = []"), "zero sequences"),
    (("[trajectories]", "[unused]\nx = 1\n[trajectories]"), "unused: unknown key in the top level"),
    (("height_R = 2.5", "height_R = -1.0"), "height_R"),
])
def test_a_bad_sweep_is_one_clear_error(sweep, tmp_path, capsys, change, words):
    sweep.write_text(SMALL_SWEEP.replace(*change))
    rc = main(["dataset", "--sweep", str(sweep), "--out", str(tmp_path / "root"),
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "root").exists()  # refused before anything is written


def test_an_output_root_that_is_a_file_is_one_clear_error(sweep, tmp_path, capsys):
    (tmp_path / "root").write_text("not a folder")
    rc = main(["dataset", "--sweep", str(sweep), "--out", str(tmp_path / "root"),
               "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "is a file" in err and len(err.strip().splitlines()) == 1


def test_without_ray_the_ray_engine_says_how_to_install_it(monkeypatch):
    from render.engines import make_engine

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(RenderError, match=r"pip install 'p3p-danger\[cluster\]'"):
        make_engine("ray")


def test_a_worker_that_cannot_see_the_root_is_named(tmp_path):
    from render.engines import probe_root

    host, why = probe_root(str(tmp_path / "elsewhere" / ".reach-check-x"))
    assert host and "not this node's view" in why
    (tmp_path / ".reach-check-x").write_bytes(b"")
    assert probe_root(str(tmp_path / ".reach-check-x"))[1] is None


# -- the local engine -------------------------------------------------------------------------
def fail_first_attempt_of(monkeypatch, sequence_id):
    monkeypatch.setattr(render.dataset, "_fails_first_attempt", lambda i: i == sequence_id)


def test_local_engine_retries_a_failed_sequence_and_skips_finished_ones(sweep, tmp_path,
                                                                        llvm_variant,
                                                                        monkeypatch):
    root = tmp_path / "root"
    planned = expand_sweep(sweep, root)[:2]
    fail_first_attempt_of(monkeypatch, IDS[1])
    run = render_dataset(planned, root, progress=False)
    assert run.retried == 1 and run.rendered == 2
    records = assert_complete(root, IDS[:2])
    assert [r["attempts"] for r in records] == [1, 2] and records[0]["node"]
    again = render_dataset(planned, root, progress=False)
    assert again.skipped == 2 and again.rendered == 0
    assert read_manifest(root) == records  # finished sequences are left as they were


def test_a_sequence_that_keeps_failing_is_reported_and_the_others_go_on(sweep, tmp_path,
                                                                       llvm_variant):
    root = tmp_path / "root"
    planned = expand_sweep(sweep, root)[:2]
    blocker = Path(planned[0].job.out_dir)
    blocker.mkdir(parents=True)
    (blocker / "mine.txt").write_text("not a dataset")  # every attempt is refused
    with pytest.raises(RenderError, match=f"1 of 2 sequences failed: {IDS[0]}: RenderError"):
        render_dataset(planned, root, progress=False, retries=1)
    first, second = read_manifest(root)
    assert first["status"] == "failed" and first["attempts"] == 2 and "not empty" in first["error"]
    assert second["status"] == "done"


# -- the Ray engine ---------------------------------------------------------------------------
def test_ray_writes_the_same_images_as_local(sweep, tmp_path, ray_cluster, llvm_variant):
    render_dataset(expand_sweep(sweep, tmp_path / "local"), tmp_path / "local", progress=False)
    rc = main(["dataset", "--sweep", str(sweep), "--out", str(tmp_path / "ray"), "--engine",
               "ray", "--jobs", "2", "--no-progress"])
    assert rc == 0
    local, on_ray = assert_complete(tmp_path / "local"), assert_complete(tmp_path / "ray")
    for a, b in zip(local, on_ray):
        assert (a["scene_sha256"], a["seed"], a["fingerprint"]) == (
            b["scene_sha256"], b["seed"], b["fingerprint"])
        ia, ib = images(tmp_path / "local" / a["out_dir"]), images(tmp_path / "ray" / b["out_dir"])
        assert list(ia) == list(ib)
        for name in ia:
            assert np.array_equal(ia[name], ib[name]), (a["id"], name)
        for f in ("frames.jsonl", "groundtruth.txt", "tags.json", "camera.json"):
            assert (tmp_path / "local" / a["out_dir"] / f).read_bytes() == (
                tmp_path / "ray" / b["out_dir"] / f).read_bytes()


def test_ray_retries_a_task_that_fails_once(sweep, tmp_path, ray_cluster, llvm_variant,
                                            monkeypatch):
    root = tmp_path / "root"
    fail_first_attempt_of(monkeypatch, IDS[2])
    run = render_dataset(expand_sweep(sweep, root), root, engine="ray", progress=False)
    assert run.retried == 1
    records = assert_complete(root)
    assert [r["attempts"] for r in records] == [1, 1, 2, 1]
    assert all(r["node"] and r["seconds"] > 0 for r in records)


def test_ray_resumes_an_interrupted_run_without_redoing_finished_ones(sweep, tmp_path,
                                                                      ray_cluster,
                                                                      llvm_variant,
                                                                      monkeypatch):
    root = tmp_path / "root"
    planned = expand_sweep(sweep, root)

    def stop_after_two(finished):
        if finished >= 2:
            raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(render.dataset, "_after_sequence", stop_after_two)
        with pytest.raises(KeyboardInterrupt):
            render_dataset(planned, root, engine="ray", jobs=2, progress=False)
    finished = {r["id"]: r for r in read_manifest(root)}
    assert len(finished) == 2 and all(r["status"] == "done" for r in finished.values())
    kept, partial = sorted(finished)
    stamps = {p: p.stat().st_mtime_ns for p in (root / kept / "images").iterdir()}
    (root / partial / "images" / "000001.png").unlink()  # as if cut short there

    run = render_dataset(planned, root, engine="ray", jobs=2, progress=False)
    records = {r["id"]: r for r in assert_complete(root)}
    assert records[kept] == finished[kept]
    assert {p: p.stat().st_mtime_ns for p in (root / kept / "images").iterdir()} == stamps
    assert records[partial]["rendered"] == 1  # only the missing image
    assert run.skipped + run.rendered == 4 and run.skipped >= 1


def test_ray_tasks_reserve_their_cpus_and_a_gpu_for_cuda(ray_cluster):
    from render.engines import make_engine

    eng = make_engine("ray", cpus_per_task=2)
    assert (eng.cpus, eng.gpus, eng.threads, eng.slots) == (2, 0, 2, 1)  # 2-CPU cluster
    with pytest.raises(RenderError, match="has only 2 CPUs"):
        make_engine("ray", cpus_per_task=4)
    with pytest.raises(RenderError, match="cuda_ad_rgb needs a GPU per task"):
        make_engine("ray", variant="cuda_ad_rgb")  # this cluster has no GPU
    assert ray_cluster.is_initialized()  # an instance the engine did not start stays up


def test_the_test_cluster_listens_on_loopback_only(ray_cluster):
    assert {n["NodeManagerAddress"] for n in ray_cluster.nodes()} == {"127.0.0.1"}
