"""Templates and feather deformation (farmcoat.feather) against FIELD.md's Algorithm 2."""

import numpy as np
import pytest

import farmcoat as fc
from farmcoat.errors import FarmcoatError

from . import reference as ref
from .meshes import PARAMS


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
    np.testing.assert_allclose(
        fc.rigid(field, tpl, roots, s), ref.deform(rf, tpl.vertices, tpl.polygons, roots, s, rigid=True), atol=1e-12
    )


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
    faces = np.concatenate(
        [
            np.stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()], 1),
            np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()], 1),
        ]
    )
    N = fc.vertex_normals(V, faces)
    T = np.tile([0.6, 0.8, 0.0], (len(V), 1))
    # n1 = 0: no normal term, so F is parallel to T and G to U everywhere: the field is uniform.
    field = fc.VectorField(V, N, T, 0.0, 1.0, 8, 8, 0.01)
    tpl = fc.Template.builtin("contour")
    np.testing.assert_allclose(
        fc.deform(field, tpl, [112, 0, 30], 0.5), fc.rigid(field, tpl, [112, 0, 30], 0.5), atol=1e-12
    )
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
