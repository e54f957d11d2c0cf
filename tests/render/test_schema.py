"""The JSON Schemas of the sweep file and the dataset files: generated from render.schema,
checked in, and met by what the renderer writes and reads."""

import json

import jsonschema
import pytest

import scenes
from render import render_sequence
from render.schema import SCHEMA_DIR, FrameRecord, SweepFile, json_schemas
from scenes.fields import write_schemas

from .conftest import small_scene_dict

SWEEP = """scenes = ["paper-crossing"]
seeds = 2
[render]
frames = 2
[scene]
camera = { width = 160, height = 120, fov_x_deg = 70.0 }
look = { min_tag_px = 2.0, margin_px = 1.0 }
[trajectories]
crossing = [{ kind = "radial", theta_deg = 90, height_R = 2.5, back = false, speed_R = 0.1 }]
"""


def schema(name):
    return json.loads((SCHEMA_DIR / f"{name}.schema.json").read_text())


def test_the_checked_in_schemas_are_the_generated_ones(tmp_path):
    # regenerate with: python -m render.write_schemas
    for path in write_schemas(tmp_path, json_schemas()):
        assert (SCHEMA_DIR / path.name).read_bytes() == path.read_bytes(), (
            f"{SCHEMA_DIR / path.name} is stale: run python -m render.write_schemas")
    assert sorted(p.name for p in SCHEMA_DIR.glob("*.json")) == sorted(json_schemas())


def test_a_rendered_dataset_meets_the_schemas(tmp_path, llvm_variant):
    out = tmp_path / "seq"
    render_sequence(scenes.load(small_scene_dict()), out, frames=2, spp=1, progress=False)
    for name in ("camera", "tags", "metadata"):
        jsonschema.validate(json.loads((out / f"{name}.json").read_text()), schema(name))
    lines = (out / "frames.jsonl").read_text().splitlines()
    assert len(lines) == 2
    for line in lines:
        jsonschema.validate(json.loads(line), schema("frames"))
    meta = json.loads((out / "metadata.json").read_text())
    jsonschema.validate(meta["scene"], json.loads(
        (scenes.PRESET_DIR.parent / "schemas" / "scene.schema.json").read_text()))


def test_a_manifest_meets_its_schema(tmp_path, monkeypatch):
    import render.dataset as dataset
    from render.manifest import read_manifest
    from render.sweep import expand_sweep

    (tmp_path / "s.toml").write_text(SWEEP)
    monkeypatch.setattr(dataset, "run_task", lambda job, inject=False: {
        "frames": 2, "rendered": 2, "variant": "llvm_ad_rgb", "seconds": 0.5, "node": "here"})
    dataset.render_dataset(expand_sweep(tmp_path / "s.toml", tmp_path / "root"),
                           tmp_path / "root", progress=False)
    records = read_manifest(tmp_path / "root")
    assert [r["status"] for r in records] == ["done", "done"]
    for r in records:
        jsonschema.validate(r, schema("manifest"))


def test_a_sweep_file_meets_its_schema_and_a_bad_one_fails_both():
    import tomllib

    data = tomllib.loads(SWEEP)
    jsonschema.validate(data, schema("sweep"))
    SweepFile.model_validate(data)
    for bad in ({"colour": 1}, {"seed": -1}, {"render": {"quality": "fancy"}},
                {"render": {"fps": 3}}):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate({**data, **bad}, schema("sweep"))
        with pytest.raises(ValueError):
            SweepFile.model_validate({**data, **bad})


def test_a_frame_record_with_a_field_too_many_is_refused():
    good = {"index": 0, "timestamp": 0.0, "R_world_cam": [[1.0, 0, 0], [0, 1, 0], [0, 0, 1]],
            "C_world": [0.0, 0, 1], "tags": {}, "cylinder_distance": 0.1,
            "cylinder_distance_R": 0.1, "trajectory_frame": 0, "segment": "s", "image": "i.png"}
    assert FrameRecord(**good).record() == good
    with pytest.raises(ValueError, match="extra"):
        FrameRecord(**good, speed=1.0)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**good, "speed": 1.0}, schema("frames"))
