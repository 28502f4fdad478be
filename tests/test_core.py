"""The coat core against FIELD.md: a plain-loop reference, analytic cases and real meshes."""

import numpy as np
import pytest
import trimesh

import farmcoat as fc
from farmcoat.coat import CoatSpec, Roots, Surface, grow
from farmcoat.errors import FarmcoatError

from . import reference as ref

ASSETS = "/work/shared/assets"


def load(name):
    from pathlib import Path

    here = Path(__file__).resolve().parents[1] / "scenes" / "assets" / f"{name}.obj"
    path = here if here.exists() else Path(ASSETS) / f"{name}.obj"
    m = trimesh.load(str(path), process=False, force="mesh")
    return np.asarray(m.vertices, float), np.asarray(m.faces)


def random_points(V, count, seed=0, spread=0.3):
    rng = np.random.default_rng(seed)
    return V[rng.integers(0, len(V), count)] + spread * rng.normal(size=(count, 3))


PARAMS = [(0.5, 1.0, 8, 8, 0.01, 10), (1.0, 0.4, 8, 4, 0.01, 10), (4, 15, 9, 9, 0.01, 7),
          (0.1, 6, 1, 8, 0.5, 3), (1.0, 0.6, 3, 3, 0.2, 500)]


def test_normals_match_reference_on_spot_with_seams():
    V, F = load("spot")
    np.testing.assert_allclose(fc.vertex_normals(V, F), ref.normals(V, F), rtol=0, atol=1e-12)


@pytest.mark.parametrize("params", PARAMS)
def test_evaluate_frames_match_reference(blob, params):
    V, F, N, T, _ = blob
    *p, K = params
    field = fc.VectorField(V, N, T, *p, neighbours=K)
    rf = ref.Field(V, N, T, *p, K=K)
    P = np.concatenate([random_points(V, 40, seed=K), V[:5]])
    Fv, Gv = field.evaluate(P)
    frames = field.frames(P)
    for i, point in enumerate(P):
        Fr, Gr = rf.FG(point)
        np.testing.assert_allclose(Fv[i] / np.linalg.norm(Fv[i]), Fr / np.linalg.norm(Fr), atol=1e-9)
        np.testing.assert_allclose(Gv[i] / np.linalg.norm(Gv[i]), Gr / np.linalg.norm(Gr), atol=1e-9)
        # Same common factor for F and G.
        np.testing.assert_allclose(np.linalg.norm(Fv[i]) / np.linalg.norm(Gv[i]),
                                   np.linalg.norm(Fr) / np.linalg.norm(Gr), rtol=1e-9)
        np.testing.assert_allclose(frames[i], rf.frame(point), atol=1e-9)


def test_frames_are_orthonormal_and_right_handed(blob):
    V, F, N, T, _ = blob
    fr = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01).frames(random_points(V, 300))
    np.testing.assert_allclose(np.einsum("mij,mkj->mik", fr, fr), np.broadcast_to(np.eye(3), fr.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(fr), 1.0, atol=1e-12)


def test_knn_ties_broken_by_lower_index():
    # A regular grid: a point above a vertex has rings of equidistant neighbours.
    x, y = np.meshgrid(np.arange(6.0), np.arange(6.0))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(36)], axis=1)
    N = np.tile([0, 0, 1.0], (36, 1))
    T = np.tile([0, 1.0, 0], (36, 1))
    field = fc.VectorField(V, N, T, 0.5, 1, 8, 8, 0.01, neighbours=6)
    idx, _ = field.nearest([[2.0, 2.0, 0.5]])
    # Distance order: 14 (centre), then 8, 13, 15, 20 (ring 1), then 7, 9, 19, 21 (diagonals): take 7.
    assert idx[0].tolist() == [14, 8, 13, 15, 20, 7]


def test_trace_matches_reference(blob):
    V, F, N, T, _ = blob
    field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01)
    rf = ref.Field(V, N, T, 0.5, 1.0, 8, 8, 0.01)
    lines = field.trace(V[[3, 50, 90]], 0.05, 12)
    assert lines.shape == (3, 12, 3)
    np.testing.assert_array_equal(lines[:, 0], V[[3, 50, 90]])
    for line, start in zip(lines, V[[3, 50, 90]]):
        np.testing.assert_allclose(line, rf.trace(start, 0.05, 12), atol=1e-9)
    rk4 = field.trace(V[[3]], 0.05, 12, method="rk4")
    # The higher-order tracer follows the same line: close to Euler at this step, not identical.
    assert 0 < np.abs(rk4 - lines[:1]).max() < 0.05


def test_field_at_root_points_along_a_n_plus_t(blob):
    V, F, N, T, _ = blob
    n1 = 0.7
    field = fc.VectorField(V, N, T, n1, 1.0, 8, 8, 0.01)
    Fv, _ = field.evaluate(V)
    want = n1 * N + T
    np.testing.assert_allclose(Fv / np.linalg.norm(Fv, axis=1, keepdims=True),
                               want / np.linalg.norm(want, axis=1, keepdims=True), atol=1e-9)
    # At a root the thickness axis is +N exactly when the field is tangential (n1 = 0).
    fr = fc.VectorField(V, N, T, 0.0, 1.0, 8, 8, 0.01).frames(V)
    np.testing.assert_allclose(fr[:, 2], N, atol=1e-9)


@pytest.mark.parametrize("name", ["contour", "flight", "quill"])
def test_deform_matches_plain_loop_reference(blob, name):
    V, F, N, T, s = blob
    tpl = fc.Template.builtin(name)
    field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01)
    rf = ref.Field(V, N, T, 0.5, 1.0, 8, 8, 0.01)
    roots = [0, 17, 101]
    got = fc.deform(field, tpl, roots, s)
    want = ref.deform(rf, tpl.vertices, tpl.polygons, roots, s)
    np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_allclose(fc.rigid(field, tpl, roots, s), ref.deform(rf, tpl.vertices, tpl.polygons, roots, s, rigid=True), atol=1e-12)


def test_deform_with_quad_template_and_scalar_scale(blob):
    V, F, N, T, _ = blob
    # A 3x4 quad grid, base not at the origin, vertex order scrambled.
    g = np.array([[x * 0.2 - 0.2, y * 0.3 + 0.05, 0.02 * x] for y in range(4) for x in range(3)])
    quads = [[r * 3 + c, r * 3 + c + 1, (r + 1) * 3 + c + 1, (r + 1) * 3 + c] for r in range(3) for c in range(2)]
    perm = np.random.default_rng(1).permutation(len(g))
    inv = np.argsort(perm)
    tv = g[perm]
    faces = [[int(inv[i]) for i in q] for q in quads]
    tpl = fc.Template(tv, faces)
    field = fc.VectorField(V, N, T, 1.0, 0.6, 8, 8, 0.01)
    rf = ref.Field(V, N, T, 1.0, 0.6, 8, 8, 0.01)
    got = fc.deform(field, tpl, [5, 6], 0.4)
    np.testing.assert_allclose(got, ref.deform(rf, tv, faces, [5, 6], 0.4), atol=1e-9)
    # Vertex order does not matter: the unscrambled template gives the same feathers, reordered.
    plain = fc.deform(field, fc.Template(g, quads), [5, 6], 0.4)
    np.testing.assert_allclose(got, plain[:, perm], atol=1e-12)


def test_deform_equals_rigid_in_a_uniform_field():
    x, y = np.meshgrid(np.linspace(-2, 2, 15), np.linspace(-2, 2, 15))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    idx = np.arange(225).reshape(15, 15)
    faces = np.concatenate([np.stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()], 1),
                            np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()], 1)])
    N = fc.vertex_normals(V, faces)
    T = np.tile([0.6, 0.8, 0.0], (len(V), 1))
    # n1 = 0: no normal term, so F is parallel to T and G to U everywhere: the field is uniform.
    field = fc.VectorField(V, N, T, 0.0, 1.0, 8, 8, 0.01)
    tpl = fc.Template.builtin("contour")
    np.testing.assert_allclose(fc.deform(field, tpl, [112, 0, 30], 0.5), fc.rigid(field, tpl, [112, 0, 30], 0.5), atol=1e-12)
    # And with a normal term it does differ (the test can fail).
    bent = fc.VectorField(V, N, T, 1.0, 1.0, 8, 8, 0.01)
    assert np.abs(fc.deform(bent, tpl, [112], 0.5) - fc.rigid(bent, tpl, [112], 0.5)).max() > 1e-3


@pytest.mark.parametrize("name", ["contour", "flight", "scale", "quill", "clump"])
def test_bound_holds_on_every_vertex(blob, name):
    V, F, N, T, s = blob
    tpl = fc.Template.builtin(name)
    for p in PARAMS[:4]:
        field = fc.VectorField(V, N, T, *p[:5], neighbours=p[5])
        roots = np.arange(0, len(V), 3)
        P = fc.deform(field, tpl, roots, s * 2)
        dist = np.linalg.norm(P - V[roots][:, None, :], axis=2)
        assert (dist <= (s[roots] * 2)[:, None] * tpl.reach[None, :] * (1 + 1e-12) + 1e-15).all()
        assert (dist.max(axis=1) <= s[roots] * 2 * tpl.radius * (1 + 1e-12)).all()


def test_template_base_layers_and_rejection():
    tpl = fc.Template([[0, 0.5, 0], [0, 0, 0], [1, 0, 0], [0, 1, 0]], [[1, 2, 3], [0, 1, 3]])
    assert tpl.base == 1  # smallest y, lowest index on ties (vertices 1 and 2 tie)
    assert tpl.layer_of.tolist() == [1, 0, 1, 1]
    with pytest.raises(FarmcoatError, match="2 of 5 template vertices are not connected"):
        fc.Template([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 0], [6, 5, 0]], [[0, 1, 2]])
    with pytest.raises(FarmcoatError, match="NaN or infinite"):
        fc.Template([[0, 0, 0], [1, np.nan, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(FarmcoatError, match="no faces"):
        fc.Template([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [])
    with pytest.raises(FarmcoatError, match="unknown built-in 'wing'"):
        fc.Template.builtin("wing")


def test_builtins_have_single_base_at_origin():
    for name in ["contour", "flight", "scale", "quill", "clump"]:
        tpl = fc.Template.builtin(name)
        np.testing.assert_array_equal(tpl.vertices[tpl.base], [0, 0, 0])
        assert (tpl.vertices[:, 1] > 0).sum() == len(tpl.vertices) - 1
        assert 0.9 <= np.ptp(tpl.vertices[:, 1]) <= 1.0
    assert np.ptp(fc.Template.builtin("quill").vertices[:, 2]) > 0.05  # real thickness
    assert len(fc.Template.builtin("contour").vertices) == 49


@pytest.mark.parametrize("name", ["spot", "cow", "teapot"])
def test_orientation_keys_reproduced_and_tangent(name):
    V, F = load(name)
    N = fc.vertex_normals(V, F)
    keys = [10, 500, 1500]
    vectors = np.array([[0.0, 0.0, -0.2], [0.3, 0.1, 0.0], [0.0, 0.05, 0.05]])
    T, s = fc.orientation_field(V, F, keys, vectors)
    np.testing.assert_allclose(np.linalg.norm(T, axis=1), 1, atol=1e-12)
    np.testing.assert_allclose((T * N).sum(axis=1), 0, atol=1e-12)
    proj = vectors - (vectors * N[keys]).sum(1, keepdims=True) * N[keys]
    np.testing.assert_allclose(T[keys], proj / np.linalg.norm(proj, axis=1, keepdims=True), atol=1e-12)
    np.testing.assert_allclose(s[keys], np.linalg.norm(vectors, axis=1), rtol=1e-12)
    lengths = np.linalg.norm(vectors, axis=1)
    assert lengths.min() - 1e-9 <= s.min() and s.max() <= lengths.max() + 1e-9
    # Smooth: neighbouring tangents mostly agree.
    e = trimesh.Trimesh(V, F, process=False).edges_unique
    assert np.median((T[e[:, 0]] * T[e[:, 1]]).sum(1)) > 0.95


def test_orientation_is_unique_and_seams_are_invisible_on_spot():
    V, F = load("spot")
    T, s = fc.orientation_field(V, F, [0], [[0, 0, -0.05]])
    T2, s2 = fc.orientation_field(V, F, [0], [[0, 0, -0.05]])
    np.testing.assert_array_equal(T, T2)
    groups = {}
    for i, v in enumerate(map(tuple, V)):
        groups.setdefault(v, []).append(i)
    seams = [g for g in groups.values() if len(g) > 1]
    assert seams
    for g in seams:
        np.testing.assert_array_equal(T[g], np.broadcast_to(T[g[0]], (len(g), 3)))


def test_diffusion_is_a_named_alternative():
    V, F = load("spot")
    T, s = fc.orientation_field(V, F, [0], [[0, 0, -0.05]], method="diffusion")
    N = fc.vertex_normals(V, F)
    np.testing.assert_allclose((T * N).sum(1), 0, atol=1e-12)
    heat, _ = fc.orientation_field(V, F, [0], [[0, 0, -0.05]])
    assert not np.allclose(T, heat)
    with pytest.raises(FarmcoatError, match="unknown method 'turk'"):
        fc.orientation_field(V, F, [0], [[0, 0, -0.05]], method="turk")


def test_spot_coat_has_one_feather_per_welded_position():
    V, F = load("spot")
    surface = Surface(V, F, "spot.obj")
    spec = CoatSpec(fc.Template.builtin("contour"), [0], [[0, 0, -0.05]])
    grown = grow(surface, spec)
    assert len(grown.roots) == len(np.unique(V, axis=0)) == 2930
    assert len(np.unique(surface.vertices[grown.roots], axis=0)) == len(grown.roots)
    coat = grown.coat()
    assert coat.vertices.shape == (2930 * 49, 3) and np.isfinite(coat.vertices).all()
    np.testing.assert_array_equal(coat.faces[: len(spec.template.faces)], spec.template.faces)
    np.testing.assert_array_equal(coat.faces[-len(spec.template.faces):], spec.template.faces + 2929 * 49)


def test_placement_modes_are_deterministic():
    V, F = load("cow")
    surface = Surface(V, F)
    n = len(surface.vertices)
    assert len(Roots("every", 3).select(surface)) == len(range(0, n, 3))
    spaced = Roots("spacing", 0.05).select(surface)
    d = np.linalg.norm(surface.vertices[spaced][:, None] - surface.vertices[spaced][None], axis=2)
    assert d[np.triu_indices(len(spaced), 1)].min() >= 0.05 and len(spaced) < n
    np.testing.assert_array_equal(spaced, Roots("spacing", 0.05).select(surface))
    counted = Roots("count", 200).select(surface)
    assert len(counted) == 200 and len(np.unique(counted)) == 200
    mask = np.zeros(len(V), bool)
    mask[[1, 2, 3]] = True
    assert Roots("mask", mask).select(surface).tolist() == [1, 2, 3]
    centre = surface.vertices[0]
    sub = Roots("all", centre=tuple(centre), radius=0.1).select(surface)
    assert 0 < len(sub) < n and (np.linalg.norm(surface.vertices[sub] - centre, axis=1) <= 0.1).all()


# -- bad input -------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, message", [
    ({"n2": 0}, "n2: the cut-over distance must be > 0"),
    ({"k1": -1}, "k1: the decay exponent must be >= 0"),
    ({"k2": -0.5}, "k2: the decay exponent must be >= 0"),
    ({"neighbours": 0}, "neighbours: must be an integer >= 1"),
    ({"n1": float("nan")}, "n1: must be finite"),
])
def test_bad_field_parameters(blob, kwargs, message):
    V, F, N, T, _ = blob
    params = dict(n1=0.5, n2=1.0, k1=8, k2=8, b=0.01, neighbours=10) | kwargs
    with pytest.raises(FarmcoatError, match=message):
        fc.VectorField(V, N, T, **params)


@pytest.mark.parametrize("keys, vectors, message", [
    ([], np.zeros((0, 3)), "at least one key vector"),
    ([100000], [[1, 0, 0]], "key vertex 100000 is out of range"),
    ([3], [[0, 0, 0]], "is zero"),
])
def test_bad_keys(blob, keys, vectors, message):
    V, F, *_ = blob
    with pytest.raises(FarmcoatError, match=message):
        fc.orientation_field(V, F, keys, vectors)


def test_key_parallel_to_normal(blob):
    V, F, N, *_ = blob
    with pytest.raises(FarmcoatError, match="parallel to the surface normal"):
        fc.orientation_field(V, F, [7], [N[7] * 0.3])


@pytest.mark.parametrize("mutate, message", [
    (lambda V, F: (np.where(np.arange(len(V))[:, None] == 4, np.nan, V), F), "NaN or infinite"),
    (lambda V, F: (V, F[:0]), "no faces"),
    (lambda V, F: (V, np.concatenate([F, [[0, 0, 1]]])), "degenerate faces"),
    (lambda V, F: (np.concatenate([V, V[:1]]), np.concatenate([F, [[0, 1, len(V)]]])), "degenerate faces"),
    (lambda V, F: (np.concatenate([V, [[9, 9, 9]]]), np.concatenate([F, [[F[0, 0], F[0, 1], len(V)]]])), "non-manifold edges"),
])
def test_bad_meshes(blob, mutate, message):
    V, F, *_ = blob
    with pytest.raises(FarmcoatError, match=message):
        Surface(*mutate(V, F), name="blob.obj")


def test_duplicate_and_isolated_vertices_are_handled(blob):
    V, F, *_ = blob
    V2 = np.concatenate([V, V[:10], [[5.0, 5, 5]]])
    F2 = F.copy()
    F2[:5] = np.where(F2[:5] < 10, F2[:5] + len(V), F2[:5])  # some faces use the duplicates
    surface = Surface(V2, F2)
    assert len(surface.vertices) == len(V)
    grown = grow(surface, CoatSpec(fc.Template.builtin("scale"), [0], [[0, 0, 1.0]]))
    assert grown.feathers.shape == (len(V), 71, 3) and np.isfinite(grown.feathers).all()
