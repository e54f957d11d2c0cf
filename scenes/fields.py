"""Typed file fields whose validation errors are one line naming the field.

The value types (:data:`Num`, :data:`Vec3`, ...) check the value before pydantic does, so an
error says what the value should be (``= [1, 2] is not a list of 3 finite numbers``);
:func:`error_line` turns pydantic's first error into ``field: problem``, with the known keys of
an unknown key's table, and :func:`write_schemas` / :func:`main` write JSON Schemas.
"""

from __future__ import annotations

import json
import math
import re
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError
from pydantic_core import PydanticCustomError


# -- value types whose errors say what the value should be ------------------------------------
def finite(x) -> bool:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:  # an int too large for a float
        return False


def check_type(want: str, ok, error: str = "wrong_type") -> BeforeValidator:
    """A type check run before pydantic's own: on failure the error says ``= value is not want``
    (``error="impossible"``: ``= value is impossible: want``; ``"must"``: ``must be want, got
    value``; ``"unknown_value"``: ``value is unknown; use one of want``; ``"use"``:
    ``= value: want``)."""
    def check(v):
        if not ok(v):
            raise PydanticCustomError(error, "{want}", {"want": want})
        return v
    return BeforeValidator(check)


def check_bound(want: str, ok) -> BeforeValidator:
    """A bound on a value of the right type: ``= value is impossible: want``."""
    def check(v):
        if finite(v) and not ok(v):
            raise PydanticCustomError("impossible", "{want}", {"want": want})
        return v
    return BeforeValidator(check)


def numbers(n: int | None):
    return lambda v: isinstance(v, list) and (n is None or len(v) == n) and all(map(finite, v))


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def number(*checks, **bounds):
    """A finite number (an int is taken as a float), with pydantic bounds ``gt``, ``ge``, ``lt``,
    ``le`` and further ``checks`` (:func:`check_bound`); the bounds go into the JSON Schema."""
    return Annotated[float, Field(**bounds), check_type("a finite number", finite), *checks]


def integer(*checks, **bounds):
    """An integer (not a bool), with bounds and checks as :func:`number`."""
    return Annotated[int, Field(**bounds), check_type("an integer", _is_int), *checks]


Num = number()
Positive = number(gt=0)
NonNeg = number(ge=0)
Int = integer()
Bool = Annotated[bool, check_type("true or false", lambda v: isinstance(v, bool))]
Str = Annotated[str, check_type("a string", lambda v: isinstance(v, str))]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3),
                 check_type("a list of 3 finite numbers", numbers(3))]
Vec2 = Annotated[list[float], Field(min_length=2, max_length=2),
                 check_type("a list of 2 finite numbers", numbers(2))]
Mat3 = Annotated[list[Annotated[list[float], Field(min_length=3, max_length=3)]],
                 Field(min_length=3, max_length=3),
                 check_type("a 3 x 3 list of finite numbers", lambda v: isinstance(v, list)
                            and len(v) == 3 and all(map(numbers(3), v)))]
Ints3 = Annotated[list[int], Field(min_length=3, max_length=3),
                  check_type("a list of 3 integers", lambda v: isinstance(v, list)
                             and len(v) == 3 and all(map(_is_int, v)))]
NumOr3 = Annotated[Union[float, Annotated[list[float], Field(min_length=3, max_length=3)]],
                   check_type("a finite number or a list of 3",
                              lambda v: finite(v) or numbers(3)(v))]


def fail(field: str, message: str):
    """A check across fields: the error names ``field`` of the table being validated."""
    raise PydanticCustomError("field", "{message}", {"field": field, "message": message})


class Table(BaseModel):
    """A TOML table or JSON object: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid")


# -- errors -----------------------------------------------------------------------------------
def _key(key) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", str(key)) else json.dumps(str(key))


def _strip(t):
    while typing.get_origin(t) is Annotated:
        t = typing.get_args(t)[0]
    return t


def _walk(root: type, loc) -> tuple[list, type | None, Any, Any]:
    """Along ``loc`` from model ``root``: the field names (union tags left out), the model
    holding the last one, that field's FieldInfo, and the type reached (None when unknown)."""
    names, t, model, info = [], root, None, None
    loc = list(loc)
    while loc:
        t = _strip(t)
        item = loc.pop(0)
        if isinstance(t, type) and issubclass(t, BaseModel):
            model, info = t, t.model_fields.get(item)
            names.append(item)
            t = info.annotation if info is not None else None
            continue
        info = None
        if typing.get_origin(t) in (Union, types.UnionType):
            arms = [_strip(a) for a in typing.get_args(t) if a is not type(None)]
            if len(arms) == 1:  # X | None
                t = arms[0]
                loc.insert(0, item)
                continue
            if item in _kinds(t):
                t = _kinds(t)[item]
                continue
        if (typing.get_origin(t) is list and isinstance(item, int)
                or typing.get_origin(t) is dict):
            names.append(item)
            t = typing.get_args(t)[-1]
            continue
        names.append(item)
        t = None
    return names, model, info, _strip(t) if t is not None else None


def _kinds(union) -> dict[str, type]:
    """The models of a union tagged by their ``kind``, by kind."""
    arms = [_strip(a) for a in typing.get_args(_strip(union))]
    return {_strip(m.model_fields["kind"].annotation).__args__[0]: m for m in arms
            if isinstance(m, type) and issubclass(m, BaseModel) and "kind" in m.model_fields}


def _name(names) -> str:
    out = ""
    for n in names:
        out += f"[{n}]" if isinstance(n, int) else (f".{_key(n)}" if out else _key(n))
    return out


def error_line(exc: ValidationError, root: type) -> str:
    """Pydantic's first error in validating model ``root``: ``field: what is wrong and what
    would be right`` (the field as TOML names it: ``trajectory[0].speed_R``), one line."""
    e = exc.errors(include_url=False)[0]
    kind, ctx, value = e["type"], e.get("ctx") or {}, e.get("input")
    names, model, info, t = _walk(root, e["loc"])
    if kind == "field":
        names.append(ctx["field"])
        problem = ctx["message"]
    elif kind == "missing":
        why = info.description if info is not None and info.description else ""
        problem = f"is missing{': ' + why if why else ''}"
    elif kind == "extra_forbidden":
        where = _name(names[:-1]) or "the top level"
        known = ", ".join(sorted(model.model_fields)) if model is not None else ""
        problem = f"unknown key in {where}; known keys are: {known}"
    elif kind in ("union_tag_invalid", "union_tag_not_found") and isinstance(value, dict):
        names.append("kind")
        kinds = ", ".join(_kinds(t)) if t is not None else ctx.get("expected_tags", "")
        problem = (f"is missing: one of {kinds}" if kind == "union_tag_not_found"
                   else f"= {value.get('kind')!r} is impossible: kinds are {kinds}")
    elif kind in ("model_type", "model_attributes_type", "dict_type", "union_tag_not_found",
                  "union_tag_invalid"):
        problem = f"must be a table, got {type(value).__name__}"
    elif kind == "wrong_type":
        problem = f"= {value!r} is not {ctx['want']}"
    elif kind in ("impossible", "use"):
        problem = f"= {value!r}{': ' if kind == 'use' else ' is impossible: '}{ctx['want']}"
    elif kind == "must":  # read as one phrase: ``field must be want, got value``
        return f"{_name(names)} must be {ctx['want']}, got {value!r}"
    elif kind == "unknown_value":
        return f"{_name(names)} {value!r} is unknown; use one of {ctx['want']}"
    elif kind == "literal_error":
        problem = f"= {value!r} is impossible: use {ctx['expected']}"
    elif kind in _BOUNDS:
        op, key = _BOUNDS[kind]
        problem = f"= {value!r} is impossible: must be {op} {ctx[key]:g}"
    else:
        problem = f"= {value!r} is not valid: {e['msg']}"
    return f"{_name(names) or 'the top level'}: {problem}"


_BOUNDS = {"greater_than": (">", "gt"), "greater_than_equal": (">=", "ge"),
           "less_than": ("<", "lt"), "less_than_equal": ("<=", "le")}


# -- JSON Schemas -----------------------------------------------------------------------------
def write_schemas(out_dir: Path, schemas: dict[str, dict]) -> list[Path]:
    """Write each schema as ``out_dir/<name>``, indented, keys in model order."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, schema in schemas.items():
        path = out_dir / name
        path.write_text(json.dumps(schema, indent=2) + "\n", encoding="utf-8")
        paths.append(path)
    return paths


def main(argv, schemas, default_dir: Path) -> int:
    """``python -m PACKAGE.write_schemas [--out DIR]``: write ``schemas()`` (name -> schema)."""
    import argparse

    p = argparse.ArgumentParser(description="write the JSON Schemas of this package's files")
    p.add_argument("--out", type=Path, default=default_dir, help=f"folder (default {default_dir})")
    args = p.parse_args(argv)
    for path in write_schemas(args.out, schemas()):
        print(path)
    return 0
