"""``--set KEY=VALUE`` overrides: parsed from the command line and applied to a parsed job."""

from __future__ import annotations

import re

from ..errors import FarmcoatError
from .yamltext import parse_yaml

#: The most dotted parts in one ``--set`` key (a job is nested about 8 deep).
MAX_KEY_PARTS = 32
_INDEX = re.compile(r"-?[0-9]{1,9}")


def _shown(text: str) -> str:
    """``text`` for a message: control characters escaped, at most 80 characters."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))
    return text if len(text) <= 80 else text[:77] + "..."


def parse_override(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` from the command line: a dotted key (list items by number) and a YAML value."""
    key, sep, value = str(text).partition("=")
    if not sep or not key.strip():
        raise FarmcoatError(f"--set {_shown(text)}: expected KEY=VALUE, e.g. render.spp=4 or coats.0.field.n1=0.6")
    key = key.strip()
    if not all(c.isprintable() for c in key) or len(key.split(".")) > MAX_KEY_PARTS:
        raise FarmcoatError(
            f"--set {_shown(key)}: a key is dotted names and numbers, e.g. render.spp "
            f"(at most {MAX_KEY_PARTS} parts, no control characters)"
        )
    value, _ = parse_yaml(value, f"--set {_shown(key)}")
    return key, value


def apply_overrides(data: dict, lines: dict, overrides: dict) -> None:
    """Set each dotted key of ``overrides`` in the parsed job (creating mappings on the way)."""
    for dotted, value in overrides.items():
        parts = [int(p) if _INDEX.fullmatch(p) else p for p in str(dotted).split(".")]
        node = data
        for depth, part in enumerate(parts[:-1]):
            where = ".".join(map(str, parts[: depth + 1]))
            if isinstance(node, list):
                if not (isinstance(part, int) and -len(node) <= part < len(node)):
                    raise FarmcoatError(f"--set {dotted}: there is no {where} in the job")
                child = node[part]
            else:
                child = node.get(part)
            if child is None and isinstance(node, dict):
                child = node[part] = {}
            if not isinstance(child, (dict, list)):
                raise FarmcoatError(f"--set {dotted}: {where} is not a mapping or list in the job")
            node = child
        last = parts[-1]
        if isinstance(node, list):
            if not (isinstance(last, int) and -len(node) <= last < len(node)):
                raise FarmcoatError(f"--set {dotted}: no item {last} in the list")
        node[last] = value
        lines[tuple(parts)] = f"--set {dotted}"
