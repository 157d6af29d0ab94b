"""Render the config reference (docs/config.md) from the schema's own metadata, so the
documentation cannot drift from what the loader accepts (a test compares them)."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any

from .loader import _fmt_range
from .schema import Config


def _type_name(tp: Any) -> str:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type_name(args[0])}"
        return f"list of {len(args)} {_type_name(args[0])}"
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return f"{_type_name(inner[0])} or null"
    if dataclasses.is_dataclass(tp):
        return "mapping"
    return getattr(tp, "__name__", str(tp))


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        v = f.default
    elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        v = f.default_factory()  # type: ignore[misc]
    else:
        return ""
    if dataclasses.is_dataclass(v):
        return "(section)"
    if isinstance(v, tuple) and v and dataclasses.is_dataclass(v[0]):
        return f"{len(v)} entries"
    return f"`{v!r}`" if not isinstance(v, str) else f"`{v}`"


def _rows(cls: type, prefix: str, out: list[str]) -> None:
    hints = typing.get_type_hints(cls)
    nested = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        key = f"{prefix}{f.name}"
        meta = f.metadata
        allowed = ""
        if meta.get("choices"):
            allowed = ", ".join(f"`{c}`" for c in meta["choices"])
        elif meta.get("range") and (meta["range"][0] is not None or meta["range"][1] is not None):
            allowed = _fmt_range(meta["range"])
        out.append(f"| `{key}` | {_type_name(tp)} | {_default(f)} | {allowed} | "
                   f"{meta.get('doc', '')} |")
        inner = tp
        while typing.get_origin(inner) is tuple:
            inner = typing.get_args(inner)[0]
            key += "[i]"
        if isinstance(inner, type) and dataclasses.is_dataclass(inner):
            nested.append((inner, key + "."))
    for inner, key in nested:
        _rows(inner, key, out)


def render() -> str:
    out = [
        "# Configuration reference",
        "",
        "Generated from the schema by `python -m smcd.config.doc > docs/config.md`; a test "
        "keeps it in step. A config file is YAML merged onto the shipped defaults (the paper's "
        "setup, `smcd/config/paper.yaml`), after an optional `--preset`. Unknown keys, wrong "
        "types and out-of-range values stop start-up with `error: <key path>: <reason>` and "
        "exit code 2. Ranges: `(` `)` exclusive, `[` `]` inclusive. `plant.params` defaults to "
        "`model`, key by key.",
        "",
        "| key | type | default | allowed | meaning |",
        "|---|---|---|---|---|",
    ]
    _rows(Config, "", out)
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(render(), end="")
