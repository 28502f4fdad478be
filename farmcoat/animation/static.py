"""Static meshes read with trimesh, keeping the file's vertices.

What trimesh parses is kept in :mod:`farmcoat.diskcache`, so the processes that render a shot's
frames after the first load the arrays instead (trimesh, and the scipy it imports, take a third
of a second to import).
"""

from __future__ import annotations

import warnings
from importlib import metadata
from pathlib import Path

import numpy as np

from farmcoat.animation.body import Body
from farmcoat.diskcache import cached_arrays, file_key
from farmcoat.errors import FarmcoatError
from farmcoat.geometry import coordinate_problem

#: Names what _parse_mesh makes of a file: change it when that changes, so old cache entries are not used.
_READER = "read_mesh 1: process=False, maintain_order=True, STL merged"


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
        key = file_key(path, _READER, f"trimesh {metadata.version('trimesh')}")
    except OSError as exc:
        raise FarmcoatError(f"{path}: mesh: cannot read ({exc.strerror or type(exc).__name__})") from None
    arrays = cached_arrays(key, lambda: _parse_mesh(path), ("vertices", "faces"))
    vertices, faces = arrays["vertices"], arrays["faces"]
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


#: Mesh formats that are text only.
_TEXT_FORMATS = (".obj", ".off")


def _parse_mesh(path: Path) -> dict[str, np.ndarray]:
    """What trimesh reads of the file: ``vertices`` and ``faces`` (checked by read_mesh)."""
    import trimesh

    try:
        if path.suffix.lower() in _TEXT_FORMATS:
            # UTF-8 (or ASCII) only: trimesh guesses other encodings when charset_normalizer is
            # installed (requests brings it), and then reads a UTF-16 file or binary data as text.
            path.read_bytes().decode("utf-8")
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
    return {"vertices": vertices, "faces": faces}


def read_texcoords(path) -> np.ndarray | None:
    """``(F, 3, 2)`` texture coordinates of each corner of the triangles :func:`read_mesh` gives
    (OBJ ``vt``, PLY ``s t``), u right and v up as OBJ has them; None for a mesh without them.

    trimesh splits a mesh's vertices along its UV seams to give each one uv; the corners of the
    split mesh are matched to :func:`read_mesh`'s by position, so a seam vertex keeps the uv of
    each face around it."""
    import trimesh

    path = Path(path)
    vertices, faces = read_mesh(path)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            mesh = trimesh.load(str(path), process=False, force="mesh")
            uv = getattr(mesh.visual, "uv", None)
            split = np.asarray(mesh.vertices, dtype=np.float64)
            split_faces = np.asarray(mesh.faces, dtype=np.int64)
    except Exception as exc:  # noqa: BLE001 (read_mesh read it; trimesh's uv reader can still fail)
        message = " ".join(str(exc).split())[:200]
        problem = f"cannot read texture coordinates ({type(exc).__name__}: {message})"
        raise FarmcoatError(f"{path}: mesh: {problem}") from None
    if uv is None or len(uv) != len(split):
        return None
    uv = np.asarray(uv, dtype=np.float64)
    if split_faces.shape != faces.shape or not np.array_equal(split[split_faces], vertices[faces]):
        raise FarmcoatError(f"{path}: mesh: the texture coordinates do not line up with the triangles")
    if not np.isfinite(uv).all():
        raise FarmcoatError(f"{path}: mesh: texture coordinates contain NaN or infinity")
    return uv[split_faces]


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
