"""``load_body``: pick the reader for a static mesh, a mesh sequence or a glTF file."""

from __future__ import annotations

from pathlib import Path

from farmcoat.animation.body import Body
from farmcoat.animation.static import load_static, read_texcoords
from farmcoat.errors import FarmcoatError

# The glTF and sequence readers are imported where they are used: a static mesh's frame does not
# load pygltflib.


def load_body(mesh_path, *, animation=None, sequence=None, rest_frame=None, fps: float = 24.0) -> Body:
    """Load the body a coat grows on.

    Parameters
    ----------
    mesh_path : path
        A static mesh (any format trimesh reads) or a ``.glb``/``.gltf``. With ``sequence`` it is
        the reference mesh (may be None: the first frame is the reference then).
    animation : str, optional
        The glTF animation to play (default: the first one, if any).
    sequence : str, optional
        A pattern such as ``"frames/wing_{frame:04d}.ply"``: frame ``f`` is that file.
    rest_frame : number, optional
        Take ``rest_vertices`` from this frame instead of the bind pose / reference mesh.
    fps : float
        glTF frames per second: frame ``f`` is time ``f / fps``.
    """
    path = None if mesh_path is None else Path(mesh_path)
    is_gltf = path is not None and path.suffix.lower() in (".glb", ".gltf")
    if sequence is not None:
        if is_gltf or animation is not None:
            raise FarmcoatError(f"{path}: sequence: a mesh sequence cannot be combined with a glTF animation")
        from farmcoat.animation.sequence import load_sequence

        return load_sequence(path, sequence, rest_frame=rest_frame)
    if path is None:
        raise FarmcoatError("mesh: no mesh file given")
    if is_gltf:
        from farmcoat.animation.gltf import load_gltf

        return load_gltf(path, animation=animation, rest_frame=rest_frame, fps=fps)
    if animation is not None:
        raise FarmcoatError(f"{path}: animation: {animation!r} given but the file is not glTF (.glb/.gltf)")
    return load_static(path)


def load_texcoords(mesh_path):
    """``(F, 3, 2)`` texture coordinates of each corner of the body's triangles (u right, v up as
    in OBJ), in the order of :func:`load_body`'s ``faces`` for the same ``mesh_path`` (a static
    mesh, a sequence's reference mesh or a glTF's ``TEXCOORD_0``), or None when it has none."""
    path = Path(mesh_path)
    if path.suffix.lower() in (".glb", ".gltf"):
        from farmcoat.animation.gltf import gltf_texcoords

        return gltf_texcoords(path)
    return read_texcoords(path)
