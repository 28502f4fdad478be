"""Bodies over time: static meshes, mesh sequences and glTF skinned/morphed animation.

Usage::

    body = load_body("scenes/wing/wing.glb", animation="fold")
    first, last = body.frame_range
    vertices = body.vertices_at(first)  # (N, 3) float64, triangles in body.faces
"""

from farmcoat.animation.body import Body
from farmcoat.animation.load import load_body, load_texcoords

__all__ = ["Body", "load_body", "load_texcoords"]
