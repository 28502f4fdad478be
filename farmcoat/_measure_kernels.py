"""Compiled kernels of the coat measurements (numba): exact triangle-triangle tests behind a grid
broad phase, bounding volume hierarchies for winding numbers, distances and rays.

Every result is computed per item (a candidate feather pair, a query point, a ray), start to finish,
from inputs in a fixed order, and written to its own slot of an array allocated by the caller, so
the numbers are bit-identical for any thread count. Candidate lists are sorted (numpy) before the
narrow phase, so they do not depend on the order the parallel loops produce them in either.

The triangle-triangle test is Guigue and Devillers' (2003, "Fast and robust triangle-triangle
overlap test using orientation predicates"): signs of 3x3 determinants only, no constructed points,
with its own 2D test for coplanar triangles. Triangles are closed sets: touching counts. The
predicates are evaluated in float64 (no adaptive exact arithmetic), so they are exact whenever the
determinants are (small-integer coordinates, as in the tests) and otherwise wrong only for
configurations within rounding of touching.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_OPTS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}
_INLINE = {**_OPTS, "inline": "always"}
#: Items (candidate pairs, points, rays) per parallel work item.
BLOCK = 64
#: BVH leaves hold at most this many items.
LEAF = 4
#: Traversal stack depth (a median-split BVH of n items is about log2(n / LEAF) deep).
STACK = 256
_FOUR_PI = 4.0 * np.pi


# -- small vector helpers on 3-tuples ----------------------------------------------------------------
@njit(**_INLINE)
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(**_INLINE)
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(**_INLINE)
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(**_INLINE)
def _point(T, i, k):
    return (T[i, 3 * k], T[i, 3 * k + 1], T[i, 3 * k + 2])


# -- Guigue-Devillers: the coplanar case (2D) -----------------------------------------------------------
@njit(**_INLINE)
def _o2(a, b, c):
    return (a[0] - c[0]) * (b[1] - c[1]) - (a[1] - c[1]) * (b[0] - c[0])


@njit(**_OPTS)
def _test_vertex(P1, Q1, R1, P2, Q2, R2):
    if _o2(R2, P2, Q1) >= 0.0:
        if _o2(R2, Q2, Q1) <= 0.0:
            if _o2(P1, P2, Q1) > 0.0:
                return _o2(P1, Q2, Q1) <= 0.0
            if _o2(P1, P2, R1) >= 0.0:
                return _o2(Q1, R1, P2) >= 0.0
            return False
        if _o2(P1, Q2, Q1) <= 0.0:
            if _o2(R2, Q2, R1) <= 0.0:
                return _o2(Q1, R1, Q2) >= 0.0
        return False
    if _o2(R2, P2, R1) >= 0.0:
        if _o2(Q1, R1, R2) >= 0.0:
            return _o2(P1, P2, R1) >= 0.0
        if _o2(Q1, R1, Q2) >= 0.0:
            return _o2(R2, R1, Q2) >= 0.0
    return False


@njit(**_OPTS)
def _test_edge(P1, Q1, R1, P2, Q2, R2):
    if _o2(R2, P2, Q1) >= 0.0:
        if _o2(P1, P2, Q1) >= 0.0:
            return _o2(P1, Q1, R2) >= 0.0
        if _o2(Q1, R1, P2) >= 0.0:
            return _o2(R1, P1, P2) >= 0.0
        return False
    if _o2(R2, P2, R1) >= 0.0:
        if _o2(P1, P2, R1) >= 0.0:
            if _o2(P1, R1, R2) >= 0.0:
                return True
            return _o2(Q1, R1, R2) >= 0.0
    return False


@njit(**_OPTS)
def _ccw_2d(p1, q1, r1, p2, q2, r2):
    """Both triangles counter-clockwise."""
    if _o2(p2, q2, p1) >= 0.0:
        if _o2(q2, r2, p1) >= 0.0:
            if _o2(r2, p2, p1) >= 0.0:
                return True
            return _test_edge(p1, q1, r1, p2, q2, r2)
        if _o2(r2, p2, p1) >= 0.0:
            return _test_edge(p1, q1, r1, r2, p2, q2)
        return _test_vertex(p1, q1, r1, p2, q2, r2)
    if _o2(q2, r2, p1) >= 0.0:
        if _o2(r2, p2, p1) >= 0.0:
            return _test_edge(p1, q1, r1, q2, r2, p2)
        return _test_vertex(p1, q1, r1, q2, r2, p2)
    return _test_vertex(p1, q1, r1, r2, p2, q2)


@njit(**_OPTS)
def tri_tri_2d(p1, q1, r1, p2, q2, r2):
    """Do two closed triangles of the plane (2-tuples) overlap?"""
    if _o2(p1, q1, r1) < 0.0:
        if _o2(p2, q2, r2) < 0.0:
            return _ccw_2d(p1, r1, q1, p2, r2, q2)
        return _ccw_2d(p1, r1, q1, p2, q2, r2)
    if _o2(p2, q2, r2) < 0.0:
        return _ccw_2d(p1, q1, r1, p2, r2, q2)
    return _ccw_2d(p1, q1, r1, p2, q2, r2)


@njit(**_OPTS)
def _coplanar(p1, q1, r1, p2, q2, r2, n1):
    """Coplanar triangles: projected on the axis plane where their area is largest."""
    nx, ny, nz = abs(n1[0]), abs(n1[1]), abs(n1[2])
    if nx > nz and nx >= ny:
        return tri_tri_2d(
            (q1[2], q1[1]), (p1[2], p1[1]), (r1[2], r1[1]), (q2[2], q2[1]), (p2[2], p2[1]), (r2[2], r2[1])
        )
    if ny > nz and ny >= nx:
        return tri_tri_2d(
            (q1[0], q1[2]), (p1[0], p1[2]), (r1[0], r1[2]), (q2[0], q2[2]), (p2[0], p2[2]), (r2[0], r2[2])
        )
    return tri_tri_2d((p1[0], p1[1]), (q1[0], q1[1]), (r1[0], r1[1]), (p2[0], p2[1]), (q2[0], q2[1]), (r2[0], r2[1]))


# -- Guigue-Devillers: the general case (3D) ----------------------------------------------------------
@njit(**_INLINE)
def _check_min_max(p1, q1, r1, p2, q2, r2):
    """The two intervals on the planes' common line overlap (p1, p2 alone on their sides)."""
    n = _cross(_sub(p2, q1), _sub(p1, q1))
    if _dot(_sub(q2, q1), n) > 0.0:
        return False
    n = _cross(_sub(p2, p1), _sub(r1, p1))
    if _dot(_sub(r2, p1), n) > 0.0:
        return False
    return True


@njit(**_OPTS)
def _tri_tri_3d(p1, q1, r1, p2, q2, r2, dp2, dq2, dr2, n1):
    """T2's vertices permuted so that p2 is alone on its side of T1's plane."""
    if dp2 > 0.0:
        if dq2 > 0.0:
            return _check_min_max(p1, r1, q1, r2, p2, q2)
        if dr2 > 0.0:
            return _check_min_max(p1, r1, q1, q2, r2, p2)
        return _check_min_max(p1, q1, r1, p2, q2, r2)
    if dp2 < 0.0:
        if dq2 < 0.0:
            return _check_min_max(p1, q1, r1, r2, p2, q2)
        if dr2 < 0.0:
            return _check_min_max(p1, q1, r1, q2, r2, p2)
        return _check_min_max(p1, r1, q1, p2, q2, r2)
    if dq2 < 0.0:
        if dr2 >= 0.0:
            return _check_min_max(p1, r1, q1, q2, r2, p2)
        return _check_min_max(p1, q1, r1, p2, q2, r2)
    if dq2 > 0.0:
        if dr2 > 0.0:
            return _check_min_max(p1, r1, q1, p2, q2, r2)
        return _check_min_max(p1, q1, r1, q2, r2, p2)
    if dr2 > 0.0:
        return _check_min_max(p1, q1, r1, r2, p2, q2)
    if dr2 < 0.0:
        return _check_min_max(p1, r1, q1, r2, p2, q2)
    return _coplanar(p1, q1, r1, p2, q2, r2, n1)


@njit(**_OPTS)
def tri_tri(p1, q1, r1, p2, q2, r2):
    """Do two closed triangles (3-tuples of 3-tuples) intersect? Guigue-Devillers."""
    n2 = _cross(_sub(p2, r2), _sub(q2, r2))
    dp1 = _dot(_sub(p1, r2), n2)
    dq1 = _dot(_sub(q1, r2), n2)
    dr1 = _dot(_sub(r1, r2), n2)
    if dp1 * dq1 > 0.0 and dp1 * dr1 > 0.0:
        return False
    n1 = _cross(_sub(q1, p1), _sub(r1, p1))
    dp2 = _dot(_sub(p2, r1), n1)
    dq2 = _dot(_sub(q2, r1), n1)
    dr2 = _dot(_sub(r2, r1), n1)
    if dp2 * dq2 > 0.0 and dp2 * dr2 > 0.0:
        return False
    if dp1 > 0.0:
        if dq1 > 0.0:
            return _tri_tri_3d(r1, p1, q1, p2, r2, q2, dp2, dr2, dq2, n1)
        if dr1 > 0.0:
            return _tri_tri_3d(q1, r1, p1, p2, r2, q2, dp2, dr2, dq2, n1)
        return _tri_tri_3d(p1, q1, r1, p2, q2, r2, dp2, dq2, dr2, n1)
    if dp1 < 0.0:
        if dq1 < 0.0:
            return _tri_tri_3d(r1, p1, q1, p2, q2, r2, dp2, dq2, dr2, n1)
        if dr1 < 0.0:
            return _tri_tri_3d(q1, r1, p1, p2, q2, r2, dp2, dq2, dr2, n1)
        return _tri_tri_3d(p1, q1, r1, p2, r2, q2, dp2, dr2, dq2, n1)
    if dq1 < 0.0:
        if dr1 >= 0.0:
            return _tri_tri_3d(q1, r1, p1, p2, r2, q2, dp2, dr2, dq2, n1)
        return _tri_tri_3d(p1, q1, r1, p2, q2, r2, dp2, dq2, dr2, n1)
    if dq1 > 0.0:
        if dr1 > 0.0:
            return _tri_tri_3d(p1, q1, r1, p2, r2, q2, dp2, dr2, dq2, n1)
        return _tri_tri_3d(q1, r1, p1, p2, q2, r2, dp2, dq2, dr2, n1)
    if dr1 > 0.0:
        return _tri_tri_3d(r1, p1, q1, p2, q2, r2, dp2, dq2, dr2, n1)
    if dr1 < 0.0:
        return _tri_tri_3d(r1, p1, q1, p2, r2, q2, dp2, dr2, dq2, n1)
    return _coplanar(p1, q1, r1, p2, q2, r2, n1)


@njit(**_INLINE)
def _tri_tri_rows(A, i, B, j):
    """Rows ``A[i]``, ``B[j]`` of (N,9) triangle arrays."""
    return tri_tri(_point(A, i, 0), _point(A, i, 1), _point(A, i, 2), _point(B, j, 0), _point(B, j, 1), _point(B, j, 2))


@njit(**_INLINE)
def _boxes_meet(A, i, B, j):
    """Closed boxes ``A[i]``, ``B[j]`` (rows lo xyz, hi xyz) overlap or touch."""
    return (
        A[i, 0] <= B[j, 3]
        and B[j, 0] <= A[i, 3]
        and A[i, 1] <= B[j, 4]
        and B[j, 1] <= A[i, 4]
        and A[i, 2] <= B[j, 5]
        and B[j, 2] <= A[i, 5]
    )


@njit(parallel=True, **_OPTS)
def tri_tri_rows(A, B, out):
    """``out[i] = A[i]`` meets ``B[i]`` for (N,9) triangle rows."""
    n = len(A)
    for blk in prange((n + BLOCK - 1) // BLOCK):
        for i in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            out[i] = _tri_tri_rows(A, i, B, i)


@njit(parallel=True, **_OPTS)
def triangle_pair_counts(A, Abox, B, Bbox, counts):
    """Pass one of :func:`triangle_pair_fill`: intersecting partners in B of each row of A."""
    for i in prange(len(A)):
        c = 0
        for j in range(len(B)):
            if _boxes_meet(Abox, i, Bbox, j) and _tri_tri_rows(A, i, B, j):
                c += 1
        counts[i] = c


@njit(parallel=True, **_OPTS)
def triangle_pair_fill(A, Abox, B, Bbox, starts, out):
    """Every intersecting (i, j), i in A, j in B, in order of i then j (``starts`` from the counts)."""
    for i in prange(len(A)):
        c = starts[i]
        for j in range(len(B)):
            if _boxes_meet(Abox, i, Bbox, j) and _tri_tri_rows(A, i, B, j):
                out[c, 0] = i
                out[c, 1] = j
                c += 1


# -- feather pairs: broad phase on a grid ------------------------------------------------------------------
@njit(parallel=True, **_OPTS)
def grid_entries(lo_cell, hi_cell, dims, starts, cell, item):
    """The (cell, feather) entries of every feather, feather by feather (``starts`` from the counts)."""
    for f in prange(len(lo_cell)):
        c = starts[f]
        for ix in range(lo_cell[f, 0], hi_cell[f, 0] + 1):
            for iy in range(lo_cell[f, 1], hi_cell[f, 1] + 1):
                for iz in range(lo_cell[f, 2], hi_cell[f, 2] + 1):
                    cell[c] = (ix * dims[1] + iy) * dims[2] + iz
                    item[c] = f
                    c += 1


@njit(**_INLINE)
def _owns(a, b, lo_cell, dims, here):
    """A pair is listed once: in the cell holding the larger of its boxes' low corners."""
    ix = max(lo_cell[a, 0], lo_cell[b, 0])
    iy = max(lo_cell[a, 1], lo_cell[b, 1])
    iz = max(lo_cell[a, 2], lo_cell[b, 2])
    return (ix * dims[1] + iy) * dims[2] + iz == here


@njit(parallel=True, **_OPTS)
def candidate_counts(run_start, cell, item, fbox, lo_cell, dims, group, cross_only, counts):
    """Pass one of :func:`candidate_fill`: candidate pairs per run of entries of one cell."""
    for r in prange(len(run_start) - 1):
        s, e = run_start[r], run_start[r + 1]
        here = cell[s]
        c = 0
        for p in range(s, e):
            a = item[p]
            for q in range(p + 1, e):
                b = item[q]
                if cross_only and group[a] == group[b]:
                    continue
                if _boxes_meet(fbox, a, fbox, b) and _owns(a, b, lo_cell, dims, here):
                    c += 1
        counts[r] = c


@njit(parallel=True, **_OPTS)
def candidate_fill(run_start, cell, item, fbox, lo_cell, dims, group, cross_only, starts, out):
    """Feather pairs (a, b), a < b, whose boxes meet, each once."""
    for r in prange(len(run_start) - 1):
        s, e = run_start[r], run_start[r + 1]
        here = cell[s]
        c = starts[r]
        for p in range(s, e):
            a = item[p]
            for q in range(p + 1, e):
                b = item[q]
                if cross_only and group[a] == group[b]:
                    continue
                if _boxes_meet(fbox, a, fbox, b) and _owns(a, b, lo_cell, dims, here):
                    out[c, 0] = min(a, b)
                    out[c, 1] = max(a, b)
                    c += 1


# -- triangles sharing an apex (two feathers grown at one root) ----------------------------------------------
@njit(**_INLINE)
def _o3(a, b, c, d):
    return _dot(_sub(a, d), _cross(_sub(b, d), _sub(c, d)))


@njit(**_INLINE)
def _on_segment_2d(a, b, p):
    """p, known collinear with a and b, lies on the closed segment ab."""
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


@njit(**_OPTS)
def _segments_2d(p, q, a, b):
    """Closed segments pq and ab of the plane meet."""
    d1, d2 = _o2(p, q, a), _o2(p, q, b)
    d3, d4 = _o2(a, b, p), _o2(a, b, q)
    if ((d1 > 0.0 and d2 < 0.0) or (d1 < 0.0 and d2 > 0.0)) and ((d3 > 0.0 and d4 < 0.0) or (d3 < 0.0 and d4 > 0.0)):
        return True
    return (
        (d1 == 0.0 and _on_segment_2d(p, q, a))
        or (d2 == 0.0 and _on_segment_2d(p, q, b))
        or (d3 == 0.0 and _on_segment_2d(a, b, p))
        or (d4 == 0.0 and _on_segment_2d(a, b, q))
    )


@njit(**_INLINE)
def _in_triangle_2d(p, a, b, c):
    d1, d2, d3 = _o2(a, b, p), _o2(b, c, p), _o2(c, a, p)
    return (d1 >= 0.0 and d2 >= 0.0 and d3 >= 0.0) or (d1 <= 0.0 and d2 <= 0.0 and d3 <= 0.0)


@njit(**_OPTS)
def _drop(p, axis):
    if axis == 0:
        return (p[1], p[2])
    if axis == 1:
        return (p[0], p[2])
    return (p[0], p[1])


@njit(**_OPTS)
def seg_tri(p, q, a, b, c):
    """The closed segment pq meets the closed triangle abc (orientation signs; coplanar in 2D)."""
    s1, s2 = _o3(a, b, c, p), _o3(a, b, c, q)
    if (s1 > 0.0 and s2 > 0.0) or (s1 < 0.0 and s2 < 0.0):
        return False
    if s1 == 0.0 and s2 == 0.0:
        n = _cross(_sub(b, a), _sub(c, a))
        axis = 0 if abs(n[0]) >= abs(n[1]) and abs(n[0]) >= abs(n[2]) else (1 if abs(n[1]) >= abs(n[2]) else 2)
        P, Q, A, B, C = _drop(p, axis), _drop(q, axis), _drop(a, axis), _drop(b, axis), _drop(c, axis)
        return (
            _in_triangle_2d(P, A, B, C)
            or _in_triangle_2d(Q, A, B, C)
            or _segments_2d(P, Q, A, B)
            or _segments_2d(P, Q, B, C)
            or _segments_2d(P, Q, C, A)
        )
    u, v, w = _o3(p, q, a, b), _o3(p, q, b, c), _o3(p, q, c, a)
    return (u >= 0.0 and v >= 0.0 and w >= 0.0) or (u <= 0.0 and v <= 0.0 and w <= 0.0)


@njit(**_OPTS)
def shared_apex(A, i, ci, B, j, cj):
    """Triangles ``A[i]``, ``B[j]`` with one common vertex (corners ``ci``, ``cj``) meet anywhere
    else. Their intersection is convex and holds the apex, so it holds another point exactly when
    the edge opposite the apex of one meets the other triangle."""
    a1, a2 = _point(A, i, (ci + 1) % 3), _point(A, i, (ci + 2) % 3)
    b1, b2 = _point(B, j, (cj + 1) % 3), _point(B, j, (cj + 2) % 3)
    return seg_tri(a1, a2, _point(B, j, 0), _point(B, j, 1), _point(B, j, 2)) or seg_tri(
        b1, b2, _point(A, i, 0), _point(A, i, 1), _point(A, i, 2)
    )


@njit(**_INLINE)
def _same_corner(A, i, ci, B, j, cj):
    return (
        A[i, 3 * ci] == B[j, 3 * cj] and A[i, 3 * ci + 1] == B[j, 3 * cj + 1] and A[i, 3 * ci + 2] == B[j, 3 * cj + 2]
    )


@njit(**_INLINE)
def _meet(tri, tbase, ta, tb):
    """Triangles ta, tb meet, not counting a touch only at a base vertex they share."""
    ca, cb = tbase[ta], tbase[tb]
    if ca >= 0 and cb >= 0 and _same_corner(tri, ta, ca, tri, tb, cb):
        return shared_apex(tri, ta, ca, tri, tb, cb)
    return _tri_tri_rows(tri, ta, tri, tb)


@njit(parallel=True, **_OPTS)
def narrow_phase(cand, tri, tbox, tbase, fstart, fbox, out):
    """``out[p]``: feathers ``cand[p]`` have an intersecting triangle pair (stops at the first).
    ``tbase[t]`` is the corner of triangle t at its feather's base vertex (-1: none); two
    triangles touching only at a base vertex they share do not count."""
    n = len(cand)
    for blk in prange((n + BLOCK - 1) // BLOCK):
        for p in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            a, b = cand[p, 0], cand[p, 1]
            olo0, olo1, olo2 = max(fbox[a, 0], fbox[b, 0]), max(fbox[a, 1], fbox[b, 1]), max(fbox[a, 2], fbox[b, 2])
            ohi0, ohi1, ohi2 = min(fbox[a, 3], fbox[b, 3]), min(fbox[a, 4], fbox[b, 4]), min(fbox[a, 5], fbox[b, 5])
            hit = False
            for ta in range(fstart[a], fstart[a + 1]):
                if (
                    tbox[ta, 0] > ohi0
                    or tbox[ta, 3] < olo0
                    or tbox[ta, 1] > ohi1
                    or tbox[ta, 4] < olo1
                    or tbox[ta, 2] > ohi2
                    or tbox[ta, 5] < olo2
                ):
                    continue
                for tb in range(fstart[b], fstart[b + 1]):
                    if _boxes_meet(tbox, ta, tbox, tb) and _meet(tri, tbase, ta, tb):
                        hit = True
                        break
                if hit:
                    break
            out[p] = hit


# -- feathers against the body --------------------------------------------------------------------------
@njit(**_INLINE)
def _meet_body(tri, tbase, ta, btri, j):
    """Feather triangle ``ta`` meets body triangle ``btri[j]``, not counting a touch only at the
    feather's base vertex where it is a corner of the body triangle (a root on the skin)."""
    ca = tbase[ta]
    if ca >= 0:
        for cb in range(3):
            if _same_corner(tri, ta, ca, btri, j, cb):
                return shared_apex(tri, ta, ca, btri, j, cb)
    return _tri_tri_rows(tri, ta, btri, j)


@njit(parallel=True, **_OPTS)
def body_narrow_phase(cand, tri, tbox, tbase, fstart, btri, bbox, out):
    """``out[p]``: a triangle of feather ``cand[p, 0]`` meets body triangle ``cand[p, 1]`` (stops
    at the first); ``tbase`` as for :func:`narrow_phase`, the base corner matched against any
    corner of the body triangle."""
    n = len(cand)
    for blk in prange((n + BLOCK - 1) // BLOCK):
        for p in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            a, j = cand[p, 0], cand[p, 1]
            hit = False
            for ta in range(fstart[a], fstart[a + 1]):
                if _boxes_meet(tbox, ta, bbox, j) and _meet_body(tri, tbase, ta, btri, j):
                    hit = True
                    break
            out[p] = hit


# -- bounding volume hierarchy ------------------------------------------------------------------------
@njit(**_OPTS)
def build_bvh(lo, hi, leaf):
    """A median-split BVH over items with boxes ``lo``, ``hi`` (n,3).

    Returns ``order`` (items in leaf order), per node ``box`` (lo xyz, hi xyz), ``child`` (the first
    of two consecutive children, -1 for a leaf) and ``first``/``last`` (its range in ``order``).
    Children always follow their parent, so a reverse sweep over nodes is bottom-up.
    """
    n = len(lo)
    order = np.arange(n)
    cap = 2 * n + 1
    box = np.empty((cap, 6))
    child = np.full(cap, -1, dtype=np.int64)
    first = np.zeros(cap, dtype=np.int64)
    last = np.zeros(cap, dtype=np.int64)
    first[0], last[0] = 0, n
    stack = np.empty(cap, dtype=np.int64)
    top = 1
    stack[0] = 0
    nodes = 1
    keys = np.empty(n)
    while top > 0:
        top -= 1
        k = stack[top]
        s, e = first[k], last[k]
        for d in range(3):
            box[k, d] = np.inf
            box[k, 3 + d] = -np.inf
        clo = np.full(3, np.inf)
        chi = np.full(3, -np.inf)
        for p in range(s, e):
            i = order[p]
            for d in range(3):
                box[k, d] = min(box[k, d], lo[i, d])
                box[k, 3 + d] = max(box[k, 3 + d], hi[i, d])
                c = 0.5 * (lo[i, d] + hi[i, d])
                clo[d] = min(clo[d], c)
                chi[d] = max(chi[d], c)
        if e - s <= leaf:
            continue
        axis = 0
        for d in range(1, 3):
            if chi[d] - clo[d] > chi[axis] - clo[axis]:
                axis = d
        if not chi[axis] > clo[axis]:
            continue  # all centres at one point: a (large) leaf
        for p in range(s, e):
            i = order[p]
            keys[p - s] = 0.5 * (lo[i, axis] + hi[i, axis])
        idx = np.argsort(keys[: e - s], kind="mergesort")
        sub = order[s:e].copy()
        for p in range(e - s):
            order[s + p] = sub[idx[p]]
        mid = (s + e) // 2
        child[k] = nodes
        first[nodes], last[nodes] = s, mid
        first[nodes + 1], last[nodes + 1] = mid, e
        stack[top] = nodes
        stack[top + 1] = nodes + 1
        top += 2
        nodes += 2
    return order, box[:nodes].copy(), child[:nodes].copy(), first[:nodes].copy(), last[:nodes].copy()


@njit(**_OPTS)
def dipoles(tri, order, child, first, last):
    """Per BVH node of triangles: the area vector (sum of half cross products), the area-weighted
    centre and the radius of a sphere about it holding the node's triangles (rows of 7)."""
    n = len(child)
    out = np.zeros((n, 7))
    for k in range(n - 1, -1, -1):
        area = 0.0
        cx = cy = cz = 0.0
        ax = ay = az = 0.0
        bx = by = bz = 0.0
        for p in range(first[k], last[k]):
            i = order[p]
            a, b, c = _point(tri, i, 0), _point(tri, i, 1), _point(tri, i, 2)
            nrm = _cross(_sub(b, a), _sub(c, a))
            ax += 0.5 * nrm[0]
            ay += 0.5 * nrm[1]
            az += 0.5 * nrm[2]
            w = 0.5 * np.sqrt(_dot(nrm, nrm))
            area += w
            cx += w * (a[0] + b[0] + c[0]) / 3.0
            cy += w * (a[1] + b[1] + c[1]) / 3.0
            cz += w * (a[2] + b[2] + c[2]) / 3.0
            bx += (a[0] + b[0] + c[0]) / 3.0
            by += (a[1] + b[1] + c[1]) / 3.0
            bz += (a[2] + b[2] + c[2]) / 3.0
        if area > 0.0:
            cx, cy, cz = cx / area, cy / area, cz / area
        else:
            m = max(last[k] - first[k], 1)
            cx, cy, cz = bx / m, by / m, bz / m
        r = 0.0
        for p in range(first[k], last[k]):
            i = order[p]
            for v in range(3):
                q = _point(tri, i, v)
                d = _sub(q, (cx, cy, cz))
                r = max(r, np.sqrt(_dot(d, d)))
        out[k, 0], out[k, 1], out[k, 2] = ax, ay, az
        out[k, 3], out[k, 4], out[k, 5] = cx, cy, cz
        out[k, 6] = r
    return out


@njit(**_INLINE)
def _solid_angle(tri, i, q):
    """The solid angle of triangle ``tri[i]`` seen from ``q``, over 4 pi (van Oosterom-Strackee)."""
    a = _sub(_point(tri, i, 0), q)
    b = _sub(_point(tri, i, 1), q)
    c = _sub(_point(tri, i, 2), q)
    la, lb, lc = np.sqrt(_dot(a, a)), np.sqrt(_dot(b, b)), np.sqrt(_dot(c, c))
    det = _dot(a, _cross(b, c))
    div = la * lb * lc + _dot(a, b) * lc + _dot(b, c) * la + _dot(c, a) * lb
    return np.arctan2(det, div) / (2.0 * np.pi)


@njit(parallel=True, **_OPTS)
def winding_exact(tri, points, out):
    """Generalised winding numbers, the exact sum over every triangle (in triangle order)."""
    n = len(points)
    for blk in prange((n + BLOCK - 1) // BLOCK):
        for p in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            q = (points[p, 0], points[p, 1], points[p, 2])
            w = 0.0
            for i in range(len(tri)):
                w += _solid_angle(tri, i, q)
            out[p] = w


@njit(parallel=True, **_OPTS)
def winding_fast(tri, order, child, first, last, dip, beta, margin, points, out, exact):
    """Generalised winding numbers by the BVH (Barill et al. 2018, first order): a node farther
    than ``beta`` times its radius counts as its dipole. A point whose result lies within
    ``margin`` of 0.5 is summed again exactly (``exact[p]`` set), so the inside test (> 0.5) is
    the exact sum's wherever the approximation errs by less than ``margin``."""
    n = len(points)
    for blk in prange((n + BLOCK - 1) // BLOCK):
        stack = np.empty(STACK, dtype=np.int64)
        for p in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            q = (points[p, 0], points[p, 1], points[p, 2])
            w = 0.0
            top = 1
            stack[0] = 0
            while top > 0:
                top -= 1
                k = stack[top]
                d = (dip[k, 3] - q[0], dip[k, 4] - q[1], dip[k, 5] - q[2])
                dist = np.sqrt(_dot(d, d))
                if dist > beta * dip[k, 6]:
                    w += (d[0] * dip[k, 0] + d[1] * dip[k, 1] + d[2] * dip[k, 2]) / (_FOUR_PI * dist * dist * dist)
                elif child[k] < 0 or top + 2 > STACK:
                    for s in range(first[k], last[k]):
                        w += _solid_angle(tri, order[s], q)
                else:
                    stack[top] = child[k] + 1
                    stack[top + 1] = child[k]
                    top += 2
            if abs(w - 0.5) < margin:
                w = 0.0
                for s in range(len(order)):
                    w += _solid_angle(tri, s, q)
                exact[p] = True
            out[p] = w


@njit(**_INLINE)
def _closest_squared(tri, i, p):
    """Squared distance from ``p`` to triangle ``tri[i]`` (Ericson, Real-Time Collision Detection 5.1.5)."""
    a, b, c = _point(tri, i, 0), _point(tri, i, 1), _point(tri, i, 2)
    ab, ac, ap = _sub(b, a), _sub(c, a), _sub(p, a)
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return _dot(ap, ap)
    bp = _sub(p, b)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return _dot(bp, bp)
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        x = _sub(ap, (v * ab[0], v * ab[1], v * ab[2]))
        return _dot(x, x)
    cp = _sub(p, c)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return _dot(cp, cp)
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        x = _sub(ap, (w * ac[0], w * ac[1], w * ac[2]))
        return _dot(x, x)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        bc = _sub(c, b)
        x = _sub(bp, (w * bc[0], w * bc[1], w * bc[2]))
        return _dot(x, x)
    denom = 1.0 / (va + vb + vc)
    v, w = vb * denom, vc * denom
    x = _sub(ap, (ab[0] * v + ac[0] * w, ab[1] * v + ac[1] * w, ab[2] * v + ac[2] * w))
    return _dot(x, x)


@njit(**_INLINE)
def _box_squared(box, k, p):
    s = 0.0
    for d in range(3):
        if p[d] < box[k, d]:
            s += (box[k, d] - p[d]) ** 2
        elif p[d] > box[k, 3 + d]:
            s += (p[d] - box[k, 3 + d]) ** 2
    return s


@njit(parallel=True, **_OPTS)
def nearest_distance(tri, order, box, child, first, last, points, out):
    """Distance from each point to the nearest triangle (branch and bound on the BVH's boxes)."""
    n = len(points)
    for blk in prange((n + BLOCK - 1) // BLOCK):
        stack = np.empty(STACK, dtype=np.int64)
        for p in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            q = (points[p, 0], points[p, 1], points[p, 2])
            best = np.inf
            top = 1
            stack[0] = 0
            while top > 0:
                top -= 1
                k = stack[top]
                if _box_squared(box, k, q) >= best:
                    continue
                if child[k] < 0 or top + 2 > STACK:
                    for s in range(first[k], last[k]):
                        best = min(best, _closest_squared(tri, order[s], q))
                else:
                    c0, c1 = child[k], child[k] + 1
                    if _box_squared(box, c0, q) <= _box_squared(box, c1, q):
                        stack[top], stack[top + 1] = c1, c0
                    else:
                        stack[top], stack[top + 1] = c0, c1
                    top += 2
            out[p] = np.sqrt(best)


@njit(**_INLINE)
def _ray_box(box, k, o, inv, tmax):
    """The ray o + t d, 0 <= t <= tmax, meets box k (slabs; ``inv`` = 1/d, infinities allowed)."""
    t0, t1 = 0.0, tmax
    for d in range(3):
        if inv[d] == np.inf or inv[d] == -np.inf:
            if o[d] < box[k, d] or o[d] > box[k, 3 + d]:
                return False
            continue
        a = (box[k, d] - o[d]) * inv[d]
        b = (box[k, 3 + d] - o[d]) * inv[d]
        if a > b:
            a, b = b, a
        t0 = max(t0, a)
        t1 = min(t1, b)
        if t0 > t1:
            return False
    return True


@njit(**_INLINE)
def _ray_triangle(tri, i, o, d, tmax):
    """Moller-Trumbore: the ray meets the closed triangle at some 0 <= t <= tmax."""
    a, b, c = _point(tri, i, 0), _point(tri, i, 1), _point(tri, i, 2)
    e1, e2 = _sub(b, a), _sub(c, a)
    pv = _cross(d, e2)
    det = _dot(e1, pv)
    if det == 0.0:
        return False
    inv = 1.0 / det
    tv = _sub(o, a)
    u = _dot(tv, pv) * inv
    if u < 0.0 or u > 1.0:
        return False
    qv = _cross(tv, e1)
    v = _dot(d, qv) * inv
    if v < 0.0 or u + v > 1.0:
        return False
    t = _dot(e2, qv) * inv
    return 0.0 <= t <= tmax


@njit(parallel=True, **_OPTS)
def rays_hit(tri, tbox, fstart, order, box, child, first, last, origins, directions, tmax, out):
    """``out[r]``: ray r (unit direction) meets a triangle within ``tmax``. The BVH is over groups
    of triangles (feathers: ``fstart``), each group's triangles pre-filtered by their boxes."""
    n = len(origins)
    for blk in prange((n + BLOCK - 1) // BLOCK):
        stack = np.empty(STACK, dtype=np.int64)
        for r in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            o = (origins[r, 0], origins[r, 1], origins[r, 2])
            d = (directions[r, 0], directions[r, 1], directions[r, 2])
            inv = (
                1.0 / d[0] if d[0] != 0.0 else np.inf,
                1.0 / d[1] if d[1] != 0.0 else np.inf,
                1.0 / d[2] if d[2] != 0.0 else np.inf,
            )
            hit = False
            top = 1
            stack[0] = 0
            while top > 0 and not hit:
                top -= 1
                k = stack[top]
                if not _ray_box(box, k, o, inv, tmax):
                    continue
                if child[k] < 0 or top + 2 > STACK:
                    for s in range(first[k], last[k]):
                        g = order[s]
                        for i in range(fstart[g], fstart[g + 1]):
                            if _ray_box(tbox, i, o, inv, tmax) and _ray_triangle(tri, i, o, d, tmax):
                                hit = True
                                break
                        if hit:
                            break
                else:
                    stack[top] = child[k] + 1
                    stack[top + 1] = child[k]
                    top += 2
            out[r] = hit
