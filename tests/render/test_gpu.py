"""Mitsuba's cuda_ad_rgb variant renders the same frames as llvm_ad_rgb, within a tolerance.

The GPU test runs wherever Dr.Jit finds a CUDA device and skips, saying why, elsewhere. The
comparison itself is checked on every machine: it accepts scalar_rgb against llvm_ad_rgb (two
other back ends of the same scene) and rejects a frame moved by one pixel.
"""

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from render.variant import _cuda_available

from .conftest import detect_tags

ROOT = Path(__file__).resolve().parents[2]

FRAMES = 3
#: Same scene, same sampler seed, different back end: the frames differ only by rounding.
MEAN_TOLERANCE = 0.5        # grey levels, mean |difference| over the frame
OUTLIER_LEVELS = 8          # a pixel differing by more than this ...
OUTLIER_SHARE = 1e-3        # ... may be at most this share of the frame
CENTRE_TOLERANCE_PX = 0.02  # detected tag centres


def render(tmp_path, variant: str):
    """The frames rendered with ``variant`` in a process of their own, so that this one keeps
    its Mitsuba variant and no thread of an earlier test can hold the renderer up."""
    out = tmp_path / variant
    script = (
        "import sys, scenes\n"
        "from render import render_sequence\n"
        "from tests.render.conftest import small_scene_dict\n"
        "render_sequence(scenes.load(small_scene_dict(320, 240)), sys.argv[1], "
        f"frames={FRAMES}, variant={variant!r}, progress=False)\n")
    run = subprocess.run([sys.executable, "-c", script, str(out)], cwd=ROOT, timeout=600,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    return sorted((out / "images").glob("*.png"))


def read(path) -> np.ndarray:
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def differences(a: np.ndarray, b: np.ndarray) -> dict:
    """How far two renders of one frame are apart: pixel statistics and tag-centre shifts."""
    d = np.abs(a.astype(np.int16) - b.astype(np.int16))
    ta, tb = detect_tags(a), detect_tags(b)
    shifts = [float(np.linalg.norm(ta[i]["center"] - tb[i]["center"])) for i in ta if i in tb]
    return {"mean": float(d.mean()), "outliers": float((d > OUTLIER_LEVELS).mean()),
            "same_tags": set(ta) == set(tb) == {0, 1, 2},
            "centre_shift": max(shifts, default=np.inf)}


def assert_same_render(a: np.ndarray, b: np.ndarray, what: str) -> None:
    diff = differences(a, b)
    assert diff["mean"] <= MEAN_TOLERANCE, (what, diff)
    assert diff["outliers"] <= OUTLIER_SHARE, (what, diff)
    assert diff["same_tags"], (what, diff)
    assert diff["centre_shift"] <= CENTRE_TOLERANCE_PX, (what, diff)


@pytest.mark.gpu
def test_cuda_renders_the_frames_llvm_renders(tmp_path, llvm_variant):
    if not _cuda_available():
        # A skip, not a hidden failure: without a CUDA device there is nothing to compare, the
        # comparison itself is tested below on every machine, and the reason says what runs it.
        pytest.skip("no CUDA device: Dr.Jit finds no CUDA back end here (needs an NVIDIA GPU "
                    "and its driver); on a GPU machine this test runs with ./dev.sh test")
    cpu, gpu = render(tmp_path, "llvm_ad_rgb"), render(tmp_path, "cuda_ad_rgb")
    assert len(cpu) == len(gpu) == FRAMES
    for a, b in zip(cpu, gpu):
        assert_same_render(read(a), read(b), a.name)


def test_the_comparison_accepts_another_back_end_and_rejects_a_moved_frame(tmp_path, llvm_variant):
    llvm, scalar = render(tmp_path, "llvm_ad_rgb"), render(tmp_path, "scalar_rgb")
    assert len(llvm) == len(scalar) == FRAMES
    for a, b in zip(llvm, scalar):
        assert_same_render(read(a), read(b), a.name)
    a = read(llvm[0])
    moved = np.roll(a, 1, axis=1)
    with pytest.raises(AssertionError):
        assert_same_render(a, moved, "moved by one pixel")
