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

#: The format specs a frame number may have: an alignment (with a fill of ``_`` or a space, or zeros
#: on the left), a sign, zero padding, a width and ``d``: ``{frame}``, ``{frame:04d}``, ``{frame:>6}``,
#: ``{frame:0>4}``, ``{frame:_<4}``. (Zeros on the right would read frame 1 as 1000.)
_FRAME_SPEC = re.compile(r"(?:[_ ]?[<>=^]|0[>=])?[+-]?0?(?P<width>[1-9][0-9]*)?d?")
#: The widest a frame number may be padded (a frame number has at most 11 characters).
MAX_FRAME_WIDTH = 32


def pattern_problem(pattern: str) -> str | None:
    """What is wrong with a sequence pattern, or None: it must name the frame once, as ``{frame}``
    with a frame number's format spec (:data:`_FRAME_SPEC`, at most :data:`MAX_FRAME_WIDTH` wide:
    ``{frame:>999999999}`` would make names of a gigabyte); no other field, conversion, attribute
    or index."""
    hint = "use {frame} or {frame:04d} for the frame number"
    try:
        pieces = list(string.Formatter().parse(pattern))
    except ValueError as exc:
        return f"bad file pattern ({exc}): {hint}"
    fields = [(name, spec, conversion) for _, name, spec, conversion in pieces if name is not None]
    if [name for name, _, _ in fields] != ["frame"]:
        shown = ", ".join(f"{{{name[:40]}}}" for name, _, _ in fields[:4]) or "none"
        return f"the pattern must contain {{frame}} exactly once (found fields: {shown}): {hint}"
    _, spec, conversion = fields[0]
    match = _FRAME_SPEC.fullmatch(spec or "")
    if conversion is not None or match is None:
        written = f"{{frame{'!' + conversion if conversion else ''}{':' + spec if spec else ''}}}"
        return f"{written[:60]} is not a frame number's format: {hint}, or {{frame:>6}}"
    if int(match["width"] or 0) > MAX_FRAME_WIDTH:
        return f"the frame number's width {match['width'][:20]} is more than {MAX_FRAME_WIDTH}"
    return None


def _split_pattern(pattern: str) -> list[tuple[str, str | None]]:
    """``(literal, format_spec)`` pieces of the pattern; the only field allowed is ``frame``."""
    problem = pattern_problem(pattern)
    if problem:
        raise FarmcoatError(f"{pattern}: sequence: {problem}")
    return [(literal, None if name is None else spec) for literal, name, spec, _ in string.Formatter().parse(pattern)]


def sequence_frames(pattern: str) -> list[int]:
    """The frame numbers whose files exist, sorted, for a pattern such as ``mesh_{frame:04d}.ply``."""
    pieces = _split_pattern(pattern)
    wildcard = "".join(glob.escape(lit) + ("*" if spec is not None else "") for lit, spec in pieces)
    # The frame's text with its padding (spaces, '_', zeros, a sign), read as a number below.
    regex = re.compile("".join(re.escape(lit) + ("([-+0-9_ ]+)" if spec is not None else "") for lit, spec in pieces))
    frames = set()
    for name in glob.glob(wildcard):
        match = regex.fullmatch(name)
        frame = _number(match.group(1)) if match else None
        # Formatting back rejects names the pattern would not produce (e.g. '7' for '{frame:04d}').
        if frame is not None and pattern.format(frame=frame) == name:
            frames.add(frame)
    return sorted(frames)


def _number(text: str) -> int | None:
    """The frame number in ``text`` (padded by the pattern's fill: spaces, '_' or zeros before a
    sign), or None when there is none."""
    match = re.fullmatch(r"[_ 0]*?([-+]?[0-9]{1,11})[_ ]*", text)
    return int(match.group(1)) if match else None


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
