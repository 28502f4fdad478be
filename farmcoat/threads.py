"""How many threads this process may use: ``FARMCOAT_THREADS``, set for worker processes that share a
machine's cores (the local runner and the farm divide them)."""

from __future__ import annotations

import os

from .errors import FarmcoatError

ENV = "FARMCOAT_THREADS"
#: The most threads a process may be given: more is a typo, and the renderer fails to start them
#: (Dr.Jit raises "Resource temporarily unavailable" for 100000).
MAX_THREADS = 1024


def env_threads() -> int | None:
    """``FARMCOAT_THREADS`` as a whole number in 1..:data:`MAX_THREADS`, or None when it is unset or empty."""
    value = os.environ.get(ENV, "").strip()
    if not value:
        return None
    try:
        count = int(value)
    except ValueError:
        count = 0
    if not 1 <= count <= MAX_THREADS:
        raise FarmcoatError(f"{ENV}: must be a whole number from 1 to {MAX_THREADS}, got {value[:40]!r}")
    return count


def thread_share(processes: int) -> int:
    """The threads each of ``processes`` worker processes on this machine gets: its cores divided
    among them, within 1..:data:`MAX_THREADS` (as :func:`env_threads` reads them back)."""
    return min(MAX_THREADS, max(1, (os.cpu_count() or 1) // processes))
