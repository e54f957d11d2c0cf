"""``python -m detect.write_schemas [--out DIR]``: the JSON Schema of ``detections.jsonl``, from
:mod:`detect.schema` (default ``detect/schemas/``; a test checks the checked-in copy)."""

from scenes.fields import main

from .schema import SCHEMA_DIR, json_schemas

if __name__ == "__main__":
    raise SystemExit(main(None, json_schemas, SCHEMA_DIR))
