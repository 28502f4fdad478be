"""Issue 9 item 6 (keys and meshes): ``near: [1e308, 1e308, 1e308]`` and meshes with coordinates
near 1e300 gave a KD-tree ValueError; they are refused in one line."""

from __future__ import annotations

import numpy as np
import pytest

from farmcoat.animation import load_body
from farmcoat.animation.static import read_mesh
from farmcoat.geometry import check_mesh
from farmcoat.keys import KeyCurve, key_vectors_static, resolve_key_vertices

from .helpers import KEYS, assert_cli_bad, invoke, raises_one_line, sphere, write_obj


def _curve(**place):
    return KeyCurve(**place, frames=[1], directions=[[0, 0, -1.0]], lengths=[0.1], label="keys.yaml:2: keys[0]")


@pytest.mark.parametrize("near", [[1e308, 1e308, 1e308], [1e200, 0, 0], [-1e151, 0, 0]])
def test_near_overflowing_is_refused(near):
    raises_one_line(lambda: _curve(near=near), "keys.yaml:2: keys[0]", "near")


@pytest.mark.parametrize("near", [[np.nan, 0, 0], [np.inf, 0, 0]])
def test_near_not_finite_is_refused(near):
    raises_one_line(lambda: _curve(near=near), "keys[0]", "near")


def test_near_resolves_on_a_mesh_near_1e300_is_refused():
    V, F = sphere()
    curve = _curve(near=[0.0, 0.0, 1.0])
    raises_one_line(lambda: resolve_key_vertices([curve], V * 1e300), "vert")


def test_key_vectors_static_on_huge_mesh():
    V, F = sphere()
    raises_one_line(lambda: key_vectors_static([_curve(near=[0, 0, 1.0])], V * 1e300, F), "vert")


def test_check_mesh_refuses_huge_coordinates():
    V, F = sphere()
    raises_one_line(lambda: check_mesh(V * 1e200, F, "big.obj"), "big.obj", "1e+150")
    check_mesh(V * 1e100, F, "fine.obj")  # large but squared distances stay finite


def test_read_mesh_refuses_huge_coordinates(tmp_path):
    V, F = sphere()
    path = write_obj(tmp_path / "huge.obj", V * 1e300, F)
    raises_one_line(lambda: read_mesh(path), "huge.obj")
    raises_one_line(lambda: load_body(path), "huge.obj")


def test_cli_near_1e308(tmp_path):
    V, F = sphere()
    mesh = write_obj(tmp_path / "s.obj", V, F)
    keys = tmp_path / "keys.yaml"
    keys.write_text(
        "keys:\n  - near: [1e308, 1e308, 1e308]\n    curve: [{frame: 1, direction: [0, 0, -1], length: 0.1}]\n"
    )
    code, out, err = invoke("coat", mesh, "--keys", keys, "--out", tmp_path / "coat.ply")
    assert_cli_bad(code, err, "keys.yaml", "near")
    assert not (tmp_path / "coat.ply").exists()


def test_cli_mesh_near_1e300(tmp_path):
    V, F = sphere()
    mesh = write_obj(tmp_path / "huge.obj", V * 1e300, F)
    keys = tmp_path / "keys.yaml"
    keys.write_text("keys:\n  - near: [0, 0, 1]\n    curve: [{frame: 1, direction: [1, 0, 0], length: 0.1}]\n")
    code, out, err = invoke("coat", mesh, "--keys", keys, "--out", tmp_path / "coat.ply")
    assert_cli_bad(code, err, "huge.obj")
    assert not (tmp_path / "coat.ply").exists()
    (tmp_path / "k2.yaml").write_text(KEYS)
    code, out, err = invoke("coat", mesh, "--keys", tmp_path / "k2.yaml", "--out", tmp_path / "coat.ply")
    assert_cli_bad(code, err, "huge.obj")
