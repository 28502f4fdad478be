"""A cache on disk of arrays computed from an input file, keyed by the file's bytes.

Every ``farmcoat frame`` process (a farm task, an array job) would otherwise parse the same mesh
anew, importing the library that reads it. The parsed arrays are kept as ``.npz`` files under
``FARMCOAT_CACHE`` (default ``$XDG_CACHE_HOME/farmcoat``, else ``~/.cache/farmcoat``; ``off`` turns
the cache off), each named by a hash of the file's bytes and of what was computed from them (the
reader and its library's version), so an edited file or a new reader is a new entry and an entry
is never stale. Entries are written atomically. One that cannot be read is computed anew, and a
cache that cannot be written is passed over: it only saves time, and the arrays are the same
either way.
"""

from __future__ import annotations

import hashlib
import os
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .errors import EnvironmentFailure
from .fileio import atomic_path, file_sha256

ENV = "FARMCOAT_CACHE"


def cache_dir() -> Path | None:
    """Where entries live, or None when ``FARMCOAT_CACHE`` is ``off``."""
    value = os.environ.get(ENV, "").strip()
    if value.lower() == "off":
        return None
    if value:
        return Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "farmcoat"


def file_key(path: str | os.PathLike[str], *what: str) -> str:
    """The entry name for ``what`` computed from the file at ``path``: a SHA-256 of both."""
    return hashlib.sha256("\0".join((*what, file_sha256(path))).encode()).hexdigest()


def cached_arrays(key: str, compute: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The arrays stored under ``key``, or ``compute()``'s, stored for next time. An error that
    ``compute`` raises is raised, and nothing is stored."""
    folder = cache_dir()
    entry = None if folder is None else folder / f"{key}.npz"
    if entry is not None and entry.is_file():
        try:
            with np.load(entry, allow_pickle=False) as stored:
                return {name: stored[name] for name in stored.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile):
            pass  # unreadable (truncated by a full disk, say): computed and written again below
    arrays = compute()
    if entry is not None:
        named: dict[str, Any] = arrays  # (numpy's stubs would take a name for one of savez's options)
        try:
            with atomic_path(entry) as tmp, open(tmp, "wb") as f:
                np.savez(f, **named)
        except EnvironmentFailure:
            pass  # no room or no permission: the next process computes them too
    return arrays
