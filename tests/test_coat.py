"""Surfaces, placement and coats (farmcoat.coat) on real meshes."""

import numpy as np

import farmcoat as fc
from farmcoat.coat import CoatInputs, Roots, Surface, grow

from .meshes import load


def test_spot_coat_has_one_feather_per_welded_position():
    V, F = load("spot")
    surface = Surface(V, F, "spot.obj")
    spec = CoatInputs(fc.Template.builtin("contour"), [0], [[0, 0, -0.05]])
    grown = grow(surface, spec)
    assert len(grown.roots) == len(np.unique(V, axis=0)) == 2930
    assert len(np.unique(surface.vertices[grown.roots], axis=0)) == len(grown.roots)
    coat = grown.coat()
    assert coat.vertices.shape == (2930 * 49, 3) and np.isfinite(coat.vertices).all()
    np.testing.assert_array_equal(coat.faces[: len(spec.template.faces)], spec.template.faces)
    np.testing.assert_array_equal(coat.faces[-len(spec.template.faces) :], spec.template.faces + 2929 * 49)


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
