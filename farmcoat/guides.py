"""Previews of a coat's guides, as in the paper's Figure 2: orientation arrows and field lines.

Both are written as files any mesh viewer opens: the arrows as a triangle mesh (flat arrows lying
in each vertex's tangent plane), the field lines as OBJ polylines (``l`` elements).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import FarmcoatError
from .fileio import atomic_path, atomic_write_text


def arrow_mesh(points, tangents, normals, lengths, width: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """Flat arrows (vertices, faces) from ``points`` along ``tangents`` of ``lengths``.

    Each arrow is a shaft quad and a head triangle in the plane spanned by its tangent and
    ``normals x tangents``; ``width`` is the head's half width relative to the length.
    """
    P = np.asarray(points, float)
    T = np.asarray(tangents, float)
    L = np.asarray(lengths, float).reshape(-1, 1)
    side = np.cross(np.asarray(normals, float), T) * L
    along = T * L
    shaft = 0.3 * width
    # Shaft quad (0..3) then head triangle (4..6) per arrow.
    corners = [
        P - shaft * side,
        P + shaft * side,
        P + 0.7 * along + shaft * side,
        P + 0.7 * along - shaft * side,
        P + 0.7 * along - width * side,
        P + 0.7 * along + width * side,
        P + along,
    ]
    verts = np.stack(corners, axis=1).reshape(-1, 3)
    local = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]])
    faces = (local[None] + 7 * np.arange(len(P))[:, None, None]).reshape(-1, 3)
    return verts, faces


def write_arrows(path, points, tangents, normals, lengths) -> Path:
    """Write the orientation field as a mesh of flat arrows (PLY, OBJ, GLB ...)."""
    import trimesh

    verts, faces = arrow_mesh(points, tangents, normals, lengths)
    path = Path(path)
    with atomic_path(path) as tmp:
        trimesh.Trimesh(verts, faces, process=False).export(str(tmp), file_type=path.suffix.lstrip(".").lower())
    return path


def write_polylines(path, lines) -> Path:
    """Write polylines (S,C,3) as an OBJ file of ``v`` and ``l`` elements."""
    path = Path(path)
    if path.suffix.lower() != ".obj":
        raise FarmcoatError(f"{path}: field lines are written as OBJ polylines; use a .obj name")
    lines = np.asarray(lines, float)
    S, C = lines.shape[:2]
    verts = "\n".join(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in lines.reshape(-1, 3))
    ids = 1 + np.arange(S * C).reshape(S, C)
    elems = "\n".join("l " + " ".join(map(str, row)) for row in ids)
    atomic_write_text(path, f"# farmcoat field lines: {S} lines of {C} points\n{verts}\n{elems}\n")
    return path
