import numpy as np
import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.render.exr import read_exr, read_exr_header, write_exr


def _layers(h=6, w=7):
    rng = np.random.default_rng(1)
    return {
        "rgba": rng.random((h, w, 4), dtype=np.float32),
        "depth": rng.random((h, w), dtype=np.float32) * 1000.0 + 0.123456,
        "normal": rng.random((h, w, 3), dtype=np.float32) * 2 - 1,
        "feather_id": rng.integers(0, 5_000_000, (h, w)).astype(np.float32),
    }


def test_round_trip_channel_names_and_values(tmp_path):
    layers = _layers()
    path = tmp_path / "f.exr"
    write_exr(path, layers, half=True, metadata={"job": "coat", "frame": "12"})
    ch = read_exr(path)
    assert set(ch) == {"R", "G", "B", "A", "Z", "N.X", "N.Y", "N.Z", "id.feather"}
    assert all(a.dtype == np.float32 and a.shape == (6, 7) for a in ch.values())
    # half-stored colour is close, depth and ids (always float32) are exact
    np.testing.assert_allclose(ch["G"], layers["rgba"][:, :, 1], atol=1e-3)
    np.testing.assert_allclose(ch["A"], layers["rgba"][:, :, 3], atol=1e-3)
    np.testing.assert_allclose(ch["N.Z"], layers["normal"][:, :, 2], atol=1e-3)
    assert np.array_equal(ch["Z"], layers["depth"])
    assert np.array_equal(ch["id.feather"], layers["feather_id"])


def test_header_types_size_and_metadata(tmp_path):
    path = tmp_path / "f.exr"
    write_exr(path, _layers(4, 9), half=True, metadata={"job": "coat", "frame": "12"})
    hdr = read_exr_header(path)
    assert (hdr["width"], hdr["height"]) == (9, 4)
    assert hdr["channels"]["R"] == "half" and hdr["channels"]["N.X"] == "half"
    assert hdr["channels"]["Z"] == "float" and hdr["channels"]["id.feather"] == "float"
    assert hdr["compression"] == "ZIP_COMPRESSION"
    assert hdr["attributes"] == {"job": "coat", "frame": "12"}


def test_full_float_and_rgb(tmp_path):
    rgb = np.linspace(0, 1, 2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3) + 1e-4
    path = tmp_path / "rgb.exr"
    write_exr(path, {"rgb": rgb}, half=False)
    ch = read_exr(path)
    assert set(ch) == {"R", "G", "B"}
    assert np.array_equal(ch["B"], rgb[:, :, 2])
    assert read_exr_header(path)["channels"]["R"] == "float"


def test_write_is_atomic_on_bad_layer(tmp_path):
    path = tmp_path / "f.exr"
    write_exr(path, {"depth": np.ones((2, 2))})
    with pytest.raises(FarmcoatError):
        write_exr(path, {"depth": np.ones((2, 2)), "rgba": np.ones((3, 3, 4))})
    assert read_exr(path)["Z"].shape == (2, 2)  # old file intact
    assert [p.name for p in tmp_path.iterdir()] == ["f.exr"]  # no temp files left


def test_missing_file(tmp_path):
    with pytest.raises(FarmcoatError, match="no such EXR file"):
        read_exr(tmp_path / "nope.exr")


def test_corrupt_file(tmp_path):
    path = tmp_path / "bad.exr"
    path.write_bytes(b"\x76\x2f\x31\x01" + b"garbage" * 20)
    with pytest.raises(FarmcoatError, match="not a readable EXR"):
        read_exr(path)


def test_unknown_layer(tmp_path):
    with pytest.raises(FarmcoatError, match="unknown layer 'albedo'"):
        write_exr(tmp_path / "f.exr", {"albedo": np.ones((2, 2, 3))})


def test_wrong_shape(tmp_path):
    with pytest.raises(FarmcoatError, match=r"layers.normal: shape \(2, 2\) is not \(H, W, 3\)"):
        write_exr(tmp_path / "f.exr", {"normal": np.ones((2, 2))})


def test_mismatched_sizes(tmp_path):
    with pytest.raises(FarmcoatError, match="channel sizes differ"):
        write_exr(tmp_path / "f.exr", {"depth": np.ones((2, 2)), "feather_id": np.ones((2, 3))})


def test_empty_image(tmp_path):
    with pytest.raises(FarmcoatError, match="image is empty"):
        write_exr(tmp_path / "f.exr", {"depth": np.ones((0, 3))})


def test_no_layers(tmp_path):
    with pytest.raises(FarmcoatError, match="nothing to write"):
        write_exr(tmp_path / "f.exr", {})


def test_reserved_metadata(tmp_path):
    with pytest.raises(FarmcoatError, match="metadata.compression: reserved"):
        write_exr(tmp_path / "f.exr", {"depth": np.ones((2, 2))}, metadata={"compression": "none"})
