"""The orientation field from key vectors (farmcoat.orient)."""

import numpy as np
import pytest
import trimesh

import farmcoat as fc
from farmcoat.errors import FarmcoatError

from .meshes import load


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


@pytest.mark.parametrize(
    "keys, vectors, message",
    [
        ([], np.zeros((0, 3)), "at least one key vector"),
        ([100000], [[1, 0, 0]], "key vertex 100000 is out of range"),
        ([3], [[0, 0, 0]], "is zero"),
    ],
)
def test_bad_keys(blob, keys, vectors, message):
    V, F, *_ = blob
    with pytest.raises(FarmcoatError, match=message):
        fc.orientation_field(V, F, keys, vectors)


def test_key_parallel_to_normal(blob):
    V, F, N, *_ = blob
    with pytest.raises(FarmcoatError, match="parallel to the surface normal"):
        fc.orientation_field(V, F, [7], [N[7] * 0.3])
