"""Jobs for the render-farm managers studios run, beside :mod:`farmcoat.farm.export`'s SLURM script:
an OpenCue job spec (the XML that cuebot reads and pyoutline writes) and an Open Job Description
template for AWS Deadline Cloud. The first task runs ``farmcoat plan JOB`` (the shot's plan,
built once), and every other task ``farmcoat frame JOB --frame N`` (no queue) once it is done: so
the frame tasks never wait on the plan's lock, and a failing plan fails once.

OpenCue: a ``plan`` layer (type ``Util``, one task), then one layer per evenly spaced run of the
frames (its ``range`` is ``A-BxS``), ``chunk`` frames per task, each depending on the plan layer
(``LAYER_ON_LAYER``); a task of one frame runs ``farmcoat frame ... --frame #IFRAME#``, a chunk
``farmcoat frame ... --frames #FRAME_START#-#FRAME_END#xS`` (one process: the start-up is paid once
a chunk).

Deadline Cloud: a ``Plan`` step (one task), then a ``Frames`` step depending on it whose task
parameter ``Frame`` is ``CHUNK[INT]`` (the ``TASK_CHUNKING`` extension) over the job parameter
``Frames``, ``ChunkSize`` frames per task (``NONCONTIGUOUS``, so any frame list chunks); the task
runs an embedded ``bash`` script that checks the chunk's range expression (``1-4``, ``1-9:2,12``)
and passes it to one ``farmcoat frame --frames`` (``:`` read as farmcoat's ``x``).

Values are quoted for the shell; control characters, the managers' own substitution tokens
(``#IFRAME#``) and format strings (``{{ }}``) in values are refused in one line.
"""

from __future__ import annotations

import getpass
import json
import os
import re
import shlex
import xml.etree.ElementTree as Et
from pathlib import Path
from typing import Any

from ..errors import FarmcoatError
from ..fileio import atomic_write_text
from ..frameranges import format_frames, parse_frames
from ..rundir import RunDir
from .export import _plain, farmcoat_command, task_options

#: The OpenCue job spec version written (cuebot reads cjsl 1.5 .. 1.16; pyoutline writes 1.15).
CJSL_VERSION = "1.15"
OJD_VERSION = "jobtemplate-2023-09"
#: What OpenCue's names (job, layer) may hold: an XML NMTOKEN, kept to the safe ASCII subset.
_NMTOKEN_BAD = re.compile(r"[^A-Za-z0-9_.-]")
_CUE_TOKEN = re.compile(r"#[A-Z_]+#")
#: The name of the layer (OpenCue) and step (Deadline Cloud) that builds the shot's plan.
PLAN_LAYER, PLAN_STEP = "plan", "Plan"


def _runs(frames: list[int]) -> list[tuple[int, int, int]]:
    """``frames`` (sorted, unique) as maximal evenly spaced runs ``(first, last, step)``."""
    runs: list[tuple[int, int, int]] = []
    i = 0
    while i < len(frames):
        if i + 1 == len(frames):
            runs.append((frames[i], frames[i], 1))
            break
        step = frames[i + 1] - frames[i]
        j = i + 1
        while j + 1 < len(frames) and frames[j + 1] - frames[j] == step:
            j += 1
        runs.append((frames[i], frames[j], step))
        i = j + 1
    return runs


def _job_frames(job_path, frames, overrides) -> tuple[Any, list[int]]:
    from ..job import load_job
    from ..pipeline import Shot

    job = load_job(job_path, overrides)
    frames = Shot(job, frames=parse_frames(frames) if isinstance(frames, str) else frames).frames
    return job, sorted(set(frames))


def _value(value, where: str) -> str:
    """:func:`farmcoat.farm.export._plain`, also refusing the managers' substitution syntax."""
    text = _plain(value, where)
    if _CUE_TOKEN.search(text) or "{{" in text or "}}" in text:
        raise FarmcoatError(
            f"{where}: {text!r:.120} contains a farm manager's substitution syntax (#NAME# or {{{{ }}}}); rename it"
        )
    return text


def _chunk(chunk, where: str = "--chunk") -> int:
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise FarmcoatError(f"{where}: {chunk!r}: the chunk size must be a whole number >= 1")
    return chunk


def _task_args(job, job_path, out_dir, overrides: dict | None, write_coats: bool = False) -> list[str]:
    """The job file and the options of a task's ``farmcoat frame`` (``write_coats``) or ``farmcoat
    plan``, quoted for a shell."""
    out = None if out_dir is None else _value(Path(os.path.abspath(out_dir)), "--out")
    words = [_value(job.path, f"{job_path}: job file path"), *task_options(out, overrides, _value, write_coats)]
    return [shlex.quote(w) for w in words]


def _name(text: str) -> str:
    return _NMTOKEN_BAD.sub("_", text)


# -- OpenCue ------------------------------------------------------------------------------------------------
def _cue_range(first: int, last: int, step: int) -> str:
    if first == last:
        return str(first)
    return f"{first}-{last}" + (f"x{step}" if step > 1 else "")


def _cue_layer(
    layers: Et.Element,
    name: str,
    kind: str,
    cmd: str,
    frames: str,
    chunk: int,
    resources: list[tuple[str, str]],
    service: str,
) -> None:
    """A ``<layer>`` of ``kind`` (Render, Util) in ``layers``, running ``cmd`` over ``frames``, with
    ``resources`` (``cores``, ``memory``) and ``service`` (already checked), in the DTD's order."""
    layer = Et.SubElement(layers, "layer", {"name": name, "type": kind})
    Et.SubElement(layer, "cmd").text = cmd
    Et.SubElement(layer, "range").text = frames
    Et.SubElement(layer, "chunk").text = str(chunk)
    for tag, text in resources:
        Et.SubElement(layer, tag).text = text
    Et.SubElement(layer, "env")
    services = Et.SubElement(layer, "services")
    Et.SubElement(services, "service").text = service
    Et.SubElement(layer, "outputs")


def _cue_depend(depends: Et.Element, job: str, layer: str, on_layer: str) -> None:
    """``layer`` of ``job`` waiting for every frame of ``on_layer`` (what pyoutline writes for
    ``layer.depend_all(on_layer)``)."""
    depend = Et.SubElement(depends, "depend", {"type": "LAYER_ON_LAYER", "anyframe": "False"})
    for tag, text in (("depjob", job), ("deplayer", layer), ("onjob", job), ("onlayer", on_layer)):
        Et.SubElement(depend, tag).text = text


def opencue_outline(
    job_path,
    frames=None,
    chunk: int = 1,
    out_dir=None,
    overrides: dict | None = None,
    write_coats: bool = False,
    show: str = "testing",
    shot: str | None = None,
    user: str | None = None,
    farmcoat: str = "farmcoat",
    cores: float | None = None,
    memory: str | None = None,
    service: str | None = None,
    priority: int = 100,
    max_retries: int = 2,
) -> str:
    """An OpenCue job spec (cjsl XML, as pyoutline serialises an outline) rendering ``frames``
    (a list or range text; default the job's) of the job at ``job_path``, ``chunk`` frames per task.

    ``show``/``shot``/``user``: where cuebot files the job (default show ``testing``, the job's
    name, the current user). ``farmcoat``: the command each task runs. ``cores``, ``memory``
    (e.g. ``"4g"``), ``service`` (default ``shell``, pyoutline's for shell commands): the layers' resources.
    The ``plan`` layer's one task builds the shot's plan; every frame layer depends on it.
    """
    chunk = _chunk(chunk)
    job, frame_list = _job_frames(job_path, frames, overrides)
    name = _value(job.name, job.where("name"))
    exe = shlex.quote(farmcoat_command(farmcoat, _value))
    args = _task_args(job, job_path, out_dir, overrides, write_coats)
    resources = [] if cores is None else [("cores", f"{float(cores):0.1f}")]
    resources += [] if memory is None else [("memory", _value(memory, "--memory"))]
    service = _value(service or "shell", "--service")
    root = Et.Element("spec")
    Et.SubElement(root, "show").text = _value(show, "--show")
    Et.SubElement(root, "shot").text = _value(shot or name, "--shot")
    Et.SubElement(root, "user").text = _value(user or getpass.getuser(), "--user")
    job_name = _name(f"farmcoat-{name}")
    spec_job = Et.SubElement(root, "job", {"name": job_name})
    Et.SubElement(spec_job, "paused").text = "False"
    Et.SubElement(spec_job, "priority").text = str(int(priority))
    Et.SubElement(spec_job, "maxretries").text = str(int(max_retries))
    Et.SubElement(spec_job, "autoeat").text = "False"
    Et.SubElement(spec_job, "env")
    layers = Et.SubElement(spec_job, "layers")
    plan_cmd = " ".join([exe, "plan", *_task_args(job, job_path, out_dir, overrides)])
    _cue_layer(layers, PLAN_LAYER, "Util", plan_cmd, "1", 1, resources, service)
    depends = Et.Element("depends")
    runs = _runs(frame_list)
    for first, last, step in runs:
        layer_name = "frames" if len(runs) == 1 else _name(f"frames_{first}-{last}" + (f"x{step}" if step > 1 else ""))
        if chunk == 1:
            cmd = " ".join([exe, "frame", args[0], "--frame", "#IFRAME#", *args[1:]])
        else:
            cmd = " ".join([exe, "frame", args[0], "--frames", f"#FRAME_START#-#FRAME_END#x{step}", *args[1:]])
        _cue_layer(layers, layer_name, "Render", cmd, _cue_range(first, last, step), chunk, resources, service)
        _cue_depend(depends, job_name, layer_name, PLAN_LAYER)
    root.append(depends)  # after the job, as the DTD orders them
    Et.indent(root)
    head = (
        '<?xml version="1.0"?>\n'
        f"<!-- farmcoat: job {name}, frames {format_frames(frame_list)} ({len(frame_list)}), "
        f"{chunk} per task, after the plan layer. "
        "Submit with cuebot (e.g. pycuerun or opencue.api.launchSpec). -->\n"
        '<!DOCTYPE spec PUBLIC "SPI Cue  Specification Language" '
        f'"http://localhost:8080/spcue/dtd/cjsl-{CJSL_VERSION}.dtd">\n'
    )
    return head + Et.tostring(root, encoding="unicode") + "\n"


# -- Deadline Cloud (Open Job Description) ---------------------------------------------------------------
def openjd_range(frames: list[int]) -> str:
    """``frames`` as an Open Job Description range expression (``1-9:2,12``)."""
    parts = []
    for first, last, step in _runs(sorted(set(frames))):
        if first == last:
            parts.append(str(first))
        elif step == 1:
            parts.append(f"{first}-{last}")
        else:
            parts.append(f"{first}-{last}:{step}")
    return ",".join(parts)


#: The task's script: check the chunk's range expression ($2), then compute it in one process.
_TASK_SCRIPT = """\
#!/usr/bin/env bash
# farmcoat: one Deadline Cloud task, a chunk of frames as a range expression (1-4, 1-9:2,12).
set -euo pipefail
FARMCOAT="$1"; CHUNK="$2"; shift 2
IFS=, read -ra ITEMS <<< "$CHUNK"
for item in "${ITEMS[@]}"; do
  if ! [[ "$item" =~ ^(-?[0-9]+)(-(-?[0-9]+)(:([0-9]+))?)?$ ]]; then
    echo "farmcoat: bad frame range item '$item' in '$CHUNK'" >&2; exit 2
  fi
done
exec "$FARMCOAT" frame "$@" --frames "${CHUNK//:/x}"
"""


def deadline_template(
    job_path,
    frames=None,
    chunk: int = 1,
    out_dir=None,
    overrides: dict | None = None,
    write_coats: bool = False,
    farmcoat: str = "farmcoat",
    target_runtime_seconds: int | None = None,
    template_dir=None,
) -> dict[str, Any]:
    """An Open Job Description job template (``jobtemplate-2023-09``, for Deadline Cloud) rendering
    ``frames`` of the job at ``job_path``, ``chunk`` frames per task by default (the ``ChunkSize``
    job parameter; ``target_runtime_seconds`` lets the scheduler adapt it). Returns the template
    as a mapping (:func:`template_text` writes it as YAML or JSON). Its ``Plan`` step's one task
    builds the shot's plan; the ``Frames`` step depends on it. The PATH parameters' defaults (the
    job file, the run directory) are relative to ``template_dir``, the folder the template is kept
    in (default: the current one), as Open Job Description wants them: ``openjd run`` refuses an
    absolute default and joins a relative one to the template's folder."""
    chunk = _chunk(chunk)
    here = os.path.abspath(template_dir if template_dir is not None else os.getcwd())
    job, frame_list = _job_frames(job_path, frames, overrides)
    name = _value(job.name, job.where("name"))
    job_file = _value(os.path.relpath(job.path, here), f"{job_path}: job file path")
    parameters: list[dict[str, Any]] = [
        {
            "name": "JobFile",
            "type": "PATH",
            "objectType": "FILE",
            "dataFlow": "IN",
            "default": job_file,
            "description": "The farmcoat job file (on storage every worker shares).",
        },
        {
            "name": "Frames",
            "type": "STRING",
            "default": openjd_range(frame_list),
            "minLength": 1,
            "description": "The frames to render, as a range expression (1-48, 1-9:2,12).",
        },
        {"name": "ChunkSize", "type": "INT", "default": chunk, "minValue": 1, "description": "Frames per task."},
        {
            "name": "Farmcoat",
            "type": "STRING",
            "default": farmcoat_command(farmcoat, _value),
            "minLength": 1,
            "description": "The farmcoat command on the workers.",
        },
    ]
    out = None
    if out_dir is not None:
        parameters.append(
            {
                "name": "OutDir",
                "type": "PATH",
                "objectType": "DIRECTORY",
                "dataFlow": "OUT",
                "default": _value(os.path.relpath(os.path.abspath(out_dir), here), "--out"),
                "description": "The run directory.",
            }
        )
        out = "{{Param.OutDir}}"
    frame_args = ["{{Task.Param.Frame}}", "{{Param.JobFile}}", *task_options(out, overrides, _value, write_coats)]
    plan_args = ["plan", "{{Param.JobFile}}", *task_options(out, overrides, _value)]
    chunks: dict[str, Any] = {"defaultTaskCount": "{{Param.ChunkSize}}", "rangeConstraint": "NONCONTIGUOUS"}
    if target_runtime_seconds is not None:
        if (
            isinstance(target_runtime_seconds, bool)
            or not isinstance(target_runtime_seconds, int)
            or target_runtime_seconds < 1
        ):
            raise FarmcoatError(f"--target-runtime: {target_runtime_seconds!r}: must be a whole number of seconds >= 1")
        chunks["targetRuntimeSeconds"] = target_runtime_seconds
    return {
        "specificationVersion": OJD_VERSION,
        "extensions": ["TASK_CHUNKING"],
        "name": f"farmcoat {name}",
        "description": f"farmcoat: job {name}, frames {format_frames(frame_list)} ({len(frame_list)}); "
        "the Plan step runs `farmcoat plan` once, then each task of the Frames step `farmcoat frame` "
        "for the frames of its chunk.",
        "parameterDefinitions": parameters,
        "steps": [
            {
                "name": PLAN_STEP,
                "description": "The shot's plan (each coat's placement, levels plan and levels of detail), once.",
                "script": {"actions": {"onRun": {"command": "{{Param.Farmcoat}}", "args": plan_args}}},
            },
            {
                "name": "Frames",
                "dependencies": [{"dependsOn": PLAN_STEP}],
                "parameterSpace": {
                    "taskParameterDefinitions": [
                        {"name": "Frame", "type": "CHUNK[INT]", "range": "{{Param.Frames}}", "chunks": chunks}
                    ]
                },
                "script": {
                    "embeddedFiles": [{"name": "Run", "type": "TEXT", "runnable": True, "data": _TASK_SCRIPT}],
                    "actions": {
                        "onRun": {"command": "bash", "args": ["{{Task.File.Run}}", "{{Param.Farmcoat}}", *frame_args]}
                    },
                },
            },
        ],
    }


def template_text(template: dict[str, Any], fmt: str = "yaml") -> str:
    """A job template as YAML or JSON text."""
    if fmt == "json":
        return json.dumps(template, indent=2) + "\n"
    if fmt != "yaml":
        raise FarmcoatError(f"template: unknown format {fmt!r} (choose yaml or json)")
    import yaml

    return yaml.safe_dump(template, sort_keys=False, width=1000, allow_unicode=True)


# -- writing them --------------------------------------------------------------------------------------------
def _target(job_path, path, out_dir, overrides, suffix: str) -> Path:
    from ..job import load_job

    job = load_job(job_path, overrides)
    out = Path(os.path.abspath(out_dir or job.output))
    if path is not None:
        return RunDir(out).refuse_own(path, "export --script")
    return out / f"{job.name}{suffix}"


def export_opencue(
    job_path, path=None, frames=None, chunk: int = 1, out_dir=None, overrides: dict | None = None, **options: Any
) -> Path:
    """Write :func:`opencue_outline` (default ``OUT/NAME.cue.xml``) atomically; returns the path."""
    target = _target(job_path, path, out_dir, overrides, ".cue.xml")
    atomic_write_text(target, opencue_outline(job_path, frames, chunk, out_dir, overrides, **options))
    return target


def export_deadline(
    job_path, path=None, frames=None, chunk: int = 1, out_dir=None, overrides: dict | None = None, **options: Any
) -> Path:
    """Write :func:`deadline_template` (default ``OUT/NAME.template.yaml``; a ``.json`` path gets
    JSON) atomically; returns the path."""
    target = _target(job_path, path, out_dir, overrides, ".template.yaml")
    fmt = "json" if target.suffix.lower() == ".json" else "yaml"
    if target.suffix.lower() not in (".json", ".yaml", ".yml"):
        raise FarmcoatError(f"{target}: a job template is .yaml, .yml or .json")
    template = deadline_template(job_path, frames, chunk, out_dir, overrides, template_dir=target.parent, **options)
    text = template_text(template, fmt)
    atomic_write_text(target, text)
    return target


__all__ = [
    "CJSL_VERSION",
    "OJD_VERSION",
    "deadline_template",
    "export_deadline",
    "export_opencue",
    "opencue_outline",
    "openjd_range",
    "template_text",
]
