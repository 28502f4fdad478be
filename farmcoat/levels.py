"""Feathers on their own level sets (``deform: levels``): coats whose feathers do not meet each other
or the body, built without any collision search at frame time.

The construction (see ``../shared/LAYERS.md`` for the reasoning and the measured figures):

* Once per shot, on the rest pose (:meth:`LevelPlan.build`):

  - a level function ``lambda`` per surface vertex, the least-squares solution of
    ``grad lambda ~ T`` (a cotangent Poisson solve; it rises along the coat's orientation field);
  - each feather's footprint: its template laid in the root's tangent frame (x along U, y along T,
    times its scale) and projected to the closest point of the feather's own surface patch (the
    faces connected to the root inside a ball about the feather's size), kept as face + barycentrics;
  - a conflict graph: two feathers conflict when their footprints share a face or touch faces that
    share a vertex;
  - one integer level slot ``m_i`` per feather, greedily in order of decreasing ``lambda``: the
    largest integer below ``min over its footprint of lambda / delta`` that no conflicting feather
    holds yet. So conflicting feathers get level values ``c_i = m_i delta`` at least ``delta``
    apart, and no feather sinks more than its conflict degree (no chaining);
  - all of this in each key state of the shot (the orientation field and scales at its frames,
    when its keys move): footprints that overlap in any state conflict, each slot lies below the
    feather's levels in every state, and each later state's feet follow the previous one's by the
    laid template's motion (so none jumps across the body as the keys turn);
  - with ``max_stem``, the feathers whose base would float too high are left out and the rest
    planned again; with ``untangle``, the coat is grown in each state (or in the poses of the
    shot's sampled frames, beside the other coats) and tested exactly, and the feathers that are
    inside the body, meet another coat or are needed to cover the intersecting pairs are left out,
    the rest unchanged (the triangulation's error can outrun the level gap on sharply curved skin).

* Every frame (:func:`levels_deform`): vertex j of feather i is its foot point ``q_j`` (in the
  frame's key state) on the moved surface, lifted along the interpolated vertex normal by

      h_j = rho(q_j) * (h0 + alpha * (lambda(q_j) - c_i + theta * delta * z_j))

  with ``z_j`` in [0, 1] the template's thickness coordinate, ``rho(q)`` in (0, 1] a clearance
  factor that depends on the surface point only (it shrinks heights where another layer of the
  body comes close in front, as on the folded wing). At every surface point, two conflicting
  feathers' heights differ by at least ``rho alpha (1 - theta) delta``, whatever their shapes,
  so they are disjoint up to the discretisation's error; feathers of disjoint footprints lie over
  disjoint skin; every height is at least ``rho h0 > 0``, so nothing enters the body. Each feather
  depends only on the plan's data for its own root and on the surface: frames stay independent,
  linear and parallel, and culling works unchanged.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from . import buffers
from .errors import FarmcoatError

#: Defaults, in units of the coat's median feather scale where they are lengths.
ALPHA = 0.3  # rise of a feather per unit of lambda (its slope off the skin)
DELTA = 0.02  # level gap between conflicting feathers (times the median scale)
THETA = 0.2  # share of the level gap a feather's thickness may use
LIFT = 0.25  # h0, the lowest height, as a share of alpha * delta
CLEARANCE = 2.0  # heights stay below clearance / CLEARANCE in front of another layer
SAFETY = 1.5  # margin on the measured discretisation error
PHONG = 0.75  # Phong tessellation's blend for the foot points (0: the flat faces)
CONE = 0.5  # "in front" of a vertex: within acos(CONE) of its normal (full weight)
OVERLAP_MARGIN = 0.5  # footprints nearer than this many of their edge lengths conflict
CONE_EDGE = 0.2  # and fading out to acos(CONE_EDGE), so nothing jumps as a layer comes round


def _kernels():
    from . import _levels_kernels

    return _levels_kernels


def _csr(rows, cols, n):
    order = np.lexsort((cols, rows))
    rows, cols = rows[order], cols[order]
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=ptr[1:])
    return ptr, np.ascontiguousarray(cols, dtype=np.int64)


def level_function(V, F, T) -> tuple[np.ndarray, np.ndarray]:
    """lambda (N,) with grad lambda ~ T in least squares (area-weighted, per face), its area-weighted
    mean zero on each connected component; and its vertex gradients (N,3). Solved by
    :func:`_poisson_solve`, so the same bit for bit on any CPU: a plan's discrete choices (slots,
    ``max_stem``, ``untangle``) hang on these values' last bits."""
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(b - a, c - a)
    dbl = np.linalg.norm(n, axis=1)
    ok = dbl > 1e-300
    nu = np.divide(n, dbl[:, None], out=np.zeros_like(n), where=ok[:, None])
    area = 0.5 * dbl
    # grad phi_i = n x (v_k - v_j) / (2A) for the corner i opposite edge (j, k)
    grads = []
    for _i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        e = V[F[:, k]] - V[F[:, j]]
        grads.append(np.divide(np.cross(nu, e), dbl[:, None], out=np.zeros_like(e), where=ok[:, None]))
    nf, nv = len(F), len(V)
    rows = np.concatenate([3 * np.repeat(np.arange(nf), 3) + np.tile(np.arange(3), nf)] * 3)
    cols = np.concatenate([np.repeat(F[:, corner], 3) for corner in range(3)])
    vals = np.concatenate([g.reshape(-1) for g in grads])
    G = sp.csr_matrix((vals, (rows, cols)), shape=(3 * nf, nv))
    Tf = (np.asarray(T, np.float64)[F].sum(axis=1)) / 3.0
    Tf -= np.einsum("ij,ij->i", Tf, nu)[:, None] * nu
    length = np.linalg.norm(Tf, axis=1, keepdims=True)
    Tf = np.divide(Tf, length, out=np.zeros_like(Tf), where=length > 0)
    L = (G.T @ sp.diags(np.repeat(area, 3)) @ G).tocsr()
    L.eliminate_zeros()
    L.sort_indices()
    rhs = G.T @ (np.repeat(area, 3) * Tf.reshape(-1))
    mass = np.bincount(F.reshape(-1), weights=np.repeat(area / 3.0, 3), minlength=nv)
    lam = _poisson_solve(L, rhs, mass)
    # Vertex gradients (area-weighted face gradients, in the tangent plane) for the smooth
    # interpolant of lambda (see foot_levels).
    gf = (G @ lam).reshape(nf, 3)
    grad = np.zeros((nv, 3))
    for corner in range(3):
        for axis in range(3):
            grad[:, axis] += np.bincount(F[:, corner], weights=area * gf[:, axis], minlength=nv)
    wsum = np.bincount(F.reshape(-1), weights=np.repeat(area, 3), minlength=nv)
    grad = np.divide(grad, wsum[:, None], out=np.zeros_like(grad), where=wsum[:, None] > 0)
    return lam, grad


def _poisson_solve(L, rhs, mass, tol=1e-12) -> np.ndarray:
    """The solution x of ``L x = rhs`` (L a cotangent-like Laplacian, CSR with sorted indices) whose
    ``mass``-weighted mean is zero on each connected component of L's graph.

    Conjugate gradients in plain, ordered IEEE arithmetic (:func:`_levels_kernels.laplacian_solve`)
    rather than a sparse LU: SuperLU's BLAS kernels differ between CPUs in the last bits, and
    OpenBLAS picks them by CPU (``OPENBLAS_CORETYPE``), so two farm nodes would plan different coats.
    Raises FarmcoatError if it does not converge (a mesh far too ill-shaped to solve on)."""
    from scipy.sparse.csgraph import connected_components

    n = L.shape[0]
    _, comp = connected_components(L, directed=False)
    comp = comp.astype(np.int64)
    count = np.bincount(comp).astype(np.float64)
    x = np.zeros(n)
    max_iter = 20 * n + 1000
    used = _kernels().laplacian_solve(
        L.indptr.astype(np.int64),
        L.indices.astype(np.int64),
        L.data,
        np.asarray(rhs, np.float64),
        comp,
        count,
        tol,
        max_iter,
        x,
    )
    if used > max_iter:
        raise FarmcoatError(f"levels: the level function's solve did not converge in {max_iter} iterations")
    weight = np.bincount(comp, weights=mass)
    mean = np.divide(np.bincount(comp, weights=mass * x), weight, out=np.zeros_like(weight), where=weight > 0)
    return x - mean[comp]


def foot_levels(V, F, lam, grad, face, bary, smooth=True) -> np.ndarray:
    """lambda at foot points (face, barycentrics): with ``smooth``, the barycentric blend of each
    corner's first-order expansion lambda_k + grad_k . (x - v_k), which is continuous across edges
    and has much smaller kinks there than the linear interpolant."""
    corners = F[face]
    lin = (lam[corners] * bary).sum(axis=-1)
    if not smooth:
        return lin
    x = (V[corners] * bary[..., None]).sum(axis=-2)
    corr = np.einsum("...kd,...kd->...k", grad[corners], x[..., None, :] - V[corners])
    return lin + (corr * bary).sum(axis=-1)


def _adjacency(F, nv):
    """vertex -> faces and face -> faces sharing a vertex (CSR, sorted)."""
    nf = len(F)
    fid = np.repeat(np.arange(nf), 3)
    vf_ptr, vf_idx = _csr(F.reshape(-1), fid, nv)
    VF = sp.csr_matrix((np.ones(3 * nf), (fid, F.reshape(-1))), shape=(nf, nv))
    FF = (VF @ VF.T).tocsr()
    FF.sort_indices()
    return vf_ptr, vf_idx, FF


def _outline_edges(t, tri) -> np.ndarray:
    """The edges (B,2) of a template (vertices ``t``, triangles ``tri``) that outline it seen along
    z: those only one triangle has, and those between triangles facing opposite ways in z (the rim
    of a thick, closed template)."""
    te = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    a, b = t[tri[:, 1]] - t[tri[:, 0]], t[tri[:, 2]] - t[tri[:, 0]]
    facing = np.tile(np.sign(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), 3)
    edges, inverse, count = np.unique(te, axis=0, return_inverse=True, return_counts=True)
    lo = np.full(len(edges), np.inf)
    hi = np.full(len(edges), -np.inf)
    np.minimum.at(lo, inverse.reshape(-1), facing)
    np.maximum.at(hi, inverse.reshape(-1), facing)
    rim = (count == 1) | (lo <= 0) & (hi >= 0) & ((lo < 0) | (hi > 0))
    return np.ascontiguousarray(edges[rim], dtype=np.int64)


def _edge_faces(E, tri) -> np.ndarray:
    """For each template edge (sorted pairs E), one triangle of ``tri`` that has it."""
    te = np.concatenate([np.sort(tri[:, [0, 1]], 1), np.sort(tri[:, [1, 2]], 1), np.sort(tri[:, [2, 0]], 1)])
    owner = np.tile(np.arange(len(tri)), 3)
    key = te[:, 0] * (int(E.max(initial=0)) + 1) + te[:, 1]
    ek = E[:, 0] * (int(E.max(initial=0)) + 1) + E[:, 1]
    order = np.argsort(key, kind="stable")
    pos = np.searchsorted(key[order], ek)
    return owner[order][np.minimum(pos, len(order) - 1)]


def _vertex_grid(V, reach, max_cells=1 << 21):
    """A uniform grid binning the vertices ``V`` for radius queries up to ``reach``: (origin, cell
    size, dims, CSR cell -> vertices in x-major cell order). The cell is the median positive reach,
    grown when the bounding box would need more than ``max_cells`` cells."""
    origin = V.min(axis=0)
    extent = np.maximum(V.max(axis=0) - origin, 1e-300)
    cell = float(np.median(reach[reach > 0]))
    cell = max(cell, float(np.cbrt(np.prod(extent) / max_cells)), float(extent.max()) / max_cells)
    dims = np.minimum(np.floor(extent / cell).astype(np.int64) + 1, max_cells)
    ijk = np.minimum(np.floor((V - origin) / cell).astype(np.int64), dims - 1)
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    ptr, idx = _csr(key, np.arange(len(V), dtype=np.int64), int(np.prod(dims)))
    return origin, cell, dims, ptr, idx


def _thickness(z, template_z) -> np.ndarray:
    """Template thickness coordinates ``z`` as a share of the template's z range (0 without one)."""
    lo, hi = template_z.min(), template_z.max()
    return (z - lo) / (hi - lo) if hi > lo else np.zeros(len(z))


def _patch_radius(s, t) -> np.ndarray:
    """The radius of each feather's own patch about its root: 1.3 times its laid template's reach."""
    return 1.3 * s * float(np.sqrt((t[:, 0] ** 2 + t[:, 1] ** 2).max())) + 1e-12


def _conflicts(rest, roots, face, bary, template, overlap) -> np.ndarray:
    """Candidate conflicts (P,2), row pairs a < b: footprints that share a face or touch faces
    sharing a vertex; with ``overlap``, only those whose footprints overlap, or nearly."""
    M, J = face.shape
    t, tri, E = template.vertices, template.faces, template.edges
    A = sp.csr_matrix((np.ones(M * J), (np.repeat(np.arange(M), J), face.reshape(-1))), shape=(M, len(rest.F)))
    A.data[:] = 1.0
    A.sum_duplicates()
    A.data[:] = 1.0
    C = sp.triu(A @ rest.FF @ A.T, 1).tocoo()
    ca, cb = C.row.astype(np.int64), C.col.astype(np.int64)
    if overlap and len(ca):
        # Face-level contact is coarse on a coarse body (half of those pairs lie more than a
        # footprint edge apart): keep the pairs whose footprints really overlap, or nearly.
        X = np.ascontiguousarray((rest.V[rest.F[face]] * bary[..., None]).sum(axis=-2))
        edge_len = np.linalg.norm(X[:, E[:, 0]] - X[:, E[:, 1]], axis=-1)
        margin = OVERLAP_MARGIN * float(np.median(edge_len))
        hit = np.zeros(len(ca), np.bool_)
        _kernels().footprints_overlap(
            X, np.ascontiguousarray(rest.N[roots]), ca, cb, _outline_edges(t, tri), tri, margin, hit
        )
        ca, cb = ca[hit], cb[hit]
    return np.stack([ca, cb], axis=1)


class _RestSurface:
    """The rest pose with the adjacency tables the foot-point search needs."""

    def __init__(self, V, N, F):
        self.V = np.ascontiguousarray(V, np.float64)
        self.N = np.ascontiguousarray(N, np.float64)
        self.F = np.ascontiguousarray(F, np.int64)
        self.vf_ptr, self.vf_idx, self.FF = _adjacency(self.F, len(self.V))
        self.ff_ptr = self.FF.indptr.astype(np.int64)
        self.ff_idx = self.FF.indices.astype(np.int64)

    def feet(self, roots, radius, points) -> tuple[np.ndarray, np.ndarray]:
        """Foot points (face, barycentrics) of (M, P, 3) points on each feather's own patch."""
        face = np.zeros(points.shape[:2], np.int64)
        bary = np.zeros((*points.shape[:2], 3))
        _kernels().foot_points(
            self.V,
            self.F,
            self.vf_ptr,
            self.vf_idx,
            self.ff_ptr,
            self.ff_idx,
            roots,
            radius,
            np.ascontiguousarray(points),
            face,
            bary,
        )
        return face, bary

    def tracked(self, roots, radius, points, seed_face) -> tuple[np.ndarray, np.ndarray]:
        """Foot points (face, barycentrics) of (M, P, 3) points on each feather's own patch that
        follow them from ``seed_face`` (M, P): their feet in a nearby key state (``tracked_feet``)."""
        face = np.zeros(points.shape[:2], np.int64)
        bary = np.zeros((*points.shape[:2], 3))
        _kernels().tracked_feet(
            self.V,
            self.F,
            self.ff_ptr,
            self.ff_idx,
            roots,
            radius,
            np.ascontiguousarray(points),
            seed_face,
            face,
            bary,
        )
        return face, bary

    def laid(self, roots, T, s, points) -> np.ndarray:
        """Template-space ``points`` (P, 3; x and y used) laid in each root's tangent frame, x along
        U = T x N and y along T (``T`` (M,3) the tangents at the roots), times its scale ``s`` (M,):
        (M, P, 3)."""
        U = np.cross(T, self.N[roots])
        return self.V[roots][:, None, :] + s[:, None, None] * (
            points[None, :, 0:1] * U[:, None, :] + points[None, :, 1:2] * T[:, None, :]
        )

    def at(self, face, bary) -> np.ndarray:
        """The points at foot points (face, barycentrics)."""
        return (self.V[self.F[face]] * bary[..., None]).sum(axis=-2)

    def followed(self, roots, radius, points, before, laid_before, face_before):
        """Foot points of laid ``points`` in a key state next to one whose laid points
        ``laid_before`` have their feet at ``before`` (positions) on faces ``face_before``: each foot
        moves from there by its laid point's motion and is tracked to the surface, so a foot moves
        at most twice as far as its laid point (projecting the laid points themselves, a few of
        which lie deep below a curved surface, would move some feet several times as far)."""
        return self.tracked(roots, radius, before + (points - laid_before), face_before)


def greedy_cover(pairs, n, ties=()) -> np.ndarray:
    """A small vertex cover (n,) bool of the graph on n nodes with edges ``pairs`` (P,2): every edge
    has an end in it. Greedy, in rounds: each round takes every node that is in more of the edges
    not yet covered than each of its neighbours there (ties broken by ``ties``, a sequence of (n,)
    keys, the last the most significant after the count, then by the higher node), so the node
    in the most edges always goes first; vectorised, and deterministic."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    taken = np.zeros(n, np.bool_)
    while len(pairs):
        count = np.bincount(pairs.reshape(-1), minlength=n)
        rank = np.empty(n, np.int64)
        rank[np.lexsort((np.arange(n), *ties, count))] = np.arange(n)
        a, b = pairs[:, 0], pairs[:, 1]
        best = np.zeros(n, np.bool_)
        best[pairs.reshape(-1)] = True
        best[np.where(rank[a] < rank[b], a, b)] = False
        taken |= best
        pairs = pairs[~(best[a] | best[b])]
    return taken


def _check_roots(roots, nv) -> np.ndarray:
    roots = np.asarray(roots, np.int64).reshape(-1)
    if roots.size and (roots.min() < 0 or roots.max() >= nv):
        raise FarmcoatError(f"levels: root vertices must lie in 0..{nv - 1}")
    if len(np.unique(roots)) != len(roots):
        raise FarmcoatError("levels: root vertices must be distinct")
    return roots


def _between_points(template) -> np.ndarray:
    """Template points between the vertices (edge midpoints, then centroids): the discretisation
    error is how far the feather's triangles there lie from its level surface."""
    t, E, tri = template.vertices, template.edges, template.faces
    return np.concatenate([0.5 * (t[E[:, 0]] + t[E[:, 1]]), t[tri].mean(axis=1)])


def _state_feet(rest, Ts, ss, roots, template, smooth) -> list[dict]:
    """Per key state, what each root's feather has on its own: foot points of the template's
    vertices (``face``, ``bary``) and of the points between them (``xface``, ``xbary``), lambda
    (``lam``) and its values there (``lam_foot``, ``lam_x``), the laid points (``lv``, ``lx``).
    Later states follow the previous one's feet, so no foot jumps as the keys move."""
    V, F = rest.V, rest.F
    t, extra = template.vertices, _between_points(template)
    out: list[dict] = []
    for T, s in zip(Ts, ss):
        radius = _patch_radius(s[roots], t)
        lv, lx = rest.laid(roots, T[roots], s[roots], t), rest.laid(roots, T[roots], s[roots], extra)
        if out:
            b = out[-1]
            face, bary = rest.followed(roots, radius, lv, rest.at(b["face"], b["bary"]), b["lv"], b["face"])
            xface, xbary = rest.followed(roots, radius, lx, rest.at(b["xface"], b["xbary"]), b["lx"], b["xface"])
        else:
            face, bary = rest.feet(roots, radius, lv)
            xface, xbary = rest.feet(roots, radius, lx)
        lam, grad = level_function(V, F, T)
        out.append(
            {
                "face": face,
                "bary": bary,
                "xface": xface,
                "xbary": xbary,
                "lam": lam,
                "lam_foot": foot_levels(V, F, lam, grad, face, bary, smooth),
                "lam_x": foot_levels(V, F, lam, grad, xface, xbary, smooth),
                "lv": lv,
                "lx": lx,
            }
        )
    return out


def _key_states(tangents, scales, nv) -> tuple[np.ndarray, np.ndarray]:
    """Tangents (S, N, 3) and scales (S, N): one row per key state, from (N, 3) or (S, N, 3)
    tangents and scales that are a number, (N,) or (S, N)."""
    T = np.asarray(tangents, np.float64)
    T = T[None] if T.ndim == 2 else T
    s = np.asarray(scales, np.float64)
    if T.ndim != 3 or T.shape[1:] != (nv, 3):
        raise FarmcoatError(f"levels: tangents must be (N, 3) or (states, N, 3) with N = {nv}")
    try:
        s = np.broadcast_to(s if s.ndim != 1 else s[None], (len(T), nv)).copy()
    except ValueError:
        raise FarmcoatError(f"levels: scales must be one finite number per surface vertex ({nv})") from None
    if not np.isfinite(s).all():
        raise FarmcoatError(f"levels: scales must be one finite number per surface vertex ({nv})")
    return np.ascontiguousarray(T), s


@dataclass
class LevelPlan:
    """Everything ``deform: levels`` computes once per shot on the rest pose (see the module text).

    A plan holds one or more key states (the orientation field and scales at the shot's frames,
    when its keys move): S of them. Per plan row (one per root, rows in the order of ``roots``):
    ``face`` (S,M,J) and ``bary`` (S,M,J,3) the foot points in each state, ``height`` (S,M,J) the
    heights before the clearance factor, ``slot`` (M,) the level slot (``c = slot * delta``, one for
    every state), ``hmax`` (M,) the largest height, and the patch vertices (faces, ``pv_ptr``,
    ``pv_idx``) for the culling radius, ``err`` (M,) the discretisation error bound and ``degree``
    (M,) the number of conflicting feathers, over all states; ``root_tangents`` (S,M,3) and
    ``root_scales`` (S,M) each state's frame at the roots. ``lam`` (S,N) is lambda per surface
    vertex, ``hv`` (N,) the largest height over each vertex and ``rest_rho`` the clearance factor
    at rest. :meth:`cached` keeps plans on disk (:mod:`farmcoat.diskcache`), keyed by every input.
    """

    roots: np.ndarray
    row_of: np.ndarray
    lam: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    height: np.ndarray
    slot: np.ndarray
    hmax: np.ndarray
    pv_ptr: np.ndarray
    pv_idx: np.ndarray
    hv: np.ndarray
    rest_vertices: np.ndarray
    rest_normals: np.ndarray
    rest_rho: np.ndarray | None
    faces: np.ndarray
    alpha: float
    delta: float
    degree: np.ndarray
    err: np.ndarray
    root_tangents: np.ndarray
    root_scales: np.ndarray
    h0: float
    theta: float
    smooth: bool
    clearance: float = CLEARANCE
    beta: float = PHONG

    @classmethod
    def build(
        cls,
        vertices,
        faces,
        normals,
        tangents,
        scales,
        roots,
        template,
        max_stem=None,
        untangle=False,
        poses=None,
        **options,
    ) -> LevelPlan:
        """The plan for feathers of ``template`` at surface vertices ``roots`` of the rest pose
        (``vertices``, ``faces``, unit ``normals``), in one or more key states: unit ``tangents`` T
        (N,3), or (S,N,3) for S states, and ``scales`` (a number, per vertex, or (S,N); already
        times the coat's scale). ``options`` are :meth:`build_once`'s.

        With several states, two feathers conflict when their footprints overlap in any of them,
        and each slot lies below the feather's levels in every state: so each state's coat keeps
        the guarantee, and a feather keeps its slot as the keys move (no level jumps).

        With ``max_stem`` (in feather lengths: the distance from the template's base to its farthest
        vertex, times the feather's scale), a feather whose level would float its base higher than
        that above its root in any state is left out, and the plan is built again for the others,
        until none floats so high. Where many feathers overlap, the few that sink deepest stand far
        off the skin and meet the others there; leaving them out settles the rest (on the demo,
        ``max_stem`` 0.5 leaves out 16 % of the feathers and removes 96 % of the intersecting
        pairs). The plan's ``roots`` are then the kept ones, in their order.

        With ``untangle``, the plan's coat is then grown in each key state on the rest pose (or in
        ``poses``, an iterable read once: (state, vertices, normals) of the body at some of the
        shot's frames, with the other coats it must not meet there) and tested with the exact
        tests ``farmcoat measure`` counts with; the feathers with a vertex inside the body or
        meeting another coat, then the fewest that leave no intersecting pair, are left out
        (:meth:`tangled_rows`). The others keep their slots and heights bit for bit, so in those
        poses no feather enters the body and no two meet. This search runs once per shot: frames
        still grow each feather from its own root alone."""
        rest = _RestSurface(vertices, normals, faces)
        roots = _check_roots(roots, len(rest.V))
        Ts, ss = _key_states(tangents, scales, len(rest.V))
        # What each feather has on its own is found once; leaving feathers out only re-plans.
        feet = _state_feet(rest, Ts, ss, roots, template, options.get("smooth", True))
        while True:
            plan = cls.build_once(vertices, faces, normals, tangents, scales, roots, template, feet=feet, **options)
            if max_stem is None or not len(roots):
                break
            t = template.vertices
            extent = float(np.linalg.norm(t - t[template.base], axis=1).max())
            floating = (plan.height[:, :, template.base] > float(max_stem) * extent * ss[:, roots]).any(axis=0)
            if not floating.any():
                break
            roots = roots[~floating]
            feet = [{k: v if k == "lam" else v[~floating] for k, v in state.items()} for state in feet]
        if untangle:
            plan = plan.without(plan.tangled_rows(template, poses))
        return plan

    @classmethod
    def build_once(
        cls,
        vertices,
        faces,
        normals,
        tangents,
        scales,
        roots,
        template,
        alpha=ALPHA,
        delta=DELTA,
        theta=THETA,
        lift=LIFT,
        clearance=CLEARANCE,
        smooth=True,
        phong=PHONG,
        safety=SAFETY,
        fan=True,
        overlap=True,
        feet=None,
    ) -> LevelPlan:
        """One plan for all of ``roots`` (see :meth:`build`). ``delta`` is in units of the median
        feather scale (of the first state). ``feet``: :func:`_state_feet` of these roots, when
        known."""
        K = _kernels()
        rest = _RestSurface(vertices, normals, faces)
        V, F = rest.V, rest.F
        nv = len(V)
        roots = _check_roots(roots, nv)
        Ts, ss = _key_states(tangents, scales, nv)
        t = template.vertices
        M, J = len(roots), len(t)
        zt = _thickness(t[:, 2], t[:, 2])
        scale_unit = float(np.median(ss[0, roots])) if M else 1.0
        d = float(delta) * scale_unit
        h0 = lift * alpha * d
        E = template.edges
        tri = template.faces
        extra = _between_points(template)
        ezt = _thickness(extra[:, 2], t[:, 2])
        edge_face = _edge_faces(E, tri)
        at_base = np.concatenate([(E == template.base).any(axis=1), (tri == template.base).any(axis=1)])
        rows_ = np.arange(M)
        ones = np.ones(nv)
        if feet is None:
            feet = _state_feet(rest, Ts, ss, roots, template, smooth)
        states: list[tuple] = []
        errs, pairs = [], []
        for state in feet:
            face, bary, xface, xbary = state["face"], state["bary"], state["xface"], state["xbary"]
            lam_foot = state["lam_foot"]
            lam_min = lam_foot.min(axis=1) if M else np.zeros(0)
            hv_ = h0 + alpha * (lam_foot - lam_min[:, None] + theta * d * zt[None, :])
            hx_ = h0 + alpha * (state["lam_x"] - lam_min[:, None] + theta * d * ezt[None, :])
            Pv = np.empty((M, J, 3))
            Px = np.empty((M, len(extra), 3))
            K.feathers_kernel(Pv, rows_, V, rest.N, F, face, bary, np.ascontiguousarray(hv_), ones, float(phong))
            K.feathers_kernel(Px, rows_, V, rest.N, F, xface, xbary, np.ascontiguousarray(hx_), ones, float(phong))
            chord = np.concatenate([0.5 * (Pv[:, E[:, 0]] + Pv[:, E[:, 1]]), Pv[:, tri].mean(axis=2)], axis=1)
            # Only the offset across the sheet matters (along it a point just slides in its level
            # set): measure along the normal of the feather's triangle at that point.
            tn = np.cross(Pv[:, tri[:, 1]] - Pv[:, tri[:, 0]], Pv[:, tri[:, 2]] - Pv[:, tri[:, 0]])
            tn /= np.maximum(np.linalg.norm(tn, axis=-1, keepdims=True), 1e-300)
            nrm = np.concatenate([tn[:, edge_face], tn], axis=1)
            dev = np.abs(np.einsum("mkd,mkd->mk", chord - Px, nrm))
            if not fan and (~at_base).any():
                # Leave the base vertex's own triangles out (measure.feather_pairs(drop_fan=True)).
                dev = dev[:, ~at_base]
            errs.append(safety * dev.max(axis=1) if M else np.zeros(0))
            pairs.append(_conflicts(rest, roots, face, bary, template, overlap))
            states.append((face, bary, lam_foot, lam_min))
        err = np.max(errs, axis=0)
        ca, cb = np.unique(np.concatenate(pairs), axis=0).T if M else (np.zeros(0, np.int64),) * 2
        nb_ptr, nb_idx = _csr(np.concatenate([ca, cb]), np.concatenate([cb, ca]), M)
        degree = np.diff(nb_ptr)
        # Level slots, below every state's levels: in order of decreasing lambda (ties: lower root
        # vertex first).
        lam_min = np.min([state[3] for state in states], axis=0)
        lam_slot = np.floor(lam_min / d).astype(np.int64)
        order = np.lexsort((roots, -lam_min)).astype(np.int64)
        slot = np.zeros(M, np.int64)
        K.assign_slots(order, lam_slot, nb_ptr, nb_idx, err, alpha * d, float(theta), slot)
        height = np.stack(
            [h0 + alpha * (lf - (slot * d)[:, None] + theta * d * zt[None, :]) for _, _, lf, *_ in states]
        )
        hmax = height.max(axis=(0, 2)) if M else np.zeros(0)
        # Patch faces (those of the foot points in any state) for the culling bound; the largest
        # height over each vertex.
        pf = np.unique(
            np.concatenate([np.stack([np.repeat(rows_, J), f.reshape(-1)], axis=1) for f, *_ in states]), axis=0
        )
        pv_ptr, pv_idx = _csr(pf[:, 0], pf[:, 1], M)
        hv = np.zeros(nv)
        for corner in range(3):
            np.maximum.at(hv, F[pf[:, 1], corner], hmax[pf[:, 0]])
        row_of = np.full(nv, -1, np.int64)
        row_of[roots] = np.arange(M)
        plan = cls(
            roots,
            row_of,
            np.stack([state["lam"] for state in feet]),
            np.stack([f for f, *_ in states]),
            np.stack([b for _, b, *_ in states]),
            height,
            slot,
            hmax,
            pv_ptr,
            pv_idx,
            hv,
            V.copy(),
            rest.N.copy(),
            None,
            F.copy(),
            float(alpha),
            d,
            degree,
            err,
            np.ascontiguousarray(Ts[:, roots]),
            np.ascontiguousarray(ss[:, roots]),
            float(h0),
            float(theta),
            bool(smooth),
            float(clearance),
            float(phong),
        )
        plan.rest_rho = plan.rho(V, rest.N)
        return plan

    def feathers_at(self, state=0, vertices=None, normals=None) -> np.ndarray:
        """The plan's feathers (M,J,3), in row order, in key state ``state`` on the body at
        ``vertices`` with unit vertex ``normals`` (the surface's; default: the rest pose), as
        :func:`levels_deform` grows them on a frame of that pose."""
        V = self.rest_vertices if vertices is None else np.ascontiguousarray(vertices, np.float64)
        N = self.rest_normals if normals is None else np.ascontiguousarray(normals, np.float64)
        M, J = self.face.shape[1:]
        out = buffers.empty((M, J, 3))
        _kernels().feathers_kernel(
            out,
            np.arange(M, dtype=np.int64),
            V,
            N,
            self.faces,
            self.face[state],
            self.bary[state],
            self.height[state],
            self.rho(V, N),
            self.beta,
        )
        return out

    def tangled_rows(self, template, poses=None) -> np.ndarray:
        """Rows (sorted) whose leaving out leaves none of the plan's feathers in the body, none
        meeting another coat and no two meeting, in each of ``poses`` ((state, vertices, normals)
        of :meth:`feathers_at`, and optionally a fourth item: the other coats there, a list of
        (feathers (K,J',3), faces, base vertex); default: every key state on the rest pose), as
        ``farmcoat measure`` counts them (:func:`farmcoat.measure.inside` for the vertices but the
        base, :func:`~farmcoat.measure.cross_pairs`, :func:`~farmcoat.measure.feather_pairs`).
        Every feather inside or meeting another coat goes, then a greedy cover of the pairs
        (:func:`greedy_cover`; ties: the higher base, then the higher root vertex)."""
        from .measure import body_tree, cross_pairs, feather_pairs, inside

        M, J = self.face.shape[1:]
        if poses is None:
            poses = [(state, None, None) for state in range(len(self.face))]
        others = np.arange(J) != template.base
        dropped = np.zeros(M, np.bool_)
        found = []
        for state, vertices, normals, *coats in poses:
            V = self.rest_vertices if vertices is None else np.asarray(vertices, np.float64)
            X = self.feathers_at(state, V, normals)
            ins = inside(V, self.faces, X[:, others].reshape(-1, 3), body_tree(V, self.faces))
            dropped |= ins.reshape(M, J - 1).any(axis=1)
            for feathers, faces, base in coats[0] if coats else []:
                dropped[cross_pairs(X, template.faces, feathers, faces, template.base, base)[:, 0]] = True
            found.append(feather_pairs(X, template.faces, template.base))
        pairs = np.unique(np.concatenate(found), axis=0) if found else np.zeros((0, 2), np.int64)
        pairs = pairs[~(dropped[pairs[:, 0]] | dropped[pairs[:, 1]])]
        base = self.height[:, :, template.base].max(axis=0) if M else np.zeros(0)
        return np.flatnonzero(dropped | greedy_cover(pairs, M, (self.roots, base)))

    def without(self, rows) -> LevelPlan:
        """The plan less feathers ``rows``; the others keep every figure bit for bit. The clearance
        (``hv``, ``rest_rho``) stays that of the whole plan, an upper bound on the kept heights, so
        that no kept feather moves."""
        keep = np.ones(len(self.roots), np.bool_)
        keep[np.asarray(rows, np.int64)] = False
        if keep.all():
            return self
        row_of = np.full(len(self.row_of), -1, np.int64)
        row_of[self.roots[keep]] = np.arange(int(keep.sum()))
        counts = np.diff(self.pv_ptr)
        pv_ptr = np.concatenate([[0], np.cumsum(counts[keep])]).astype(np.int64)
        pv_idx = self.pv_idx[np.repeat(keep, counts)]
        per_row = {"roots": 0, "slot": 0, "hmax": 0, "degree": 0, "err": 0}
        per_row.update({"face": 1, "bary": 1, "height": 1, "root_tangents": 1, "root_scales": 1})
        fields = {name: np.compress(keep, getattr(self, name), axis=axis) for name, axis in per_row.items()}
        return dataclasses.replace(self, row_of=row_of, pv_ptr=pv_ptr, pv_idx=pv_idx, **fields)

    @functools.cached_property
    def _rest_surface(self) -> _RestSurface:
        """The rest pose with its adjacency, made once per plan (each frame between the plan's
        states finds its feet on it)."""
        return _RestSurface(self.rest_vertices, self.rest_normals, self.faces)

    def footprint(self, template, rows, tangents, scales, seed=0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Foot points (face (R,J), barycentrics (R,J,3)) and heights (R,J) of plan ``rows`` in a key
        state that the plan does not hold (rest-pose ``tangents`` (N,3) and ``scales``), with the
        plan's slots, the feet followed from those of its state ``seed`` (the one sampled before):
        what a frame between the plan's states uses. The guarantee holds where the footprints' overlaps are
        those of the plan's states."""
        rest = self._rest_surface
        T, s = _key_states(tangents, scales, len(self.row_of))
        T, s = T[0], s[0]
        t = template.vertices
        roots = self.roots[rows]
        before = self.face[seed][rows], self.bary[seed][rows]
        face, bary = rest.followed(
            roots,
            _patch_radius(s[roots], t),
            rest.laid(roots, T[roots], s[roots], t),
            rest.at(*before),
            rest.laid(roots, self.root_tangents[seed][rows], self.root_scales[seed][rows], t),
            np.ascontiguousarray(before[0]),
        )
        lam, grad = level_function(rest.V, rest.F, T)
        lam_foot = foot_levels(rest.V, rest.F, lam, grad, face, bary, self.smooth)
        zt = _thickness(t[:, 2], t[:, 2])
        height = self.h0 + self.alpha * (
            lam_foot - (self.slot[rows] * self.delta)[:, None] + self.theta * self.delta * zt[None, :]
        )
        return face, bary, np.maximum(height, self.h0)

    @classmethod
    def cached(cls, vertices, faces, normals, tangents, scales, roots, template, **options) -> LevelPlan:
        """:meth:`build`, kept on disk by :mod:`farmcoat.diskcache` under a hash of every input, the
        options and this construction's code (so a changed body, key, template or farmcoat builds
        anew): each process of a farm that renders the shot loads the plan instead of building it.
        ``poses`` (see :meth:`build`) are hashed as inputs; or, costly to make, they are a function
        returning them (a generator may grow each pose as it is tested), called only when the plan
        is built, and ``poses_key`` (a string) stands for them in the hash. Likewise ``fields``, a
        function returning ``(tangents, scales)`` (the key states' orientation fields, a vector heat
        solve each), with ``fields_key`` standing for them, in place of ``tangents`` and ``scales``
        (then None): a process that finds the plan solves none of them."""
        from . import _levels_kernels
        from .diskcache import cached_arrays

        poses, poses_key = options.pop("poses", None), options.pop("poses_key", None)
        fields, fields_key = options.pop("fields", None), options.pop("fields_key", None)
        if (fields is not None) != (tangents is None and scales is None):
            raise ValueError("LevelPlan.cached: give tangents and scales, or fields and fields_key")
        inputs = [vertices, faces, normals, roots, template.vertices, template.faces]
        inputs += [] if fields is not None else [tangents, scales]
        for state, V, N, *coats in [] if callable(poses) else poses or []:
            inputs += [np.asarray(state), V, N] + [np.asarray(a) for coat in (coats[0] if coats else []) for a in coat]
            inputs.append(np.asarray(len(coats[0]) if coats else -1))
        told = poses_key if callable(poses) else len(poses or [])
        digest = hashlib.sha256(repr((sorted(options.items()), told, fields_key)).encode())
        for module in (__file__, _levels_kernels.__file__):
            digest.update(Path(module).read_bytes())
        for a in inputs:
            a = np.ascontiguousarray(a)
            digest.update(f"{a.dtype.str}{a.shape}".encode())
            digest.update(a.tobytes())

        def compute() -> dict[str, np.ndarray]:
            T, S = fields() if fields is not None else (tangents, scales)
            made = poses() if callable(poses) else poses
            return cls.build(vertices, faces, normals, T, S, roots, template, poses=made, **options).to_arrays()

        return cls.from_arrays(cached_arrays("levels-" + digest.hexdigest(), compute, cls.array_names()))

    @classmethod
    def array_names(cls) -> list[str]:
        """The names of :meth:`to_arrays`: one per field."""
        return [f.name for f in dataclasses.fields(cls)]

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The plan as named arrays (numbers as 0-d arrays), for storing: :meth:`from_arrays` inverts it."""
        return {name: np.asarray(getattr(self, name)) for name in self.array_names()}

    @classmethod
    def from_arrays(cls, arrays) -> LevelPlan:
        """The plan stored as :meth:`to_arrays` made it."""
        fields: dict[str, Any] = {name: arrays[name] for name in cls.array_names()}
        for name in ("alpha", "delta", "h0", "theta", "clearance", "beta"):
            fields[name] = float(fields[name])
        fields["smooth"] = bool(fields["smooth"])
        return cls(**fields)

    # -- per frame --------------------------------------------------------------------------------
    def rows(self, roots) -> np.ndarray:
        roots = np.asarray(roots, np.int64).reshape(-1)
        if roots.size and (roots.min() < 0 or roots.max() >= len(self.row_of)):
            raise FarmcoatError(f"levels: root vertices must lie in 0..{len(self.row_of) - 1}")
        rows = self.row_of[roots]
        if (rows < 0).any():
            raise FarmcoatError(
                f"levels: root vertex {int(roots[rows < 0][0])} is not in the plan "
                "(the plan is built once per shot for the coat's placement)"
            )
        return rows

    def rho(self, V, N) -> np.ndarray:
        """The clearance factor per surface vertex at vertices ``V`` (unit normals ``N``): 1, or less
        where another layer of the body lies in front within ``clearance`` times the heights there."""
        V = np.ascontiguousarray(V, np.float64)
        if self.rest_rho is not None and np.array_equal(V, self.rest_vertices):
            return self.rest_rho
        reach = self.clearance * self.hv
        out = np.full(len(V), np.inf)
        if float(reach.max(initial=0.0)) > 0:
            origin, cell, dims, ptr, idx = _vertex_grid(V, reach)
            _kernels().clearance_kernel(
                out, V, np.ascontiguousarray(N, np.float64), reach, origin, cell, dims, ptr, idx, CONE, CONE_EDGE
            )
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = np.where(reach > 0, np.minimum(1.0, out / np.where(reach > 0, reach, 1.0)), 1.0)
        return rho

    def radii(self, vertices, roots) -> np.ndarray:
        """Radii (M,) of spheres about the roots (at ``vertices``) that hold the feathers."""
        rows = self.rows(roots)
        out = np.empty(len(rows))
        _kernels().radii_kernel(
            out,
            rows,
            np.asarray(roots, np.int64).reshape(-1),
            np.ascontiguousarray(vertices, np.float64),
            self.faces,
            self.pv_ptr,
            self.pv_idx,
            self.hmax,
            self.beta,
        )
        return out


def levels_deform(
    field, template, roots, scale, plan: LevelPlan, surface_vertices, surface_faces, state=0
) -> np.ndarray:
    """Feathers (M,J,3) on their level sets, in FIELD.md's output order, at the frame's surface
    (``surface_vertices``, ``surface_faces``; normals from ``field.N``, or computed when ``field``
    is None). ``state`` is the index of the plan's key state of this frame, or the frame's own
    ``(tangents, scales, seed)`` on the rest pose when the plan holds none for it
    (:meth:`LevelPlan.footprint`). ``scale`` is accepted for the common signature: a feather's size
    is the plan's."""
    from ._kernels import threads
    from .geometry import area_weighted_normals

    V = np.ascontiguousarray(surface_vertices, np.float64)
    F = np.ascontiguousarray(surface_faces, np.int64)
    if F.shape != plan.faces.shape or not np.array_equal(F, plan.faces):
        raise FarmcoatError("levels: the surface's faces differ from those the plan was built on")
    if len(template.vertices) != plan.face.shape[2]:
        raise FarmcoatError("levels: the template differs from the one the plan was built for")
    N = area_weighted_normals(V, F) if field is None else np.ascontiguousarray(field.N, np.float64)
    rows = plan.rows(roots)
    rho = plan.rho(V, N)
    if isinstance(state, tuple):
        face, bary, height = plan.footprint(template, rows, *state)
        rows = np.arange(len(rows))
    else:
        face, bary, height = plan.face[state], plan.bary[state], plan.height[state]
    out = np.empty((len(rows), plan.face.shape[2], 3))
    with threads():
        _kernels().feathers_kernel(out, rows, V, N, F, face, bary, height, rho, plan.beta)
    return out
