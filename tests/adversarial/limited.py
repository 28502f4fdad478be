"""The installed ``farmcoat`` in a subprocess with bounded memory (RLIMIT_DATA) and time: an input that
would eat the machine fails its test instead of taking the test machine down."""

from __future__ import annotations

import os
import resource
import subprocess
import sys

from .helpers import FARMCOAT

GIB = 2**30


def run_limited(*args, memory: int = 2 * GIB, timeout: float = 60, cwd=None, env=None):
    """``(exit code, stdout, stderr)``; a run past ``timeout`` counts as exit code 124."""
    exe = [str(FARMCOAT)] if FARMCOAT.exists() else [sys.executable, "-m", "farmcoat.cli"]
    full_env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    full_env.update(env or {})

    def limit():
        resource.setrlimit(resource.RLIMIT_DATA, (memory, memory))

    try:
        proc = subprocess.run(
            [*exe, *map(str, args)],
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=cwd,
            env=full_env,
            preexec_fn=limit,
        )
    except subprocess.TimeoutExpired as exc:
        return 124, exc.stdout or "", f"timed out after {timeout} s"
    return proc.returncode, proc.stdout, proc.stderr
