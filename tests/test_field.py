"""The vector field (farmcoat.field) against a plain-loop transcription of FIELD.md and analytic cases."""

import numpy as np
import pytest

import farmcoat as fc
from farmcoat.errors import FarmcoatError

from . import reference as ref
from .meshes import PARAMS, random_points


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
        np.testing.assert_allclose(
            np.linalg.norm(Fv[i]) / np.linalg.norm(Gv[i]), np.linalg.norm(Fr) / np.linalg.norm(Gr), rtol=1e-9
        )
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
    np.testing.assert_allclose(
        Fv / np.linalg.norm(Fv, axis=1, keepdims=True), want / np.linalg.norm(want, axis=1, keepdims=True), atol=1e-9
    )
    # At a root the thickness axis is +N exactly when the field is tangential (n1 = 0).
    fr = fc.VectorField(V, N, T, 0.0, 1.0, 8, 8, 0.01).frames(V)
    np.testing.assert_allclose(fr[:, 2], N, atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n2": 0}, "n2: the cut-over distance must be > 0"),
        ({"k1": -1}, "k1: the decay exponent must be >= 0"),
        ({"k2": -0.5}, "k2: the decay exponent must be >= 0"),
        ({"neighbours": 0}, "neighbours: must be an integer >= 1"),
        ({"n1": float("nan")}, "n1: must be finite"),
    ],
)
def test_bad_field_parameters(blob, kwargs, message):
    V, F, N, T, _ = blob
    params = dict(n1=0.5, n2=1.0, k1=8, k2=8, b=0.01, neighbours=10) | kwargs
    with pytest.raises(FarmcoatError, match=message):
        fc.VectorField(V, N, T, **params)
