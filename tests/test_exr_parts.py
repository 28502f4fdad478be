"""Multi-part EXRs (``render.exr_parts: multipart``): one part per layer, read back with the real
OpenEXR library, read by farmcoat like the single-part file with the same channels, the Cryptomatte
still decodable, and bad or lying multi-part files refused in one line."""

import json
import struct

import numpy as np
import OpenEXR
import pytest

from farmcoat.check import compare_images
from farmcoat.errors import FarmcoatError
from farmcoat.job import job_hash, load_job
from farmcoat.render import cryptomatte as cm
from farmcoat.render.exr import read_exr, read_exr_header, write_exr
from farmcoat.render.preview import read_rgba

from .adversarial.helpers import raises_one_line

H, W = 12, 16
NAMES = ["contour/0", "contour/1", "flight/0"]


def _frame(seed=0):
    """Every layer, a CryptoFeather and a CryptoCoat, and the header a render writes."""
    rng = np.random.default_rng(seed)
    layers = {
        "rgba": rng.random((H, W, 4), dtype=np.float32),
        "depth": rng.random((H, W), dtype=np.float32) * 100,
        "normal": rng.random((H, W, 3), dtype=np.float32) * 2 - 1,
        "position": rng.random((H, W, 3), dtype=np.float32),
        "motion": rng.random((H, W, 2), dtype=np.float32) - 0.5,
        "feather_id": rng.integers(-1, 3, (H, W)).astype(np.float32),
    }
    ids = rng.integers(-1, 3, (H, W, 9))
    feathers, feather_meta = cm.encode(ids, NAMES, "CryptoFeather")
    owner = np.array([0, 0, 1, -1])
    coats, coat_meta = cm.encode(owner[ids], ["contour", "flight"], "CryptoCoat")
    meta = {"job": "coat", "frame": "7", "renderer": "mitsuba", **feather_meta, **coat_meta}
    return layers, {**feathers, **coats}, meta, ids


def _write(path, parts, names="openexr", seed=0):
    layers, extra, meta, ids = _frame(seed)
    write_exr(path, layers, metadata=meta, extra=extra, names=names, parts=parts)
    return meta, ids


def test_one_part_per_layer_read_back_with_openexr(tmp_path):
    path = tmp_path / "multi.exr"
    meta, _ = _write(path, "multipart")
    f = OpenEXR.File(str(path), separate_channels=True)
    parts = {p.name(): p for p in f.parts}
    assert list(parts) == ["rgba", "depth", "N", "P", "motion", "id", "CryptoFeather", "CryptoCoat"]
    channels = {name: sorted(p.channels) for name, p in parts.items()}
    assert channels["rgba"] == ["A", "B", "G", "R"] and channels["depth"] == ["Z"]
    assert channels["N"] == ["N.X", "N.Y", "N.Z"] and channels["P"] == ["P.X", "P.Y", "P.Z"]
    assert channels["motion"] == ["motion.X", "motion.Y"] and channels["id"] == ["id.feather"]
    assert channels["CryptoFeather"] == sorted(f"CryptoFeather0{k}.{c}" for k in range(3) for c in "RGBA")
    assert channels["CryptoCoat"] == sorted(f"CryptoCoat0{k}.{c}" for k in range(3) for c in "RGBA")
    types = {name: {c.pixels.dtype for c in p.channels.values()} for name, p in parts.items()}
    assert types["rgba"] == types["N"] == {np.dtype(np.float16)}  # half colour and normals
    for name in ("depth", "P", "motion", "id", "CryptoFeather", "CryptoCoat"):
        assert types[name] == {np.dtype(np.float32)}, name
    for p in f.parts:
        assert p.header["compression"] == OpenEXR.ZIP_COMPRESSION and p.type() == OpenEXR.scanlineimage
        assert (p.width(), p.height()) == (W, H)
        assert p.header["job"] == "coat" and p.header["frame"] == "7" and p.header["renderer"] == "mitsuba"
    # The Cryptomatte attributes: all in the first part (Nuke reads a file's metadata there), and
    # each layer's in its own part, none in the other parts.
    crypto = {k: v for k, v in meta.items() if k.startswith("cryptomatte/")}
    feather_key = f"cryptomatte/{cm.layer_key('CryptoFeather')}/"

    def crypto_of(part):
        return {k: v for k, v in parts[part].header.items() if k.startswith("cryptomatte/")}

    assert crypto_of("rgba") == crypto
    assert crypto_of("CryptoFeather") == {k: v for k, v in crypto.items() if k.startswith(feather_key)}
    assert crypto_of("CryptoCoat") == {k: v for k, v in crypto.items() if not k.startswith(feather_key)}
    assert crypto_of("depth") == crypto_of("id") == {}


def test_multipart_reads_like_the_single_part_file(tmp_path):
    _write(tmp_path / "single.exr", "single")
    _write(tmp_path / "multi.exr", "multipart")
    single, multi = read_exr(tmp_path / "single.exr"), read_exr(tmp_path / "multi.exr")
    assert set(single) == set(multi) and len(single) == 3 + 1 + 1 + 3 + 3 + 2 + 1 + 24
    for name in single:
        np.testing.assert_array_equal(multi[name], single[name], err_msg=name)
    a, b = read_exr_header(tmp_path / "single.exr"), read_exr_header(tmp_path / "multi.exr")
    assert a["parts"] == [] and b["parts"][:2] == ["rgba", "depth"] and len(b["parts"]) == 8
    assert {k: a[k] for k in ("width", "height", "channels", "compression", "attributes")} == {
        k: b[k] for k in ("width", "height", "channels", "compression", "attributes")
    }
    # previews, contact sheets and report thumbnails read it alike
    np.testing.assert_array_equal(read_rgba(tmp_path / "multi.exr"), read_rgba(tmp_path / "single.exr"))
    # a multi-part frame checked against a single-part golden: identical, every channel compared
    result = compare_images(multi, single)
    assert result.verdict == "pass" and result.max_diff == 0.0, result
    # and nuke names: depth.Z in the depth part
    write_exr(tmp_path / "nuke.exr", {"depth": np.ones((2, 3))}, names="nuke", parts="multipart")
    (part,) = OpenEXR.File(str(tmp_path / "nuke.exr"), separate_channels=True).parts
    assert part.name() == "depth" and list(part.channels) == ["depth.Z"]


def _decode(channels: dict, header: dict, layer: str, name: str) -> np.ndarray:
    """A Cryptomatte mask by the specification: the coverage of every rank whose id is ``name``'s
    hash, with the layer found through the header's ``cryptomatte/<key>/name`` and its manifest."""
    (key,) = [k[: -len("name")] for k, v in header.items() if k.endswith("/name") and v == layer]
    assert header[key + "hash"] == "MurmurHash3_32" and header[key + "conversion"] == "uint32_to_float32"
    want = np.uint32(int(json.loads(header[key + "manifest"])[name], 16))
    mask = np.zeros((H, W), np.float64)
    for level in range(3):
        for id_channel, coverage in (("R", "G"), ("B", "A")):
            ids = channels[f"{layer}{level:02d}.{id_channel}"].view(np.uint32)
            mask += np.where(ids == want, channels[f"{layer}{level:02d}.{coverage}"], 0.0)
    return mask


def test_a_cryptomatte_mask_decodes_from_the_multipart_file(tmp_path):
    cryptomatte_api = pytest.importorskip("cryptomatte_api")
    _write(tmp_path / "single.exr", "single")
    _, ids = _write(tmp_path / "multi.exr", "multipart")
    channels, header = read_exr(tmp_path / "multi.exr"), read_exr_header(tmp_path / "multi.exr")["attributes"]
    # cryptomatte-api (an independent reader) reads only the first part of a file, so it decodes the
    # single-part twin; the multi-part file's masks decode the same, and as the samples say.
    mattes = {m.metadata().name(): m for m in cryptomatte_api.Cryptomatte.load(str(tmp_path / "single.exr"))}
    for k, name in enumerate(NAMES):
        mask = _decode(channels, header, "CryptoFeather", name)
        np.testing.assert_allclose(mask, (ids == k).mean(axis=-1), atol=1e-6)
        np.testing.assert_allclose(mask, mattes["CryptoFeather"].mask(name), atol=1e-6)
    coat = _decode(channels, header, "CryptoCoat", "contour")
    np.testing.assert_allclose(coat, ((ids == 0) | (ids == 1)).mean(axis=-1), atol=1e-6)


def test_write_is_atomic_and_bad_layouts_are_refused(tmp_path):
    path = tmp_path / "f.exr"
    _write(path, "multipart")
    before = path.read_bytes()
    with pytest.raises(FarmcoatError, match=r"f.exr: parts: unknown EXR layout 'layered' \(valid: single, multipart\)"):
        _write(path, "layered")
    with pytest.raises(FarmcoatError, match="channel sizes differ"):
        write_exr(path, {"rgba": np.ones((3, 4, 4)), "depth": np.ones((3, 5))}, parts="multipart")
    with pytest.raises(FarmcoatError, match="channels: R is given twice"):
        write_exr(path, {"rgba": np.ones((3, 4, 4)), "rgb": np.ones((3, 4, 3))}, parts="multipart")
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["f.exr"]


def _two_parts(path, second_shape=(H, W), second="depth.Z"):
    """Two float parts, ``R`` in ``rgba`` and ``second`` in ``depth`` (its own size), as bytes."""
    window = (np.array([0, 0], np.int32), np.array([W - 1, H - 1], np.int32))  # shared, as OpenEXR wants
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "displayWindow": window}
    a = OpenEXR.Part(dict(header), {"R": np.ones((H, W), np.float32)}, "rgba")
    b = OpenEXR.Part(dict(header), {second: np.ones(second_shape, np.float32)}, "depth")
    OpenEXR.File([a, b]).write(str(path))
    return path.read_bytes()


def test_bad_multipart_files_are_one_line(tmp_path, capfd):
    path = tmp_path / "bad.exr"
    _two_parts(path, second_shape=(H, W + 1))
    raises_one_line(lambda: read_exr(path), "bad.exr", "parts[1].header.dataWindow", "differs from part 0")
    _two_parts(path, second="R")
    raises_one_line(lambda: read_exr(path), "bad.exr", "parts[1].channels.R", "also in an earlier part")
    good = _two_parts(path)
    assert set(read_exr(path)) == {"R", "depth.Z"}
    for cut in (0.3, 0.6, 0.95):  # truncated in the headers, the offset tables, the chunks
        path.write_bytes(good[: int(len(good) * cut)])
        raises_one_line(lambda: read_exr(path), "bad.exr")
    # a chunk that names the wrong part, and a part claiming more scanlines than its chunks hold
    data = bytearray(good)
    table = next(t for t in range(8, len(data) - 16) if struct.unpack_from("<Q", data, t)[0] == t + 16)
    (second,) = struct.unpack_from("<Q", data, table + 8)  # both parts fit one chunk each
    struct.pack_into("<i", data, second, 0)  # part 1's chunk says it belongs to part 0
    path.write_bytes(bytes(data))
    raises_one_line(lambda: read_exr(path), "bad.exr", "chunk 0 of 1 of part 1", "it names part 0")
    key = b"dataWindow\0box2i\0"
    data = bytearray(good)
    at = data.rindex(key) + len(key) + 4
    struct.pack_into("<4i", data, at, 0, 0, W - 1, 40 * H)
    path.write_bytes(bytes(data))
    raises_one_line(lambda: read_exr(path), "bad.exr", "parts[1].header")
    out, err = capfd.readouterr()
    assert out == "" and err == "", (out, err)  # OpenEXR's own messages do not leak


JOB = """name: parts
frames: 1
output: out
body: {mesh: octahedron.obj}
coats:
  - name: contour
    template: builtin:contour
    roots: {every: 1}
    field: {n2: 0.5}
    keys:
      - vertex: 0
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.3}]
render:
  width: 24
  height: 18
  spp: 1
  aovs: [depth, feather_id, cryptomatte]
  camera: {origin: [0, 0, 4], target: [0, 0, 0], fov: 40}
"""


def test_job_field_is_hashed_only_when_set_and_bad_values_are_one_line(tmp_path):
    from .test_job import DATA

    (tmp_path / "octahedron.obj").write_bytes((DATA / "octahedron.obj").read_bytes())
    job = tmp_path / "job.yaml"
    job.write_text(JOB)
    plain = load_job(job)
    assert plain.render.exr_parts == "single"
    job.write_text(JOB + "  exr_parts: single\n")
    assert job_hash(load_job(job)) == job_hash(plain)  # the default keeps the hash of older jobs
    job.write_text(JOB + "  exr_parts: multipart\n")
    assert load_job(job).render.exr_parts == "multipart" and job_hash(load_job(job)) != job_hash(plain)
    job.write_text(JOB + "  exr_parts: layered\n")
    line = len(JOB.splitlines()) + 1
    text = raises_one_line(lambda: load_job(job), f"job.yaml:{line}: render.exr_parts", "layered")
    assert "single" in text and "multipart" in text


def test_a_multipart_run_checks_against_a_single_part_golden(tmp_path):
    pytest.importorskip("mitsuba")
    from farmcoat.check import bless, check_dirs
    from farmcoat.runner import execute_frame

    from .test_job import DATA

    outputs = {}
    for parts in ("single", "multipart"):
        d = tmp_path / parts
        d.mkdir()
        (d / "octahedron.obj").write_bytes((DATA / "octahedron.obj").read_bytes())
        (d / "job.yaml").write_text(JOB + f"  exr_parts: {parts}\n")
        outcome = execute_frame(d / "job.yaml", 1, out_dir=d / "out")
        assert outcome.record["status"] == "done", outcome.record["error"]
        outputs[parts] = d / "out" / outcome.record["outputs"]["exr"]
    assert read_exr_header(outputs["multipart"])["parts"] == [
        "rgba",
        "depth",
        "id",
        "CryptoFeather",
        "CryptoCoat",
    ]
    single, multi = read_exr(outputs["single"]), read_exr(outputs["multipart"])
    assert set(single) == set(multi)
    for name in single:
        np.testing.assert_array_equal(multi[name], single[name], err_msg=name)
    bless(tmp_path / "single" / "out", tmp_path / "golden")  # a single-part golden
    report = check_dirs(tmp_path / "multipart" / "out", tmp_path / "golden")
    assert [f.verdict for f in report.frames] == ["pass"], report
