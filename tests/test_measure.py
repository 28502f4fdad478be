"""farmcoat.measure: constructed cases with known answers, an exact integer reference and python-fcl
for the triangle test, and determinism across thread counts and feather orders."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numba
import numpy as np
import pytest
import trimesh

import farmcoat as fc
from farmcoat import measure as m
from farmcoat import quality

ROOT = Path(__file__).resolve().parents[1]
QUAD = np.array([[0, 1, 2], [0, 2, 3]])


def quad(corner, u, v):
    """A quad (4,3) from ``corner`` spanned by ``u`` and ``v``; vertex 0 is the corner."""
    c, u, v = (np.asarray(x, dtype=float) for x in (corner, u, v))
    return np.array([c, c + u, c + u + v, c + v])


def sphere(subdivisions=3):
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(s.vertices), np.asarray(s.faces)


# -- an exact reference for the triangle test (Python integers) ---------------------------------------------
def _o3(a, b, c, d):
    ax, ay, az = a[0] - d[0], a[1] - d[1], a[2] - d[2]
    bx, by, bz = b[0] - d[0], b[1] - d[1], b[2] - d[2]
    cx, cy, cz = c[0] - d[0], c[1] - d[1], c[2] - d[2]
    return ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)


def _o2(a, b, c):
    return (a[0] - c[0]) * (b[1] - c[1]) - (a[1] - c[1]) * (b[0] - c[0])


def _on(a, b, p):
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def _seg_seg_2d(p, q, a, b):
    d1, d2, d3, d4 = _o2(p, q, a), _o2(p, q, b), _o2(a, b, p), _o2(a, b, q)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return True
    return (
        (d1 == 0 and _on(p, q, a))
        or (d2 == 0 and _on(p, q, b))
        or (d3 == 0 and _on(a, b, p))
        or (d4 == 0 and _on(a, b, q))
    )


def _in_tri_2d(p, a, b, c):
    s = (_o2(a, b, p), _o2(b, c, p), _o2(c, a, p))
    return all(x >= 0 for x in s) or all(x <= 0 for x in s)


def _axis(a, b, c):
    n = np.cross(np.subtract(b, a), np.subtract(c, a))
    return int(np.argmax(np.abs(n)))


def _drop(p, axis):
    return tuple(p[k] for k in range(3) if k != axis)


def _seg_tri(p, q, a, b, c):
    s1, s2 = _o3(a, b, c, p), _o3(a, b, c, q)
    if s1 * s2 > 0:
        return False
    if s1 == 0 and s2 == 0:
        k = _axis(a, b, c)
        P, Q, A, B, C = (_drop(x, k) for x in (p, q, a, b, c))
        return (
            _in_tri_2d(P, A, B, C)
            or _in_tri_2d(Q, A, B, C)
            or any(_seg_seg_2d(P, Q, X, Y) for X, Y in ((A, B), (B, C), (C, A)))
        )
    u, v, w = _o3(p, q, a, b), _o3(p, q, b, c), _o3(p, q, c, a)
    return (u >= 0 and v >= 0 and w >= 0) or (u <= 0 and v <= 0 and w <= 0)


def exact_tri_tri(A, B) -> bool:
    """Do closed triangles A, B (3x3 integer coordinates, non-degenerate) meet? Exact."""
    A = [tuple(int(x) for x in p) for p in A]
    B = [tuple(int(x) for x in p) for p in B]
    if all(_o3(*B, a) == 0 for a in A):  # coplanar: the 2D test
        k = _axis(*A)
        a2, b2 = [_drop(p, k) for p in A], [_drop(p, k) for p in B]
        return (
            any(_in_tri_2d(p, *b2) for p in a2)
            or any(_in_tri_2d(p, *a2) for p in b2)
            or any(
                _seg_seg_2d(p, q, r, s)
                for p, q in itertools.combinations(a2, 2)
                for r, s in itertools.combinations(b2, 2)
            )
        )
    edges = itertools.combinations(range(3), 2)
    return any(_seg_tri(A[i], A[j], *B) for i, j in edges) or any(
        _seg_tri(B[i], B[j], *A) for i, j in itertools.combinations(range(3), 2)
    )


def _nondegenerate(T):
    return np.abs(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])).sum(axis=1) > 0


# -- pairs: constructed cases -------------------------------------------------------------------------------
def test_two_crossing_quads_are_one_pair():
    a = quad([-1, -1, 0], [2, 0, 0], [0, 2, 0])
    b = quad([0, 0.2, -1], [0, 0.6, 0], [0, 0, 2])
    pairs = m.feather_pairs(np.stack([a, b]), QUAD, exclude_vertex=0)
    assert pairs.tolist() == [[0, 1]]
    # b crosses a's second triangle (y > x), with both of its own triangles (its diagonal meets a).
    assert m.triangle_pairs(a[QUAD], b[QUAD]).tolist() == [[1, 0], [1, 1]]


def test_two_parallel_quads_are_no_pair():
    a = quad([0, 0, 0], [1, 0, 0], [0, 1, 0])
    pairs = m.feather_pairs(np.stack([a, a + [0, 0, 0.1], a + [0, 0, 0.2]]), QUAD, exclude_vertex=0)
    assert pairs.shape == (0, 2)
    # Coplanar and overlapping counts (the 2D test), coplanar and apart does not.
    assert m.feather_pairs(np.stack([a, a + [0.5, 0.5, 0]]), QUAD).tolist() == [[0, 1]]
    assert m.feather_pairs(np.stack([a, a + [1.5, 0, 0]]), QUAD).shape == (0, 2)


def test_touching_only_at_a_shared_base_vertex_is_no_pair():
    a = quad([0, 0, 0], [1, 0, 0], [0, 1, 0])
    b = quad([0, 0, 0], [-1, 0, 0.2], [0, -1, 0.3])  # the same base point, pointing away
    both = np.stack([a, b])
    assert m.feather_pairs(both, QUAD, exclude_vertex=0).shape == (0, 2)
    assert m.feather_pairs(both, QUAD).tolist() == [[0, 1]]  # without exclusion they touch
    assert m.cross_pairs(a[None], QUAD, b[None], QUAD, 0, 0).shape == (0, 2)
    # The same base, but crossing beyond it: a pair.
    c = quad([0, 0, 0], [1, 0, -0.5], [0.2, 0, 1])
    assert m.feather_pairs(np.stack([a, c]), QUAD, exclude_vertex=0).tolist() == [[0, 1]]
    # Coplanar wedges overlapping beyond their common apex: a pair; touching along one edge: a pair.
    d = quad([0, 0, 0], [1, 0.5, 0], [0, 0.5, 0])
    assert m.feather_pairs(np.stack([a, d]), QUAD, exclude_vertex=0).tolist() == [[0, 1]]
    e = quad([0, 0, 0], [0, -1, 0.0], [-1, 0, 0])  # shares a's edge along x = 0? no: only the corner
    assert m.feather_pairs(np.stack([a, e]), QUAD, exclude_vertex=0).shape == (0, 2)
    f = quad([0, 0, 0], [1, 0, 0], [0, 0, 1])  # shares a's edge from the base along +x
    assert m.feather_pairs(np.stack([a, f]), QUAD, exclude_vertex=0).tolist() == [[0, 1]]
    # drop_fan leaves out every triangle at the base: c's crossing there no longer counts.
    assert m.feather_pairs(np.stack([a, c]), QUAD, exclude_vertex=0, drop_fan=True).shape == (0, 2)


def test_triangles_of_one_feather_never_count():
    # A feather folded through itself: its own triangles cross, but no other feather is there.
    a = quad([-1, -1, 0], [2, 0, 0], [0, 2, 0])
    b = quad([0, -0.5, -1], [0, 1, 0], [0, 0, 2])
    one = np.concatenate([a, b])[None]
    faces = np.concatenate([QUAD, QUAD + 4])
    assert m.feather_pairs(one, faces).shape == (0, 2)


def test_pair_counts_on_a_grid_of_crossings():
    # n x n crossing quads on a lattice: quad (i) horizontal, quad (n*n + i) vertical through it.
    n = 5
    flat = [quad([3 * i, 3 * j, 0], [1, 0, 0], [0, 1, 0]) for i in range(n) for j in range(n)]
    upright = [quad([3 * i + 0.5, 3 * j - 0.5, -1], [0, 2, 0], [0, 0, 2]) for i in range(n) for j in range(n)]
    pairs = m.feather_pairs(np.stack(flat + upright), QUAD, exclude_vertex=0)
    assert pairs.tolist() == [[k, n * n + k] for k in range(n * n)]


# -- the triangle test against exact and independent references ---------------------------------------------------
def test_triangle_test_is_exact_on_small_integer_coordinates():
    """Small integers make every predicate exact in float64: many touching, collinear and coplanar
    cases, compared with a Python-integer reference."""
    rng = np.random.default_rng(11)
    A = rng.integers(-2, 3, size=(6000, 3, 3)).astype(float)
    B = rng.integers(-2, 3, size=(6000, 3, 3)).astype(float)
    # A third of the pairs coplanar (z = 0), a third sharing a vertex.
    A[:2000, :, 2] = 0
    B[:2000, :, 2] = 0
    B[2000:4000, 0] = A[2000:4000, 1]
    keep = _nondegenerate(A) & _nondegenerate(B)
    A, B = A[keep], B[keep]
    got = m.intersects(A, B)
    want = np.array([exact_tri_tri(a, b) for a, b in zip(A, B)])
    assert len(A) > 4000 and 0.2 < want.mean() < 0.9
    assert (got == want).all(), np.flatnonzero(got != want)[:10]


fcl = None


def _fcl():
    global fcl
    try:
        import fcl as module
    except ImportError:
        pytest.skip("python-fcl is not installed (pip install python-fcl, the 'test' extra): no cross-check")
    fcl = module
    return module


def _fcl_object(triangles):
    f = _fcl()
    v = np.asarray(triangles, float).reshape(-1, 3)
    model = f.BVHModel()
    model.beginModel(len(v), len(v) // 3)
    model.addSubModel(v, np.arange(len(v)).reshape(-1, 3))
    model.endModel()
    return f.CollisionObject(model, f.Transform())


def _fcl_collide(a, b) -> bool:
    f = _fcl()
    result = f.CollisionResult()
    return f.collide(_fcl_object(a), _fcl_object(b), f.CollisionRequest(), result) > 0


def _fcl_distance(a, b) -> float:
    f = _fcl()
    result = f.DistanceResult()
    return f.distance(_fcl_object(a), _fcl_object(b), f.DistanceRequest(), result)


def _scaled(T, k):
    c = T.mean(axis=0)
    return c + k * (T - c)


def test_triangle_test_agrees_with_fcl_on_random_pairs():
    _fcl()
    rng = np.random.default_rng(5)
    n = 3000
    A = rng.random((n, 3, 3))
    B = rng.random((n, 3, 3)) * 0.8 + 0.1
    # Near-coplanar: B in A's plane, either lifted off it by 1e-3 (apart) or tilted by 1e-3 rad
    # about a line through A's centroid (crossing).
    for i in range(0, 600):
        nrm = np.cross(A[i, 1] - A[i, 0], A[i, 2] - A[i, 0])
        nrm /= np.linalg.norm(nrm)
        if i % 2:
            B[i] = _scaled(A[i], 0.7) + rng.normal(size=3) * [1, 1, 1] * 0.05
            B[i] -= np.outer(np.ones(3), nrm) * ((B[i] - A[i, 0]) @ nrm)[:, None]  # into the plane
            B[i] += 1e-3 * nrm  # then lifted
        else:
            c = A[i].mean(axis=0)
            B[i] = _scaled(A[i], 0.6)[[1, 2, 0]] + 0.02 * rng.normal(size=(3, 3))
            B[i] -= np.outer(np.ones(3), nrm) * ((B[i] - c) @ nrm)[:, None]
            along = (B[i] - c) @ np.cross(nrm, B[i, 0] - c) / np.linalg.norm(np.cross(nrm, B[i, 0] - c))
            B[i] += 1e-3 * np.outer(along, nrm)
    ours = m.intersects(A, B)
    compared = [0, 0]
    for i in range(n):
        hit = _fcl_collide(A[i], B[i])
        if hit:  # unambiguous: still colliding with both triangles shrunk by 1e-4
            if not _fcl_collide(_scaled(A[i], 1 - 1e-4), _scaled(B[i], 1 - 1e-4)):
                continue
        elif _fcl_distance(A[i], B[i]) < 1e-6:
            continue
        assert ours[i] == hit, (i, A[i].tolist(), B[i].tolist())
        compared[hit] += 1
    assert compared[0] > 800 and compared[1] > 800, compared
    near = np.arange(600)
    assert not ours[near[1::2]].any() and ours[near[0::2]].mean() > 0.9


@pytest.fixture(scope="module")
def small_coat(blob):
    """Contour feathers at every vertex of the bumpy sphere: ``(V, F, field, template, feathers, s)``."""
    V, F, N, T, s = blob
    field = fc.VectorField(V, N, T, 0.3, 0.1, 8, 8, 0.01, neighbours=10)
    template = fc.Template.builtin("contour")
    s = 2.5 * s  # feathers about 0.75 long, 2.5 vertex spacings: many overlap
    return V, F, field, template, fc.deform(field, template, np.arange(len(V)), s), s


def test_feather_pairs_agree_with_fcl_on_a_real_coat(small_coat):
    _fcl()
    V, F, field, template, P, s = small_coat
    pairs = m.feather_pairs(P, template.faces, exclude_vertex=template.base)
    lo, hi = P.min(axis=1), P.max(axis=1)
    i, j = np.triu_indices(len(P), 1)
    meet = ((lo[i] <= hi[j]) & (lo[j] <= hi[i])).all(axis=1)
    i, j = i[meet], j[meet]
    objects = [_fcl_object(p[template.faces]) for p in P]
    f = _fcl()
    want = []
    for a, b in zip(i, j):
        result = f.CollisionResult()
        if f.collide(objects[a], objects[b], f.CollisionRequest(), result):
            want.append((a, b))
    assert len(pairs) > 50
    assert pairs.tolist() == [list(p) for p in want]


# -- inside the body ----------------------------------------------------------------------------------------------
def test_vertex_inside_a_sphere_is_counted():
    V, F = sphere()
    pts = np.array([[0, 0, 0], [0.5, 0.2, -0.3], [0.0, 0.97, 0.0], [2, 0, 0], [0, 1.05, 0], [0.3, -3, 1]])
    assert m.inside(V, F, pts).tolist() == [True, True, True, False, False, False]
    assert m.inside_fraction(V, F, pts) == 0.5
    w = m.winding_numbers(V, F, pts, exact=True)
    assert np.allclose(w, [1, 1, 1, 0, 0, 0], atol=0.2)


def test_fast_winding_numbers_classify_as_the_exact_sum(blob):
    V, F = blob[0], blob[1]
    rng = np.random.default_rng(2)
    d = rng.normal(size=(4000, 3))
    pts = d / np.linalg.norm(d, axis=1)[:, None] * rng.uniform(0.5, 1.5, size=(4000, 1))
    fast, exact = m.winding_numbers(V, F, pts), m.winding_numbers(V, F, pts, exact=True)
    assert ((fast > 0.5) == (exact > 0.5)).all()
    assert 0.2 < (exact > 0.5).mean() < 0.8


def test_open_body_is_detected_and_still_measured():
    V, F = sphere(2)
    assert m.open_edges(F) == (0, 0)
    assert m.open_edges(F[1:]) == (3, 0)
    top = F[V[F].mean(axis=1)[:, 1] > -0.5]  # a bowl: the bottom cut off
    boundary, _ = m.open_edges(top)
    assert boundary > 10
    # Inside the bowl's hull well above the rim: still inside by the generalised winding number.
    assert m.inside(V, top, [[0, 0.5, 0], [0, 2, 0]]).tolist() == [True, False]


# -- through the body surface ------------------------------------------------------------------------------------
def cube():
    """A cube of side 2 about the origin, each face in eight triangles round its centre: the face
    centres ((1, 0, 0), ...) and edge midpoints ((1, 1, 0), ...) are vertices; small dyadic
    coordinates, so the triangle tests below are exact."""
    b = trimesh.creation.box(extents=(2, 2, 2))
    V, F = trimesh.remesh.subdivide(b.vertices, b.faces)
    return np.asarray(V), np.asarray(F)


#: a feather of two triangles, base vertex 0: the fan [0, 1, 2] and [1, 3, 2]
FEATHER = np.array([[0, 1, 2], [1, 3, 2]])
#: by the cube's edge x = y = 1, every vertex outside (x > 1 or y > 1): the second triangle's edge
#: 1-3 cuts the corner (through (0.875, 0.875, 0)), the fan is clear of the cube
THROUGH = np.array([[1.5, 0, 0], [1.25, 0.5, 0], [1.5, 1.5, 0], [0.5, 1.25, 0]])


def test_a_triangle_through_the_body_with_every_vertex_outside_is_a_crossing():
    V, F = cube()
    above = THROUGH + [0.1875, 0.1875, 0]  # x + y >= 2.125 on it: just clear of the cube (x + y <= 2)
    feathers = np.stack([THROUGH, above])
    assert not m.inside(V, F, feathers.reshape(-1, 3)).any()  # what the inside count sees: nothing
    assert m.body_crossings(feathers, FEATHER, V, F, exclude_vertex=0).tolist() == [True, False]
    assert set(m.triangle_pairs(THROUGH[FEATHER], V[F])[:, 0].tolist()) == {1}  # not the fan
    assert m.body_crossings(feathers, FEATHER, V, F, exclude_vertex=0, drop_fan=True).tolist() == [True, False]
    # The broad phase does not depend on where the feathers are in the list.
    many = np.concatenate([np.stack([above + [0, 0, z], THROUGH + [0, 0, z]]) for z in np.arange(-0.75, 1, 0.25)])
    assert m.body_crossings(many, FEATHER, V, F, 0).tolist() == [False, True] * 7


def test_the_base_fan_is_excluded_as_in_the_pair_test():
    V, F = cube()
    root = np.array([1.0, 0, 0])  # a vertex of the cube, as a field or rigid coat's roots are
    assert (V == root).all(axis=1).any()
    rising = root + np.array([[0, 0, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [1, 0, 0]])  # touches at the root only
    assert m.body_crossings(rising[None], FEATHER, V, F, exclude_vertex=0).tolist() == [False]
    assert m.body_crossings(rising[None], FEATHER, V, F).tolist() == [True]  # without the exclusion it touches
    assert m.body_crossings(rising[None], FEATHER, V, F, exclude_vertex=0, drop_fan=True).tolist() == [False]
    # Anything more than the root counts: a fan lying along the skin, a fan whose edge opposite the
    # root (at the cube's edge midpoint (1, 1, 0)) cuts the corner; drop_fan leaves both out.
    along = root + np.array([[0, 0, 0], [0, -0.5, 0], [0.5, 0.5, 0]])
    dipping = np.array([[1.0, 1, 0], [1.25, 0.5, 0], [0.5, 1.25, 0]])
    fans = np.stack([along, dipping])
    one = np.array([[0, 1, 2]])
    assert m.body_crossings(fans, one, V, F, exclude_vertex=0).tolist() == [True, True]
    assert m.body_crossings(fans, one, V, F, exclude_vertex=0, drop_fan=True).tolist() == [False, False]


def test_body_crossings_agree_with_fcl_on_a_real_coat(small_coat):
    """Field-line feathers at every vertex of the bumpy sphere: each touches the skin at its root
    (a body vertex) and none crosses it. Moved along their roots' normals, some off the skin and
    most into it: the feathers python-fcl finds meeting the body."""
    V, F, field, template, P, s = small_coat
    assert not m.body_crossings(P, template.faces, V, F, template.base).any()
    assert m.body_crossings(P, template.faces, V, F).all()  # without the exclusion: the roots touch
    f = _fcl()
    sunk = P - (np.random.default_rng(3).uniform(-0.02, 0.05, len(P))[:, None] * field.N)[:, None]
    body = _fcl_object(V[F])
    request = f.CollisionRequest()
    want = [f.collide(_fcl_object(p[template.faces]), body, request, f.CollisionResult()) > 0 for p in sunk]
    ours = m.body_crossings(sunk, template.faces, V, F, template.base)
    assert 10 < sum(want) < len(P) - 10 and ours.tolist() == want


def test_max_body_crossings_fails_a_frame_over_it():
    assert m.quality_problems({"body_crossings": 6}, {"max_body_crossings": 0}) == [
        "body crossings 6 > max_body_crossings 0"
    ]
    assert m.quality_problems({"body_crossings": 6}, {"max_body_crossings": 6}) == []
    assert m.quality_problems({"body_crossings": 6}, {"max_pairs": 0}) == []  # not bounded: not checked
    demo = ROOT / "jobs" / "demo.yaml"
    assert fc.load_job(demo, {"quality.max_body_crossings": 0}).quality.max_body_crossings == 0
    assert fc.load_job(demo).quality.max_body_crossings is None  # the shipped jobs do not bound it yet


@pytest.mark.slow
def test_the_demo_has_feathers_through_the_body_with_no_vertex_inside():
    """demo frame 1 (levels, untangled): no vertex inside, yet a few kept feathers (6 when this was
    written, feather 11 among them: its fan triangle [0, 5, 4]'s edge 5-4 dips through the skin)
    cross the body surface: what the inside count cannot see. (Should untangle learn to leave
    them out, point this at a coat that still has some.)"""
    from farmcoat.pipeline import Shot, frame_coat

    job = fc.load_job(ROOT / "jobs" / "demo.yaml", {"render": None})
    q = m.measure_frame(frame_coat(Shot(job, frames=[1]), 1))
    (c,) = q.coats
    assert c.inside == 0 and c.body_crossings > 0
    assert q.body_crossings == c.body_crossings == len(c.crossing_array) == q.as_dict()["coats"][0]["body_crossings"]
    assert f"{c.body_crossings} crossing the body" in q.summary()


def test_surface_distance():
    V, F = sphere(3)
    d = m.surface_distance(V, F, [[0, 0, 0], [0, 0, 0.5], [0, 0, 3]])
    # From the centre: the nearest face plane (faces lie a little inside the unit sphere).
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    planes = np.abs(np.einsum("ij,ij->i", n / np.linalg.norm(n, axis=1)[:, None], V[F[:, 0]]))
    assert d[0] == pytest.approx(planes.min(), rel=1e-12)
    assert 0.45 < d[1] < 0.5 and 2.0 <= d[2] < 2.01


# -- pops -------------------------------------------------------------------------------------------------------
def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def test_rigidly_moving_feather_does_not_pop_and_a_jump_does():
    rng = np.random.default_rng(3)
    M = 50
    roots = rng.normal(size=(M, 3))
    frames = np.stack([_rotation(rng.normal(size=3), rng.uniform(0, 3)) for _ in range(M)])
    tips = roots + rng.normal(size=(M, 3)) * 0.2
    lengths = np.full(M, 0.3)
    before = m.local_tips(tips, roots, frames, lengths)
    # The whole animation moves each feather with its root frame: rotation R, translation t.
    R, t = _rotation([1, 2, 3], 0.7), np.array([0.5, -1, 2])
    moved = m.local_tips(tips @ R.T + t, roots @ R.T + t, frames @ R.T, lengths)
    still = m.pops(before, moved)
    assert still.count == 0 and still.max < 1e-12
    jumped = tips.copy()
    jumped[7] += frames[7, 2] * 0.12  # 0.4 feather lengths along N
    p = m.pops(before, m.local_tips(jumped, roots, frames, lengths))
    assert p.count == 1 and p.max == pytest.approx(0.4) and np.argmax(p.moves) == 7
    assert m.pops(before, m.local_tips(jumped, roots, frames, lengths), threshold=0.5).count == 0


def test_skin_frames_move_with_the_skin_and_ignore_the_orientation_field():
    from farmcoat.geometry import area_weighted_normals

    mesh = trimesh.creation.icosphere(subdivisions=2)
    V, F = mesh.vertices, mesh.faces
    roots = np.array([0, 17, 101])
    frames = m.skin_frames(V, F, area_weighted_normals(V, F), roots)
    assert np.allclose(np.einsum("mij,mkj->mik", frames, frames), np.eye(3))  # orthonormal rows
    assert np.allclose(np.linalg.det(frames), 1.0)  # right-handed: U = T x N
    # T runs to the lowest-numbered neighbour, in the tangent plane
    nb = [min({int(v) for f in F if r in f for v in f} - {int(r)}) for r in roots]
    e = V[nb] - V[roots]
    assert (np.einsum("ij,ij->i", frames[:, 1], e) > 0).all()
    assert np.allclose(np.einsum("ij,ij->i", frames[:, 1], frames[:, 2]), 0)
    # a rigid motion of the body turns the frames with it
    R, t = _rotation([1, -2, 0.5], 1.1), np.array([3.0, 0, -1])
    W = V @ R.T + t
    moved = m.skin_frames(W, F, area_weighted_normals(W, F), roots)
    assert np.allclose(moved, frames @ R.T)


def test_pops_match_feathers_by_id():
    i, j = m.match_ids([3, 5, 9, 12], [5, 12, 13])
    assert i.tolist() == [1, 3] and j.tolist() == [0, 1]


# -- bald -------------------------------------------------------------------------------------------------------
def test_bald_fraction_of_a_full_shell_is_zero_and_of_no_coat_is_one():
    V, F = sphere(2)
    shell = (1.2 * V)[F]  # one "feather" of one triangle per face
    tri = np.array([[0, 1, 2]])
    assert m.bald_fraction(V, F, [(shell, tri)], bound=0.5) == 0.0
    assert m.bald_fraction(V, F, [(shell, tri)], bound=0.1) == 1.0  # the shell is out of reach
    assert m.bald_fraction(V, F, [], bound=0.5) == 1.0
    up = V[F].mean(axis=1)[:, 2] > 0
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    half = m.bald_fraction(V, F, [(shell[up], tri)], bound=0.5)
    assert half == pytest.approx(area[~up].sum() / area.sum(), rel=1e-12)


# -- determinism ---------------------------------------------------------------------------------------------------
def _with_threads(n, fn):
    before = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        return fn()
    finally:
        numba.set_num_threads(before)


def test_same_numbers_with_one_and_two_threads(small_coat, monkeypatch):
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba sees one thread only")
    monkeypatch.delenv("FARMCOAT_THREADS", raising=False)
    V, F, field, template, P, s = small_coat
    pts = P.reshape(-1, 3)

    def run():
        return (
            m.feather_pairs(P, template.faces, template.base),
            m.winding_numbers(V, F, pts),
            m.surface_distance(V, F, pts),
            m.bald_fraction(V, F, [(P, template.faces)], 0.3),
        )

    one, two = _with_threads(1, run), _with_threads(2, run)
    assert np.array_equal(one[0], two[0]) and len(one[0]) > 50
    assert np.array_equal(one[1], two[1]) and np.array_equal(one[2], two[2]) and one[3] == two[3]


def test_pairs_do_not_depend_on_feather_order(small_coat):
    V, F, field, template, P, s = small_coat
    pairs = m.feather_pairs(P, template.faces, template.base)
    perm = np.random.default_rng(8).permutation(len(P))
    shuffled = m.feather_pairs(P[perm], template.faces, template.base)
    back = np.sort(perm[shuffled], axis=1)
    assert np.array_equal(back[np.lexsort((back[:, 1], back[:, 0]))], pairs)


# -- whole frames ---------------------------------------------------------------------------------------------------
def _grown(blob, deform="field", name="coat", template="contour"):
    from farmcoat.coat import CoatInputs, Surface, grow

    V, F = blob[0], blob[1]
    spec = CoatInputs(
        fc.Template.builtin(template),
        np.array([0, 40]),
        np.array([[0, 0, -0.8], [0.8, 0.16, 0.0]]),
        n1=0.3,
        n2=0.1,
        deform=deform,
        name=name,
    )
    return grow(Surface(V, F), spec)


def test_measure_frame_on_two_coats_at_the_same_roots(blob):
    from farmcoat.pipeline import FrameCoats

    V, F = blob[0], blob[1]
    a, b = _grown(blob, name="a"), _grown(blob, "rigid", name="b")
    q = m.measure_frame(FrameCoats(1, V, F, [a, b]))
    ca, cb = q.coats
    assert ca.pairs == len(m.feather_pairs(a.feathers, a.spec.template.faces, 0))
    assert cb.pairs == len(m.feather_pairs(b.feathers, b.spec.template.faces, 0))
    cross = m.cross_pairs(a.feathers, a.spec.template.faces, b.feathers, b.spec.template.faces, 0, 0)
    assert q.cross[0]["pairs"] == len(cross) and q.pairs == ca.pairs + cb.pairs + len(cross)
    assert q.cross[0]["shared_root_pairs"] == int((a.roots[cross[:, 0]] == b.roots[cross[:, 1]]).sum())
    crossing = m.body_crossings(a.feathers, a.spec.template.faces, V, F, a.spec.template.base)
    assert ca.crossing_array.tolist() == np.flatnonzero(crossing).tolist()
    assert q.body_crossings == ca.body_crossings + cb.body_crossings
    assert not q.open and q.boundary_edges == 0
    assert ca.pairs > 100 and 0 <= q.bald < 1
    d = json.loads(json.dumps(q.as_dict()))
    assert d["coats"][0]["pairs"] == ca.pairs and d["body"]["open"] is False
    assert d["coats"][1]["body_crossings"] == cb.body_crossings and d["body_crossings"] == q.body_crossings
    assert "frame 1:" in q.summary()
    # The same coats again: no pops.
    again = m.measure_frame(FrameCoats(2, V, F, [a, b]), previous=q)
    assert again.coats[0].pops.count == 0 and again.coats[0].pops.max == 0.0
    # Coat a mirrored through each root's tangent plane: into the body, and every tip pops.
    root, N = a.surface.vertices[a.roots][:, None], a.surface.normals[a.roots][:, None]
    c = dataclasses.replace(a, feathers=a.feathers - 2 * ((a.feathers - root) * N).sum(-1, keepdims=True) * N)
    q2 = m.measure_frame(FrameCoats(2, V, F, [c, b]), previous=q)
    cc = q2.coats[0]
    pts = c.feathers[:, 1:].reshape(-1, 3)
    assert cc.inside == int((m.winding_numbers(V, F, pts, exact=True) > 0.5).sum()) > 1000
    assert cc.worst_depth > 0.1 and cc.pops.count > 100
    assert cc.body_crossings > ca.body_crossings and cc.body_crossings > 0.9 * cc.feathers


def test_measure_frame_reports_an_open_body(blob):
    from farmcoat.pipeline import FrameCoats

    V, F = blob[0], blob[1]
    a = _grown(blob)
    q = m.measure_frame(FrameCoats(1, V, F[1:], [a]))
    assert q.open and q.boundary_edges == 3


def test_measure_job_on_the_pine_cone():
    qs = quality.measure_job(ROOT / "jobs" / "scales.yaml", frames=[1])
    assert len(qs) == 1 and qs[0].coats[0].feathers == 320
    assert qs[0].coats[0].pops is not None and qs[0].coats[0].pops.count == 0  # a static body
