"""Cryptomatte to Psyop's specification, checked against an independent decoder (cryptomatte-api)."""

import json

import mmh3
import numpy as np
import OpenEXR
import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.render import cryptomatte as cm
from farmcoat.render.exr import read_exr, read_exr_header, write_exr

cryptomatte_api = pytest.importorskip("cryptomatte_api")


def test_ids_follow_the_specification():
    # The specification's reference: hash of "bunny" is 327490166 and its float keeps those bits.
    assert cm.name_hash("bunny") == mmh3.hash("bunny", signed=False) == 327490166
    assert cm.hash_to_float([327490166]).view(np.uint32)[0] == 327490166
    # Exponents 0 and 255 would give denormals or NaN: the lowest exponent bit is flipped.
    for bits in (0x00000001, 0x7F800001, 0xFF800000, 0x80000000):
        f = cm.hash_to_float([bits])[0]
        assert np.isfinite(f) and f != 0 and abs(f) >= np.finfo(np.float32).tiny
        assert int(cm.hash_to_float([bits]).view(np.uint32)[0]) == bits ^ (1 << 23)
    assert cm.layer_key("CryptoFeather") == f"{mmh3.hash('CryptoFeather', signed=False):08x}"[:7]


def scene(S=4, H=6, W=8, seed=3):
    """Per-sample object indices: three objects with soft, overlapping edges, and background."""
    rng = np.random.default_rng(seed)
    x = (np.arange(W)[None, :, None] + rng.random((H, W, S))) / W
    y = (np.arange(H)[:, None, None] + rng.random((H, W, S))) / H
    ids = np.full((H, W, S), -1)
    ids[x < 0.6] = 0
    ids[(x > 0.4) & (y < 0.5)] = 1
    ids[(x > 0.8) & (y > 0.3)] = 2
    return ids


def test_coverage_is_real_and_sums_to_one_where_covered():
    ids = scene()
    names = ["contour/0", "contour/1", "flight/0"]
    channels, meta = cm.encode(ids, names, "CryptoFeather")
    assert sorted(channels) == [f"CryptoFeather0{k}.{c}" for k in range(3) for c in "ABGR"]
    coverage = sum(channels[f"CryptoFeather0{k}.{c}"] for k in range(3) for c in "GA")
    hit = (ids >= 0).mean(axis=-1)
    np.testing.assert_allclose(coverage, hit, atol=1e-6)  # 1 where every sample hit something
    assert ((coverage > 0) & (coverage < 1)).any()  # soft edges
    # Rank 0 is the object covering most of each pixel.
    r0 = channels["CryptoFeather00.R"].view(np.uint32)
    for i, j in [(0, 0), (5, 7), (2, 5)]:
        counts = np.bincount(ids[i, j][ids[i, j] >= 0], minlength=3)
        if counts.any():
            assert r0[i, j] == cm.hash_to_float([cm.name_hash(names[int(np.argmax(counts))])]).view(np.uint32)[0]
    assert json.loads(meta[f"cryptomatte/{cm.layer_key('CryptoFeather')}/manifest"]) == cm.manifest(names)


def test_an_independent_decoder_extracts_each_feathers_mask(tmp_path):
    ids = scene(S=9, H=12, W=16)
    names = ["contour/0", "contour/1", "flight/0"]
    channels, meta = cm.encode(ids, names, "CryptoFeather")
    path = tmp_path / "frame.exr"
    rgba = np.zeros((12, 16, 4), np.float32)
    write_exr(path, {"rgba": rgba}, metadata=meta, extra=channels)
    header = read_exr_header(path)["attributes"]
    assert header[f"cryptomatte/{cm.layer_key('CryptoFeather')}/hash"] == "MurmurHash3_32"
    assert read_exr(path)["CryptoFeather00.R"].dtype == np.float32
    (matte,) = cryptomatte_api.Cryptomatte.load(str(path))
    assert matte.num_levels() == 6
    for k, name in enumerate(names):
        expected = (ids == k).mean(axis=-1)
        np.testing.assert_allclose(matte.mask(name), expected, atol=1e-6)


def test_more_objects_in_a_pixel_than_ranks_keeps_the_largest():
    ids = np.array([[[0, 0, 0, 1, 1, 2, 3, 4, 5, 6, 7, 8]]])
    channels, _ = cm.encode(ids, [f"f/{i}" for i in range(9)], "CryptoFeather", ranks=2)
    assert channels["CryptoFeather00.G"][0, 0] == pytest.approx(3 / 12)
    assert channels["CryptoFeather00.A"][0, 0] == pytest.approx(2 / 12)


@pytest.mark.parametrize(
    "samples, message",
    [
        (np.zeros((2, 2)), "expected \\(H, W, S\\)"),
        (np.full((1, 1, 2), 5), "object indices must lie in -1..0"),
    ],
)
def test_bad_samples_are_one_line(samples, message):
    with pytest.raises(FarmcoatError, match=message):
        cm.encode(samples, ["only"], "CryptoCoat")


# -- names whose hash is no float: the manifest carries the converted ID ------------------------------------
def _spec_id(name):
    """The specification's ID of ``name`` as float32 bits, written from its definition (mmh3 seed 0,
    then ``uint32_to_float32``: exponent 0 or 255 flips the lowest exponent bit)."""
    bits = mmh3.hash(name.encode("utf-8"), 0, signed=False)
    if (bits >> 23) & 255 in (0, 255):
        bits ^= 1 << 23
    return bits


def _named_with_exponent(prefix, exponent):
    """The first of ``PREFIX0``, ``PREFIX1``, ... whose raw hash has float exponent ``exponent``."""
    return next(
        f"{prefix}{i}" for i in range(5000) if (mmh3.hash(f"{prefix}{i}", 0, signed=False) >> 23) & 255 == exponent
    )


#: feather and coat names whose raw hash would be a denormal (exponent 0) or a NaN (exponent 255)
AWKWARD_FEATHERS = [_named_with_exponent("contour/", 0), _named_with_exponent("flight/", 255)]
AWKWARD_COATS = [_named_with_exponent("coat", 0), _named_with_exponent("coat", 255)]


def _spec_decode(path):
    """Every Cryptomatte layer of the EXR ``path``, read with OpenEXR and decoded by the specification:
    ``{layer: (manifest as {float32 bits: name}, the bits of every ID in its rank channels)}``."""
    f = OpenEXR.File(str(path), separate_channels=True)  # its header and channels go with it when closed
    header, channels = f.header(), f.channels()
    layers = {}
    for key, layer in header.items():
        if not (key.startswith("cryptomatte/") and key.endswith("/name")):
            continue
        prefix = key[: -len("name")]
        assert header[prefix + "hash"] == "MurmurHash3_32" and header[prefix + "conversion"] == "uint32_to_float32"
        by_bits = {int(hex_id, 16): name for name, hex_id in json.loads(header[prefix + "manifest"]).items()}
        present = set()
        for channel, values in channels.items():
            rank_level, _, component = channel.rpartition(".")
            if rank_level[: len(layer)] == layer and rank_level[len(layer) :].isdigit() and component in "RB":
                pixels = np.asarray(values.pixels)
                assert pixels.dtype == np.float32
                ids = pixels.view(np.uint32)
                present |= set(ids[pixels != 0].tolist())  # 0.0: an empty rank
        layers[layer] = (by_bits, present)
    return layers


def test_the_manifest_carries_the_ids_the_pixels_carry_for_every_exponent(tmp_path):
    # Raw hashes 0x00...... / 0x7f8..... are no IDs: a picker that follows the specification looks the
    # pixel's float bits up in the manifest, so the manifest must hold the converted bits.
    names = [*AWKWARD_FEATHERS, "contour/0"]
    assert [(mmh3.hash(n, signed=False) >> 23) & 255 for n in names[:2]] == [0, 255]
    ids = scene(S=9, H=12, W=16)
    channels, meta = cm.encode(ids, names, "CryptoFeather")
    path = tmp_path / "frame.exr"
    write_exr(path, {"rgba": np.zeros((12, 16, 4), np.float32)}, metadata=meta, extra=channels)
    ((layer, (by_bits, present)),) = _spec_decode(path).items()
    assert layer == "CryptoFeather"
    assert by_bits == {_spec_id(n): n for n in names}
    assert present == set(by_bits)  # every ID in the pixels names an object, and every object is there
    # each object's manifest digits are the bits of rank 0's ID where it covers most of the pixel
    r0 = read_exr(path)["CryptoFeather00.R"].view(np.uint32)
    counts = (ids == np.arange(len(names))[:, None, None, None]).sum(axis=-1)
    most = np.where(counts.max(axis=0) > 0, np.argmax(counts, axis=0), -1)
    written = json.loads(meta[f"cryptomatte/{cm.layer_key(layer)}/manifest"])
    for k, name in enumerate(names):
        assert set(r0[most == k].tolist()) == {int(written[name], 16)}
    np.testing.assert_array_equal(cm.name_ids(names).view(np.uint32), [_spec_id(n) for n in names])


# -- rendered by Mitsuba ------------------------------------------------------------------------------------
def _two_feathers(path, feathers, coats):
    """Render two 'feathers' (spheres), one per coat, with Cryptomatte to ``path``; its layers."""
    import trimesh

    from farmcoat.camera import Camera
    from farmcoat.render.renderers import Mitsuba, render_to_exr
    from farmcoat.render.scene import Light, Material, MeshItem, Scene

    def ball(name, x, fid):
        s = trimesh.creation.icosphere(subdivisions=3, radius=0.8)
        return MeshItem(
            name,
            s.vertices + [x, 0, 0],
            s.faces,
            Material("diffuse", (0.5, 0.5, 0.5)),
            feather_id=np.full(len(s.faces), fid),
        )

    scene = Scene(
        [ball(coats[0], -0.9, 0), ball(coats[1], 0.9, 1)],
        Camera(np.array([0.0, 0.0, 5.0]), np.array([0.0, 0.0, 0.0]), fov=45.0),
        lights=[Light("constant")],
        width=48,
        height=32,
        spp=4,
        aovs=("feather_id", "cryptomatte"),
        feather_names=tuple(feathers),
        feather_coats=tuple(coats),
    )
    return render_to_exr(Mitsuba(), scene, path, half=False)


def test_a_rendered_frame_decodes_by_the_specification_for_names_of_every_exponent(tmp_path):
    path = tmp_path / "frame.exr"
    layers = _two_feathers(path, AWKWARD_FEATHERS, AWKWARD_COATS)
    decoded = _spec_decode(path)
    assert set(decoded) == {"CryptoFeather", "CryptoCoat"}
    for layer, names in (("CryptoFeather", AWKWARD_FEATHERS), ("CryptoCoat", AWKWARD_COATS)):
        by_bits, present = decoded[layer]
        assert present and present <= set(by_bits), f"{layer}: ids in the pixels that no manifest name has"
        assert sorted(by_bits.values()) == sorted(names) and set(by_bits) == {_spec_id(n) for n in names}
    # and the independent decoder finds each feather where the feather-id pass has it
    mattes = {m.metadata().name(): m for m in cryptomatte_api.Cryptomatte.load(str(path))}
    for fid, feather in enumerate(AWKWARD_FEATHERS):
        assert np.median(mattes["CryptoFeather"].mask(feather)[layers["feather_id"] == fid]) == 1.0


def test_a_rendered_frames_mattes_match_its_feather_id_pass(tmp_path):
    """Two 'feathers' (spheres) of two coats: each feather's matte, as an independent decoder reads
    it, is 1 inside the feather-id pass's pixels of that feather, soft on its edge, 0 elsewhere."""

    path = tmp_path / "frame.exr"
    ids = _two_feathers(path, ("contour/0", "flight/0"), ("contour", "flight"))["feather_id"]
    mattes = {m.metadata().name(): m for m in cryptomatte_api.Cryptomatte.load(str(path))}
    assert set(mattes) == {"CryptoFeather", "CryptoCoat"}
    for fid, (feather, coat) in enumerate([("contour/0", "contour"), ("flight/0", "flight")]):
        mask = mattes["CryptoFeather"].mask(feather)
        inner = ids == fid
        assert np.median(mask[inner]) == 1.0 and mask[0, 0] == 0.0
        assert (mask[ids == -1] == 1.0).mean() < 0.02  # the id pass's one sample can fall in a sliver
        assert ((mask > 0) & (mask < 1)).any()  # soft edges from the sub-samples
        np.testing.assert_allclose(mattes["CryptoCoat"].mask(coat), mask, atol=1e-6)
        # Where the feather-id pass names a feather, its matte covers the pixel at least half.
        assert (mask[inner] >= 0.5).mean() > 0.95
    total = mattes["CryptoFeather"].mask("contour/0") + mattes["CryptoFeather"].mask("flight/0")
    assert total.max() <= 1.0 + 1e-6


def test_a_job_asks_for_cryptomatte_and_its_frames_carry_stable_names(tmp_path):
    from farmcoat.local import run_job
    from farmcoat.rundir import RunDir

    from .test_cli import GOOD_JOB

    job = tmp_path / "job.yaml"
    job.write_text(GOOD_JOB.replace("  spp: 1\n", "  spp: 1\n  aovs: [feather_id, cryptomatte]\n"))
    assert not run_job(job, frames=[1, 2]).failed
    names = []
    for frame in (1, 2):
        path = RunDir(tmp_path / "out").frame_paths("shot", frame)["exr"]
        header = read_exr_header(path)["attributes"]
        key = f"cryptomatte/{cm.layer_key('CryptoFeather')}"
        manifest = json.loads(header[f"{key}/manifest"])
        assert all(name.startswith("contour/") for name in manifest) and manifest
        names.append(set(manifest))
        (coat,) = [m for m in cryptomatte_api.Cryptomatte.load(str(path)) if m.metadata().name() == "CryptoCoat"]
        ids = read_exr(path)["id.feather"]
        under = coat.mask("contour")[ids >= 0]  # the coat's matte where the id pass hit a feather
        assert under.mean() > 0.5 > coat.mask("contour")[ids < 0].mean()
    assert names[0] & names[1]  # the same feathers keep their names from frame to frame
