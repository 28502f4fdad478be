"""How many threads this process may use: ``FARMCOAT_THREADS``, set for worker processes that share a
machine's cores (the local runner and the farm divide them)."""

from __future__ import annotations

import os

from .errors import FarmcoatError

ENV = "FARMCOAT_THREADS"


def env_threads() -> int | None:
    """``FARMCOAT_THREADS`` as a whole number >= 1, or None when it is unset or empty."""
    value = os.environ.get(ENV, "").strip()
    if not value:
        return None
    try:
        count = int(value)
    except ValueError:
        count = 0
    if count < 1:
        raise FarmcoatError(f"{ENV}: must be a whole number >= 1, got {value!r}")
    return count
