"""mkdocs hooks (``hooks:`` in mkdocs.yml): the pages that are written from the code at build time.

- ``<!-- job-reference -->`` in a page becomes the job file's reference: one table per section of
  a job, every field with its type, default, unit and meaning, read from the pydantic models of
  :mod:`farmcoat.job.schema` (the meaning is each field's ``description``; a trailing ``[unit]``
  in it goes to the unit column).
- ``<!-- benchmark-results -->`` becomes every ``benchmarks/results/*.md`` the benchmarks have
  written, or a line saying how to produce them.
- The docstrings' reStructuredText roles (``:func:`x```) are dropped from the rendered API pages,
  and the command line's tables show no default where an option has none (mkdocs-click 0.9 prints
  click 8.3's ``Sentinel.UNSET`` there).

A type the reference cannot name is a warning, so ``mkdocs build --strict`` fails on it.
"""

from __future__ import annotations

import logging
import re
import types
import typing
from pathlib import Path
from typing import Any, Union

from pydantic import BaseModel
from pydantic.fields import FieldInfo

log = logging.getLogger("mkdocs.hooks.farmcoat")

ROOT = Path(__file__).resolve().parent.parent
JOB_REFERENCE = "<!-- job-reference -->"
BENCHMARK_RESULTS = "<!-- benchmark-results -->"
_UNIT = re.compile(r"\s*\[([^\[\],]+)\]\.?$")
_ROLE = re.compile(r":(?:func|class|meth|mod|attr|data|exc|obj):(<code>)~?")
_ROLE_TEXT = re.compile(r":(?:func|class|meth|mod|attr|data|exc|obj):`~?")
_UNSET = "<td><code>Sentinel.UNSET</code></td>"


# -- the job reference ---------------------------------------------------------------------------


def _vocabulary() -> dict[Any, str]:
    """The schema's named types and what the reference calls them (compared by equality)."""
    from farmcoat.job import vocabulary as v
    from farmcoat.job.tracks import KeyVec3

    return {
        v.Vec3: "[x, y, z]",
        v.Direction: "[x, y, z], not all 0",
        v.Colour: "[r, g, b], each in [0, 1]",
        v.Radiance: "[r, g, b], each ≥ 0",
        v.Name: "name (letters, digits, `_`, `.`, `-`)",
        v.JobName: "name (letters, digits, `_`, `.`, `-`) short enough for file names",
        v.InputFile: "file path, relative to the job file",
        v.OutputDir: "directory path, relative to the job file",
        v.TemplateRef: "`builtin:NAME` or a mesh file path",
        v.SequencePattern: "file path pattern with `{frame}` (or `{frame:04d}`)",
        KeyVec3: "[x, y, z], or a [vector track](#vectortrack)",
    }


def _anchor(model: type[BaseModel]) -> str:
    return model.__name__.lower()


def _number_bounds(metadata) -> str | None:
    """``≥ 0``-style bounds of a :func:`farmcoat.job.vocabulary.number`, read from its check."""
    from farmcoat.job.vocabulary import INT32_MAX, INT32_MIN, UINT32_MAX

    for item in metadata:
        problem = _free(getattr(item, "func", None), "problem")
        if problem is None:
            continue
        tests = _free(problem, "tests")
        shown = {">": ">", ">=": "≥", "<": "<", "<=": "≤"}
        hidden = (None, INT32_MIN, INT32_MAX, UINT32_MAX)  # a whole number's 32 bits go without saying
        return ", ".join(f"{shown[sym]} {bound:g}" for bound, sym, _ in tests if bound not in hidden)
    return None


def _free(func, name: str):
    """The value of the variable ``name`` that the closure ``func`` holds, or None."""
    code, cells = getattr(func, "__code__", None), getattr(func, "__closure__", None) or ()
    found = dict(zip(code.co_freevars, cells)) if code is not None else {}
    return found[name].cell_contents if name in found else None


def _constraints(base, metadata) -> list[str]:
    """What pydantic's own constraints (``Field(ge=..)``, ``min_length``) and the named checks add."""
    from farmcoat.job.vocabulary import increasing

    words = []
    symbols = {"Ge": "≥", "Le": "≤", "Gt": ">", "Lt": "<"}
    for item in metadata:
        for constraint in getattr(item, "metadata", [item]):
            name = type(constraint).__name__
            if name in symbols:
                words.append(f"{symbols[name]} {getattr(constraint, name.lower())}")
            elif name == "MinLen" and constraint.min_length == 1:
                words.append("not empty" if base is str else "at least one")
            elif getattr(constraint, "func", None) is increasing:
                words.append("frames strictly increasing")
            elif getattr(getattr(constraint, "func", None), "__name__", "") == "_unique":
                words.append("no repeats")
    return words


def type_text(annotation, where: str) -> str:
    """The reference's words for the type of a field (``where``: the field, for warnings)."""
    named = _vocabulary()
    for alias, text in named.items():
        if annotation == alias:
            return text
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        base, metadata = args[0], annotation.__metadata__
        bounds = _number_bounds(metadata)
        if bounds is not None:
            kind = "integer" if base is int else "number"
            return f"{kind} {bounds}".strip()
        if any(type(m).__name__ == "Discriminator" for m in metadata):  # keyframable: a value or a track
            value, track = typing.get_args(base)
            model = typing.get_args(track)[0]
            return f"{type_text(value, where)}, or a [track](#{_anchor(model)})"
        if any(getattr(m, "discriminator", None) == "type" for m in metadata):  # the lights
            options = typing.get_args(base)
            return ", ".join(f"[{m.__name__}](#{_anchor(m)})" for m in options) + " (chosen by `type`)"
        validators = [getattr(m, "func", None) for m in metadata]
        names = {getattr(f, "__name__", "") for f in validators}
        if "frame_range_text" in names:
            return "frame range (`1-48`, `1-48x2`, `1,5,10-20`) or a frame number"
        if "_roots" in names:
            return f"{type_text(base, where)}, or `all`"
        text = type_text(base, where)
        extra = _constraints(base, metadata)
        if not extra:
            return text
        return f"{text}{'' if extra[0][0] in '≥≤<>' else ','} {', '.join(extra)}"
    if origin in (Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        text = " or ".join(type_text(a, where) for a in rest)
        return f"{text}, or null" if len(rest) < len(args) else text
    if origin is typing.Literal:
        return f"`{args[0]}`" if len(args) == 1 else "one of " + ", ".join(f"`{a}`" for a in args)
    if origin is list:
        item = type_text(args[0], where)
        if typing.get_origin(args[0]) is typing.Literal:
            item = item.replace("one of", "any of", 1)
        return f"list of {item}"
    if origin is dict:
        return f"mapping of coat names to {type_text(args[1], where)}"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return f"[{annotation.__name__}](#{_anchor(annotation)})"
    simple = {bool: "true or false", str: "text", float: "number", int: "integer", Path: "path"}
    if annotation in simple:
        return simple[annotation]
    log.warning("job reference: %s: no words for the type %r", where, annotation)
    return str(annotation)


def _flow(value) -> str:
    """A default as YAML's flow style writes it."""
    if isinstance(value, BaseModel):
        value = value.model_dump(mode="json")
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_flow(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_flow(v)}" for k, v in value.items()) + "}"
    return str(value)


def default_text(info: FieldInfo) -> str:
    """The field's default for the table: *required*, or the value as YAML writes it."""
    if info.is_required():
        return "*required*"
    default = info.default
    if isinstance(default, BaseModel) and default == type(default)():
        return "`{}` (its own defaults)"
    return f"`{_flow(default)}`"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def models_in(annotation) -> list[type[BaseModel]]:
    """The job models an annotation names, in the order it names them."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    found: list[type[BaseModel]] = []
    for arg in typing.get_args(annotation):
        found += [m for m in models_in(arg) if m not in found]
    return found


def job_models() -> dict[type[BaseModel], list[str]]:
    """Every model reachable from :class:`Job` (breadth first), with the places in a job file where
    it appears (below the first place of each model that holds it)."""
    from farmcoat.job.schema import Job

    places: dict[type[BaseModel], list[str]] = {Job: []}
    queue: list[type[BaseModel]] = [Job]
    while queue:
        model = queue.pop(0)
        hints = typing.get_type_hints(model, include_extras=True)
        parent = f"{places[model][0]}." if places[model] else ""
        for name in model.model_fields:
            annotation = hints[name]
            kind = typing.get_origin(_unwrap(annotation))
            place = f"{parent}{name}{'[]' if kind is list else '.NAME' if kind is dict else ''}"
            for found in models_in(annotation):
                if found not in places:
                    places[found] = []
                    queue.append(found)
                places[found].append(place)
    return places


def _unwrap(annotation):
    """The annotation without ``Annotated`` and ``Optional``."""
    while True:
        origin, args = typing.get_origin(annotation), typing.get_args(annotation)
        if origin is typing.Annotated:
            annotation = args[0]
        elif origin in (Union, types.UnionType) and type(None) in args and len(args) == 2:
            annotation = next(a for a in args if a is not type(None))
        else:
            return annotation


def _where(places: list[str]) -> str:
    if not places:
        return "The job file itself."
    shown = ", ".join(f"`{p}`" for p in places[:4])
    return f"At {shown}{f' and {len(places) - 4} more' if len(places) > 4 else ''}."


def model_section(model: type[BaseModel], places: list[str]) -> str:
    """One model's heading, where it appears, its docstring's first paragraph and its table of fields."""
    hints = typing.get_type_hints(model, include_extras=True)
    doc = (model.__doc__ or "").strip().split("\n\n")[0]
    doc = _ROLE_TEXT.sub("`", " ".join(doc.split()).replace("``", "`"))
    lines = [f"## {model.__name__} {{#{_anchor(model)}}}", "", f"{_where(places)} {doc}".strip(), ""]
    lines += ["| key | type | default | unit | meaning |", "| --- | --- | --- | --- | --- |"]
    for name, info in model.model_fields.items():
        where = f"{model.__name__}.{name}"
        description = info.description or ""
        if not description:
            log.warning("job reference: %s has no description", where)
        match = _UNIT.search(description)
        unit = match.group(1) if match else "–"
        meaning = (description[: match.start()] + "." if match else description).replace("``", "`")
        cells = [f"`{name}`", type_text(hints[name], where), default_text(info), unit, meaning]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def job_reference() -> str:
    """The whole reference: a section per model reachable from a job."""
    return "\n".join(model_section(model, places) for model, places in job_models().items())


# -- benchmark results ---------------------------------------------------------------------------


def benchmark_results() -> str:
    """Every benchmarks/results/*.md, each under its file name, or how to write them."""
    files = sorted((ROOT / "benchmarks" / "results").glob("*.md"))
    if not files:
        return (
            "No benchmark has written its results in this checkout yet: "
            "`.venv/bin/python benchmarks/bench_owl.py` writes `benchmarks/results/owl.md` "
            "(and `owl.json`), and the next `mkdocs build` shows it here.\n"
        )
    parts = []
    for file in files:
        body = re.sub(r"^#", "###", file.read_text(encoding="utf-8"), flags=re.MULTILINE)
        parts.append(f"## `benchmarks/results/{file.name}`\n\n{body}")
    return "\n".join(parts)


# -- mkdocs events -------------------------------------------------------------------------------


def on_page_markdown(markdown: str, page, config, files) -> str:
    """Fill the markers of the generated pages."""
    if JOB_REFERENCE in markdown:
        markdown = markdown.replace(JOB_REFERENCE, job_reference())
    if BENCHMARK_RESULTS in markdown:
        markdown = markdown.replace(BENCHMARK_RESULTS, benchmark_results())
    return markdown


def on_page_content(html: str, page, config, files) -> str:
    """Drop the reStructuredText roles the docstrings use (``:func:`x``` renders as ``x``), and the
    click sentinel that stands for an option without a default."""
    return _ROLE.sub(r"\1", html).replace(_UNSET, "<td>–</td>")
