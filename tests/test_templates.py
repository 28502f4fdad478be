"""The vaned-feather family (farmcoat.templates.feather) and template uv (issue 12)."""

import numpy as np
import pytest
from click.testing import CliRunner

import farmcoat as fc
from farmcoat.cli import main
from farmcoat.errors import FarmcoatError
from farmcoat.templates import BUILTINS, FAMILIES, FAMILY_BUILTINS, family, feather

from .meshes import PARAMS

VANED = sorted(FAMILY_BUILTINS)


@pytest.mark.parametrize("name", VANED)
def test_family_builtins_keep_the_field_conventions(name):
    tpl = fc.Template.builtin(name)
    V = tpl.vertices
    np.testing.assert_array_equal(V[tpl.base], [0, 0, 0])  # the base at the origin, the smallest y
    assert tpl.base == 0 and (V[1:, 1] > 0).all()
    assert np.isclose(V[:, 1].max(), 1.0)  # unit length along +y
    assert np.ptp(V[:, 0]) > np.ptp(V[:, 2])  # width along x, thin in z
    assert (tpl.layer_of >= 0).all()  # every vertex reachable (Template raises otherwise)
    # uv: the base at (0.5, 0), u across in [0, 1] with the rachis at 0.5, v along in [0, 1].
    uv = tpl.uv
    assert uv.shape == (len(V), 2) and uv.min() >= 0 and uv.max() <= 1
    np.testing.assert_array_equal(uv[0], [0.5, 0.0])
    for v in np.unique(uv[1:, 1]):  # along every row, x grows with u
        row = np.flatnonzero(uv[:, 1] == v)
        assert (np.diff(V[row[np.argsort(uv[row, 0])], 0]) > 0).all()
    assert np.corrcoef(uv[1:, 1], V[1:, 1])[0, 1] > 0.9  # v runs base to tip


def test_u_runs_from_the_outer_edge_through_the_rachis_to_the_inner_edge():
    V, _, uv = feather(curvature=0.0, cols=9, rows=6)
    rows = V[1:].reshape(6, 9, 3)
    u = uv[1:].reshape(6, 9, 2)[..., 0]
    assert (np.diff(rows[..., 0], axis=1) > 0).all()  # x increases with u along every row
    np.testing.assert_allclose(rows[:, 4, 0], 0.0, atol=1e-12)  # the rachis column at x = 0
    np.testing.assert_allclose(u[:, 4], 0.5)


def test_the_parameters_shape_the_feather():
    base, _, _ = feather()
    wide, _, _ = feather(width=1.2)
    assert np.isclose(np.ptp(wide[:, 0]), 2 * np.ptp(base[:, 0]), rtol=1e-9)
    long, _, _ = feather(length=2.0)
    assert np.isclose(long[:, 1].max(), 2.0)
    bent, _, uv = feather(curvature=0.2)
    rachis = np.isclose(uv[:, 0], 0.5)
    assert np.isclose(bent[rachis, 0].max(), 0.2)  # the tip of the shaft moved sideways
    arched, _, _ = feather(arch=0.1, cup=0.0, rachis=0.0)
    assert np.isclose(arched[:, 2].min(), -0.1)
    lop, _, uv = feather(asymmetry=0.5, cols=9)
    outer, inner = -lop[uv[:, 0] == 0].min(axis=0)[0], lop[uv[:, 0] == 1].max(axis=0)[0]
    assert np.isclose(inner / outer, 3.0)  # (1 + 0.5) / (1 - 0.5)
    notched, _, uv = feather(notch=0.5, rows=20)
    plain, _, _ = feather(rows=20)
    edge = uv[:, 0] == 1
    ratio = notched[edge, 0] / plain[edge, 0]
    assert ratio.min() < 0.6 and np.isclose(ratio.max(), 1.0, atol=1e-3)
    assert np.allclose(notched[uv[:, 0] == 0], plain[uv[:, 0] == 0])  # the outer vane is untouched
    split, _, uv = feather(split=2, split_depth=0.2, cols=9)
    tip = uv[:, 1] == 1
    y = split[tip, 1]
    assert np.isclose(y.max(), 1.0) and y.min() < 0.85  # a zig-zag tip: points and notches


def test_bad_parameters_are_one_line_errors():
    for params, message in (
        ({"width": 0}, "width = 0 must be > 0"),
        ({"cols": 8}, "cols = 8 must be an odd"),
        ({"asymmetry": 0.95}, "asymmetry"),
        ({"profile": "star"}, "profile"),
    ):
        with pytest.raises(FarmcoatError, match=message):
            feather(**params)
    with pytest.raises(FarmcoatError, match="unknown family 'wing'"):
        family("wing")
    with pytest.raises(FarmcoatError, match="unknown parameter 'colour'"):
        family("contour", colour=1)


@pytest.mark.parametrize("name", VANED)
def test_uv_does_not_change_the_deformation(blob, name):
    V, F, N, T, s = blob
    tpl = fc.Template.builtin(name)
    bare = fc.Template(tpl.vertices, tpl.polygons)
    assert bare.uv is None
    field = fc.VectorField(V, N, T, *PARAMS[0][:5], neighbours=PARAMS[0][5])
    roots = np.arange(0, len(V), 5)
    np.testing.assert_array_equal(fc.deform(field, tpl, roots, s), fc.deform(field, bare, roots, s))
    np.testing.assert_array_equal(fc.rigid(field, tpl, roots, s), fc.rigid(field, bare, roots, s))
    P = fc.deform(field, tpl, roots, s * 2)
    dist = np.linalg.norm(P - V[roots][:, None, :], axis=2)
    assert (dist.max(axis=1) <= s[roots] * 2 * tpl.radius * (1 + 1e-12)).all()


def test_old_builtins_gain_uv_and_keep_their_vertices():
    assert len(fc.Template.builtin("contour").vertices) == 49
    for name in ("contour", "flight"):
        tpl = fc.Template.builtin(name)
        assert tpl.uv.shape == (len(tpl.vertices), 2)
    with pytest.raises(FarmcoatError, match=r"uv must be \(3, 2\)"):
        fc.Template([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], uv=[[0, 0]])


def test_obj_keeps_polygons_and_uv(tmp_path):
    tpl = fc.Template.builtin("primary")
    path = tpl.save(tmp_path / "primary.obj")
    back = fc.Template.load(path)
    np.testing.assert_allclose(back.vertices, tpl.vertices, atol=1e-8)
    np.testing.assert_allclose(back.uv, tpl.uv, atol=1e-8)


def test_template_command_writes_a_family_feather(tmp_path):
    out = tmp_path / "f.obj"
    result = CliRunner().invoke(
        main, ["template", "--family", "contour", "--width", "0.8", "--notch", "0.2", "--split", "2", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    tpl = fc.Template.load(out)
    want, _, uv = family("contour", width=0.8, notch=0.2, split=2)
    np.testing.assert_allclose(tpl.vertices, want, atol=1e-8)
    np.testing.assert_allclose(tpl.uv, uv, atol=1e-8)
    # A built-in by name still works; names and --family do not mix.
    assert CliRunner().invoke(main, ["template", "flight", "--out", str(tmp_path / "g.obj")]).exit_code == 0
    both = CliRunner().invoke(main, ["template", "flight", "--family", "down", "--out", str(out)])
    assert both.exit_code == 2 and "not both" in both.output
    shaped = CliRunner().invoke(main, ["template", "flight", "--width", "2", "--out", str(out)])
    assert shaped.exit_code == 2 and "--width shapes a --family only" in shaped.output
    bad = CliRunner().invoke(main, ["template", "--family", "down", "--cols", "4", "--out", str(out)])
    assert bad.exit_code != 0 and "cols = 4" in bad.output


def test_every_family_is_a_builtin():
    assert set(FAMILY_BUILTINS.values()) == set(FAMILIES)
    assert set(FAMILY_BUILTINS) <= set(BUILTINS)
