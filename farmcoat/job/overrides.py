"""``--set KEY=VALUE`` overrides: parsed from the command line and applied to a parsed job."""

from __future__ import annotations

import yaml

from ..errors import FarmcoatError


def parse_override(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` from the command line: a dotted key (list items by number) and a YAML value."""
    key, sep, value = str(text).partition("=")
    if not sep or not key.strip():
        raise FarmcoatError(f"--set {text}: expected KEY=VALUE, e.g. render.spp=4 or coats.0.field.n1=0.6")
    try:
        return key.strip(), yaml.safe_load(value)
    except yaml.YAMLError as exc:
        raise FarmcoatError(f"--set {text}: the value is not valid YAML ({exc})") from None


def apply_overrides(data: dict, lines: dict, overrides: dict) -> None:
    """Set each dotted key of ``overrides`` in the parsed job (creating mappings on the way)."""
    for dotted, value in overrides.items():
        parts = [int(p) if p.lstrip("-").isdigit() else p for p in str(dotted).split(".")]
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
