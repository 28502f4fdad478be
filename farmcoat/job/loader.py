"""Reading job and keys files: YAML with the line of every key, and pydantic errors as one line
``job.yaml:12: coats[0].field.n2: must be > 0 (got 0)``."""

from __future__ import annotations

import difflib
import os
import re
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ..errors import FarmcoatError
from ..keys import KeyCurve
from .lines import record_lines, where_in_file
from .overrides import apply_overrides
from .schema import Job, KeysFileSpec
from .vocabulary import brief
from .yamltext import parse_yaml

#: A job or keys file larger than this is refused before it is read (a job is a few kilobytes).
MAX_FILE_BYTES = 16 * 2**20


def _parse_yaml(text: str, shown: str):
    data, node = parse_yaml(text, shown)
    lines = {}
    if node is not None:
        record_lines(node, (), lines, set())
    return data, lines


def _file_path(data, err) -> tuple:
    """The path in the file of a pydantic error: its location (less union tags and keys added by
    validators, which are not in the file) plus the error's own ``at``."""
    loc = tuple(err["loc"]) + tuple((err.get("ctx") or {}).get("at", ()))
    path, cur = [], data
    for part in loc:
        if isinstance(cur, dict) and part in cur:
            cur = cur[part]
        elif isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur):
            cur = cur[part]
        else:
            continue
        path.append(part)
    if err["type"] == "missing" and isinstance(loc[-1], str):
        path.append(loc[-1])
    return tuple(path)


def _choices_hint(expected: str, got) -> str:
    choices = re.findall(r"'([^']*)'", expected)
    close = difflib.get_close_matches(str(got), choices, n=1) if isinstance(got, str) else []
    return f" (did you mean '{close[0]}'?)" if close else ""


def _message(err) -> str:
    kind, ctx, got = err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "farmcoat":
        return err["msg"]
    if kind == "missing":
        return "required, but missing"
    if kind == "literal_error":
        return f"must be {ctx['expected']} (got {brief(got)}){_choices_hint(ctx['expected'], got)}"
    if kind == "union_tag_invalid":
        expected = ctx["expected_tags"]
        return f"unknown type {ctx['tag']!r}: must be {expected}{_choices_hint(expected, ctx['tag'])}"
    if kind == "union_tag_not_found":
        return f"needs a {ctx['discriminator']} key"
    if kind in ("too_short", "too_long"):
        word = "at least" if kind == "too_short" else "at most"
        n = ctx["min_length"] if kind == "too_short" else ctx["max_length"]
        return f"needs {word} {n} item{'s' if n != 1 else ''} (got {ctx['actual_length']})"
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "int_parsing_size":
        return f"is too large for a whole number (got {brief(got)})"
    if kind == "value_error":
        return err["msg"].removeprefix("Value error, ")
    plain = {
        ("int_type", "int_parsing", "int_from_float"): "must be a whole number",
        ("float_type", "float_parsing"): "must be a number",
        ("finite_number",): "must be a finite number",
        ("bool_type", "bool_parsing"): "must be true or false",
        ("string_type",): "must be text",
        ("list_type", "tuple_type"): "must be a list",
        ("dict_type", "model_type", "model_attributes_type"): "must be a mapping of keys",
    }
    for kinds, text in plain.items():
        if kind in kinds:
            return f"{text} (got {brief(got)})"
    return err["msg"]


def one_line(exc: ValidationError, data, lines: dict, shown: str) -> FarmcoatError:
    errors = exc.errors()
    first = errors[0]
    more = f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})" if len(errors) > 1 else ""
    return FarmcoatError(f"{where_in_file(shown, lines, _file_path(data, first))}: {_message(first)}{more}")


def read_yaml(path, what: str, expected: str = ""):
    """The YAML mapping in ``path`` with the line of every key: ``(data, lines, shown)``."""
    path = Path(path)
    shown = str(path)
    try:
        if path.exists() and not path.is_file():
            raise FarmcoatError(f"{shown}: the {what} is not a regular file")
        with open(path, "rb") as stream:
            raw = stream.read(MAX_FILE_BYTES + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise FarmcoatError(f"{shown}: the {what} is larger than {MAX_FILE_BYTES // 2**20} MiB")
        text = raw.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")  # as read_text() reads it
    except OSError as exc:
        raise FarmcoatError(f"{shown}: cannot read the {what}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise FarmcoatError(f"{shown}: the {what} is not UTF-8 text") from None
    data, lines = _parse_yaml(text, shown)
    if not isinstance(data, dict):
        got = "empty" if data is None else f"a {type(data).__name__}, not a mapping of keys"
        raise FarmcoatError(f"{shown}:1: the {what} is {got}{expected}")
    return data, lines, shown, text


def load_job(path, overrides: dict | None = None) -> Job:
    """Read, parse and validate the job file at ``path``. Raises one-line :class:`FarmcoatError`.

    ``overrides`` maps dotted keys to values set on top of the file before validation (``--set``
    on the command line), e.g. ``{"render.spp": 4, "coats.0.field.n1": 0.6}``.
    """
    data, lines, shown, text = read_yaml(path, "job file", " (expected name:, body:, coats:, ...)")
    if overrides:
        apply_overrides(data, lines, overrides)
    absolute = Path(os.path.abspath(path))
    try:
        job = Job.model_validate(data, context={"base": absolute.parent})
    except ValidationError as exc:
        raise one_line(exc, data, lines, shown) from None
    job._path, job._shown, job._lines, job._source = absolute, shown, lines, text
    job._overrides = dict(overrides or {})
    return job


def load_keys_file(path) -> list[KeyCurve]:
    """The key curves of a keys file (``keys:`` in a job's key syntax), labelled with their lines."""
    data, lines, shown, _ = read_yaml(path, "keys file", " (expected keys:)")
    try:
        spec = KeysFileSpec.model_validate(data)
    except ValidationError as exc:
        raise one_line(exc, data, lines, shown) from None
    return [key.curve_of(where_in_file(shown, lines, ("keys", i))) for i, key in enumerate(spec.keys)]


def read_mask(path, vertex_count: int, where: str | None = None) -> np.ndarray:
    """A root mask file (``.npy``, or text of whitespace-separated 0/1) as a bool array (vertex_count,).

    ``where`` names the field in errors (e.g. ``job.where("coats", 0, "roots", "mask_file")``).
    """
    where = where or str(path)
    try:
        if str(path).endswith(".npy"):
            values = np.load(path, allow_pickle=False)
        else:
            values = np.loadtxt(path, ndmin=1)
    except (OSError, ValueError) as exc:
        raise FarmcoatError(f"{where}: cannot read the mask {path}: {exc}") from None
    values = np.asarray(values).reshape(-1)
    if values.shape[0] != vertex_count:
        raise FarmcoatError(f"{where}: the mask has {values.shape[0]} values but the mesh has {vertex_count} vertices")
    if not np.all((values == 0) | (values == 1)):
        raise FarmcoatError(f"{where}: the mask must hold only 0 and 1")
    return values.astype(bool)
