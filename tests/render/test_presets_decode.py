"""The upstream AprilTag detector decodes all three ids on every frame of every preset.

The default run checks 6 frames of each preset spread over its trajectory (first and last
included) in both qualities' geometry (clean); ``-m slow`` checks every frame, and a few shaded
frames of each preset.
"""

import numpy as np
import pytest

import scenes
from render.groundtruth import tag_projections
from render.mitsuba_scene import MitsubaRenderer
from render.sequence import render_frame

from .conftest import detect_tags


def _check(scene, renderer, frames, spp, centre_tol, rms_tol=0.08):
    ids = {t.id for t in scene.tags}
    errs = []
    for f in frames:
        f = int(f)
        gray = render_frame(scene, renderer, f, spp=spp)
        found = detect_tags(gray, scene.tags[0].family)
        assert set(found) == ids, f"{scene.name} frame {f}: decoded {sorted(found)}"
        gt = tag_projections(scene, scene.trajectory.R_world_cam[f], scene.trajectory.C_world[f])
        for tid in ids:
            g = gt[str(tid)]
            assert g["visible"]
            err = np.linalg.norm(found[tid]["center"] - g["center_px"])
            errs.append(err)
            assert err < centre_tol, f"{scene.name} frame {f} tag {tid}: centre off by {err:.3f} px"
            corner = np.linalg.norm(found[tid]["corners"] - g["corners_px"], axis=1).max()
            assert corner < 1.0, f"{scene.name} frame {f} tag {tid}: corners off by {corner:.2f} px"
    rms = float(np.sqrt(np.mean(np.square(errs))))
    assert rms < rms_tol, f"{scene.name}: detector centres {rms:.3f} px RMS from the truth"


@pytest.mark.parametrize("name", scenes.presets())
def test_every_preset_decodes_on_frames_spread_over_it(name, llvm_variant):
    s = scenes.load(name)
    _check(s, MitsubaRenderer(s, "clean"), s.frame_indices(6), 4, centre_tol=0.2)


@pytest.mark.slow
@pytest.mark.parametrize("name", scenes.presets())
def test_every_preset_decodes_on_every_frame(name, llvm_variant):
    s = scenes.load(name)
    _check(s, MitsubaRenderer(s, "clean"), range(len(s.trajectory)), 4, centre_tol=0.35)


@pytest.mark.slow
@pytest.mark.parametrize("name", scenes.presets())
def test_every_preset_decodes_when_shaded(name, llvm_variant):
    s = scenes.load(name)
    _check(s, MitsubaRenderer(s, "shaded"), s.frame_indices(4), 16, centre_tol=0.4, rms_tol=0.2)
