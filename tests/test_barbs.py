"""Barb, rachis and strand curves on deformed feathers (farmcoat.barbs)."""

import numpy as np
import pytest

from farmcoat.barbs import BARB_ANGLE, BARB_POINTS, Curves, feather_curves, write_curve_file
from farmcoat.errors import FarmcoatError
from farmcoat.feather import Template

VANED = ["vane_contour", "covert", "primary", "secondary", "rectrix", "down", "contour", "flight"]


def _bent(template: Template, count: int, seed: int = 0) -> np.ndarray:
    """(count, J, 3) feathers: the template bent, twisted and moved, differently for each (not affine)."""
    rng = np.random.default_rng(seed)
    t = template.vertices
    out = []
    for _ in range(count):
        a, b, c = rng.uniform(-1.5, 1.5, 3)
        y = t[:, 1]
        x = t[:, 0] * np.cos(b * y) - t[:, 2] * np.sin(b * y)
        z = t[:, 0] * np.sin(b * y) + t[:, 2] * np.cos(b * y) + a * y**2 + c * t[:, 0] ** 2
        out.append(np.stack([x, y, z], -1) * rng.uniform(0.5, 2) + rng.normal(size=3))
    return np.array(out)


def _sampled(curves: Curves) -> np.ndarray:
    """The sampled points of each curve (a B-spline's mirror points left out)."""
    return curves.points[:, 1:-1] if curves.basis == "bspline" else curves.points


@pytest.mark.parametrize("name", VANED)
def test_every_control_point_lies_on_its_deformed_feather(name):
    template = Template.builtin(name)
    P = _bent(template, 3)
    found = feather_curves(template, P, 1.0, barbs=12)
    for kind, curves in found.items():
        pts = _sampled(curves)
        for m in range(len(P)):
            mine = pts[curves.feather == m].reshape(-1, 3)
            distance = _distance_to_triangles(mine, P[m][template.faces])
            assert distance.max() < 1e-9 * (1 + np.abs(P[m]).max()), (kind, m)


def test_many_feathers_at_once_are_the_feathers_one_by_one():
    template = Template.builtin("covert")
    P = _bent(template, 5, seed=3)
    scales = np.linspace(0.5, 2.0, 5)
    together = feather_curves(template, P, scales, barbs=9)
    for m in range(5):
        alone = feather_curves(template, P[m : m + 1], scales[m], barbs=9)
        for kind in together:
            mine = together[kind].feather == m
            assert np.array_equal(together[kind].points[mine], alone[kind].points)
            assert np.array_equal(together[kind].radii[mine], alone[kind].radii)
            assert np.array_equal(together[kind].segment_uv[mine], alone[kind].segment_uv)


def _boundary(template: Template) -> np.ndarray:
    """(E,2,3) the template's boundary edges (those of one triangle)."""
    e = np.sort(template.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    edges, count = np.unique(e, axis=0, return_counts=True)
    return template.vertices[edges[count == 1]]


def _distance_to_segments(p: np.ndarray, seg: np.ndarray) -> np.ndarray:
    a, b = seg[None, :, 0], seg[None, :, 1]
    t = np.clip(((p[:, None] - a) * (b - a)).sum(-1) / np.maximum(((b - a) ** 2).sum(-1), 1e-30), 0, 1)
    return np.linalg.norm(p[:, None] - (a + t[..., None] * (b - a)), axis=-1).min(axis=1)


def _distance_to_triangles(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(N,) distance of each point to the nearest of the (T,3,3) triangles: to the plane where
    the point projects inside a triangle, else to its edges."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    d = ((p[:, None] - a[None]) * n[None]).sum(-1)  # (N,T)
    q = p[:, None] - d[..., None] * n[None]
    inside = np.ones(d.shape, dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= (np.cross(v - u, q - u[None]) * n[None]).sum(-1) >= -1e-12
    plane = np.where(inside, np.abs(d), np.inf).min(axis=1)
    edges = np.concatenate([np.stack([a, b], 1), np.stack([b, c], 1), np.stack([c, a], 1)])
    return np.minimum(plane, _distance_to_segments(p, edges))


@pytest.mark.parametrize("name", ["vane_contour", "primary", "down"])
def test_barbs_run_from_the_rachis_to_the_outline_at_the_barb_angle(name):
    template = Template.builtin(name)
    barbs = feather_curves(template, template.vertices[None], 1.0, barbs=16)["barbs"]
    assert len(barbs) == 32  # every barb of both vanes lies on this template
    pts = _sampled(barbs)
    assert np.allclose(barbs.segment_uv[:, 0, 0], 0.5, atol=0.5 / (BARB_POINTS - 1))  # from the rachis
    assert _distance_to_segments(pts[:, -1], _boundary(template)).max() < 1e-6  # to the outline
    u = barbs.segment_uv[..., 0]
    assert (u[:16] < 0.5).all() and (u[16:] > 0.5).all()  # the outer vane (u < 0.5) first, then the inner
    # In the flat template, mid-vane barbs leave the rachis at the barb angle (the template's width
    # changes from row to row, so uv is not quite proportional to x and y: within a few degrees).
    d = pts[4:12, 1] - pts[4:12, 0]
    angle = np.degrees(np.arctan2(np.abs(d[:, 0]), d[:, 1]))
    assert np.abs(angle - BARB_ANGLE).max() < 12


def test_widths_taper_and_follow_each_feathers_scale():
    template = Template.builtin("vane_contour")
    P = np.stack([template.vertices, 2 * template.vertices])
    found = feather_curves(template, P, [1.0, 2.0], barbs=10)
    for curves in found.values():
        r = curves.radii[:, 1:-1]
        assert (np.diff(r, axis=1) < 0).all() and (r > 0).all()
        assert np.allclose(curves.radii[curves.feather == 1], 2 * curves.radii[curves.feather == 0])
        # a scaled feather's curves are the curves scaled
        assert np.allclose(curves.points[curves.feather == 1], 2 * curves.points[curves.feather == 0])
    thick = found["rachis"].radii[found["rachis"].feather == 0, 1]
    assert thick.min() > found["barbs"].radii[found["barbs"].feather == 0, 1].max()  # the rachis is thicker
    # fewer barbs are wider: the same coverage of a wider spacing
    few = feather_curves(template, P[:1], 1.0, barbs=5)["barbs"]
    assert few.radii[0, 1] == pytest.approx(2 * found["barbs"].radii[0, 1])


def test_a_bspline_starts_and_ends_on_its_sampled_points():
    template = Template.builtin("primary")
    P = _bent(template, 2, seed=5)
    b = feather_curves(template, P, 1.0, barbs=6, basis="bspline")["barbs"]
    lin = feather_curves(template, P, 1.0, barbs=6, basis="linear")["barbs"]
    # uniform cubic B-spline at its start: (P0 + 4 P1 + P2) / 6, and at its end likewise
    start = (b.points[:, 0] + 4 * b.points[:, 1] + b.points[:, 2]) / 6
    end = (b.points[:, -3] + 4 * b.points[:, -2] + b.points[:, -1]) / 6
    assert np.allclose(start, lin.points[:, 0]) and np.allclose(end, lin.points[:, -1])
    assert b.points.shape[1] == BARB_POINTS + 2 and lin.points.shape[1] == BARB_POINTS
    assert b.segments == lin.segments == BARB_POINTS - 1


@pytest.mark.parametrize("name", ["quill", "clump"])
def test_templates_without_uv_are_one_strand_along_the_centre_line(name):
    template = Template.builtin(name)
    P = _bent(template, 4, seed=2)
    found = feather_curves(template, P, 1.0, basis="linear")
    assert list(found) == ["strands"]
    s = found["strands"]
    assert len(s) == 4 and np.array_equal(s.feather, np.arange(4))
    assert np.allclose(s.points[:, 0], P[:, template.base])  # from the root
    tip = np.flatnonzero(template.layer_of == template.layer_of.max())
    assert np.allclose(s.points[:, -1], P[:, tip].mean(axis=1))  # to the tip
    # each point is the centroid of one layer (vertices as many edges from the base)
    layer = template.layer_of == 3
    assert np.allclose(s.points[:, 3], P[:, layer].mean(axis=1))
    ring = template.vertices[layer]
    assert np.allclose(s.radii[:, 3], np.linalg.norm(ring - ring.mean(axis=0), axis=1).mean())
    assert s.radii[0, 0] == 0 and (s.radii >= 0).all()  # the base is one vertex


def test_the_curve_file_is_mitsubas_format(tmp_path):
    template = Template.builtin("down")
    curves = feather_curves(template, _bent(template, 2), 1.0, barbs=3)["barbs"]
    path = write_curve_file(tmp_path / "barbs.txt", curves, chunk=4)  # several chunks
    text = path.read_text()
    blocks = [b for b in text.split("\n\n") if b.strip()]
    assert len(blocks) == len(curves) and text.endswith("\n\n")
    values = np.array([[float(x) for x in line.split()] for line in blocks[5].splitlines()])
    expect = np.concatenate([curves.points[5], curves.radii[5, :, None]], axis=1).astype(np.float32)
    assert values.shape == (curves.points.shape[1], 4) and np.array_equal(values.astype(np.float32), expect)
    assert [p.name for p in tmp_path.iterdir()] == ["barbs.txt"]  # no temporary left


def test_bad_input_is_one_line(tmp_path):
    template = Template.builtin("vane_contour")
    P = template.vertices[None]
    with pytest.raises(FarmcoatError, match=r"barbs: feathers must be \(M, 64, 3\)"):
        feather_curves(template, P[:, :10], 1.0)
    with pytest.raises(FarmcoatError, match="scales must be"):
        feather_curves(template, P, [1.0, 2.0])
    with pytest.raises(FarmcoatError, match="unknown curve basis 'cubic'"):
        feather_curves(template, P, 1.0, basis="cubic")
    with pytest.raises(FarmcoatError, match="0 barbs per vane"):
        feather_curves(template, P, 1.0, barbs=0)
    with pytest.raises(FarmcoatError, match="coverage 0"):
        feather_curves(template, P, 1.0, coverage=0)
    empty = feather_curves(template, P[:0], 1.0)["barbs"]
    with pytest.raises(FarmcoatError, match="no curves to write"):
        write_curve_file(tmp_path / "x.txt", empty)
    bad = feather_curves(template, P, 1.0)["barbs"]
    bad.points[0, 0, 0] = np.nan
    with pytest.raises(FarmcoatError, match="NaN or infinite"):
        write_curve_file(tmp_path / "x.txt", bad)
    assert not list(tmp_path.iterdir())
    # uv that leave u = 0.5 (where the rachis runs) off the template
    squeezed = Template(template.vertices, template.polygons, uv=template.uv * [0.8, 1.0], name="squeezed")
    with pytest.raises(FarmcoatError, match=r"squeezed: the rachis \(u = 0.5\) leaves the template's uv at v = 0"):
        feather_curves(squeezed, P, 1.0)
