"""The tiny scene rendered, detected and tracked once per session, as the crash and fuzz tests
start from it."""

import pytest

from tests.render.conftest import llvm_variant  # noqa: F401

from .crash import DETECT_ARGS, RENDER_ARGS, TINY_SCENE, TRACK_ARGS, copy_dataset, run_stage


@pytest.fixture(scope="session")
def inputs(tmp_path_factory, llvm_variant):  # noqa: F811
    """{stage: folder holding ds/ after that stage}, each stage run once uninterrupted on the
    previous one's output: render (8 frames of the tiny scene), detect, track. The runs (their
    file operations) are in ``inputs["runs"]``."""
    out = {"runs": {}}
    base = tmp_path_factory.mktemp("inputs")
    (base / "render").mkdir()
    (base / "render" / "tiny.toml").write_text(TINY_SCENE)
    for stage, args, before in (("render", RENDER_ARGS, None), ("detect", DETECT_ARGS, "render"),
                                ("track", TRACK_ARGS, "detect")):
        work = base / stage
        if before is not None:
            copy_dataset(out[before] / "ds", work)
        run = run_stage(work, args)
        assert run.returncode == 0, f"uninterrupted {stage} failed: {run.stderr}"
        out[stage] = work
        out["runs"][stage] = run
    return out
