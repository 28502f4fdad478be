"""Where things are in a YAML file: the line of every mapping key and sequence item, by field path."""

from __future__ import annotations

import yaml


def record_lines(node, path: tuple, lines: dict, active: set) -> None:
    """The 1-based line of every mapping key and sequence item under ``node``, by path."""
    if id(node) in active:  # an alias that contains itself
        return
    active.add(id(node))
    if isinstance(node, yaml.MappingNode):
        for key, value in node.value:
            if isinstance(key, yaml.ScalarNode):
                lines.setdefault(path + (key.value,), key.start_mark.line + 1)
                record_lines(value, path + (key.value,), lines, active)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            lines.setdefault(path + (i,), item.start_mark.line + 1)
            record_lines(item, path + (i,), lines, active)
    active.discard(id(node))


def dotted(path: tuple) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def where_in_file(shown: str, lines: dict, path: tuple) -> str:
    line = next((lines[path[:n]] for n in range(len(path), 0, -1) if path[:n] in lines), None)
    place = f"{shown} ({line})" if isinstance(line, str) else f"{shown}:{line}" if line else shown
    return f"{place}: {dotted(path)}" if path else place
