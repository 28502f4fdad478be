"""How good a frame's coats are, with exact tests: feathers that cut each other, feathers inside
the body, bald skin, tips that pop between frames.

Every figure is computed by compiled, parallel kernels (:mod:`farmcoat._measure_kernels`, numba)
and is bit-identical for any thread count and any order of the feathers (up to their labels):

- **pairs**: feather pairs with at least one intersecting triangle pair (Guigue-Devillers, closed
  triangles: touching counts). Triangles of one feather are never tested against each other. Base
  vertices are excluded in the exact sense: two triangles whose only common point is a base vertex
  both feathers share (two coats grown at one root) do not count; anything more does (the test:
  the edge opposite the shared apex of one meets the other). Feathers at different roots never
  share a base point, so for them every triangle counts: this reproduces ``../shared/LAYERS.md``'s
  figures exactly (demo 8007 / 9693 pairs). ``drop_fan`` instead drops every triangle that holds
  the base (the base fan; demo 7928 / 8833). Broad phase: per-feather boxes binned on a uniform
  grid (each pair listed once, in the cell of the larger of its low corners), then per-triangle boxes.
- **inside**: feather vertices (the base vertex excluded: it lies on the skin) whose generalised
  winding number with respect to the body exceeds 0.5 (Jacobson et al. 2013; robust to open meshes).
  A BVH with dipole far field (Barill et al. 2018) answers most points; any point whose result lies
  within 0.25 of 0.5 is summed again exactly over every triangle (on the demo coat the far field
  errs by at most 0.1, field-line or rigid, and the classification equals the exact sum's at every
  vertex). Reported for all vertices and for the outer 3/4 by layer (template layers from a quarter
  of the last on: the contour's layers 2 to 6 of 6, as LAYERS.md counts them). The worst
  penetration is the largest distance from an inside vertex to the body surface, in lengths of
  its feather (scale times the template's extent from its base).
- **body crossings**: feathers with a triangle that meets a triangle of the body (the exact test
  of the pairs; broad phase: the feathers' boxes and the body triangles' on one grid, then
  per-triangle boxes). They include what the inside count cannot see: a triangle whose edge dips
  through the skin with every vertex outside. The base vertex is excluded as for pairs: a triangle
  holding it that touches a body triangle only at the base, where the base is a corner of that
  body triangle (field and rigid grow each feather from a body vertex), does not count; anything
  more does. ``drop_fan`` drops the base fan from this test too. (A base on the skin but not at a
  body vertex would count as touching; no deform mode puts one there: levels keeps it off the skin.)
- **bald**: the share of body area (one sample per face, at its centroid, weighted by its area)
  whose outward normal ray meets no feather triangle within a bound (default: the longest feather).
- **pops**: per feather (matched by id between frames), the motion of its tip (the template vertex
  farthest from the base) in its root's skin frame (:func:`skin_frames`: the vertex normal and a
  fixed edge of the mesh, origin at the root, in feather lengths) between consecutive frames. The
  skin frame, not the coat's U, T: the orientation field can turn at a root by itself (where the
  body folds), and a feather that does not follow it has not moved relative to the skin.

The functions take and return numpy arrays; :func:`measure_frame` puts them
together for a :class:`farmcoat.pipeline.FrameCoats`; :mod:`farmcoat.quality` measures the frames of a job.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from .errors import FarmcoatError

#: Dipole far field for nodes farther than this many radii (Barill et al.'s accuracy parameter).
WINDING_BETA = 2.0
#: Points whose fast winding number lies within this of 0.5 are summed again exactly.
WINDING_MARGIN = 0.25
#: Default pop threshold, in feather lengths.
POP_THRESHOLD = 0.1


def _compiled():
    """The compiled kernels (numba loads with the first measurement, not with ``import farmcoat``)."""
    from . import _measure_kernels

    return _measure_kernels


@contextmanager
def _threads():
    """``FARMCOAT_THREADS`` when it is set; otherwise numba's current thread count is left alone
    (so a caller's ``numba.set_num_threads`` holds)."""
    import numba

    from .threads import env_threads

    count = env_threads()
    before = numba.get_num_threads()
    if count is not None:
        numba.set_num_threads(min(count, numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(before)


# -- triangles ------------------------------------------------------------------------------------------
def _rows(triangles) -> np.ndarray:
    """(N,3,3) triangles as contiguous float64 rows (N,9)."""
    T = np.asarray(triangles, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (3, 3):
        raise FarmcoatError(f"triangles: expected an (N, 3, 3) array, got shape {T.shape}")
    return np.ascontiguousarray(T.reshape(-1, 9))


def _boxes(rows: np.ndarray) -> np.ndarray:
    """Boxes (N,6: lo xyz, hi xyz) of (N,9) triangle rows."""
    P = rows.reshape(-1, 3, 3)
    return np.ascontiguousarray(np.concatenate([P.min(axis=1), P.max(axis=1)], axis=1))


def intersects(a, b) -> np.ndarray:
    """Elementwise: does triangle ``a[i]`` meet triangle ``b[i]``? ``a``, ``b`` (N,3,3) -> (N,) bool.

    Closed triangles (touching counts), Guigue-Devillers with its coplanar 2D test.
    """
    A, B = _rows(a), _rows(b)
    if A.shape != B.shape:
        raise FarmcoatError(f"intersects: {len(A)} and {len(B)} triangles; expected as many of each")
    out = np.zeros(len(A), dtype=np.bool_)
    if len(A):
        with _threads():
            _compiled().tri_tri_rows(A, B, out)
    return out


def triangle_pairs(a, b) -> np.ndarray:
    """Every intersecting pair (i, j) of triangles ``a[i]`` and ``b[j]`` ((N,3,3), (K,3,3)), as a
    (P,2) int array sorted by i then j. All N x K boxes are compared: for small sets (tests, a
    feather against a feather); whole coats go through :func:`feather_pairs`."""
    A, B = _rows(a), _rows(b)
    k = _compiled()
    counts = np.zeros(len(A), dtype=np.int64)
    if not (len(A) and len(B)):
        return np.zeros((0, 2), dtype=np.int64)
    Abox, Bbox = _boxes(A), _boxes(B)
    with _threads():
        k.triangle_pair_counts(A, Abox, B, Bbox, counts)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        out = np.empty((int(counts.sum()), 2), dtype=np.int64)
        k.triangle_pair_fill(A, Abox, B, Bbox, starts, out)
    return out


def kept_faces(faces, exclude_vertex=None) -> np.ndarray:
    """A template's triangles less those that contain ``exclude_vertex`` (its base vertex)."""
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if exclude_vertex is None:
        return F
    return F[~(F == int(exclude_vertex)).any(axis=1)]


class Soup(NamedTuple):
    """Feathers of one or more coats as triangles: ``tri`` (N,9), their boxes ``tbox`` (N,6) and
    ``tbase`` (N,), the corner of each triangle at its feather's base vertex (-1: none); feather
    ``f`` owns triangles ``start[f]:start[f + 1]``, has box ``fbox[f]`` and belongs to coat
    ``group[f]`` as its feather number ``local[f]``."""

    tri: np.ndarray
    tbox: np.ndarray
    tbase: np.ndarray
    start: np.ndarray
    fbox: np.ndarray
    group: np.ndarray
    local: np.ndarray


def soup(coats, drop_fan: bool = False) -> Soup:
    """A :class:`Soup` of ``coats``: a list of ``(vertices (M,J,3), faces (T,3))`` or
    ``(vertices, faces, base)``, faces indexing each feather's J vertices. Touching only at a base
    vertex two feathers share does not count as meeting; ``drop_fan`` instead drops every triangle
    that contains the base."""
    tris, starts, boxes, groups, locals_, corners = [], [], [], [], [], []
    offset = 0
    for g, coat in enumerate(coats):
        V = np.asarray(coat[0], dtype=np.float64)
        if V.ndim != 3 or V.shape[2] != 3:
            raise FarmcoatError(f"coat {g}: feathers must be an (M, J, 3) array, got shape {V.shape}")
        base = coat[2] if len(coat) > 2 else None
        F = kept_faces(coat[1], base if drop_fan else None)
        corner = np.full(len(F), -1, dtype=np.int64)
        if base is not None and not drop_fan:
            at, k = np.nonzero(F == int(base))
            corner[at] = k
        corners.append(np.tile(corner, V.shape[0]))
        if F.size and (F.min() < 0 or F.max() >= V.shape[1]):
            raise FarmcoatError(f"coat {g}: faces index vertices outside 0..{V.shape[1] - 1}")
        M, T = V.shape[0], len(F)
        P = V[:, F, :]  # (M,T,3,3)
        tris.append(P.reshape(-1, 9))
        starts.append(offset + T * np.arange(M, dtype=np.int64))
        offset += M * T
        if T:
            used = np.unique(F)
            boxes.append(np.concatenate([V[:, used].min(axis=1), V[:, used].max(axis=1)], axis=1))
        else:  # nothing left to test: a box that meets nothing
            boxes.append(np.tile([np.inf] * 3 + [-np.inf] * 3, (M, 1)))
        groups.append(np.full(M, g, dtype=np.int64))
        locals_.append(np.arange(M, dtype=np.int64))
    if not coats:
        e = np.zeros(0, dtype=np.int64)
        return Soup(np.zeros((0, 9)), np.zeros((0, 6)), e, np.zeros(1, np.int64), np.zeros((0, 6)), e, e)
    tri = np.ascontiguousarray(np.concatenate(tris))
    start = np.concatenate(starts + [np.array([offset], dtype=np.int64)])
    return Soup(
        tri,
        _boxes(tri),
        np.concatenate(corners),
        start,
        np.ascontiguousarray(np.concatenate(boxes)),
        np.concatenate(groups),
        np.concatenate(locals_),
    )


# -- feather pairs --------------------------------------------------------------------------------------
def _grid(fbox: np.ndarray):
    """Cell side, origin, dims and per-box cell ranges of a grid whose cell side is about the
    median box size (feathers, or feathers and body triangles; at most 64 cells a box, and at
    least 64k cells in all)."""
    valid = fbox[:, 0] <= fbox[:, 3]
    lo = fbox[valid, :3].min(axis=0)
    hi = fbox[valid, 3:].max(axis=0)
    size = (fbox[valid, 3:] - fbox[valid, :3]).max(axis=1)
    h = float(np.median(size))
    if not h > 0:
        h = max(float((hi - lo).max()), 1e-300)
    limit = max(64 * int(valid.sum()), 1 << 16)
    while np.prod(np.floor((hi - lo) / h) + 1) > limit:
        h *= 1.25
    dims = (np.floor((hi - lo) / h) + 1).astype(np.int64)
    box = np.where(valid[:, None], fbox, np.concatenate([lo, lo])[None, :])
    lo_cell = np.clip(np.floor((box[:, :3] - lo) / h), 0, dims - 1).astype(np.int64)
    hi_cell = np.clip(np.floor((box[:, 3:] - lo) / h), 0, dims - 1).astype(np.int64)
    hi_cell[~valid] = lo_cell[~valid] - 1  # no cells at all
    return dims, np.ascontiguousarray(lo_cell), np.ascontiguousarray(hi_cell)


def candidates(s: Soup, cross_only: bool = False) -> np.ndarray:
    """Feather pairs (a, b), a < b, whose boxes meet (or, with ``cross_only``, of different coats),
    sorted: the broad phase."""
    return box_pairs(s.fbox, s.group, cross_only)


def box_pairs(boxes: np.ndarray, group: np.ndarray, cross_only: bool = False) -> np.ndarray:
    """Pairs (a, b), a < b, of items whose ``boxes`` (N,6: lo xyz, hi xyz; an empty box, lo > hi,
    meets nothing) meet, with ``cross_only`` only those of different ``group``, sorted: boxes
    binned on a uniform grid (:func:`_grid`), each pair listed once."""
    M = len(boxes)
    if M < 2 or not (boxes[:, 0] <= boxes[:, 3]).any():
        return np.zeros((0, 2), dtype=np.int64)
    k = _compiled()
    dims, lo_cell, hi_cell = _grid(boxes)
    counts = np.prod(hi_cell - lo_cell + 1, axis=1)
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    cell = np.empty(int(starts[-1]), dtype=np.int64)
    item = np.empty(int(starts[-1]), dtype=np.int64)
    with _threads():
        k.grid_entries(lo_cell, hi_cell, dims, starts[:-1], cell, item)
        order = np.lexsort((item, cell))
        cell, item = cell[order], item[order]
        run_start = np.concatenate([[0], np.flatnonzero(np.diff(cell)) + 1, [len(cell)]]).astype(np.int64)
        per_run = np.zeros(len(run_start) - 1, dtype=np.int64)
        k.candidate_counts(run_start, cell, item, boxes, lo_cell, dims, group, cross_only, per_run)
        out = np.empty((int(per_run.sum()), 2), dtype=np.int64)
        k.candidate_fill(
            run_start,
            cell,
            item,
            boxes,
            lo_cell,
            dims,
            group,
            cross_only,
            np.concatenate([[0], np.cumsum(per_run)[:-1]]).astype(np.int64),
            out,
        )
    return out[np.lexsort((out[:, 1], out[:, 0]))]


def soup_pairs(s: Soup, cross_only: bool = False) -> np.ndarray:
    """Intersecting feather pairs (a, b), a < b, of a :class:`Soup` (feather numbers over the whole
    soup), sorted by a then b."""
    cand = candidates(s, cross_only)
    hit = np.zeros(len(cand), dtype=np.bool_)
    if len(cand):
        with _threads():
            _compiled().narrow_phase(cand, s.tri, s.tbox, s.tbase, s.start, s.fbox, hit)
    return cand[hit]


def feather_pairs(vertices, faces, exclude_vertex=None, drop_fan: bool = False) -> np.ndarray:
    """Intersecting feather pairs (i, j), i < j, of one coat: ``vertices`` (M,J,3), ``faces`` (T,3)
    (each feather's triangles). ``exclude_vertex`` (the template's base): two feathers touching only
    at a base vertex they share do not count (``drop_fan``: drop every triangle holding the base).
    Returns a sorted (P,2) int array."""
    return soup_pairs(soup([(vertices, faces, exclude_vertex)], drop_fan))


def cross_pairs(
    a_vertices, a_faces, b_vertices, b_faces, a_exclude=None, b_exclude=None, drop_fan: bool = False
) -> np.ndarray:
    """Intersecting pairs (i, j) of feather i of coat a and feather j of coat b, sorted (P,2);
    ``a_exclude``, ``b_exclude``, ``drop_fan`` as for :func:`feather_pairs`."""
    s = soup([(a_vertices, a_faces, a_exclude), (b_vertices, b_faces, b_exclude)], drop_fan)
    p = soup_pairs(s, cross_only=True)
    return np.stack([s.local[p[:, 0]], s.local[p[:, 1]]], axis=1) if len(p) else np.zeros((0, 2), np.int64)


# -- the body -------------------------------------------------------------------------------------------
class BodyTree(NamedTuple):
    """A body's triangles (rows of 9) in a BVH, with each node's dipole (area vector, centre, radius)."""

    tri: np.ndarray
    order: np.ndarray
    box: np.ndarray
    child: np.ndarray
    first: np.ndarray
    last: np.ndarray
    dipole: np.ndarray


def body_tree(vertices, faces) -> BodyTree:
    """The BVH of a body mesh (vertices (N,3), triangles (F,3)), for winding numbers and distances."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if not len(F):
        raise FarmcoatError("body: the mesh has no faces")
    tri = np.ascontiguousarray(V[F].reshape(-1, 9))
    box = _boxes(tri)
    k = _compiled()
    order, nbox, child, first, last = k.build_bvh(
        np.ascontiguousarray(box[:, :3]), np.ascontiguousarray(box[:, 3:]), k.LEAF
    )
    return BodyTree(tri, order, nbox, child, first, last, k.dipoles(tri, order, child, first, last))


def _points(points) -> np.ndarray:
    P = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    if not np.isfinite(P).all():
        raise FarmcoatError(f"points: {(~np.isfinite(P).all(axis=1)).sum()} are NaN or infinite")
    return P


def winding_numbers(vertices, faces, points, exact: bool = False, tree: BodyTree | None = None) -> np.ndarray:
    """Generalised winding numbers (n,) of ``points`` with respect to the mesh (about 1 inside a
    closed outward mesh, 0 outside). ``exact`` sums every triangle for every point; otherwise the BVH
    answers, exact again wherever the result lies within :data:`WINDING_MARGIN` of 0.5."""
    tree = body_tree(vertices, faces) if tree is None else tree
    P = _points(points)
    out = np.empty(len(P))
    k = _compiled()
    with _threads():
        if exact:
            k.winding_exact(tree.tri, P, out)
        else:
            again = np.zeros(len(P), dtype=np.bool_)
            k.winding_fast(
                tree.tri,
                tree.order,
                tree.child,
                tree.first,
                tree.last,
                tree.dipole,
                WINDING_BETA,
                WINDING_MARGIN,
                P,
                out,
                again,
            )
    return out


def inside(vertices, faces, points, tree: BodyTree | None = None) -> np.ndarray:
    """(n,) bool: the points' winding number exceeds 0.5."""
    return winding_numbers(vertices, faces, points, tree=tree) > 0.5


def inside_fraction(vertices, faces, points, tree: BodyTree | None = None) -> float:
    """The fraction of ``points`` inside the body (0 for no points)."""
    P = _points(points)
    return float(inside(vertices, faces, P, tree).mean()) if len(P) else 0.0


def surface_distance(vertices, faces, points, tree: BodyTree | None = None) -> np.ndarray:
    """Distance (n,) from each point to the nearest point of the mesh's triangles."""
    tree = body_tree(vertices, faces) if tree is None else tree
    P = _points(points)
    out = np.empty(len(P))
    with _threads():
        _compiled().nearest_distance(tree.tri, tree.order, tree.box, tree.child, tree.first, tree.last, P, out)
    return out


def soup_body_crossings(s: Soup, body_tri: np.ndarray) -> np.ndarray:
    """(M,) bool: feather f of the :class:`Soup` has a triangle that meets a triangle of the body
    (rows (F,9), as ``BodyTree.tri``), closed triangles, the exact test of the pairs. The base
    vertex is excluded as in the pair test: a triangle holding it (``s.tbase``) that touches a body
    triangle only there, where it is a corner of the body triangle (a root on the skin), does not
    count; a soup built with ``drop_fan`` has no such triangles left. Broad phase: the feathers'
    boxes and the body triangles' on one grid (:func:`box_pairs`), then per-triangle boxes."""
    M = len(s.fbox)
    crossing = np.zeros(M, dtype=np.bool_)
    if not (M and len(s.tri)):
        return crossing
    bbox = _boxes(body_tri)
    group = np.concatenate([np.zeros(M, np.int64), np.ones(len(bbox), np.int64)])
    cand = box_pairs(np.concatenate([s.fbox, bbox]), group, cross_only=True)
    cand[:, 1] -= M  # feathers come first: (feather, body triangle)
    hit = np.zeros(len(cand), dtype=np.bool_)
    if len(cand):
        with _threads():
            _compiled().body_narrow_phase(cand, s.tri, s.tbox, s.tbase, s.start, body_tri, bbox, hit)
    crossing[cand[hit, 0]] = True
    return crossing


def body_crossings(
    vertices, faces, body_vertices, body_faces, exclude_vertex=None, drop_fan: bool = False
) -> np.ndarray:
    """(M,) bool: feather i of one coat (``vertices`` (M,J,3), ``faces`` (T,3)) has a triangle that
    meets the body mesh's (``body_vertices`` (N,3), ``body_faces`` (F,3)); ``exclude_vertex`` (the
    template's base) and ``drop_fan`` as for :func:`feather_pairs` (see :func:`soup_body_crossings`)."""
    V = np.asarray(body_vertices, dtype=np.float64)
    F = np.asarray(body_faces, dtype=np.int64).reshape(-1, 3)
    return soup_body_crossings(soup([(vertices, faces, exclude_vertex)], drop_fan), _rows(V[F]))


def open_edges(faces) -> tuple[int, int]:
    """``(boundary, non-manifold)``: edges used by one face, and by more than two. Vertices should
    be welded first (a UV seam's copies otherwise count as a boundary)."""
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    e = e[e[:, 0] != e[:, 1]]
    if not len(e):
        return 0, 0
    _, counts = np.unique(e, axis=0, return_counts=True)
    return int((counts == 1).sum()), int((counts > 2).sum())


def bald_fraction(vertices, faces, coats, bound: float) -> float:
    """The share of body area whose outward normal ray meets no feather triangle within ``bound``.

    One ray per face, from its centroid along its unit normal ((b - a) x (c - a): the faces must
    face outward), weighted by the face's area. ``coats`` is a list of ``(vertices (M,J,3),
    faces (T,3))``, every triangle of every feather counting (the base fan too); or a :class:`Soup`.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    n = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(n, axis=1)
    total = float(area.sum())
    if not total > 0:
        raise FarmcoatError("bald fraction: the body has no area")
    s = coats if isinstance(coats, Soup) else soup([(x[0], x[1]) for x in coats])
    if len(s.fbox) == 0 or len(s.tri) == 0:
        return 1.0
    good = area > 0
    origins = np.ascontiguousarray(((a + b + c) / 3.0)[good])
    dirs = np.ascontiguousarray(n[good] / (2.0 * area[good])[:, None])
    k = _compiled()
    valid = np.flatnonzero(s.fbox[:, 0] <= s.fbox[:, 3])
    fbox = s.fbox[valid]
    hit = np.zeros(len(origins), dtype=np.bool_)
    with _threads():
        order, nbox, child, first, last = k.build_bvh(
            np.ascontiguousarray(fbox[:, :3]), np.ascontiguousarray(fbox[:, 3:]), k.LEAF
        )
        k.rays_hit(s.tri, s.tbox, s.start, valid[order], nbox, child, first, last, origins, dirs, float(bound), hit)
    bald = np.zeros(len(F), dtype=np.bool_)
    bald[np.flatnonzero(good)[~hit]] = True
    return float(area[bald].sum() / total)


# -- feathers in their root frames -------------------------------------------------------------------------
def template_extent(template_vertices, base: int) -> tuple[np.ndarray, float, int]:
    """Distance of each template vertex from the base, the largest (the extent) and its vertex (the
    tip; the lowest index on ties)."""
    t = np.asarray(template_vertices, dtype=np.float64)
    d = np.linalg.norm(t - t[int(base)], axis=1)
    tip = int(np.argmax(d))
    return d, float(d[tip]), tip


def outer_vertices(layer_of, fraction: float = 0.75) -> np.ndarray:
    """(J,) bool: the template's outer ``fraction`` by layer (FIELD.md's layers from the base,
    ``Template.layer_of``): vertices whose layer is at least ``(1 - fraction)`` of the last layer
    (contour: layers 2 to 6 of 6; clump: 2 to 8 of 8; never the base, layer 0). For the built-in
    templates this is also "at least a quarter of the template's extent from the base"."""
    layer = np.asarray(layer_of, dtype=np.int64)
    return (layer >= (1.0 - fraction) * layer.max()) & (layer > 0)


def local_tips(tips, roots, frames, lengths) -> np.ndarray:
    """Tips (M,3) in their root frames: ``frames`` (M,3,3) rows U, T, N, origin ``roots`` (M,3),
    divided by the feather ``lengths`` (M,)."""
    d = np.asarray(tips, dtype=np.float64) - np.asarray(roots, dtype=np.float64)
    return np.einsum("mij,mj->mi", np.asarray(frames, dtype=np.float64), d) / np.asarray(lengths, float)[:, None]


class Pops(NamedTuple):
    """Tip motion between two frames, in feather lengths: per matched feather ``moves``; ``max``,
    ``p99`` (99th percentile) and ``count`` over ``threshold``."""

    moves: np.ndarray
    max: float
    p99: float
    count: int
    threshold: float


def pops(prev_local_tips, local_tips_, threshold: float = POP_THRESHOLD) -> Pops:
    """Pops between two frames from the same feathers' :func:`local_tips` (rows matched)."""
    a = np.asarray(prev_local_tips, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(local_tips_, dtype=np.float64).reshape(-1, 3)
    if a.shape != b.shape:
        raise FarmcoatError(f"pops: {len(a)} and {len(b)} tips; match the feathers first")
    moves = np.linalg.norm(b - a, axis=1)
    if not len(moves):
        return Pops(moves, 0.0, 0.0, 0, float(threshold))
    return Pops(
        moves, float(moves.max()), float(np.percentile(moves, 99)), int((moves > threshold).sum()), float(threshold)
    )


def match_ids(prev_ids, ids) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the feathers present in both frames, ``(rows in prev, rows in this)``, by id."""
    _, i, j = np.intersect1d(np.asarray(prev_ids), np.asarray(ids), assume_unique=True, return_indices=True)
    return i, j


# -- a frame -----------------------------------------------------------------------------------------------
def _r(x, digits=4):
    return None if x is None else round(float(x), digits)


@dataclass
class CoatQuality:
    """The figures of one coat at one frame (see the module's docstring for the definitions);
    ``pair_array`` and ``crossing_array`` name the feathers (their numbers in the coat) in a pair
    and crossing the body."""

    name: str
    feathers: int
    triangles: int
    pairs: int
    feathers_in_pair: int
    vertices: int
    inside: int
    outer_vertices: int
    outer_inside: int
    worst_depth: float
    worst_feather: int
    length: float
    body_crossings: int
    pops: Pops | None = None
    pair_array: np.ndarray = field(default=None, repr=False)
    crossing_array: np.ndarray = field(default=None, repr=False)

    @property
    def feathers_in_pair_percent(self) -> float:
        return 100.0 * self.feathers_in_pair / self.feathers if self.feathers else 0.0

    @property
    def inside_percent(self) -> float:
        return 100.0 * self.inside / self.vertices if self.vertices else 0.0

    @property
    def outer_inside_percent(self) -> float:
        return 100.0 * self.outer_inside / self.outer_vertices if self.outer_vertices else 0.0

    def as_dict(self) -> dict:
        """JSON-ready figures (percentages to 3 decimals, lengths to 4)."""
        out = {
            "name": self.name,
            "feathers": self.feathers,
            "triangles_per_feather": self.triangles,
            "pairs": self.pairs,
            "feathers_in_pair": self.feathers_in_pair,
            "feathers_in_pair_percent": _r(self.feathers_in_pair_percent, 3),
            "inside_percent": _r(self.inside_percent, 3),
            "inside_outer_percent": _r(self.outer_inside_percent, 3),
            "inside_vertices": self.inside,
            "worst_depth": _r(self.worst_depth),
            "worst_feather": self.worst_feather,
            "body_crossings": self.body_crossings,
            "longest_feather": _r(self.length),
        }
        if self.pops is not None:
            out["pops"] = {
                "max": _r(self.pops.max),
                "p99": _r(self.pops.p99),
                "count": self.pops.count,
                "threshold": self.pops.threshold,
                "matched": int(len(self.pops.moves)),
            }
        return out

    def summary(self) -> str:
        s = (
            f"{self.name}: {self.feathers} feathers, {self.pairs} pairs "
            f"({self.feathers_in_pair_percent:.1f} % in a pair), "
            f"inside {self.inside_percent:.2f} % (outer 3/4 {self.outer_inside_percent:.2f} %), "
            f"worst depth {self.worst_depth:.3f} L, {self.body_crossings} crossing the body"
        )
        if self.pops is not None:
            s += f", pops max {self.pops.max:.3f} L, {self.pops.count} over {self.pops.threshold:g}"
        return s


@dataclass
class FrameQuality:
    """The figures of one frame: per coat, between coats, and for the body."""

    frame: int
    coats: list
    cross: list
    pairs: int
    feathers_in_pair_percent: float
    bald: float
    bald_bound: float
    boundary_edges: int
    nonmanifold_edges: int
    seconds: float
    tips: dict = field(default=None, repr=False)

    @property
    def body_crossings(self) -> int:
        """Feathers of every coat with a triangle crossing the body surface."""
        return sum(c.body_crossings for c in self.coats)

    @property
    def open(self) -> bool:
        """The body has boundary edges (after welding)."""
        return self.boundary_edges > 0

    def as_dict(self) -> dict:
        """JSON-ready figures."""
        return {
            "frame": self.frame,
            "pairs": self.pairs,
            "feathers_in_pair_percent": _r(self.feathers_in_pair_percent, 3),
            "body_crossings": self.body_crossings,
            "bald_percent": _r(100.0 * self.bald, 3),
            "bald_bound": _r(self.bald_bound),
            "body": {
                "open": self.open,
                "boundary_edges": self.boundary_edges,
                "nonmanifold_edges": self.nonmanifold_edges,
            },
            "coats": [c.as_dict() for c in self.coats],
            "cross": [dict(c) for c in self.cross],
            "seconds": _r(self.seconds, 3),
        }

    def summary(self) -> str:
        """One line: the frame's worst figures."""
        parts = [f"frame {self.frame}:"]
        for c in self.coats:
            parts.append(
                f"{c.name} {c.pairs} pairs ({c.feathers_in_pair_percent:.1f} %), "
                f"inside {c.inside_percent:.2f} %/{c.outer_inside_percent:.2f} % outer, "
                f"{c.body_crossings} crossing the body"
                + (f", pops max {c.pops.max:.3f} ({c.pops.count} > {c.pops.threshold:g})" if c.pops else "")
                + ";"
            )
        for x in self.cross:
            parts.append(f"{x['a']}x{x['b']} {x['pairs']} pairs ({x['shared_root_pairs']} shared-root);")
        parts.append(
            f"bald {100 * self.bald:.1f} %" + (f"; body open ({self.boundary_edges} edges)" if self.open else "")
        )
        return " ".join(parts)


def skin_frames(vertices, faces, normals, roots) -> np.ndarray:
    """Frames (M,3,3), rows U, T, N, attached to the skin at ``roots``: N the unit vertex normal, T
    the edge to the root's lowest-numbered neighbour projected into the tangent plane. The frame
    depends on the surface alone (not on the coat's orientation field, which may turn on its own),
    so a tip's motion in it is the feather's motion relative to the skin it grows from."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    roots = np.asarray(roots, dtype=np.int64)
    a = F.reshape(-1)
    b = np.roll(F, -1, axis=1).reshape(-1)
    first = np.full(len(V), np.iinfo(np.int64).max)
    np.minimum.at(first, np.concatenate([a, b]), np.concatenate([b, a]))
    N = np.asarray(normals, dtype=np.float64)[roots]
    T = V[np.minimum(first[roots], len(V) - 1)] - V[roots]
    T -= np.einsum("ij,ij->i", T, N)[:, None] * N
    T /= np.maximum(np.linalg.norm(T, axis=1, keepdims=True), 1e-300)
    return np.stack([np.cross(T, N), T, N], axis=1)


def _coat_tips(g) -> tuple[np.ndarray, np.ndarray]:
    """A grown coat's feather ids and tips in their skin frames (feather lengths)."""
    t = g.spec.template
    _, extent, tip = template_extent(t.vertices, t.base)
    lengths = g.scales[g.roots] * float(g.spec.scale) * extent
    frames = skin_frames(g.surface.vertices, g.surface.faces, g.field.N, g.roots)
    return np.asarray(g.ids), local_tips(g.feathers[:, tip], g.surface.vertices[g.roots], frames, lengths)


def frame_tips(frame_coats) -> dict:
    """``{coat index: (ids, local tips)}`` of a :class:`~farmcoat.pipeline.FrameCoats`, for pops."""
    return {i: _coat_tips(g) for i, g in enumerate(frame_coats.grown)}


def measure_frame(
    frame_coats,
    previous=None,
    pop_threshold: float = POP_THRESHOLD,
    bald_bound: float | None = None,
    outer: float = 0.75,
    drop_fan: bool = False,
) -> FrameQuality:
    """Measure a :class:`~farmcoat.pipeline.FrameCoats` (the body at the frame and its grown coats).

    ``previous`` (the previous frame's :class:`FrameQuality`, :class:`FrameCoats` or
    :func:`frame_tips`) adds pops; ``bald_bound`` defaults to the longest feather of the frame;
    ``outer`` is the outer part of each feather measured apart (by layer, :func:`outer_vertices`);
    ``drop_fan`` leaves the triangles at each feather's base out of the pair and body tests (see
    :func:`soup`, :func:`soup_body_crossings`).
    """
    from .geometry import weld

    started = time.perf_counter()
    w = weld(frame_coats.vertices, frame_coats.faces)
    BV, BF = w.vertices, w.faces
    boundary, nonmanifold = open_edges(BF)
    tree = body_tree(BV, BF)
    grown = list(frame_coats.grown)
    entries, infos = [], []
    for g in grown:
        t = g.spec.template
        d, extent, _ = template_extent(t.vertices, t.base)
        length = g.scales[g.roots] * float(g.spec.scale) * extent
        entries.append((g.feathers, t.faces, t.base))
        infos.append((t, length))
    s = soup(entries, drop_fan)
    pairs = soup_pairs(s)
    crossing = soup_body_crossings(s, tree.tri)
    tips = frame_tips(frame_coats)
    if previous is not None and not isinstance(previous, dict):
        previous = previous.tips if isinstance(previous, FrameQuality) else frame_tips(previous)
    coats = []
    ga, gb = s.group[pairs[:, 0]], s.group[pairs[:, 1]]
    for i, (g, (t, length)) in enumerate(zip(grown, infos)):
        M, J = g.feathers.shape[:2]
        mine = pairs[(ga == i) & (gb == i)]
        local = (
            np.stack([s.local[mine[:, 0]], s.local[mine[:, 1]]], axis=1) if len(mine) else np.zeros((0, 2), np.int64)
        )
        crossing_local = np.flatnonzero(crossing[s.group == i])
        keep = np.ones(J, dtype=bool)
        keep[t.base] = False
        outer_mask = outer_vertices(t.layer_of, outer)
        pts = g.feathers[:, keep].reshape(-1, 3)
        ins = inside(BV, BF, pts, tree).reshape(M, -1) if M else np.zeros((0, int(keep.sum())), bool)
        worst, worst_f = 0.0, -1
        if ins.any():
            fi, vi = np.nonzero(ins)
            depth = surface_distance(BV, BF, g.feathers[:, keep][fi, vi], tree) / length[fi]
            k = int(np.argmax(depth))
            worst, worst_f = float(depth[k]), int(np.asarray(g.ids)[fi[k]])
        p = None
        if previous is not None and i in previous:
            pi, pj = match_ids(previous[i][0], tips[i][0])
            p = pops(previous[i][1][pi], tips[i][1][pj], pop_threshold)
        coats.append(
            CoatQuality(
                name=g.spec.name,
                feathers=M,
                triangles=len(kept_faces(t.faces, t.base if drop_fan else None)),
                pairs=len(mine),
                feathers_in_pair=int(len(np.unique(local))),
                vertices=int(ins.size),
                inside=int(ins.sum()),
                outer_vertices=int(M * outer_mask.sum()),
                outer_inside=int(ins[:, outer_mask[keep]].sum()),
                worst_depth=worst,
                worst_feather=worst_f,
                length=float(length.max()) if M else 0.0,
                body_crossings=int(len(crossing_local)),
                pops=p,
                pair_array=local,
                crossing_array=crossing_local,
            )
        )
    cross = []
    for a in range(len(grown)):
        for b in range(a + 1, len(grown)):
            sel = pairs[(ga == a) & (gb == b)]
            ra, rb = grown[a].roots[s.local[sel[:, 0]]], grown[b].roots[s.local[sel[:, 1]]]
            cross.append(
                {
                    "a": grown[a].spec.name,
                    "b": grown[b].spec.name,
                    "pairs": int(len(sel)),
                    "shared_root_pairs": int((ra == rb).sum()),
                }
            )
    bound = bald_bound if bald_bound is not None else max((c.length for c in coats), default=0.0)
    full = soup(entries) if drop_fan else s
    bald = bald_fraction(BV, BF, full, bound) if len(full.tri) else 1.0
    total = len(s.fbox)
    in_pair = len(np.unique(pairs)) if len(pairs) else 0
    return FrameQuality(
        int(frame_coats.frame),
        coats,
        cross,
        int(len(pairs)),
        100.0 * in_pair / total if total else 0.0,
        bald,
        float(bound),
        boundary,
        nonmanifold,
        time.perf_counter() - started,
        tips,
    )


# -- thresholds ---------------------------------------------------------------------------------------------
#: the thresholds of a job's quality: section and the frame figure each one bounds
LIMITS = {
    "max_pairs": "pairs",
    "max_body_crossings": "body_crossings",
    "max_inside_percent": "inside_percent",
    "max_pop": "pop",
    "max_bald_percent": "bald_percent",
}


def quality_problems(figures: dict[str, Any], limits: dict[str, Any]) -> list[str]:
    """Each threshold of ``limits`` (a job's ``quality:`` section as a mapping) that ``figures`` exceed."""
    found = []
    for limit, figure in LIMITS.items():
        bound, value = limits.get(limit), figures.get(figure)
        if bound is not None and value is not None and value > bound:
            found.append(f"{figure.replace('_', ' ')} {value:g} > {limit} {bound:g}")
    return found
