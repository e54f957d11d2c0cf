"""The scene file's JSON Schema: generated from the models, checked in, and it agrees with them."""

import copy
import json
import tomllib

import jsonschema
import pytest

import scenes
from scenes.fields import write_schemas
from scenes.schema import SCHEMA_DIR, SceneFile, json_schemas


def preset_dict(name):
    return tomllib.loads((scenes.PRESET_DIR / f"{name}.toml").read_text())


def test_the_checked_in_schemas_are_the_generated_ones(tmp_path):
    # regenerate with: python -m scenes.write_schemas
    for path in write_schemas(tmp_path, json_schemas()):
        assert (SCHEMA_DIR / path.name).read_bytes() == path.read_bytes(), (
            f"{SCHEMA_DIR / path.name} is stale: run python -m scenes.write_schemas")
    assert sorted(p.name for p in SCHEMA_DIR.glob("*.json")) == sorted(json_schemas())


@pytest.mark.parametrize("name", scenes.presets())
def test_every_preset_and_its_loaded_config_meet_the_json_schema(name):
    schema = json.loads((SCHEMA_DIR / "scene.schema.json").read_text())
    jsonschema.validate(preset_dict(name), schema)
    jsonschema.validate(scenes.load(name).config, schema)


@pytest.mark.parametrize("path,value", [
    (("trajectory", 0, "speed_R"), -0.01), (("trajectory", 0, "kind"), "zigzag"),
    (("camera", "width"), 0), (("sensor", "shutter"), 1.5), (("layout", "t"), [1.0, 2.0]),
    (("tags", "family"), "tag99h1"), (("background", "props"), 1001), (("look", "zoom"), 2.0),
])
def test_what_the_loader_refuses_the_json_schema_refuses(path, value):
    d = preset_dict("paper-crossing")
    t = d
    for k in path[:-1]:
        t = t.setdefault(k, {}) if isinstance(t, dict) else t[k]
    t[path[-1]] = value
    with pytest.raises(scenes.SceneError):
        scenes.load(copy.deepcopy(d))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(d, json.loads((SCHEMA_DIR / "scene.schema.json").read_text()))


def test_defaults_fill_the_config_as_the_models_state_them():
    d = {"layout": {"t": [4.3, -4.0, -0.3]},
         "trajectory": [{"kind": "radial", "theta_deg": 90, "height_R": 2.5}],
         "tags": {"size_m": 0.25}, "camera": {"fov_x_deg": 70.0}}
    cfg = scenes.load(d).config
    defaults = SceneFile.model_validate(d).model_dump(exclude_none=True)
    assert cfg["sensor"] == defaults["sensor"] == {"noise_sigma": 0.0, "blur_subframes": 1,
                                                   "shutter": 0.5}
    assert cfg["background"] == defaults["background"]
    assert cfg["look"]["up"] == [0.0, 0.0, 1.0]  # the layout's normal, filled in on load
    s = scenes.load(d)
    assert (s.sensor.noise_sigma, s.sensor.blur_subframes, s.sensor.shutter) == (0.0, 1, 0.5)
