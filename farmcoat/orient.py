"""The surface orientation field: unit tangents T and scales s extended from a few key vectors.

The default (``method="heat"``) is the vector heat method (potpourri3d): the keys are parallel
transported over the surface and their lengths extended as a scalar; it is the solution of linear
problems, so it never depends on iteration counts or on earlier frames. Meshes that potpourri3d's
manifold solver refuses (hourglass vertices, as in cow.obj and teapot.obj) are solved with its point
cloud solver instead, which is logged. ``method="diffusion"`` is the paper's iterative diffusion
(Turk 2001), kept for comparison only.

Everything is computed on the welded mesh (UV seams closed) and scattered back to the input vertices.
"""

from __future__ import annotations

import logging

import numpy as np
import potpourri3d as pp3d
from numpy.typing import ArrayLike, NDArray

from .errors import FarmcoatError
from .geometry import area_weighted_normals, referenced, weld

log = logging.getLogger(__name__)

#: A key whose tangential part is at most this fraction of its length is "parallel to the normal".
KEY_PARALLEL = 1e-6
#: Iterations and step of the comparison-only diffusion method.
DIFFUSION_ITERATIONS = 200

METHODS = ("heat", "diffusion")

_REFUSED: set[tuple[int, bytes]] = set()  # meshes the manifold solver refused, already reported


def _unit(v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    length = np.asarray(np.linalg.norm(v, axis=-1), dtype=np.float64)
    return np.asarray(v / np.where(length > 0, length, 1.0)[..., None], dtype=np.float64), length


def _any_perpendicular(n: NDArray[np.float64]) -> NDArray[np.float64]:
    axis = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    return _unit(np.cross(n, axis))[0]


def project_tangent(
    vectors: NDArray[np.float64], normals: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit projections of ``vectors`` onto the planes normal to ``normals``, and their lengths."""
    p = vectors - (vectors * normals).sum(axis=1, keepdims=True) * normals
    return _unit(p)


def check_keys(
    key_vertices: ArrayLike, key_vectors: ArrayLike, count: int, normals: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Validate keys against a body of ``count`` vertices; return ``(indices (K,), vectors (K,3))``."""
    try:
        idx = np.asarray(key_vertices, dtype=np.int64).reshape(-1)
        vec = np.asarray(key_vectors, dtype=np.float64).reshape(-1, 3)
    except (TypeError, ValueError):
        raise FarmcoatError("keys: key vertices must be integers and key vectors 3-vectors") from None
    if len(idx) == 0:
        raise FarmcoatError("keys: at least one key vector is needed to orient the coat")
    if len(idx) != len(vec):
        raise FarmcoatError(f"keys: {len(idx)} key vertices but {len(vec)} key vectors")
    out = (idx < 0) | (idx >= count)
    if out.any():
        raise FarmcoatError(f"keys: key vertex {int(idx[out][0])} is out of range 0..{count - 1}")
    if not np.isfinite(vec).all():
        raise FarmcoatError(f"keys: key vector {int(np.argmax(~np.isfinite(vec).all(axis=1)))} is not finite")
    length = np.linalg.norm(vec, axis=1)
    if (length <= 0).any():
        k = int(np.argmax(length <= 0))
        raise FarmcoatError(f"keys: key vector {k} (vertex {int(idx[k])}) is zero; its length sets the feather size")
    _, tangential = project_tangent(vec, normals[idx])
    parallel = tangential <= KEY_PARALLEL * length
    if parallel.any():
        k = int(np.argmax(parallel))
        raise FarmcoatError(
            f"keys: key vector {k} (vertex {int(idx[k])}) is parallel to the surface normal, so it gives no "
            f"direction in the tangent plane"
        )
    # Several keys on one vertex (or on welded copies) are ambiguous; the last one given wins.
    return idx, vec


def orientation_field(
    V: ArrayLike, F: ArrayLike, key_vertices: ArrayLike, key_vectors: ArrayLike, method: str = "heat"
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit tangents T (N,3) with T . N = 0 and positive scales s (N,) from key vectors.

    ``key_vertices`` index ``V``; each key vector gives a direction (projected into the tangent
    plane, then normalised) and, by its length, the feather scale. At key vertices the result equals
    the keys exactly. ``method`` is ``"heat"`` (default) or ``"diffusion"`` (comparison only).
    """
    if method not in METHODS:
        raise FarmcoatError(f"orientation: unknown method {method!r} (choose from {', '.join(METHODS)})")
    w = weld(V, F)
    used = referenced(w.faces, len(w.vertices))
    # Solve on the vertices the faces use; isolated vertices take their nearest surface vertex's values.
    sub = np.flatnonzero(used)
    renum = np.full(len(w.vertices), -1)
    renum[sub] = np.arange(len(sub))
    Vs, Fs = w.vertices[sub], renum[w.faces]
    Ns = area_weighted_normals(Vs, Fs)
    normals = np.zeros((len(w.vertices), 3))
    normals[sub] = Ns
    idx, vec = check_keys(key_vertices, key_vectors, len(w.index), w.scatter(normals))
    ks = renum[w.index[idx]]
    if (ks < 0).any():
        raise FarmcoatError(f"keys: key vertex {int(idx[ks < 0][0])} belongs to no face")
    # Several keys on one (welded) vertex: the last one given wins.
    _, last = np.unique(ks[::-1], return_index=True)
    keep = np.sort(len(ks) - 1 - last)
    ks, vec = ks[keep], vec[keep]
    key_dir, _ = project_tangent(vec, Ns[ks])
    key_len = np.linalg.norm(vec, axis=1)
    solve = _heat if method == "heat" else _diffusion
    T, s = solve(Vs, Fs, Ns, ks, key_dir, key_len)
    T, s = _fill_unreached(Vs, Ns, T, s)
    T[ks], s[ks] = key_dir, key_len
    Tw, sw = np.zeros((len(w.vertices), 3)), np.zeros(len(w.vertices))
    Tw[sub], sw[sub] = T, s
    if len(sub) < len(w.vertices):
        from scipy.spatial import cKDTree  # rare (vertices in no face): not loaded for every frame

        lonely = np.flatnonzero(~used)
        _, near = cKDTree(Vs).query(w.vertices[lonely])
        Tw[lonely], sw[lonely] = T[near], s[near]
    return np.asarray(w.scatter(Tw), dtype=np.float64), np.asarray(w.scatter(sw), dtype=np.float64)


def _heat(
    V: NDArray[np.float64],
    F: NDArray[np.int64],
    N: NDArray[np.float64],
    ks: NDArray[np.int64],
    key_dir: NDArray[np.float64],
    key_len: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vector heat transport of the key directions and extension of their lengths (potpourri3d)."""
    try:
        solver = pp3d.MeshVectorHeatSolver(V, F)
    except RuntimeError as exc:
        # Once per mesh and process: every frame of an animation would say the same.
        key = (len(V), F.tobytes()[:4096])
        if key not in _REFUSED:
            _REFUSED.add(key)
            log.warning(
                "orientation: the mesh solver refused this mesh (%s); using the point cloud solver",
                str(exc).splitlines()[0][-120:],
            )
        solver = pp3d.PointCloudHeatSolver(V)
    bx, by, _ = solver.get_tangent_frames()
    local = np.stack([(key_dir * bx[ks]).sum(axis=1), (key_dir * by[ks]).sum(axis=1)], axis=1)
    moved = solver.transport_tangent_vectors(ks, local)
    T = moved[:, :1] * bx + moved[:, 1:] * by
    T, length = project_tangent(T, N)
    T[~(length > 0)] = np.nan
    s = np.asarray(solver.extend_scalar(ks, key_len), dtype=np.float64)
    return T, s


def _diffusion(
    V: NDArray[np.float64],
    F: NDArray[np.int64],
    N: NDArray[np.float64],
    ks: NDArray[np.int64],
    key_dir: NDArray[np.float64],
    key_len: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The paper's iterative diffusion: repeated tangent-plane averaging of neighbours, keys fixed.

    Kept for comparison: its result depends on the iteration count (DIFFUSION_ITERATIONS), which is
    exactly why it is not the default.
    """
    from scipy.sparse import coo_matrix

    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    n = len(V)
    A = coo_matrix((np.ones(2 * len(edges)), (edges.ravel(), edges[:, ::-1].ravel())), shape=(n, n)).tocsr()
    T = np.zeros((n, 3))
    s = np.zeros(n)
    reached = np.zeros(n)
    T[ks], s[ks], reached[ks] = key_dir, key_len, 1.0
    for _ in range(DIFFUSION_ITERATIONS):
        T, length = project_tangent(A @ T, N)
        weight = A @ reached
        s = np.divide(A @ (s * reached), weight, out=np.zeros(n), where=weight > 0)
        reached = ((length > 0) & (weight > 0)).astype(float)
        T[ks], s[ks], reached[ks] = key_dir, key_len, 1.0
    T[reached == 0] = np.nan
    s[reached == 0] = np.nan
    return T, s


def _fill_unreached(
    V: NDArray[np.float64], N: NDArray[np.float64], T: NDArray[np.float64], s: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vertices the solver could not reach (a component with no key) copy the nearest reached one."""
    bad = ~(np.isfinite(T).all(axis=1) & np.isfinite(s) & (s > 0))
    if not bad.any():
        return T, s
    log.warning("orientation: %d vertices lie on parts with no key; they copy the nearest keyed part", bad.sum())
    from scipy.spatial import cKDTree  # rare (parts with no key): not loaded for every frame

    good = np.flatnonzero(~bad)
    _, near = cKDTree(V[good]).query(V[bad])
    T, s = T.copy(), s.copy()
    Tb, length = project_tangent(T[good[near]], N[bad])
    # A copied direction parallel to the local normal leaves no tangent: any tangent will do.
    Tb[~(length > 0)] = _any_perpendicular(N[bad][~(length > 0)])
    T[bad], s[bad] = Tb, s[good[near]]
    return T, s
