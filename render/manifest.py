"""``ROOT/manifest.jsonl``: one line per sequence of a dataset, rewritten atomically.

    {"id", "out_dir" (relative to ROOT), "scene" (preset or file), "scene_sha256" (of the
     scene as loaded, see metadata.json's "scene"), "seed", "status": "done" | "failed",
     "error" (null when done), "frames", "rendered" (images rendered by the last run; 0 when
     it found the sequence complete), "seconds" (of the last attempt), "node" (host name),
     "attempts" (of the last run; 0 when it found the sequence complete), "variant",
     "fingerprint"}

A sequence has at most one line, in the order the dataset lists them; one that never finished
(not started yet, or interrupted) has none, and a ``done`` line is dropped when a rerun finds the
sequence no longer complete on disk (until it is done again). Every change rewrites the file
through a temporary file and a rename, so an interrupted run leaves the previous complete
manifest.
"""

from __future__ import annotations

import json
from pathlib import Path

from .errors import RenderError
from .files import atomic_write_bytes
from .schema import ManifestLine

MANIFEST = "manifest.jsonl"


class Manifest:
    def __init__(self, root: str | Path, order: list[str]):
        self.path = Path(root) / MANIFEST
        self.order = {sid: i for i, sid in enumerate(order)}
        self.records: dict[str, dict] = {}
        for rec in _records(self.path):
            self.records[rec["id"]] = rec

    def get(self, seq_id: str) -> dict | None:
        return self.records.get(seq_id)

    def set(self, record: dict) -> None:
        self.records[record["id"]] = record
        self.write()

    def write(self) -> None:
        # sequences of this dataset in its order; lines of other (earlier) sweeps kept after them
        ids = sorted(self.records, key=lambda s: (self.order.get(s, len(self.order)), s))
        text = "".join(json.dumps(self.records[s]) + "\n" for s in ids)
        atomic_write_bytes(self.path, text.encode("utf-8"))


def _records(path: Path) -> list[dict]:
    """The sequence records of a manifest file: lines that are :class:`ManifestLine`
    records (JSON objects with a string ``id``), as written. Anything else (a line a foreign
    writer cut short or damaged, bytes that are not text) is left out, and its sequence counts
    as not finished: a rerun redoes it unless it is complete on disk."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise RenderError(f"{path} cannot be read ({exc.strerror or exc}); remove it, a rerun "
                          "rebuilds it from the sequences on disk") from None
    out = []
    for line in data.decode("utf-8", errors="replace").splitlines():
        try:
            rec = json.loads(line)
            ManifestLine.model_validate(rec)
        except ValueError:  # pydantic's ValidationError is one
            continue
        out.append(rec)
    return out


def read_manifest(root: str | Path) -> list[dict]:
    """The records of ``ROOT/manifest.jsonl`` in file order (empty when there is none); lines
    that are not sequence records are left out (see :class:`Manifest`)."""
    return _records(Path(root) / MANIFEST)
