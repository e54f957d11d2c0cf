"""detections.jsonl's JSON Schema: generated from detect.schema, checked in, and met by what
p3p detect writes."""

import json

import jsonschema
import pytest

from detect.schema import SCHEMA_DIR, json_schemas
from detect.sequence import detect_sequence
from detect.synthetic import write_synthetic_dataset
from scenes.fields import write_schemas


def test_the_checked_in_schema_is_the_generated_one(tmp_path):
    # regenerate with: python -m detect.write_schemas
    for path in write_schemas(tmp_path, json_schemas()):
        assert (SCHEMA_DIR / path.name).read_bytes() == path.read_bytes(), (
            f"{SCHEMA_DIR / path.name} is stale: run python -m detect.write_schemas")
    assert sorted(p.name for p in SCHEMA_DIR.glob("*.json")) == sorted(json_schemas())


def test_written_detections_meet_the_schema(tmp_path):
    write_synthetic_dataset(tmp_path / "ds", n_frames=2, width=320, height=240, focal_px=277.0,
                            extra_tags=((5, (0.1, 0.1, 0.0)),))
    out = detect_sequence(tmp_path / "ds", progress=False)
    schema = json.loads((SCHEMA_DIR / "detections.schema.json").read_text())
    lines = [json.loads(s) for s in out.read_text().splitlines()]
    assert len(lines) == 2 and any(line["tags"] for line in lines)
    for line in lines:
        jsonschema.validate(line, schema)
    jsonschema.validate({**lines[0], "reason": "unreadable"}, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**lines[0], "usable": "yes"}, schema)
