"""Strict reading of a YAML config file: bounded size and nesting, strict UTF-8, and no
duplicate keys. Every failure is one `ConfigError` line naming the file (docs/config.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from ..errors import ConfigError

MAX_BYTES = 256 * 1024  # a full config is a few kB; large data belongs in a trajectory CSV
MAX_DEPTH = 32  # the schema nests 5 levels deep (trajectory.sines[i][k].omega)
MAX_VALUES = MAX_BYTES  # values once aliases are expanded: no file without aliases has more
_MERGE_TAG = "tag:yaml.org,2002:merge"


class StrictLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` that refuses nesting deeper than `MAX_DEPTH` while composing (so a
    hostile file cannot exhaust the recursion limit); duplicates are checked on the node tree."""

    def __init__(self, stream: str, origin: str) -> None:
        super().__init__(stream)
        self.origin = origin
        self._depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                line = self.peek_event().start_mark.line + 1
                raise ConfigError("", f"{self.origin}: line {line}: nested deeper than "
                                  f"{MAX_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _refuse_duplicates(root: Node, origin: str) -> None:
    """Walk the composed tree (each node once, so aliases cost nothing) for repeated keys."""
    seen_nodes: set[int] = set()
    stack: list[tuple[Node, str]] = [(root, "")]
    while stack:
        node, path = stack.pop()
        if id(node) in seen_nodes:
            continue
        seen_nodes.add(id(node))
        if isinstance(node, MappingNode):
            first: dict[tuple[str, str], int] = {}
            for k, v in node.value:
                if isinstance(k, ScalarNode) and k.tag == _MERGE_TAG:
                    stack.append((v, path))  # `<<: *base` overrides on purpose
                    continue
                name = str(k.value) if isinstance(k, ScalarNode) else "?"
                sub = f"{path}.{name}" if path else name
                line = k.start_mark.line + 1
                if isinstance(k, ScalarNode):
                    ident = (k.tag, k.value)
                    if ident in first:
                        raise ConfigError(sub, f"duplicate key in {origin} line {line} "
                                          f"(first at line {first[ident]})")
                    first[ident] = line
                stack.append((v, sub))
        elif isinstance(node, SequenceNode):
            stack.extend((v, f"{path}[{i}]") for i, v in enumerate(node.value))


def _refuse_expansion(root: Node, origin: str) -> None:
    """Count the values the document holds with its aliases expanded, stopping at
    `MAX_VALUES`: a few kB of nested aliases would otherwise expand to billions of entries
    for the schema to build."""
    count = 0
    stack = [root]
    while stack:
        node = stack.pop()
        count += 1
        if count > MAX_VALUES:
            raise ConfigError("", f"{origin}: more than {MAX_VALUES} values once its aliases "
                              "are expanded")
        if isinstance(node, MappingNode):
            stack.extend(x for pair in node.value for x in pair)
        elif isinstance(node, SequenceNode):
            stack.extend(node.value)


def parse_yaml(text: str, origin: str, *, allow_empty: bool = False) -> dict[str, Any]:
    """One YAML document -> its top-level mapping (`{}` for an empty one if allowed)."""
    loader = StrictLoader(text, origin)
    try:
        node = loader.get_single_node()
        if node is not None:
            _refuse_duplicates(node, origin)
            _refuse_expansion(node, origin)
        data = None if node is None else loader.construct_document(node)
    except ConfigError:
        raise
    except yaml.YAMLError as err:
        raise ConfigError("", f"{origin}: not valid YAML: {err}".replace("\n", " ")) from err
    except (ValueError, OverflowError) as err:  # e.g. a timestamp such as 2024-13-45
        raise ConfigError("", f"{origin}: not valid YAML: {err}") from err
    finally:
        loader.dispose()
    if data is None:
        if allow_empty:
            return {}
        raise ConfigError("", f"{origin}: the file is empty")
    if not isinstance(data, dict):
        raise ConfigError("", f"{origin}: the top level must be a mapping")
    return data


def read_yaml_file(path: str | Path) -> dict[str, Any]:
    """Read and parse the config file at `path`: at most `MAX_BYTES`, strict UTF-8 (a BOM is
    allowed), one non-empty YAML mapping without duplicate keys."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_BYTES + 1)
    except OSError as err:
        raise ConfigError("", f"cannot read {p}: {err.strerror}") from err
    if len(raw) > MAX_BYTES:
        raise ConfigError("", f"{p}: larger than {MAX_BYTES} bytes ({MAX_BYTES // 1024} KiB), "
                          "above the limit for a config file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = raw[:err.start].count(b"\n") + 1
        raise ConfigError("", f"{p}: not valid UTF-8 (byte 0x{raw[err.start]:02x} on line "
                          f"{line})") from None
    return parse_yaml(text, str(p))
