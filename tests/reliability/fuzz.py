"""Strategies for the reader fuzz tests: valid documents mutated in their structure (a value
replaced by any JSON value, NaN and infinities included; a key dropped or added; a list cut or
grown) or in their bytes (cut short, bytes flipped, inserted or dropped, a line doubled or
dropped), and the property every reader must keep."""

from __future__ import annotations

import copy
import json
import math

from hypothesis import strategies as st

from detect import DetectError
from eval.errors import EvalError
from render import RenderError
from scenes import SceneError
from track import TrackError

PROJECT_ERRORS = (SceneError, RenderError, DetectError, EvalError, TrackError)

_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
_scalars = (st.none() | st.booleans()
            | st.integers(-2**70, 2**70) | st.sampled_from([0, 1, 2, 3, -1, 2**31, 2**63])
            | st.floats(allow_nan=True, allow_infinity=True)
            | st.sampled_from([0.0, -0.0, 1e-300, 1e300, math.nan, math.inf, -math.inf])
            | _text)
JSON_VALUES = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=5)
                           | st.dictionaries(_text, inner, max_size=4), max_leaves=10)


def _paths(obj, path=()):
    yield path
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, path + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, path + (i,))


def _get(obj, path):
    for p in path:
        obj = obj[p]
    return obj


@st.composite
def mutated(draw, document, max_changes: int = 3):
    """``document`` (JSON-like) with 1 to ``max_changes`` structural changes."""
    doc = copy.deepcopy(document)
    for _ in range(draw(st.integers(1, max_changes))):
        paths = list(_paths(doc))
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["replace", "replace", "delete", "insert", "resize"]))
        if not path:
            if op == "replace":
                doc = draw(JSON_VALUES)
            continue
        parent, key = _get(doc, path[:-1]), path[-1]
        if op == "replace":
            parent[key] = draw(JSON_VALUES)
        elif op == "delete":
            del parent[key]
        elif op == "insert" and isinstance(parent, dict):
            parent[draw(_text)] = draw(JSON_VALUES)
        elif op == "insert":
            parent.insert(key, draw(JSON_VALUES))
        else:  # a list cut short or grown by copies of its items
            target = parent[key]
            if isinstance(target, list) and target:
                n = draw(st.integers(0, len(target) + 2))
                parent[key] = (target * 3)[:n]
    return doc


@st.composite
def mangled(draw, data: bytes, max_changes: int = 3):
    """``data`` with 1 to ``max_changes`` byte-level changes."""
    for _ in range(draw(st.integers(1, max_changes))):
        op = draw(st.sampled_from(["cut", "flip", "insert", "drop", "line twice", "line dropped"]))
        n = len(data)
        i = draw(st.integers(0, max(n - 1, 0)))
        if op == "cut":
            data = data[:i]
        elif op == "flip" and n:
            data = data[:i] + bytes([data[i] ^ draw(st.integers(1, 255))]) + data[i + 1:]
        elif op == "insert":
            data = data[:i] + draw(st.binary(min_size=1, max_size=8)) + data[i:]
        elif op == "drop" and n:
            data = data[:i] + data[i + draw(st.integers(1, 16)):]
        elif op in ("line twice", "line dropped"):
            lines = data.split(b"\n")
            k = draw(st.integers(0, len(lines) - 1))
            lines[k:k + 1] = [lines[k]] * (2 if op == "line twice" else 0)
            data = b"\n".join(lines)
    return data


EXTREMES = st.sampled_from([0, -1, 1e-300, 1e-9, -1e-9, 1e9, 1e300, -1e300, 2**62, math.nan,
                            math.inf, -math.inf]) | st.floats(allow_nan=False, width=16)


@st.composite
def extreme_numbers(draw, document):
    """``document`` with one to three of its numbers replaced by a tiny, huge, negative or
    non-finite one (what a typo or a unit mix-up gives)."""
    doc = copy.deepcopy(document)
    paths = [p for p in _paths(doc) if p and isinstance(_get(doc, p), (int, float))
             and not isinstance(_get(doc, p), bool)]
    for _ in range(draw(st.integers(1, 3)) if paths else 0):
        path = draw(st.sampled_from(paths))
        _get(doc, path[:-1])[path[-1]] = draw(EXTREMES)
    return doc


def jsonl_records(data: bytes) -> list:
    return [json.loads(line) for line in data.decode().splitlines() if line.strip()]


@st.composite
def mutated_jsonl(draw, records: list):
    """A jsonl file: one or two of its records mutated (or the whole file mangled)."""
    records = copy.deepcopy(records)
    for _ in range(draw(st.integers(1, 2))):
        k = draw(st.integers(0, len(records) - 1))
        records[k] = draw(mutated(records[k], max_changes=2) | extreme_numbers(records[k]))
    return "".join(json.dumps(r) + "\n" for r in records).encode()


def jsonl_inputs(data: bytes):
    """Either a record-level mutation or a byte-level one of a jsonl file."""
    return mutated_jsonl(jsonl_records(data)) | mangled(data)


def json_inputs(data: bytes):
    doc = json.loads(data)
    return (mutated(doc) | extreme_numbers(doc)).map(lambda d: json.dumps(d).encode()) \
        | mangled(data)


def to_toml(table: dict) -> str:
    """A JSON-like table as TOML (inline tables; a None is left out, as TOML has no null)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) \
                else repr(v)
        if isinstance(v, str):
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v if x is not None) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k, ensure_ascii=False)} = {value(x)}"
                                   for k, x in v.items() if x is not None) + "}"
        raise TypeError(v)
    if not isinstance(table, dict):
        return f"value = {value(table)}\n" if table is not None else ""
    return "".join(f"{json.dumps(k, ensure_ascii=False)} = {value(v)}\n"
                   for k, v in table.items() if v is not None)


def project_outcome(fn):
    """``fn()``'s result, or the project error it raised (a one-line message); any other
    exception goes on up and fails the test."""
    from hypothesis import event

    try:
        out = fn()
    except PROJECT_ERRORS as exc:
        message = str(exc)
        assert message and "\n" not in message, f"not a one-line message: {message!r}"
        event(f"{type(exc).__name__}")
        return exc
    event("a result")
    return out
