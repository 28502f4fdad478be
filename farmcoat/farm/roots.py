"""The farm's roots: the directories under which a job's inputs and outputs must lie.

A shared farm's workers write wherever a job's ``output`` says, as whatever user they run as, so
they accept only jobs whose job file, input files and output directory resolve (symbolic links
followed) under the farm's roots, and refuse any other in one line: ``submit`` before anything is
queued, and each worker again before it reads an input or writes a file.

The roots are, first found: ``--allow-root DIR`` (repeatable, on ``submit`` and ``worker``), then
``$FARMCOAT_ALLOW_ROOTS`` (directories separated by ``:``, set on every machine like
``$FARMCOAT_BROKER``), then the default: for the embedded farm the home directory of the farm
directory's owner (the submitting user's tree) and the system's temporary directory; a Redis farm
has no default and refuses every job until roots are given.
"""

from __future__ import annotations

import os
import pwd
import tempfile
from pathlib import Path

from ..errors import FarmcoatError

ROOTS_ENV = "FARMCOAT_ALLOW_ROOTS"


def farm_roots(config, explicit=None) -> tuple[Path, ...]:
    """The roots of a farm (see the module docstring), each resolved; () for none."""
    given = [str(p) for p in (explicit or []) if str(p).strip()]
    source = "--allow-root"
    if not given:
        given = [p for p in os.environ.get(ROOTS_ENV, "").split(os.pathsep) if p.strip()]
        source = f"${ROOTS_ENV}"
    if not given:
        return default_roots(config)
    roots = []
    for text in given:
        if any(ord(c) < 32 for c in text):
            raise FarmcoatError(f"{source}: {text!r}: control characters in a root")
        path = Path(text).expanduser()
        if not path.is_absolute():
            raise FarmcoatError(f"{source}: {text}: must be an absolute path")
        real = path.resolve()
        if not real.is_dir():
            raise FarmcoatError(f"{source}: {text}: not a directory")
        roots.append(real)
    return tuple(dict.fromkeys(roots))


def default_roots(config) -> tuple[Path, ...]:
    """The embedded farm's default: the farm directory owner's home and the temporary directory."""
    if config.kind != "sqlite":
        return ()
    roots = [Path(tempfile.gettempdir()).resolve()]
    try:
        home = Path(pwd.getpwuid(Path(config.farm_dir).stat().st_uid).pw_dir).resolve()
    except (KeyError, OSError):
        home = None
    if home is not None and home != Path(home.anchor) and home.is_dir():
        roots.insert(0, home)
    return tuple(roots)


def check_inside(roots, paths, where: str) -> None:
    """Refuse, in one line, any of ``paths`` (``(what, path)`` pairs) not under one of ``roots``."""
    if not roots:
        raise FarmcoatError(
            f"{where}: this farm has no roots for inputs and outputs: give workers and submit "
            f"--allow-root DIR (or set ${ROOTS_ENV} on every machine)"
        )
    for what, path in paths:
        real = Path(path).resolve()
        if not any(real.is_relative_to(root) for root in roots):
            shown = ", ".join(str(r) for r in roots)
            also = f" (resolves to {real})" if str(real) != os.path.abspath(path) else ""
            raise FarmcoatError(
                f"{where}: {what} {path}{also} is outside the farm's roots ({shown}); "
                f"allow it with --allow-root DIR or ${ROOTS_ENV}"
            )


def job_paths(job_file, out_dir, inputs=()) -> list:
    """``(what, path)`` pairs of a job for :func:`check_inside`: job file, output directory, inputs."""
    return [("job file", job_file), ("output", out_dir), *(("input", p) for p in inputs)]
