"""A small rendered crossing, shared by the eval tests (rendered once per session)."""

import shutil

import pytest

from tests.render.conftest import llvm_variant, preset_dict  # noqa: F401 - fixture reuse


def small_crossing_dict() -> dict:
    d = preset_dict("paper-crossing")
    d["camera"] = {"width": 640, "height": 480, "fov_x_deg": 70.0}
    d["look"] = {"min_tag_px": 2.0, "margin_px": 1.0}
    d["trajectory"][0]["speed_R"] = 0.03
    return d


@pytest.fixture(scope="session")
def tracked_dataset(tmp_path_factory, llvm_variant):  # noqa: F811
    """Rendered, detected and tracked (rieck, rieck-basic) small crossing; copy before writing."""
    import render
    import scenes
    from detect import detect_sequence
    from eval.tracking import track_sequence

    out = tmp_path_factory.mktemp("crossing") / "seq"
    render.render_sequence(scenes.load(small_crossing_dict()), out, frames=40, progress=False)
    detect_sequence(out, progress=False)
    track_sequence(out, ["rieck", "rieck-basic"], init="gt", progress=False)
    return out


@pytest.fixture
def dataset_copy(tracked_dataset, tmp_path):
    dst = tmp_path / "seq"
    shutil.copytree(tracked_dataset, dst)
    return dst
