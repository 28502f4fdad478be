"""Static meshes read with trimesh, keeping the file's vertices."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import trimesh

from farmcoat.animation.body import Body
from farmcoat.errors import FarmcoatError
from farmcoat.geometry import coordinate_problem


def read_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(N, 3)`` float64 and triangles ``(F, 3)`` int64 of a mesh file.

    Vertices keep the file's order: nothing is merged or split (an OBJ's UV seams do not split
    vertices), so a sequence of exported frames lines up vertex for vertex. Vertices that no
    triangle uses are dropped (keeping the order of the rest) because they carry no surface and
    make the Laplacians of the later steps singular. STL has no shared vertices, so its equal
    corners are merged.
    """
    path = Path(path)
    if not path.is_file():
        raise FarmcoatError(f"{path}: mesh: file not found")
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")  # trimesh and numpy warn about what is refused below
            mesh = trimesh.load(str(path), process=False, force="mesh", maintain_order=True)
            if path.suffix.lower() == ".stl":
                mesh.merge_vertices()
            faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
            vertices = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    except (UnicodeError, ModuleNotFoundError):  # trimesh guesses a text encoding, and fails
        raise FarmcoatError(
            f"{path}: mesh: cannot read (not valid text for a {path.suffix or 'mesh'} "
            "file: binary data or an unknown encoding)"
        ) from None
    except Exception as exc:  # noqa: BLE001 (trimesh raises many types for malformed files)
        message = " ".join(str(exc).split())[:200]
        raise FarmcoatError(f"{path}: mesh: cannot read ({type(exc).__name__}: {message})") from None
    if len(faces) == 0:
        raise FarmcoatError(f"{path}: mesh: has no faces")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise FarmcoatError(
            f"{path}: mesh: face indices must lie in 0..{len(vertices) - 1} (it has {len(vertices)} vertices), found "
            f"{faces.min()}..{faces.max()}"
        )
    if not np.isfinite(vertices).all():
        raise FarmcoatError(f"{path}: mesh: vertex positions contain NaN or infinity")
    problem = coordinate_problem(vertices)
    if problem:
        raise FarmcoatError(f"{path}: mesh: {problem}")
    return vertices, faces


def load_static(path) -> Body:
    """A body that does not move."""
    vertices, faces = read_mesh(path)
    return Body(path, faces, vertices, frame_range=None)


def write_obj(path, vertices, faces, comment: str = "", digits: int = 5) -> None:
    """Write a triangle mesh as a plain OBJ with fixed-precision coordinates, atomically.

    The bytes depend only on the arrays (no library version or timestamp), so a build script that
    writes a committed mesh reproduces it exactly.
    """
    from farmcoat.fileio import atomic_write_text

    lines = [f"# {comment}"] if comment else []
    lines += [f"v {x:.{digits}f} {y:.{digits}f} {z:.{digits}f}" for x, y, z in np.asarray(vertices)]
    lines += [f"f {a} {b} {c}" for a, b, c in np.asarray(faces) + 1]
    atomic_write_text(path, "\n".join(lines) + "\n")
