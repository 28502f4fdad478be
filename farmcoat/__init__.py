"""farmcoat: field-line feather coats (FIELD.md is the exact definition of the math).

The public API::

    vertex_normals(V, F) -> N
    orientation_field(V, F, key_vertices, key_vectors, method="heat") -> T, s
    VectorField(V, N, T, n1, n2, k1, k2, b, neighbours=10)  .evaluate .frames .trace
    Template(vertices, faces); Template.load(path); Template.builtin(name)
    deform(field, template, roots, scale); rigid(field, template, roots, scale)
    Coat (vertices, faces, feather_id per face; .save)
    load_job(path) -> Job; frame_coat(job, frame) -> FrameCoats (.coat() -> Coat)
"""

__version__ = "0.1.0"

from .coat import Coat
from .errors import FarmcoatError
from .feather import Template, deform, rigid
from .field import VectorField
from .geometry import vertex_normals
from .job import load_job
from .orient import orientation_field
from .pipeline import frame_coat

__all__ = [
    "Coat",
    "FarmcoatError",
    "Template",
    "VectorField",
    "deform",
    "frame_coat",
    "load_job",
    "orientation_field",
    "rigid",
    "vertex_normals",
    "__version__",
]
