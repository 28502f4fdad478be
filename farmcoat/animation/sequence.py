"""Mesh sequences: one file per frame, named by a pattern such as ``frames/wing_{frame:04d}.ply``."""

from __future__ import annotations

import functools
import glob
import math
import re
import string
from pathlib import Path

import numpy as np

from farmcoat.animation.body import Body
from farmcoat.animation.static import read_mesh
from farmcoat.errors import FarmcoatError


def _split_pattern(pattern: str) -> list[tuple[str, str | None]]:
    """``(literal, format_spec)`` pieces of the pattern; the only field allowed is ``frame``."""
    try:
        pieces = list(string.Formatter().parse(pattern))
    except ValueError as exc:
        raise FarmcoatError(f"{pattern}: sequence: bad pattern ({exc})") from None
    fields = [name for _, name, _, _ in pieces if name is not None]
    if fields != ["frame"]:
        raise FarmcoatError(
            f"{pattern}: sequence: the pattern must contain {{frame}} exactly once (found fields {fields})"
        )
    return [(literal, None if name is None else spec) for literal, name, spec, _ in pieces]


def sequence_frames(pattern: str) -> list[int]:
    """The frame numbers whose files exist, sorted, for a pattern such as ``mesh_{frame:04d}.ply``."""
    pieces = _split_pattern(pattern)
    wildcard = "".join(glob.escape(lit) + ("*" if spec is not None else "") for lit, spec in pieces)
    regex = re.compile("".join(re.escape(lit) + ("(-?[0-9]+)" if spec is not None else "") for lit, spec in pieces))
    frames = set()
    for name in glob.glob(wildcard):
        match = regex.fullmatch(name)
        # Formatting back rejects names the pattern would not produce (e.g. '7' for '{frame:04d}').
        if match and pattern.format(frame=int(match.group(1))) == name:
            frames.add(int(match.group(1)))
    return sorted(frames)


def load_sequence(mesh_path, pattern, *, rest_frame=None) -> Body:
    """A body whose frame ``f`` is the mesh file ``pattern.format(frame=f)``.

    Every frame must have the topology (vertex count and triangles) of the reference mesh:
    ``mesh_path`` when given, else the first frame found. ``rest_vertices`` is the reference
    mesh, or frame ``rest_frame`` when given. A fractional frame blends the two frames around it
    linearly. Frames are read when first asked for; the last few are kept.
    """
    pattern = str(pattern)
    frames = sequence_frames(pattern)
    if not frames:
        raise FarmcoatError(f"{pattern}: sequence: no files match the pattern")
    reference = Path(mesh_path) if mesh_path is not None else Path(pattern.format(frame=frames[0]))
    ref_vertices, faces = read_mesh(reference)

    @functools.lru_cache(maxsize=4)
    def frame_vertices(frame: int) -> np.ndarray:
        path = Path(pattern.format(frame=frame))
        if not path.is_file():
            raise FarmcoatError(f"{pattern}: sequence frame {frame}: missing (expected {path})")
        vertices, frame_faces = read_mesh(path)
        if len(vertices) != len(ref_vertices):
            raise FarmcoatError(
                f"{path}: sequence frame {frame}: has {len(vertices)} vertices, the reference "
                f"{reference} has {len(ref_vertices)}"
            )
        if frame_faces.shape != faces.shape or not np.array_equal(frame_faces, faces):
            raise FarmcoatError(f"{path}: sequence frame {frame}: triangles differ from the reference {reference}")
        vertices.setflags(write=False)
        return vertices

    def sample(frame: float) -> np.ndarray:
        lo = math.floor(frame)
        u = frame - lo
        if u == 0.0:
            return frame_vertices(lo)
        return (1.0 - u) * frame_vertices(lo) + u * frame_vertices(lo + 1)

    body = Body(reference, faces, ref_vertices, (frames[0], frames[-1]), sample)
    if rest_frame is not None:
        body.rest_vertices = body.vertices_at(rest_frame)
    return body
