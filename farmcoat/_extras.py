"""Optional parts of farmcoat and the install extra that brings each.

The coat library needs numpy, scipy, trimesh, potpourri3d and numba only; jobs and the command line,
rendering and the farm each come with an extra (``pip install 'farmcoat[render]'``). Importing a
part whose extra is missing raises one line that names the extra, not a bare ImportError.
"""

from __future__ import annotations

import importlib.util

from .errors import FarmcoatError

#: extra -> what it is for
EXTRAS = {
    "jobs": "job files, glTF animation and the command line",
    "render": "rendering (Mitsuba 3, EXR files, HDR-FLIP golden checks)",
    "farm": "the render farm (Celery, Redis, SQLAlchemy)",
    "usd": "USD export (usd-core)",
}


class MissingExtra(FarmcoatError, ImportError):
    """A part of farmcoat was used whose install extra is missing."""


def require(module: str, extra: str) -> None:
    """Raise :class:`MissingExtra` naming ``extra`` when ``module`` cannot be imported."""
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise MissingExtra(
            f"{module} is not installed: {EXTRAS[extra]} need it; "
            f"install farmcoat[{extra}] (pip install 'farmcoat[{extra}]')"
        )
