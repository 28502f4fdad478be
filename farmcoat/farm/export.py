"""Jobs for farms that already have a manager: a SLURM array job whose tasks each run
``farmcoat frame JOB --frame N`` (no queue at all), or with ``chunk`` frames a task
``farmcoat frame JOB --frames RANGE`` (one process a chunk, so the start-up is paid once).

Beside it, a one-task plan job (``farmcoat plan JOB``: the shot's plan, built once before any
frame) and a submit script that submits the plan and then the array with
``--dependency=afterok`` on it, so the frame tasks never wait on the plan's lock and a failing
plan fails once (SLURM's scripts cannot depend on each other themselves).

When the frames are one range (1-48, or 1-48x2) inside SLURM's default array bounds (0-1000) and a
task is one frame, the array indices are the frames themselves; any other frame list (gaps,
negative or large frame numbers), or chunks, is run through a mapping from array index to frame
or chunk, written in the script.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import shlex
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import FarmcoatError
from ..fileio import atomic_write_text
from ..frameranges import format_frames, parse_frames
from ..rundir import RunDir

#: The largest array index SLURM accepts with its default MaxArraySize (1001).
SLURM_MAX_INDEX = 1000

# C0 controls (newline, CR, NUL, escape...), DEL and the C1 controls: never written into a script.
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")
_OPTION = re.compile(r"[A-Za-z][A-Za-z0-9-]*")


def _plain(value, where: str) -> str:
    """``str(value)``, refused in one line if it holds a control character (a newline would end
    the ``#SBATCH`` line or the command and start a new one)."""
    text = str(value)
    bad = _CONTROL.search(text)
    if bad:
        raise FarmcoatError(
            f"{where}: {text!r:.120} contains the control character {bad.group()!r}; it cannot be written into a script"
        )
    return text


# -- what every farm manager's tasks run -----------------------------------------------------------------
def running_farmcoat() -> str:
    """The farmcoat command this process runs: its own script when started as ``farmcoat``, else
    the one beside this Python (its virtual environment), else the one on ``PATH``, else the bare
    name ``farmcoat``; as an absolute path when found."""
    started = [sys.argv[0]] if Path(sys.argv[0]).name == "farmcoat" else []
    for found in (*started, str(Path(sys.executable).with_name("farmcoat")), shutil.which("farmcoat")):
        if found and os.path.isfile(found) and os.access(found, os.X_OK):
            return os.path.abspath(found)
    return "farmcoat"


def farmcoat_command(value, check: Callable[[Any, str], str] = _plain) -> str:
    """``--farmcoat``, the command a farm task runs: a name (looked up on the worker's ``PATH``)
    or a path, made absolute (the manager, not the submitter, chooses a task's working directory).
    ``check`` refuses what cannot be written into the manager's file; an empty command is refused."""
    text = check(value, "--farmcoat")
    if not text.strip():
        raise FarmcoatError(
            "--farmcoat: empty: give the farmcoat command the workers run (a name on their PATH or a path)"
        )
    text = os.path.expanduser(text)  # ~ would stay a literal folder in the quoted command
    return os.path.abspath(text) if "/" in text else text


def task_options(
    out: str | None, overrides: dict | None, check: Callable[[Any, str], str], write_coats: bool = False
) -> list[str]:
    """The options after the job file of a task's ``farmcoat frame`` (with ``write_coats``) or
    ``farmcoat plan``: ``--out OUT`` (already checked), ``--coats``, a ``--set KEY=JSON`` per
    override, each setting checked by ``check``. Words, not yet quoted for a shell."""
    words = [] if out is None else ["--out", out]
    if write_coats:
        words.append("--coats")
    for key, value in (overrides or {}).items():
        words += ["--set", check(f"{key}={json.dumps(value)}", f"--set {key}")]
    return words


# -- SLURM ----------------------------------------------------------------------------------------------
def _sbatch_value(value, where: str) -> str:
    """An ``#SBATCH`` option value, quoted for sbatch's reader of these lines: it groups words in
    single or double quotes like a shell but takes a backslash as an escape even inside quotes,
    so backslashes are doubled before shell quoting (bash never reads these comment lines)."""
    return shlex.quote(_plain(value, where).replace("\\", "\\\\"))


def _log_pattern(logs: Path, name: str, where: str, ids: str = "%A_%a") -> str:
    """``#SBATCH --output`` for each task's log in ``logs``: the path as a literal of SLURM's
    filename patterns, where ``%j``, ``%x``, ``%A``... are replaced and ``%%`` is one ``%`` (so every
    ``%`` is doubled), then SLURM's own ``ids`` (an array task's ``%A_%a``, a job's ``%j``). A
    backslash is refused: with one anywhere in the pattern SLURM replaces nothing and drops the
    backslashes (sbatch(1), filename pattern ``\\``), so the log would go to another directory, or
    every task to one file."""
    text = str(logs / f"slurm-{name}-")
    if "\\" in text:
        raise FarmcoatError(
            f"{where}: {text!r:.120} contains a backslash, which turns off SLURM's %A/%a in the log name "
            "(#SBATCH --output); rename it, or give --sbatch output=PATTERN"
        )
    return text.replace("%", "%%") + f"{ids}.out"


def _single_range(frames: list[int]) -> str | None:
    """``A-B`` or ``A-B:S`` (SLURM's syntax) when ``frames`` is one evenly spaced run inside the bounds."""
    if frames[0] < 0 or frames[-1] > SLURM_MAX_INDEX:
        return None
    if len(frames) == 1:
        return str(frames[0])
    step = frames[1] - frames[0]
    if any(b - a != step for a, b in itertools.pairwise(frames)):
        return None
    return f"{frames[0]}-{frames[-1]}" + (f":{step}" if step > 1 else "")


def _slurm_job(job_path, out_dir, overrides) -> tuple[Any, str, str, Path, str]:
    """The job, its file and name, its run directory and where that comes from (``--out`` or the
    job's ``output``), each checked for a script."""
    from ..job import load_job

    job = load_job(job_path, overrides)
    job_file = _plain(job.path, f"{job_path}: job file path")
    name = _plain(job.name, job.where("name"))
    out = Path(os.path.abspath(out_dir or job.output))
    out_where = "--out" if out_dir is not None else job.where("output")
    _plain(out, out_where)
    return job, job_file, name, out, out_where


def _sbatch_lines(options: dict[str, str | None], sbatch: dict | None, out_where: str) -> list[str]:
    """The ``#SBATCH`` lines of ``options`` (farmcoat's) updated by ``sbatch`` (the site's), each
    name and value checked and quoted."""
    options = dict(options)
    for key, value in (sbatch or {}).items():
        key = _plain(key, "--sbatch")
        if not _OPTION.fullmatch(key):
            raise FarmcoatError(
                f"--sbatch {key!r:.60}: not an sbatch option name (letters, digits and '-', e.g. partition or time)"
            )
        options[key] = value
    where = {k: f"--sbatch {k}" if k in (sbatch or {}) else out_where for k in options}
    return [f"#SBATCH --{k}={_sbatch_value(v, where[k])}" for k, v in options.items()]


def _exec_lines(farmcoat: str, words: list[str]) -> list[str]:
    """The lines that run ``farmcoat`` (``$FARMCOAT`` when set) with ``words`` (already quoted)."""
    command = shlex.quote(farmcoat_command(farmcoat))
    return [
        f"FARMCOAT=${{FARMCOAT:-{command}}}  # a site may point $FARMCOAT at its install",
        'exec "$FARMCOAT" ' + " ".join(words),
    ]


def _task_out(out_dir, out: Path) -> str | None:
    """The ``--out`` a task passes: the run directory, absolute, when one was given."""
    return None if out_dir is None else str(out)


def slurm_script(
    job_path,
    frames=None,
    out_dir=None,
    write_coats: bool = False,
    overrides: dict | None = None,
    sbatch: dict | None = None,
    chunk: int = 1,
    farmcoat: str = "farmcoat",
) -> str:
    """The text of an array-job script rendering ``frames`` (a list or range text; default: all the
    job's frames), ``chunk`` consecutive frames of that list per array task.

    ``overrides``: ``--set`` values passed on to every task. ``sbatch``: extra ``#SBATCH`` options,
    e.g. ``{"partition": "render", "time": "01:00:00"}``. ``farmcoat``: the command the tasks run
    (``$FARMCOAT`` in a task's environment overrides it).
    """
    from ..pipeline import Shot

    job, job_file, name, out, out_where = _slurm_job(job_path, out_dir, overrides)
    frames = Shot(job, frames=parse_frames(frames) if isinstance(frames, str) else frames).frames
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise FarmcoatError(f"--chunk: {chunk!r}: the chunk size must be a whole number >= 1")
    chunks = [format_frames(frames[i : i + chunk]) for i in range(0, len(frames), chunk)]
    direct = _single_range(frames) if chunk == 1 else None
    array = direct or f"0-{len(chunks) - 1}"
    log = None if "output" in (sbatch or {}) else _log_pattern(out / "logs", name, out_where)
    options = {"job-name": f"farmcoat-{name}", "array": array, "output": log}
    command = ["frame", shlex.quote(job_file), *(["--frame", '"$FRAME"'] if chunk == 1 else ["--frames", '"$CHUNK"'])]
    command += [shlex.quote(w) for w in task_options(_task_out(out_dir, out), overrides, _plain, write_coats)]
    lines = [
        "#!/bin/bash",
        f"# farmcoat: job {name}, frames {format_frames(frames)} ({len(frames)}), "
        + ("one array task per frame." if chunk == 1 else f"{chunk} frames per array task."),
        "# Submit with the .submit.sh beside it (the shot plan first, then this array after it), or alone",
        "# with sbatch THIS_FILE (its first task then plans, the others wait); scenes and outputs on a",
        "# filesystem every node shares.",
        *_sbatch_lines(options, sbatch, out_where),
        "set -euo pipefail",
    ]
    if direct:
        lines.append('FRAME="$SLURM_ARRAY_TASK_ID"')
    elif chunk > 1:
        lines += [
            "# Array index -> the chunk of frames it computes in one process.",
            f"CHUNKS=({' '.join(chunks)})",
            'CHUNK="${CHUNKS[$SLURM_ARRAY_TASK_ID]}"',
        ]
    else:
        lines += [
            "# Array index -> frame (the frames are not one evenly spaced run inside 0..1000).",
            f"FRAMES=({' '.join(str(f) for f in frames)})",
            'FRAME="${FRAMES[$SLURM_ARRAY_TASK_ID]}"',
        ]
    lines += _exec_lines(farmcoat, command)
    return "\n".join(lines) + "\n"


def slurm_plan_script(
    job_path, out_dir=None, overrides: dict | None = None, sbatch: dict | None = None, farmcoat: str = "farmcoat"
) -> str:
    """The text of the one-task job that builds the shot's plan (``farmcoat plan``) before the array
    job's frames: the array's ``#SBATCH`` options (``sbatch``) but ``array``, its log in OUT/logs."""
    _, job_file, name, out, out_where = _slurm_job(job_path, out_dir, overrides)
    site = {k: v for k, v in (sbatch or {}).items() if k != "array"}
    log = None if "output" in site else _log_pattern(out / "logs", f"{name}-plan", out_where, "%j")
    options = {"job-name": f"farmcoat-{name}-plan", "output": log}
    command = ["plan", shlex.quote(job_file)]
    command += [shlex.quote(w) for w in task_options(_task_out(out_dir, out), overrides, _plain)]
    lines = [
        "#!/bin/bash",
        f"# farmcoat: job {name}, the shot plan (each coat's placement, levels plan and levels of detail),",
        "# built once before the array job's frames, which load it; the .submit.sh beside it submits both.",
        *_sbatch_lines(options, site, out_where),
        "set -euo pipefail",
        *_exec_lines(farmcoat, command),
    ]
    return "\n".join(lines) + "\n"


def slurm_submit_script(plan: Path, array: Path) -> str:
    """The text of the script that submits the plan job ``plan`` and then the array job ``array`` to
    start when the plan has succeeded (and to be cancelled, not left pending, when it fails)."""
    plan_file = shlex.quote(_plain(os.path.abspath(plan), "export --script"))
    array_file = shlex.quote(_plain(os.path.abspath(array), "export --script"))
    lines = [
        "#!/bin/bash",
        "# farmcoat: submit the shot plan, then the frames' array job to run once the plan has succeeded.",
        "set -euo pipefail",
        f"plan=$(sbatch --parsable {plan_file})",
        'plan="${plan%%;*}"  # --parsable prints JOBID or JOBID;CLUSTER',
        f'frames=$(sbatch --parsable --dependency=afterok:"$plan" --kill-on-invalid-dep=yes {array_file})',
        'echo "farmcoat: submitted the plan as job $plan and the frames as job ${frames%%;*} after it"',
    ]
    return "\n".join(lines) + "\n"


def slurm_companions(script: Path) -> tuple[Path, Path]:
    """The plan job's script and the submit script beside the array script ``script``
    (``NAME.sbatch``: ``NAME.plan.sbatch`` and ``NAME.submit.sh``)."""
    stem = script.name.removesuffix(".sbatch")
    return script.with_name(f"{stem}.plan.sbatch"), script.with_name(f"{stem}.submit.sh")


def export_slurm(
    job_path,
    script=None,
    frames=None,
    out_dir=None,
    write_coats: bool = False,
    overrides: dict | None = None,
    sbatch: dict | None = None,
    chunk: int = 1,
    farmcoat: str = "farmcoat",
) -> Path:
    """Write the SLURM array script (default OUT/NAME.sbatch), the plan job's script and the
    submit script beside it (:func:`slurm_companions`; all executable), and create OUT/logs,
    where SLURM writes each task's output. Returns the array script's path. Nothing is created
    unless every value is accepted."""
    from ..job import load_job

    job = load_job(job_path, overrides)
    out = Path(os.path.abspath(out_dir or job.output))
    path = out / f"{job.name}.sbatch" if script is None else Path(script)
    plan, submit = slurm_companions(path)
    run = RunDir(out)
    for target in (path, plan, submit):
        run.refuse_own(target, "export --script")
    texts = {
        plan: slurm_plan_script(job_path, out_dir, overrides, sbatch, farmcoat),
        path: slurm_script(job_path, frames, out_dir, write_coats, overrides, sbatch, chunk, farmcoat),
        submit: slurm_submit_script(plan, path),
    }
    (out / "logs").mkdir(parents=True, exist_ok=True)
    for target, text in texts.items():  # the submit script last: it is there only when what it submits is
        atomic_write_text(target, text)
        target.chmod(target.stat().st_mode | 0o111)
    return path
