"""The animated body: fixed triangles, vertices that depend on the frame."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from farmcoat.errors import FarmcoatError


class Body:
    """A triangle mesh whose vertex positions are a function of the frame number.

    Attributes
    ----------
    faces : (F, 3) int64
        Triangles, the same at every frame.
    rest_vertices : (N, 3) float64
        The reference pose (the bind pose of a glTF, the reference file of a sequence).
    frame_range : (int, int) or None
        First and last frame with data, or None for a static body (any frame allowed).
    source : Path
        The file the body came from.
    """

    def __init__(
        self,
        source,
        faces: np.ndarray,
        rest_vertices: np.ndarray,
        frame_range: tuple[int, int] | None,
        sampler: Callable[[float], np.ndarray] | None = None,
    ):
        self.source = Path(source)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        self.rest_vertices = np.ascontiguousarray(rest_vertices, dtype=np.float64)
        self.frame_range = None if frame_range is None else (int(frame_range[0]), int(frame_range[1]))
        self._sampler = sampler

    def vertices_at(self, frame) -> np.ndarray:
        """Vertex positions ``(N, 3)`` float64 at ``frame`` (a fractional frame interpolates)."""
        frame = float(frame)
        if not np.isfinite(frame):
            raise FarmcoatError(f"{self.source}: frame: {frame} is not a finite number")
        if self.frame_range is not None:
            first, last = self.frame_range
            if not first <= frame <= last:
                raise FarmcoatError(
                    f"{self.source}: frame: {frame:g} is outside the animation (frames {first}..{last})"
                )
        if self._sampler is None:
            return self.rest_vertices.copy()
        return np.array(self._sampler(frame), dtype=np.float64)

    def __repr__(self) -> str:
        return (
            f"Body({self.source.name!r}, vertices={len(self.rest_vertices)}, faces={len(self.faces)}, "
            f"frame_range={self.frame_range})"
        )
