"""``python -m scenes.write_schemas [--out DIR]``: the JSON Schema of the scene file, from
:mod:`scenes.schema` (default ``scenes/schemas/``; a test checks the checked-in copy)."""

from .fields import main
from .schema import SCHEMA_DIR, json_schemas

if __name__ == "__main__":
    raise SystemExit(main(None, json_schemas, SCHEMA_DIR))
