"""farmcoat: field-line feather coats (FIELD.md is the exact definition of the math).

The public API::

    vertex_normals(V, F) -> N
    orientation_field(V, F, key_vertices, key_vectors, method="heat") -> T, s
    VectorField(V, N, T, n1, n2, k1, k2, b, neighbours=10)  .evaluate .frames .trace
    Template(vertices, faces); Template.load(path); Template.builtin(name)
    deform(field, template, roots, scale); rigid(field, template, roots, scale)
    Coat (vertices, faces, feather_id per face; .save)
    load_job(path) -> Job; frame_coat(job, frame) -> FrameCoats (.coat() -> Coat)

Names are imported on first use, so ``import farmcoat`` (and the command line's start) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ._version import __version__

#: public name -> the module that defines it
_EXPORTS = {
    "Coat": "coat",
    "FarmcoatError": "errors",
    "Template": "feather",
    "deform": "feather",
    "rigid": "feather",
    "VectorField": "field",
    "vertex_normals": "geometry",
    "load_job": "job",
    "orientation_field": "orient",
    "frame_coat": "pipeline",
}

__all__ = [
    "Coat",
    "FarmcoatError",
    "Template",
    "VectorField",
    "__version__",
    "deform",
    "frame_coat",
    "load_job",
    "orientation_field",
    "rigid",
    "vertex_normals",
]

if TYPE_CHECKING:
    from .coat import Coat
    from .errors import FarmcoatError
    from .feather import Template, deform, rigid
    from .field import VectorField
    from .geometry import vertex_normals
    from .job import load_job
    from .orient import orientation_field
    from .pipeline import frame_coat


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'farmcoat' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
