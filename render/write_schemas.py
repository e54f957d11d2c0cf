"""``python -m render.write_schemas [--out DIR]``: the JSON Schemas of the sweep file and the
dataset files, from :mod:`render.schema` (default ``render/schemas/``; a test checks the
checked-in copies)."""

from scenes.fields import main

from .schema import SCHEMA_DIR, json_schemas

if __name__ == "__main__":
    raise SystemExit(main(None, json_schemas, SCHEMA_DIR))
