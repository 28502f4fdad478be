"""``deform: levels``: feathers on their own level sets (farmcoat/levels.py).

Held-in cases with exact counts (no intersecting feather pairs, no vertex inside the body),
determinism (a permuted or culled subset of roots gives the same feathers bit for bit; 1 or 2
threads), the culling bound, and ``deform: field`` unchanged beside it.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import farmcoat as fc
from farmcoat.coat import CoatInputs, Roots, Surface, grow
from farmcoat.feather import Template
from farmcoat.levels import LevelPlan, levels_deform


def _coat(V, F, count=160, scale=0.3, template="contour"):
    surface = Surface(V, F)
    spec = CoatInputs(
        Template.builtin(template),
        np.array([0, 40]),
        np.array([[0, 0, -1.0], [1.0, 0.2, 0.0]]),
        n1=0.3,
        n2=0.05,
        k1=8,
        k2=8,
        b=0.01,
        roots=Roots("count", count),
        scale=scale,
    )
    return surface, spec


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=3)
    return _coat(m.vertices, m.faces)


@pytest.fixture(scope="module")
def bumpy():
    m = trimesh.creation.icosphere(subdivisions=3)
    V = m.vertices * (1 + 0.15 * np.sin(3 * m.vertices[:, :1]) * np.cos(2 * m.vertices[:, 1:2]))
    return _coat(V, m.faces)


def _levels(surface, spec, roots=None, cull=None, plan=None):
    spec = CoatInputs(**{**spec.__dict__, "deform": "levels"})
    return grow(surface, spec, roots=roots, cull=cull, plan=plan)


def _plan(surface, spec):
    g = grow(surface, spec)
    return g, LevelPlan.build(
        surface.vertices,
        surface.faces,
        surface.normals,
        g.tangents,
        g.scales * float(spec.scale),
        g.roots,
        spec.template,
    )


@pytest.mark.parametrize("case", ["sphere", "bumpy"])
def test_no_pairs_and_nothing_inside(case, request):
    from farmcoat.measure import feather_pairs, inside

    surface, spec = request.getfixturevalue(case)
    g = _levels(surface, spec)
    P = g.feathers
    assert P.shape == (len(g.roots), len(spec.template.vertices), 3) and np.isfinite(P).all()
    assert len(feather_pairs(P, spec.template.faces, spec.template.base)) == 0
    outer = np.delete(np.arange(P.shape[1]), spec.template.base)
    assert not inside(surface.vertices, surface.faces, P[:, outer].reshape(-1, 3)).any()
    # the field-line coat on the same roots does intersect: the case is not trivial
    field = grow(surface, spec)
    assert len(feather_pairs(field.feathers, spec.template.faces, spec.template.base)) > 0


def test_thick_template_no_pairs(sphere):
    from farmcoat.measure import feather_pairs

    surface, spec = sphere
    spec = CoatInputs(**{**spec.__dict__, "template": Template.builtin("scale")})
    g = _levels(surface, spec)
    assert len(feather_pairs(g.feathers, spec.template.faces, spec.template.base)) == 0


def test_subset_permutation_and_threads_bit_identical(bumpy):
    import numba

    surface, spec = bumpy
    g, plan = _plan(surface, spec)
    full = levels_deform(g.field, spec.template, g.roots, 1.0, plan, surface.vertices, surface.faces)
    rng = np.random.default_rng(3)
    pick = rng.permutation(len(g.roots))[: len(g.roots) // 3]
    part = levels_deform(g.field, spec.template, g.roots[pick], 1.0, plan, surface.vertices, surface.faces)
    assert np.array_equal(part, full[pick])
    # a plan built from the roots in another order holds the same feathers
    perm = rng.permutation(len(g.roots))
    plan2 = LevelPlan.build(
        surface.vertices,
        surface.faces,
        surface.normals,
        g.tangents,
        g.scales * float(spec.scale),
        g.roots[perm],
        spec.template,
    )
    again = levels_deform(g.field, spec.template, g.roots, 1.0, plan2, surface.vertices, surface.faces)
    assert np.array_equal(again, full)
    before = numba.get_num_threads()
    try:
        outs = []
        for n in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(n)
            outs.append(levels_deform(g.field, spec.template, g.roots, 1.0, plan, surface.vertices, surface.faces))
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(outs[0], outs[1]) and np.array_equal(outs[0], full)


def test_culling_keeps_feathers_and_bound_holds(bumpy):
    surface, spec = bumpy
    g, plan = _plan(surface, spec)
    # a moved pose: the bound must hold there too
    V = surface.vertices * np.array([1.1, 0.95, 1.0]) + 0.02 * np.sin(4 * surface.vertices[:, [1, 2, 0]])
    moved = Surface(V, surface.faces)
    full = _levels(moved, spec, roots=g.roots, plan=plan)
    seen = {}

    def cull(centres, radii):
        seen["radii"] = radii
        return centres[:, 0] > 0.1

    part = _levels(moved, spec, roots=g.roots, cull=cull, plan=plan)
    assert 0 < len(part.ids) < len(g.roots)
    assert np.array_equal(part.feathers, full.feathers[part.ids])
    dist = np.linalg.norm(full.feathers - moved.vertices[g.roots][:, None, :], axis=2).max(axis=1)
    assert (dist <= seen["radii"]).all()


def test_field_mode_unchanged(sphere):
    surface, spec = sphere
    g = grow(surface, spec)
    expected = fc.deform(g.field, spec.template, g.roots, g.scales * float(spec.scale))
    assert np.array_equal(g.feathers, expected)
    rigid = grow(surface, CoatInputs(**{**spec.__dict__, "deform": "rigid"}))
    assert np.array_equal(rigid.feathers, fc.rigid(g.field, spec.template, g.roots, g.scales * float(spec.scale)))


def test_unknown_mode_and_foreign_roots(sphere):
    surface, spec = sphere
    with pytest.raises(fc.FarmcoatError, match="field, rigid or levels"):
        grow(surface, CoatInputs(**{**spec.__dict__, "deform": "bent"}))
    g, plan = _plan(surface, spec)
    other = np.setdiff1d(np.arange(len(surface.vertices)), g.roots)[:1]
    with pytest.raises(fc.FarmcoatError, match="not in the plan"):
        levels_deform(g.field, spec.template, other, 1.0, plan, surface.vertices, surface.faces)


def test_heights_positive_and_levels_separated(bumpy):
    """The construction's invariant: at a shared foot face, conflicting feathers' level values
    differ by at least one slot, and every height is positive."""
    surface, spec = bumpy
    g, plan = _plan(surface, spec)
    assert (plan.height > 0).all()
    F = plan.face
    owner = np.repeat(np.arange(len(F)), F.shape[1])
    faces = F.reshape(-1)
    order = np.lexsort((owner, faces))
    faces, owner = faces[order], owner[order]
    same = faces[1:] == faces[:-1]
    a, b = owner[1:][same], owner[:-1][same]
    differ = a != b
    assert differ.any()
    assert (np.abs(plan.slot[a[differ]] - plan.slot[b[differ]]) >= 1).all()
