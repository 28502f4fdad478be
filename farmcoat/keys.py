"""Key-vector curves: keyframed directions and lengths at key vertices, evaluated at any frame.

A key is attached to one base-mesh vertex (given by index, or as the rest vertex nearest a point) and
carries a curve of keyframes ``(frame, direction, length)``. At a frame it gives one tangent vector,
the input of the orientation field (FIELD.md). Directions are never interpolated by lerping raw
vectors (which can shrink through zero); they are interpolated by angle:

- ``space: surface`` (the default): a keyframe direction is given in rest-pose world coordinates. It is
  projected onto the rest tangent plane and stored as an angle in the key vertex's :class:`SurfaceFrames`
  frame. The angle (unwrapped along the shortest arc between consecutive keyframes) and the length are
  interpolated, and the vector is rebuilt in the key vertex's frame on the current, deformed mesh. So the
  key turns with the surface: it is carried by the deformation.
- ``space: world``: unit directions are interpolated along great circles (slerp, with the travelled
  angle as the interpolated parameter), then projected onto the current tangent plane, as the paper did
  with its invisible key objects.

Interpolation modes (:func:`interpolate`): ``step`` holds the previous keyframe; ``linear``; ``smooth``
is a cubic Hermite spline with Catmull-Rom tangents, zero tangents at the ends (values are held
constant outside the keyframes, so the curve stays C1 there) and Fritsch-Carlson limiting, so between
two keyframes it never leaves their range: lengths stay positive and constrained parameters stay valid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import FarmcoatError
from .geometry import MAX_COORDINATE, coordinate_problem, times_columns, vector_length

MODES = ("step", "linear", "smooth")
SPACES = ("surface", "world")

# A direction whose tangential part is below this fraction of its length is "along the normal".
_PARALLEL = 1e-6


def _segment(frames: np.ndarray, t: np.ndarray):
    """For frames ``t`` clamped to the keyframe range: the keyframe interval ``k`` and the position
    ``s`` in [0, 1] inside it (``s = 0`` exactly at keyframe ``k``)."""
    tc = np.clip(t, frames[0], frames[-1])
    k = np.clip(np.searchsorted(frames, tc, side="right") - 1, 0, len(frames) - 2)
    s = (tc - frames[k]) / (frames[k + 1] - frames[k])
    return k, s


def _tangents(frames: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Monotone-limited Catmull-Rom tangents, zero at both ends."""
    shape = (-1,) + (1,) * (values.ndim - 1)
    delta = np.diff(values, axis=0) / np.diff(frames).reshape(shape)
    m = np.zeros_like(values)
    if len(frames) > 2:
        cr = (values[2:] - values[:-2]) / (frames[2:] - frames[:-2]).reshape(shape)
        d0, d1 = delta[:-1], delta[1:]
        # At a local extremum the tangent is flat; elsewhere |m| <= 3 min(|d0|, |d1|) keeps each
        # interval monotone (Fritsch-Carlson), so the curve never overshoots a keyframe value.
        limit = 3.0 * np.minimum(np.abs(d0), np.abs(d1))
        m[1:-1] = np.where(d0 * d1 > 0, np.sign(cr) * np.minimum(np.abs(cr), limit), 0.0)
    return m


def interpolate(frames, values, t, mode: str = "linear") -> np.ndarray:
    """Evaluate the keyframed curve ``(frames, values)`` at frame(s) ``t``.

    ``frames`` (K,) strictly increasing; ``values`` (K,) or (K, D); ``t`` a number or an array. Before
    the first keyframe the curve holds the first value and after the last the last value. Returns an
    array of shape ``shape(t) + values.shape[1:]``.
    """
    x = np.asarray(frames, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if mode not in MODES:
        raise FarmcoatError(f"interpolation: unknown mode {mode!r} (use one of {', '.join(MODES)})")
    if len(x) == 1:
        return np.broadcast_to(y[0], t.shape + y.shape[1:]).copy()
    k, s = _segment(x, t)
    s = s.reshape(s.shape + (1,) * (y.ndim - 1))
    y0, y1 = y[k], y[k + 1]
    if mode == "step":
        return np.where(s >= 1.0, y1, y0)
    if mode == "linear":
        return y0 + s * (y1 - y0)
    m = _tangents(x, y)
    h = (x[k + 1] - x[k]).reshape(s.shape)
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * h * m[k] + (3 * s2 - 2 * s3) * y1 + (s3 - s2) * h * m[k + 1]


@dataclass(kw_only=True)
class KeyCurve:
    """One key: a vertex (``vertex`` index, or ``near`` a point whose closest rest vertex is used) and
    its keyframes ``frames`` (K,), ``directions`` (K,3), ``lengths`` (K,).

    ``label`` names the key in error messages (the job loader sets it to ``file:line: field``).
    """

    vertex: int | None = None
    near: np.ndarray | None = None
    space: str = "surface"
    interpolation: str = "smooth"
    frames: np.ndarray
    directions: np.ndarray
    lengths: np.ndarray
    label: str = "key"

    def __post_init__(self):
        if (self.vertex is None) == (self.near is None):
            raise FarmcoatError(f"{self.label}: give exactly one of vertex or near")
        if self.near is not None:
            try:
                self.near = np.asarray(self.near, dtype=np.float64).reshape(3)
            except (TypeError, ValueError):
                raise FarmcoatError(f"{self.label}: near must be a point [x, y, z]") from None
            if not np.isfinite(self.near).all():
                raise FarmcoatError(f"{self.label}: near {self.near.tolist()} must be finite")
            if np.abs(self.near).max() > MAX_COORDINATE:
                raise FarmcoatError(
                    f"{self.label}: near {self.near.tolist()} has a coordinate beyond "
                    f"+-{MAX_COORDINATE:g}, where squared distances overflow"
                )
        if self.space not in SPACES:
            raise FarmcoatError(f"{self.label}: space must be one of {', '.join(SPACES)}")
        if self.interpolation not in MODES:
            raise FarmcoatError(f"{self.label}: interpolation must be one of {', '.join(MODES)}")
        self.frames = np.asarray(self.frames, dtype=np.float64).reshape(-1)
        self.directions = np.asarray(self.directions, dtype=np.float64).reshape(-1, 3)
        self.lengths = np.asarray(self.lengths, dtype=np.float64).reshape(-1)
        K = len(self.frames)
        if K == 0 or self.directions.shape[0] != K or self.lengths.shape[0] != K:
            raise FarmcoatError(f"{self.label}: needs keyframes, each with a frame, a direction and a length")
        if not (np.all(np.isfinite(self.frames)) and np.all(np.diff(self.frames) > 0)):
            raise FarmcoatError(f"{self.label}: keyframe frames must be finite and strictly increasing")
        norms = np.linalg.norm(self.directions, axis=1)
        if not np.all(np.isfinite(norms) & (norms > 0)):
            raise FarmcoatError(f"{self.label}: every keyframe direction must be a finite, non-zero vector")
        if not np.all(np.isfinite(self.lengths) & (self.lengths > 0)):
            raise FarmcoatError(f"{self.label}: every keyframe length must be > 0")


def resolve_key_vertices(curves, rest_vertices) -> np.ndarray:
    """The base-mesh vertex of every key (M,): ``vertex`` as given (range-checked) or, for ``near``,
    the closest rest vertex (ties: the lowest index). Two keys on one vertex are an error."""
    V = np.asarray(rest_vertices, dtype=np.float64)
    out = np.empty(len(curves), dtype=np.int64)
    by_point = [c for c in curves if c.vertex is None]
    if by_point:
        problem = coordinate_problem(V, "mesh vertices")
        if problem:
            raise FarmcoatError(f"{by_point[0].label}: cannot find the vertex near a point: {problem}")
    for i, curve in enumerate(curves):
        if curve.vertex is not None:
            if not 0 <= curve.vertex < len(V):
                raise FarmcoatError(
                    f"{curve.label}: vertex {curve.vertex} is out of range (the mesh has {len(V)} vertices)"
                )
            out[i] = curve.vertex
            continue
        # Every squared distance (no k-d tree: a few keys, and scipy.spatial would cost each frame's
        # process more to load); argmin takes the first of equal ones, the lowest index.
        out[i] = np.argmin(np.sum((V - curve.near) ** 2, axis=1))
    values, counts = np.unique(out, return_counts=True)
    if np.any(counts > 1):
        vertex = values[counts > 1][0]
        a, b = np.flatnonzero(out == vertex)[:2]
        raise FarmcoatError(
            f"{curves[b].label}: resolves to vertex {vertex}, the same as {curves[a].label}; one vertex takes one key"
        )
    return out


def _unit_rows(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _neighbours(faces: np.ndarray, key_vertices: np.ndarray) -> np.ndarray:
    """Edge neighbours of each key vertex, ascending, padded with -1: (M, D)."""
    M = len(key_vertices)
    if M == 0:
        return np.full((0, 1), -1, dtype=np.int64)
    edges = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    edges = np.concatenate([edges, edges[:, ::-1]])
    order = np.argsort(key_vertices)
    sorted_keys = key_vertices[order]
    pos = np.clip(np.searchsorted(sorted_keys, edges[:, 0]), 0, M - 1)
    hit = (sorted_keys[pos] == edges[:, 0]) & (edges[:, 0] != edges[:, 1])
    pairs = np.unique(np.stack([order[pos[hit]], edges[hit, 1]], axis=1), axis=0)
    rows, nbrs = pairs[:, 0], pairs[:, 1]
    counts = np.bincount(rows, minlength=M)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = np.full((M, max(int(counts.max(initial=0)), 1)), -1, dtype=np.int64)
    out[rows, np.arange(len(rows)) - starts[rows]] = nbrs
    return out


class SurfaceFrames:
    """An orthonormal (tangent, bitangent, normal) frame at each key vertex, carried by deformation.

    The reference tangent of a key vertex is the direction to its lowest-index edge neighbour that is
    not degenerate (not at the same place, not along the normal), projected onto the tangent plane;
    the bitangent is ``normal x tangent``. The rest mesh fixes, for every neighbour, its angle in that
    frame; at any pose the tangent is rebuilt from the same neighbour on the deformed mesh (or, should it
    fold onto the normal there, from the next usable neighbour turned back by its rest angle).
    """

    def __init__(self, rest_vertices, faces, key_vertices, rest_normals, labels=None):
        self.key_vertices = np.asarray(key_vertices, dtype=np.int64).reshape(-1)
        self.labels = list(labels) if labels is not None else [f"key vertex {v}" for v in self.key_vertices]
        self.neighbours = _neighbours(np.asarray(faces, dtype=np.int64).reshape(-1, 3), self.key_vertices)
        p, usable, n = self._projected(rest_vertices, rest_normals, self.neighbours >= 0)
        first = self._first_usable(usable, "has no edge neighbour off its normal in the rest mesh")
        rows = np.arange(len(self.key_vertices))
        t = _unit_rows(p[rows, first])
        b = np.cross(n, t)
        self.usable = usable
        self.angles = np.arctan2(np.einsum("mdk,mk->md", p, b), np.einsum("mdk,mk->md", p, t))
        self.rest = np.stack([t, b, n], axis=1)

    def _projected(self, vertices, normals, mask):
        """Neighbour edges projected onto each key vertex's tangent plane, which are usable, and the
        unit normals."""
        V = np.asarray(vertices, dtype=np.float64)
        n = np.asarray(normals, dtype=np.float64)[self.key_vertices]
        norm = np.linalg.norm(n, axis=1)
        bad = np.flatnonzero(~(norm > 0) | ~np.isfinite(norm))
        if len(bad):
            raise FarmcoatError(f"{self.labels[bad[0]]}: vertex {self.key_vertices[bad[0]]} has no normal")
        n = n / norm[:, None]
        e = V[np.maximum(self.neighbours, 0)] - V[self.key_vertices][:, None, :]
        p = e - np.einsum("mdk,mk->md", e, n)[:, :, None] * n[:, None, :]
        lp, le = np.linalg.norm(p, axis=2), np.linalg.norm(e, axis=2)
        return p, mask & (le > 0) & (lp > _PARALLEL * le), n

    def _first_usable(self, usable: np.ndarray, problem: str) -> np.ndarray:
        none = np.flatnonzero(~usable.any(axis=1))
        if len(none):
            i = none[0]
            raise FarmcoatError(f"{self.labels[i]}: vertex {self.key_vertices[i]} {problem}")
        return np.argmax(usable, axis=1)

    def at(self, vertices, normals) -> np.ndarray:
        """The frames (M,3,3), rows (tangent, bitangent, normal), on the mesh ``vertices`` with unit
        vertex ``normals`` (same topology as the rest mesh)."""
        p, usable, n = self._projected(vertices, normals, self.usable)
        col = self._first_usable(usable, "has folded onto its normal: no edge neighbour is off it")
        rows = np.arange(len(self.key_vertices))
        tj = _unit_rows(p[rows, col])
        a = self.angles[rows, col][:, None]
        # Turn the neighbour's direction back by its rest angle about the normal.
        t = _unit_rows(np.cos(a) * tj - np.sin(a) * np.cross(n, tj))
        return np.stack([t, np.cross(n, t), n], axis=1)


def _surface_angles(curve: KeyCurve, rest_frame: np.ndarray) -> np.ndarray:
    """Keyframe directions as angles in the rest tangent frame, unwrapped along shortest arcs."""
    d = curve.directions
    x, y = times_columns(d, rest_frame[0]), times_columns(d, rest_frame[1])
    flat = np.flatnonzero(np.hypot(x, y) <= _PARALLEL * np.linalg.norm(d, axis=1))
    if len(flat):
        k = flat[0]
        raise FarmcoatError(
            f"{curve.label}: keyframe at frame {curve.frames[k]:g}: direction {d[k].tolist()} is along the "
            "surface normal at the key vertex, so it points nowhere in the surface"
        )
    theta = np.arctan2(y, x)
    step = (np.diff(theta) + np.pi) % (2 * np.pi) - np.pi
    return theta[0] + np.concatenate([[0.0], np.cumsum(step)])


def _world_direction(curve: KeyCurve, frame: float) -> np.ndarray:
    """The unit world direction at ``frame``: slerp between keyframes, the travelled angle being the
    interpolated quantity (so ``smooth`` eases it, ``step`` holds it)."""
    u = _unit_rows(curve.directions)
    if len(u) == 1:
        return u[0]
    omega = np.arctan2(np.linalg.norm(np.cross(u[:-1], u[1:]), axis=1), np.sum(u[:-1] * u[1:], axis=1))
    opposite = np.flatnonzero(omega > np.pi - 1e-6)
    if len(opposite):
        k = opposite[0]
        raise FarmcoatError(
            f"{curve.label}: directions at frames {curve.frames[k]:g} and {curve.frames[k + 1]:g} are "
            "opposite, so the way between them is undefined; add a keyframe in between"
        )
    phi = np.concatenate([[0.0], np.cumsum(omega)])
    k, _ = _segment(curve.frames, np.asarray(frame, dtype=np.float64))
    travelled = interpolate(curve.frames, phi, frame, curve.interpolation)
    w = omega[k]
    if w <= 1e-12:
        return u[k]
    s = np.clip((travelled - phi[k]) / w, 0.0, 1.0)
    return _unit_rows(np.sin((1 - s) * w) / np.sin(w) * u[k] + np.sin(s * w) / np.sin(w) * u[k + 1])


def key_vectors_at(curves, frame, rest_vertices, vertices, faces, normals_rest, normals):
    """The key vertices (M,) and their key vectors (M,3) at ``frame`` on the posed mesh ``vertices``.

    Each key vector lies in the current tangent plane of its vertex (``normals`` are the unit vertex
    normals of the posed mesh, ``normals_rest`` those of the rest mesh) and has the interpolated length.
    """
    key_vertices = resolve_key_vertices(curves, rest_vertices)
    if not len(curves):
        return key_vertices, np.zeros((0, 3))
    frames = SurfaceFrames(rest_vertices, faces, key_vertices, normals_rest, [c.label for c in curves])
    current = frames.at(vertices, normals)
    vectors = np.empty((len(curves), 3))
    for i, curve in enumerate(curves):
        length = interpolate(curve.frames, curve.lengths, frame, curve.interpolation)
        t, b, n = current[i]
        if curve.space == "surface":
            angles = _surface_angles(curve, frames.rest[i])
            angle = interpolate(curve.frames, angles, frame, curve.interpolation)
            direction = np.cos(angle) * t + np.sin(angle) * b
        else:
            world = _world_direction(curve, frame)
            tangential = world - times_columns(world, n) * n
            size = vector_length(tangential)
            if size <= _PARALLEL:
                raise FarmcoatError(
                    f"{curve.label}: at frame {frame:g} the world direction {np.round(world, 6).tolist()} "
                    f"is along the surface normal at vertex {key_vertices[i]}, so it points nowhere in the "
                    "surface"
                )
            direction = tangential / size
        vectors[i] = direction * length
    return key_vertices, vectors


def key_vectors_static(curves, vertices, faces, frame=None):
    """Key vectors on a mesh that does not move, at ``frame`` (default: the earliest keyframe)."""
    from .geometry import vertex_normals

    if frame is None:
        frame = min(float(c.frames[0]) for c in curves)
    normals = vertex_normals(vertices, faces)
    return key_vectors_at(curves, frame, vertices, vertices, faces, normals, normals)
