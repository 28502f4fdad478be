"""Mesh geometry: checks, welding of coincident vertices, area-weighted vertex normals.

Everything here takes and returns numpy arrays. Welding is by exact position: the copies of a vertex
split along a UV seam share one welded index, so normals and orientation fields computed on the welded
mesh and scattered back make the seam invisible (FIELD.md, Inputs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import FarmcoatError

#: The largest coordinate magnitude accepted anywhere (vertices, key points): squared distances
#: of coordinates up to this stay finite in float64 (1e150 ** 2 = 1e300 < 1.8e308).
MAX_COORDINATE = 1e150


def coordinate_problem(points: ArrayLike, what: str = "vertices") -> str | None:
    """Why ``points`` (any shape of float coordinates) cannot be used, or None: NaN/infinite
    values, or a magnitude over :data:`MAX_COORDINATE` (squared distances would overflow)."""
    P = np.asarray(points, dtype=np.float64)
    if P.size == 0:
        return None
    rows = P.reshape(len(P), -1) if P.ndim > 1 else P.reshape(-1, 1)
    bad = ~np.isfinite(rows).all(axis=1)
    if bad.any():
        return f"{int(bad.sum())} {what} are NaN or infinite (first: {int(np.argmax(bad))})"
    huge = (np.abs(rows) > MAX_COORDINATE).any(axis=1)
    if huge.any():
        first = int(np.argmax(huge))
        return (
            f"{int(huge.sum())} {what} have a coordinate beyond +-{MAX_COORDINATE:g} (first: {first}, "
            f"{float(np.abs(rows[first]).max()):.3g}), where squared distances overflow"
        )
    return None


@dataclass(frozen=True)
class Weld:
    """The result of welding vertices at identical positions.

    ``vertices`` (W,3) are the unique positions in order of first appearance, ``faces`` (F,3) index
    them, ``index`` (N,) maps each original vertex to its welded vertex and ``first`` (W,) gives the
    lowest original index of each welded vertex (the one that stands for it, e.g. as a feather root).
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    index: NDArray[np.int64]
    first: NDArray[np.int64]

    def scatter(self, values: ArrayLike) -> NDArray[Any]:
        """Per-welded-vertex ``values`` back to the original vertices."""
        return np.asarray(values)[self.index]


def weld(vertices: ArrayLike, faces: ArrayLike) -> Weld:
    """Weld vertices with bit-identical positions; faces are remapped (none are dropped)."""
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    # Rows compared as raw bytes (much faster than unique(axis=0)); +0.0 turns -0.0 into 0.0 first.
    rows = np.ascontiguousarray(V + 0.0).view(np.dtype((np.void, V.itemsize * 3))).reshape(-1)
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # np.unique sorts lexicographically; renumber so welded vertices keep first-appearance order.
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    index = rank[inverse]
    first = first[order]
    return Weld(vertices=V[first], faces=index[F], index=index, first=first)


def times_columns(points: ArrayLike, matrix: ArrayLike) -> NDArray[np.float64]:
    """``points @ matrix`` by numpy's matmul rules (a matrix, a stack of matrices or one vector on
    either side: (M,3) points and a (3,K) matrix, 4x4 transforms, a (K,) vector of weights and a
    (K,L) table), each entry the sum of its K products in index order, the first product first, in
    plain IEEE arithmetic: the same bits on any CPU. numpy's ``@`` goes to BLAS, whose kernels (and
    their use of fused multiply-adds) OpenBLAS picks by CPU, and per-shot choices (key states,
    levels of detail) compare these values, as the posed bodies' plans and coats do."""
    a = np.asarray(points, dtype=np.float64)
    b = np.asarray(matrix, dtype=np.float64)
    rows = a if a.ndim > 1 else a[None, :]
    cols = b if b.ndim > 1 else b[:, None]
    inner = rows.shape[-1]
    if cols.shape[-2] != inner:
        raise ValueError(f"times_columns: shapes {a.shape} and {b.shape} do not multiply")
    if inner == 0:
        out = np.zeros(np.broadcast_shapes(rows.shape[:-2], cols.shape[:-2]) + (rows.shape[-2], cols.shape[-1]))
    else:
        out = rows[..., :, 0:1] * cols[..., 0:1, :]
        for k in range(1, inner):
            out = out + rows[..., :, k : k + 1] * cols[..., k : k + 1, :]
    if a.ndim == 1:
        out = out[..., 0, :]
    if b.ndim == 1:
        out = out[..., 0]
    return np.asarray(out, dtype=np.float64)


def vector_length(v: ArrayLike) -> float:
    """The length of one vector, its squares summed in index order (:func:`times_columns`): numpy's
    ``np.linalg.norm`` of a vector is BLAS's dot product, whose bits depend on the CPU."""
    return float(np.sqrt(times_columns(v, v)))


def face_normals_unnormalised(vertices: ArrayLike, faces: ArrayLike) -> NDArray[np.float64]:
    """``(b - a) x (c - a)`` for every triangle: twice the area times the unit normal."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return np.asarray(np.cross(b - a, c - a), dtype=np.float64)


def area_weighted_normals(V: NDArray[np.float64], F: NDArray[np.int64]) -> NDArray[np.float64]:
    """Unit area-weighted normals (N,3) of a mesh as given (no welding: see :func:`vertex_normals`)."""
    fn = face_normals_unnormalised(V, F)
    acc = np.zeros_like(V)
    for corner in range(3):
        for axis in range(3):
            acc[:, axis] += np.bincount(F[:, corner], weights=fn[:, axis], minlength=len(V))
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    # A vertex no face touches has no normal; it stays zero rather than NaN.
    return np.asarray(np.divide(acc, length, out=np.zeros_like(acc), where=length > 0), dtype=np.float64)


def vertex_normals(vertices: ArrayLike, faces: ArrayLike) -> NDArray[np.float64]:
    """Unit area-weighted vertex normals (N,3), computed on the welded mesh and scattered back.

    The normal of a vertex is the normalised sum of the unnormalised cross products of the faces
    around it; copies of a vertex along a UV seam get the normal of the welded vertex.
    """
    w = weld(vertices, faces)
    return np.asarray(w.scatter(area_weighted_normals(w.vertices, w.faces)), dtype=np.float64)


def referenced(faces: ArrayLike, count: int) -> NDArray[np.bool_]:
    """Boolean mask (count,) of the vertices that at least one face uses."""
    mask = np.zeros(count, dtype=bool)
    mask[np.asarray(faces, dtype=np.int64).reshape(-1)] = True
    return mask


def check_mesh(
    vertices: ArrayLike, faces: ArrayLike, name: str = "mesh"
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Validate a triangle mesh for the coat; return ``(V, F)`` as float64 / int64 arrays.

    Rejects (with one line naming ``name``): non-finite vertices or coordinates beyond
    :data:`MAX_COORDINATE`, no faces, faces that are not
    triangles or index out of range, degenerate faces (a repeated vertex or zero area) and
    non-manifold edges (shared by more than two faces). Duplicate and isolated vertices are allowed.
    """
    try:
        V = np.asarray(vertices, dtype=np.float64)
        F = np.asarray(faces, dtype=np.int64)
    except (TypeError, ValueError) as exc:
        raise FarmcoatError(f"{name}: vertices and faces must be numeric arrays ({exc})") from None
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise FarmcoatError(f"{name}: vertices must be a non-empty (N, 3) array, got shape {V.shape}")
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise FarmcoatError(
            f"{name}: {int(bad.sum())} vertices are NaN or infinite (first: vertex {int(np.argmax(bad))})"
        )
    problem = coordinate_problem(V)
    if problem:
        raise FarmcoatError(f"{name}: {problem}")
    if F.size == 0:
        raise FarmcoatError(f"{name}: the mesh has no faces")
    if F.ndim != 2 or F.shape[1] != 3:
        raise FarmcoatError(f"{name}: faces must be triangles (F, 3), got shape {F.shape}")
    if F.min() < 0 or F.max() >= len(V):
        raise FarmcoatError(f"{name}: face indices must lie in 0..{len(V) - 1}, found {F.min()}..{F.max()}")
    w = weld(V, F)
    Fw = w.faces
    repeated = (Fw[:, 0] == Fw[:, 1]) | (Fw[:, 1] == Fw[:, 2]) | (Fw[:, 2] == Fw[:, 0])
    zero_area = ~(np.linalg.norm(face_normals_unnormalised(V, F), axis=1) > 0)
    degenerate = repeated | zero_area
    if degenerate.any():
        raise FarmcoatError(
            f"{name}: {int(degenerate.sum())} degenerate faces (a repeated vertex or zero area; "
            f"first: face {int(np.argmax(degenerate))})"
        )
    edges = np.sort(np.concatenate([Fw[:, [0, 1]], Fw[:, [1, 2]], Fw[:, [2, 0]]]), axis=1)
    unique_edges, counts = np.unique(edges, axis=0, return_counts=True)
    over = counts > 2
    if over.any():
        a, b = unique_edges[np.argmax(over)]
        raise FarmcoatError(
            f"{name}: {int(over.sum())} non-manifold edges shared by more than two faces "
            f"(first: between vertices {int(w.first[a])} and {int(w.first[b])})"
        )
    return V, F


def bounding_diagonal(vertices: ArrayLike) -> float:
    """Length of the diagonal of the axis-aligned bounding box."""
    V = np.asarray(vertices, dtype=np.float64)
    return vector_length(V.max(axis=0) - V.min(axis=0))


def winding_number(vertices: ArrayLike, faces: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Generalised winding numbers (M,) of ``points`` with respect to a triangle mesh.

    About 1 inside a closed, outward-oriented mesh and 0 outside; on open meshes it degrades
    gracefully (Jacobson et al. 2013), so ``> 0.5`` is a robust "inside" test.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty(len(P))
    for i, p in enumerate(P):
        a, b, c = V[F[:, 0]] - p, V[F[:, 1]] - p, V[F[:, 2]] - p
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        div = la * lb * lc + (a * b).sum(1) * lc + (b * c).sum(1) * la + (c * a).sum(1) * lb
        out[i] = np.arctan2(det, div).sum() / (2 * np.pi)
    return out
