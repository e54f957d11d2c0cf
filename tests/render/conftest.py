"""Small scenes for fast render tests (160 x 120 unless a test needs more)."""

import tomllib

import numpy as np
import pytest

import scenes


def preset_dict(name: str) -> dict:
    return tomllib.loads((scenes.PRESET_DIR / f"{name}.toml").read_text())


def small_scene_dict(width=160, height=120, frames_speed=0.1, **sensor) -> dict:
    """The paper's layout seen at low resolution: a short radial crossing, a few frames."""
    d = preset_dict("paper-crossing")
    d["camera"] = {"width": width, "height": height, "fov_x_deg": 70.0}
    d["look"] = {"min_tag_px": 2.0, "margin_px": 1.0}
    d["trajectory"][0]["speed_R"] = frames_speed
    if sensor:
        d["sensor"] = dict(sensor)
    return d


def closeup_scene_dict(width=320, height=240) -> dict:
    """Large tags (equilateral layout, tags 0.5 R) on a crossing and an orbit."""
    d = preset_dict("equilateral-crossing")
    d["camera"] = {"width": width, "height": height, "fov_x_deg": 70.0}
    d["tags"]["size_m"] = 0.5
    d["trajectory"] = [
        {"kind": "radial", "theta_deg": 30.0, "height_R": 2.5, "rho_from_R": 0.7,
         "rho_to_R": 1.3, "back": False, "speed_R": 0.2},
        {"kind": "orbit", "rho_R": 1.3, "theta_from_deg": 30.0, "theta_to_deg": 70.0,
         "height_R": 2.5, "speed_R": 0.3},
    ]
    return d


@pytest.fixture(scope="session")
def llvm_variant():
    """Activate the variant the renderer would choose here (llvm_ad_rgb on this project's
    machines). Rendering tests are skipped on the scalar_rgb fallback, which is about 100x
    slower, unless P3P_TEST_SCALAR=1."""
    import os
    import warnings

    from render.variant import choose_variant, set_variant

    choice = choose_variant()
    if choice.name == "scalar_rgb" and os.environ.get("P3P_TEST_SCALAR") != "1":
        # Not a hidden failure: it only happens where libLLVM >= 19 is missing (./dev.sh
        # installs it), the fallback itself is tested in test_variant.py, and the reason says
        # how to fix the machine or run the same tests on scalar_rgb anyway.
        pytest.skip(f"rendering tests skipped: {choice.warning} (or set P3P_TEST_SCALAR=1)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return set_variant(None).name


def detect_tags(gray: np.ndarray, family: str = "tag36h11") -> dict:
    """Upstream libapriltag detections by id, converted to OpenCV's pixel convention."""
    import apriltag

    det = apriltag.apriltag(family, decimate=1.0, refine_edges=True)
    out = {}
    for r in det.detect(gray):
        out[int(r["id"])] = {"center": np.asarray(r["center"]) - 0.5,
                             "corners": np.asarray(r["lb-rb-rt-lt"]) - 0.5,
                             "hamming": int(r["hamming"])}
    return out
