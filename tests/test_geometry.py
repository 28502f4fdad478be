"""Normals, welding and mesh checks (farmcoat.geometry) against FIELD.md and real meshes."""

import numpy as np
import pytest

import farmcoat as fc
from farmcoat.coat import CoatInputs, Surface, grow
from farmcoat.errors import FarmcoatError

from . import reference as ref
from .meshes import load


def test_normals_match_reference_on_spot_with_seams():
    V, F = load("spot")
    np.testing.assert_allclose(fc.vertex_normals(V, F), ref.normals(V, F), rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda V, F: (np.where(np.arange(len(V))[:, None] == 4, np.nan, V), F), "NaN or infinite"),
        (lambda V, F: (V, F[:0]), "no faces"),
        (lambda V, F: (V, np.concatenate([F, [[0, 0, 1]]])), "degenerate faces"),
        (lambda V, F: (np.concatenate([V, V[:1]]), np.concatenate([F, [[0, 1, len(V)]]])), "degenerate faces"),
        (
            lambda V, F: (np.concatenate([V, [[9, 9, 9]]]), np.concatenate([F, [[F[0, 0], F[0, 1], len(V)]]])),
            "non-manifold edges",
        ),
    ],
)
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
    grown = grow(surface, CoatInputs(fc.Template.builtin("scale"), [0], [[0, 0, 1.0]]))
    assert grown.feathers.shape == (len(V), 71, 3) and np.isfinite(grown.feathers).all()
