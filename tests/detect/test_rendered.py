"""On frames rendered by Mitsuba (``render/``), centres match the exact projections.

Slow (renders): run with ``-m slow``.
Presets and settings as the issue asks: 640x480, ``shaded`` quality, 16 samples per pixel.
"""

import json

import numpy as np
import pytest

from detect import (Camera, bearings_from_pixels, detect_sequence, make_detector,
                    preset_options, read_detections, read_gray_image)

pytestmark = pytest.mark.slow

PRESETS = ["default", "equilateral-crossing", "obtuse-crossing", "tilted-crossing"]
FRAMES = 4
SPP = 16


_RENDERED = {}


def rendered_preset(preset, tmp_path_factory):
    """The preset rendered once per session (shaded, 16 spp, a few frames)."""
    from render import render_sequence

    if preset not in _RENDERED:
        out = tmp_path_factory.mktemp(preset)
        render_sequence(preset, out, frames=FRAMES, quality="shaded", spp=SPP, progress=False)
        _RENDERED[preset] = out
    return _RENDERED[preset]


@pytest.fixture(scope="module", params=PRESETS)
def rendered(request, tmp_path_factory):
    return rendered_preset(request.param, tmp_path_factory)


def truth_of(d):
    return [json.loads(s) for s in (d / "frames.jsonl").read_text().splitlines() if s.strip()]


def centre_errors(rendered):
    """(centre errors (N, 2) px, bearing angle errors (N,) rad) of the tuned detector."""
    detect_sequence(rendered, progress=False)
    camera = Camera.from_json(rendered / "camera.json")
    assert (camera.width, camera.height) == (640, 480)
    tags = json.loads((rendered / "tags.json").read_text())["tags"]
    center_world = {t["id"]: np.array(t["center_world"]) for t in tags}
    errors, angles = [], []
    for f, gt in zip(read_detections(rendered), truth_of(rendered)):
        visible = {int(k) for k, v in gt["tags"].items() if v["visible"]}
        assert visible <= set(f.tags), f"frame {f.index}: missing {visible - set(f.tags)}"
        for i in visible:
            errors.append(f.tags[i].center_px - gt["tags"][str(i)]["center_px"])
            # The bearing of the same centre against the true direction to the tag's centre.
            X = np.array(gt["R_world_cam"]).T @ (center_world[i] - np.array(gt["C_world"]))
            b = bearings_from_pixels(f.tags[i].center_px, camera)
            angles.append(np.arccos(np.clip(b @ (X / np.linalg.norm(X)), -1, 1)))
    return np.array(errors), np.array(angles)


def test_rendered_centres_are_hundredths_of_a_pixel_from_the_projections(rendered):
    errors, angles = centre_errors(rendered)
    rms = float(np.sqrt(np.mean(np.sum(errors ** 2, axis=1))))
    print(f"{rendered.name}: {len(errors)} centres, RMS {rms:.4f} px, max "
          f"{np.linalg.norm(errors, axis=1).max():.3f} px; bearing error RMS "
          f"{np.sqrt(np.mean(angles ** 2)) * 1e6:.1f} urad")
    # Per preset the Monte Carlo noise of 16 samples per pixel leaves some above 0.03 px
    # (tilted-crossing about 0.04 px at 16 spp, 0.02 px at 64 spp); over the presets together
    # the RMS must stay within 0.03 px.
    assert rms <= 0.045


def test_over_all_presets_the_centre_rms_is_within_three_hundredths_of_a_pixel(tmp_path_factory):
    pooled = np.concatenate([centre_errors(rendered_preset(p, tmp_path_factory))[0]
                             for p in PRESETS])
    rms = float(np.sqrt(np.mean(np.sum(pooled ** 2, axis=1))))
    print(f"{len(PRESETS)} presets, {len(pooled)} centres: RMS {rms:.4f} px")
    assert rms <= 0.03


def test_backends_agree_on_rendered_frames(rendered):
    a, b = make_detector("apriltag", **preset_options("apriltag")), make_detector("aruco")
    for gt in truth_of(rendered):
        image = read_gray_image(rendered / gt["image"])
        da = {d.tag_id: d for d in a.detect(image)}
        db = {d.tag_id: d for d in b.detect(image)}
        assert sorted(da) == sorted(db)
        for i in da:
            assert np.linalg.norm(da[i].center_px - db[i].center_px) <= 0.2
