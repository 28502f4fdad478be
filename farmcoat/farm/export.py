"""Jobs for farms that already have a manager: a SLURM array job whose tasks each run
``farmcoat frame JOB --frame N`` (no queue at all), or with ``chunk`` frames a task
``farmcoat frame JOB --frames RANGE`` (one process a chunk, so the start-up is paid once).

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
from pathlib import Path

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


def _sbatch_value(value, where: str) -> str:
    """An ``#SBATCH`` option value, quoted for sbatch's reader of these lines: it groups words in
    single or double quotes like a shell but takes a backslash as an escape even inside quotes,
    so backslashes are doubled before shell quoting (bash never reads these comment lines)."""
    return shlex.quote(_plain(value, where).replace("\\", "\\\\"))


def _log_pattern(logs: Path, name: str, where: str) -> str:
    """``#SBATCH --output`` for each array task's log in ``logs``: the path as a literal of SLURM's
    filename patterns, where ``%j``, ``%x``, ``%A``... are replaced and ``%%`` is one ``%`` (so every
    ``%`` is doubled), then SLURM's own ``%A_%a``. A backslash is refused: with one anywhere in the
    pattern SLURM replaces nothing and drops the backslashes (sbatch(1), filename pattern ``\\``),
    so the log would go to another directory, or every task to one file."""
    text = str(logs / f"slurm-{name}-")
    if "\\" in text:
        raise FarmcoatError(
            f"{where}: {text!r:.120} contains a backslash, which turns off SLURM's %A/%a in the log name "
            "(#SBATCH --output); rename it, or give --sbatch output=PATTERN"
        )
    return text.replace("%", "%%") + "%A_%a.out"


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


def slurm_script(
    job_path,
    frames=None,
    out_dir=None,
    write_coats: bool = False,
    overrides: dict | None = None,
    sbatch: dict | None = None,
    chunk: int = 1,
) -> str:
    """The text of an array-job script rendering ``frames`` (a list or range text; default: all the
    job's frames), ``chunk`` consecutive frames of that list per array task.

    ``overrides``: ``--set`` values passed on to every task. ``sbatch``: extra ``#SBATCH`` options,
    e.g. ``{"partition": "render", "time": "01:00:00"}``.
    The script runs ``$FARMCOAT`` (default ``farmcoat``) so a site can point it at its install.
    """
    from ..job import load_job
    from ..pipeline import Shot

    job = load_job(job_path, overrides)
    frames = Shot(job, frames=parse_frames(frames) if isinstance(frames, str) else frames).frames
    job_file = _plain(job.path, f"{job_path}: job file path")
    name = _plain(job.name, job.where("name"))
    out = Path(os.path.abspath(out_dir or job.output))
    out_where = "--out" if out_dir is not None else job.where("output")
    _plain(out, out_where)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise FarmcoatError(f"--chunk: {chunk!r}: the chunk size must be a whole number >= 1")
    chunks = [format_frames(frames[i : i + chunk]) for i in range(0, len(frames), chunk)]
    direct = _single_range(frames) if chunk == 1 else None
    array = direct or f"0-{len(chunks) - 1}"
    log = None if "output" in (sbatch or {}) else _log_pattern(out / "logs", name, out_where)
    options = {"job-name": f"farmcoat-{name}", "array": array, "output": log}
    for key, value in (sbatch or {}).items():
        key = _plain(key, "--sbatch")
        if not _OPTION.fullmatch(key):
            raise FarmcoatError(
                f"--sbatch {key!r:.60}: not an sbatch option name (letters, digits and '-', e.g. partition or time)"
            )
        options[key] = value
    options = {k: _sbatch_value(v, f"--sbatch {k}" if k in (sbatch or {}) else out_where) for k, v in options.items()}
    command = ["frame", shlex.quote(job_file), *(["--frame", '"$FRAME"'] if chunk == 1 else ["--frames", '"$CHUNK"'])]
    if out_dir is not None:
        command += ["--out", shlex.quote(str(out))]
    if write_coats:
        command.append("--coats")
    for key, value in (overrides or {}).items():
        setting = _plain(f"{key}={json.dumps(value)}", f"--set {key}")
        command += ["--set", shlex.quote(setting)]
    lines = [
        "#!/bin/bash",
        f"# farmcoat: job {name}, frames {format_frames(frames)} ({len(frames)}), "
        + ("one array task per frame." if chunk == 1 else f"{chunk} frames per array task."),
        "# Submit with: sbatch THIS_FILE (scenes and outputs on a filesystem every node shares).",
        *[f"#SBATCH --{k}={v}" for k, v in options.items()],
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
    lines.append('exec "${FARMCOAT:-farmcoat}" ' + " ".join(command))
    return "\n".join(lines) + "\n"


def export_slurm(
    job_path,
    script=None,
    frames=None,
    out_dir=None,
    write_coats: bool = False,
    overrides: dict | None = None,
    sbatch: dict | None = None,
    chunk: int = 1,
) -> Path:
    """Write the SLURM array script (default OUT/NAME.sbatch, executable) and create OUT/logs,
    where SLURM writes each task's output. Returns the script's path. Nothing is created unless
    every value is accepted."""
    from ..job import load_job

    job = load_job(job_path, overrides)
    out = Path(os.path.abspath(out_dir or job.output))
    path = RunDir(out).refuse_own(script, "export --script") if script is not None else out / f"{job.name}.sbatch"
    text = slurm_script(job_path, frames, out_dir, write_coats, overrides, sbatch, chunk)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)
    path.chmod(path.stat().st_mode | 0o111)
    return path
