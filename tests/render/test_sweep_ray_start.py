"""``--engine ray`` without ``--address``: the command starts a Ray instance for the run on this
machine and stops it afterwards (seconds of Ray start-up, hence slow)."""

import pytest

from eval.cli import main
from render.manifest import read_manifest

from .test_sweep import IDS, SMALL_SWEEP, assert_complete


@pytest.mark.slow
def test_ray_engine_starts_and_stops_its_own_local_instance(tmp_path, llvm_variant):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install '.[cluster]')")
    if ray.is_initialized():  # left by another module's fixture: this test needs none running
        ray.shutdown()
    sweep = tmp_path / "small.toml"
    sweep.write_text(SMALL_SWEEP)
    argv = ["dataset", "--sweep", str(sweep), "--out", str(tmp_path / "root"), "--engine", "ray",
            "--jobs", "2", "--no-progress"]
    assert main(argv) == 0
    assert not ray.is_initialized()
    assert_complete(tmp_path / "root")
    first = read_manifest(tmp_path / "root")
    assert main(argv) == 0  # all complete: nothing submitted, the manifest unchanged
    assert read_manifest(tmp_path / "root") == first and [r["id"] for r in first] == IDS
