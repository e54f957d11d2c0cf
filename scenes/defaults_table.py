"""The table of scene keys in ``scenes/presets/README.md``, generated from :mod:`scenes.schema`.

``python -m scenes.defaults_table`` rewrites the table between the marker comments
(``--check``: exit 1 when the README's table is stale); a test checks the checked-in copy.
A row per key: name, default, the field's description (and a Literal's choices).
"""

from __future__ import annotations

import json
import sys
import types
import typing
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from .schema import SceneFile

README = Path(__file__).resolve().parent / "presets" / "README.md"
BEGIN, END = "<!-- defaults:begin -->", "<!-- defaults:end -->"


def _strip(t):
    while typing.get_origin(t) is Annotated:
        t = typing.get_args(t)[0]
    return t


def _arms(t) -> list:
    """The types of a union (None left out), else [t]."""
    t = _strip(t)
    if typing.get_origin(t) in (Union, types.UnionType):
        return [_strip(a) for a in typing.get_args(t) if a is not type(None)]
    return [t]


def _model(t) -> type[BaseModel] | None:
    arms = _arms(t)
    ok = len(arms) == 1 and isinstance(arms[0], type) and issubclass(arms[0], BaseModel)
    return arms[0] if ok else None


def value(v) -> str:
    """A default as TOML writes it (floats by ``%g``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(map(value, v)) + "]"
    return "none" if v is None else str(v)


def _default(info: FieldInfo) -> str:
    if info.is_required():
        return "(required)"
    if info.default_factory is not None:
        return ""
    return f"`{value(info.default)}`"


def _choices(t) -> str:
    arms = [a for a in _arms(t) if typing.get_origin(a) is Literal]
    names = [v for a in arms for v in typing.get_args(a)]
    return "one of " + ", ".join(f"`{value(v)}`" for v in names) if len(names) > 1 else ""


def _meaning(info: FieldInfo) -> str:
    return "; ".join(p for p in (info.description or "", _choices(info.annotation)) if p)


def _doc(model: type[BaseModel]) -> str:
    return " ".join((model.__doc__ or "").split()).replace("``", "`")


def _row(key: str, default: str, meaning: str) -> str:
    return f"| {key} | {default} | {meaning.replace('|', '/')} |"


def _fields(model: type[BaseModel], where: str, skip=("kind",)) -> list[str]:
    """Rows of a table's keys; a table inside it (``[camera.distortion]``) after its keys."""
    rows, later = [], []
    for name, info in model.model_fields.items():
        sub = _model(info.annotation)
        if name in skip:
            continue
        if sub is not None:
            later += [_row(f"**`[{where}.{name}]`**", _default(info),
                           "; ".join(p for p in (info.description, _doc(sub)) if p))]
            later += _fields(sub, f"{where}.{name}")
        else:
            rows.append(_row(f"`{name}`", _default(info), _meaning(info)))
    return rows + later


def _kind(model: type[BaseModel]) -> str:
    return typing.get_args(_strip(model.model_fields["kind"].annotation))[0]


def table_rows(root: type[BaseModel] = SceneFile) -> list[str]:
    """The Markdown rows (header included) of every key of ``root``, table by table."""
    rows = ["| key | default | meaning |", "|---|---|---|"]
    top, tables = [], []
    for name, info in root.model_fields.items():
        t = _strip(info.annotation)
        item = _strip(typing.get_args(t)[0]) if typing.get_origin(t) is list else None
        if _model(t) is not None:                          # [camera], [sensor], ...
            m = _model(t)
            tables.append(_row(f"**`[{name}]`**", _default(info),
                               "; ".join(p for p in (info.description, _doc(m)) if p)))
            tables += _fields(m, name)
        elif len(_arms(t)) > 1 or item is not None:        # [layout], [[trajectory]]
            arms = _arms(item if item is not None else t)
            head = f"[[{name}]]" if item is not None else f"[{name}]"
            tables.append(_row(f"**`{head}`**", _default(info), info.description or ""))
            common = set.intersection(*(set(a.model_fields) for a in arms)) - {"kind"}
            for a in arms:
                if item is None:   # a few kinds: their keys in rows
                    first = a is arms[0] and not a.model_fields["kind"].is_required()
                    tables.append(_row(f'`kind = "{_kind(a)}"`', "(default)" if first else "",
                                       _doc(a)))
                    tables += _fields(a, name)
                else:              # many kinds: their keys and defaults in one row
                    keys = ", ".join(f"`{k}` {_default(i).strip('`') or '(table)'}"
                                     for k, i in a.model_fields.items()
                                     if k not in common and k != "kind")
                    tables.append(_row(f'`kind = "{_kind(a)}"`', keys, _doc(a)))
            tables += [_row(f"`{k}`", _default(arms[0].model_fields[k]),
                            _meaning(arms[0].model_fields[k])) for k in sorted(common)]
        else:
            top.append(_row(f"`{name}`", _default(info), _meaning(info)))
    return rows + top + tables


def defaults_table() -> str:
    """The README's table as Markdown, one row a line, ending in a newline."""
    return "\n".join(table_rows()) + "\n"


def replace_table(text: str, table: str) -> str:
    """``text`` with what lies between the marker lines replaced by ``table``."""
    try:
        head, rest = text.split(BEGIN + "\n", 1)
        _, tail = rest.split(END, 1)
    except ValueError:
        raise ValueError(f"the README lacks the lines {BEGIN} and {END}") from None
    return f"{head}{BEGIN}\n{table}{END}{tail}"


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description="rewrite the table of scene keys and defaults in "
                                f"{README} from scenes/schema.py")
    p.add_argument("--check", action="store_true", help="exit 1 when the table is stale")
    p.add_argument("--readme", type=Path, default=README, help=f"default {README}")
    args = p.parse_args(argv)
    text = args.readme.read_text(encoding="utf-8")
    new = replace_table(text, defaults_table())
    if args.check:
        if new != text:
            print(f"{args.readme}: the table of defaults is stale; run python -m "
                  "scenes.defaults_table", file=sys.stderr)
            return 1
        return 0
    if new != text:
        args.readme.write_text(new, encoding="utf-8")
        print(args.readme)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
