"""The disk cache of parsed meshes (farmcoat.diskcache, used by farmcoat.animation.static)."""

import subprocess
import sys

import numpy as np
import pytest

from farmcoat.animation import static
from farmcoat.errors import FarmcoatError

QUAD = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n"


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("FARMCOAT_CACHE", str(folder))
    return folder


def obj(tmp_path, text=QUAD, name="quad.obj"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_mesh_read_again_comes_from_the_cache(tmp_path, cache, monkeypatch):
    path = obj(tmp_path)
    V, F = static.read_mesh(path)
    assert len(list(cache.glob("*.npz"))) == 1

    def parse(_):
        raise AssertionError("parsed again")

    monkeypatch.setattr(static, "_parse_mesh", parse)
    V2, F2 = static.read_mesh(path)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)
    assert V2.dtype == np.float64 and F2.dtype == np.int64


def test_an_edited_file_is_read_anew(tmp_path, cache):
    path = obj(tmp_path)
    static.read_mesh(path)
    path.write_text(QUAD.replace("v 1 1 0", "v 2 2 0"))
    V, _ = static.read_mesh(path)
    assert V[2].tolist() == [2.0, 2.0, 0.0]
    assert len(list(cache.glob("*.npz"))) == 2


def test_a_corrupt_entry_is_computed_and_written_again(tmp_path, cache):
    path = obj(tmp_path)
    want, _ = static.read_mesh(path)
    (entry,) = cache.glob("*.npz")
    entry.write_bytes(b"not a zip file")
    got, _ = static.read_mesh(path)
    np.testing.assert_array_equal(got, want)
    with np.load(entry) as stored:
        np.testing.assert_array_equal(stored["vertices"], want)


def test_off_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("FARMCOAT_CACHE", "off")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    static.read_mesh(obj(tmp_path))
    assert not (tmp_path / "xdg").exists()


def test_a_cache_that_cannot_be_written_is_passed_over(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("FARMCOAT_CACHE", str(blocker / "cache"))  # a folder inside a file: never made
    V, F = static.read_mesh(obj(tmp_path))
    assert V.shape == (4, 3) and F.shape == (2, 3)


def test_bad_meshes_are_refused_every_time(tmp_path, cache):
    # A mesh that parses but fails the checks: its arrays are kept, the checks run on every read.
    path = obj(tmp_path, "v 0 0 0\nv 1 0 0\nv 1 1 0\n", "no-faces.obj")
    for _ in range(2):
        with pytest.raises(FarmcoatError, match="no-faces.obj: mesh: has no faces"):
            static.read_mesh(path)
    # A file that does not parse leaves nothing behind.
    binary = tmp_path / "bad.obj"
    binary.write_bytes(bytes(range(256)) * 4)
    for _ in range(2):
        with pytest.raises(FarmcoatError, match="bad.obj: mesh: cannot read"):
            static.read_mesh(binary)
    assert len(list(cache.glob("*.npz"))) == 1


def test_a_cached_mesh_loads_without_trimesh_or_scipy_spatial(tmp_path, cache):
    """What a frame's process saves: neither trimesh nor the scipy.spatial it imports is loaded."""
    path = obj(tmp_path)
    static.read_mesh(path)
    code = (
        "import sys; from farmcoat.animation import load_body; load_body(sys.argv[1]); "
        "print('trimesh' in sys.modules, 'scipy.spatial' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
