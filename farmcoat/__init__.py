"""farmcoat: field-line feather coats (FIELD.md is the exact definition of the math).

The public API::

    vertex_normals(V, F) -> N
    orientation_field(V, F, key_vertices, key_vectors, method="heat") -> T, s
    VectorField(V, N, T, n1, n2, k1, k2, b, neighbours=10)  .evaluate .frames .trace
    Template(vertices, faces); Template.load(path); Template.builtin(name)
    deform(field, template, roots, scale); rigid(field, template, roots, scale)
    Coat; grow_coat(...)
"""

__version__ = "0.1.0"

from .errors import FarmcoatError
from .feather import Template, deform, rigid
from .field import VectorField
from .geometry import vertex_normals
from .orient import orientation_field

__all__ = [
    "FarmcoatError",
    "Template",
    "VectorField",
    "deform",
    "orientation_field",
    "rigid",
    "vertex_normals",
    "__version__",
]
