"""What a compositor would otherwise fix by hand in a frame's EXR (issue 23), read back with the real
OpenEXR library and with OpenImageIO: the colour space (``chromaticities``, ``colorInteropID``,
``oiio:ColorSpace``; ACEScg converted with the published matrix), ``framesPerSecond`` and
``timeCode``, the beauty's compression with lossless data parts, and the feather id under a layer."""

from fractions import Fraction

import numpy as np
import OpenEXR
import pytest

from farmcoat.render import cryptomatte as cm
from farmcoat.render.exr import AP1, COMPRESSIONS, REC709, read_exr, rgb_matrix, write_exr
from farmcoat.render.preview import read_rgba

from .adversarial.helpers import raises_one_line

H, W = 40, 48  # several chunks for every compression (DWAB packs 256 scanlines, so one)
# Linear Rec.709 (sRGB) -> ACEScg as OpenColorIO's ACES configs apply it (Bradford; the matrix of its
# generated shaders), the reference for rgb_matrix.
OCIO_REC709_TO_AP1 = np.array(
    [
        [0.61309740240118782, 0.3395231461841059, 0.047379451414706591],
        [0.070193722469581873, 0.91635387905734356, 0.013452398473074128],
        [0.020615592882226925, 0.10956977293813538, 0.86981463417963734],
    ]
)


def _frame(seed=0):
    rng = np.random.default_rng(seed)
    rgba = rng.random((H, W, 4), dtype=np.float32)
    rgba[..., :3] *= rgba[..., 3:]  # premultiplied
    layers = {
        "rgba": rgba,
        "depth": rng.random((H, W), dtype=np.float32) * 100,
        "normal": rng.random((H, W, 3), dtype=np.float32) * 2 - 1,
        "motion": rng.random((H, W, 2), dtype=np.float32) - 0.5,
        "feather_id": rng.integers(-1, 5_000_000, (H, W)).astype(np.float32),
    }
    ids = rng.integers(-1, 3, (H, W, 9))
    extra, meta = cm.encode(ids, ["contour/0", "contour/1", "flight/0"], "CryptoFeather")
    return layers, extra, {"job": "coat", **meta}


def _write(path, **settings):
    layers, extra, meta = _frame()
    write_exr(path, layers, metadata=meta, extra=extra, **settings)
    return layers, extra


def _attribute_types(path) -> list[str]:
    """The ``name\\0type\\0`` pairs of every header in the file, as ``name:type``."""
    data = path.read_bytes()
    found = []
    for name in (b"chromaticities", b"framesPerSecond", b"timeCode", b"colorInteropID"):
        at = data.find(name + b"\0")
        while at >= 0:
            kind = data[at + len(name) + 1 : data.index(b"\0", at + len(name) + 1)]
            found.append(f"{name.decode()}:{kind.decode()}")
            at = data.find(name + b"\0", at + 1)
    return found


def _oiio_parts(path) -> list[dict]:
    """OpenImageIO's view of every part: channel names, compression and attributes with their types
    (the test is skipped here without OpenImageIO, after its OpenEXR checks)."""
    oiio = pytest.importorskip("OpenImageIO")
    image = oiio.ImageInput.open(str(path))
    assert image is not None, oiio.geterror()
    parts = []
    try:
        while True:
            spec = image.spec()
            attributes = {a.name: (str(a.type), a.value) for a in spec.extra_attribs}
            attributes["timecode text"] = spec.get_string_attribute("smpte:TimeCode")
            parts.append({"channels": list(spec.channelnames), "attributes": attributes})
            if not image.seek_subimage(len(parts), 0):
                break
    finally:
        image.close()
    return parts


def _warnings(header, first=None) -> int:
    return int(OpenEXR.checkColorMetadata(header) if first is None else OpenEXR.checkColorMetadata(header, first))


def test_a_single_part_frame_says_it_is_linear_rec709(tmp_path):
    path = tmp_path / "f.exr"
    _write(path)
    (part,) = OpenEXR.File(str(path), header_only=True).parts
    header = part.header
    np.testing.assert_allclose(header["chromaticities"], np.ravel(REC709), atol=1e-7)
    assert header["colorInteropID"] == header["oiio:ColorSpace"] == "lin_rec709_scene"
    assert OpenEXR.chromaticitiesToColorInteropID(header["chromaticities"]) == "lin_rec709_scene"
    assert _warnings(header) == 0  # OpenEXR finds the colour metadata consistent
    assert "chromaticities:chromaticities" in _attribute_types(path)  # OpenEXR's Chromaticities type
    (seen,) = _oiio_parts(path)
    assert seen["attributes"]["chromaticities"][0] == "float[8]"
    np.testing.assert_allclose(seen["attributes"]["chromaticities"][1], np.ravel(REC709), atol=1e-7)
    assert seen["attributes"]["oiio:ColorSpace"] == ("string", "lin_rec709_scene")


def test_a_multipart_frames_data_parts_are_data(tmp_path):
    path = tmp_path / "f.exr"
    _write(path, parts="multipart")
    parts = OpenEXR.File(str(path), header_only=True).parts
    assert [p.name() for p in parts] == ["rgba", "depth", "N", "motion", "id", "CryptoFeather"]
    first = parts[0].header
    assert first["colorInteropID"] == "lin_rec709_scene" and "chromaticities" in first
    for part in parts[1:]:
        assert part.header["colorInteropID"] == part.header["oiio:ColorSpace"] == "data", part.name()
        assert "chromaticities" not in part.header, part.name()
        assert _warnings(part.header, first) == 0, part.name()
    assert _attribute_types(path).count("chromaticities:chromaticities") == 1
    assert [p["attributes"]["oiio:ColorSpace"][1] for p in _oiio_parts(path)] == ["lin_rec709_scene"] + ["data"] * 5


def test_rgb_matrix_is_the_published_rec709_to_acescg():
    np.testing.assert_allclose(rgb_matrix(REC709, AP1), OCIO_REC709_TO_AP1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rgb_matrix(REC709, AP1) @ np.ones(3), np.ones(3), atol=1e-12)  # white stays white
    np.testing.assert_allclose(rgb_matrix(AP1, REC709), np.linalg.inv(OCIO_REC709_TO_AP1), atol=1e-12)


@pytest.mark.parametrize("parts", ["single", "multipart"])
def test_acescg_converts_the_beauty_and_says_so(tmp_path, parts):
    path = tmp_path / "f.exr"
    layers, extra = _write(path, parts=parts, colorspace="acescg", half=False)
    channels = read_exr(path)
    rgba = layers["rgba"].astype(np.float64)
    want = rgba[..., :3] @ OCIO_REC709_TO_AP1.T
    got = np.stack([channels[c] for c in "RGB"], axis=-1)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    assert np.array_equal(channels["A"], layers["rgba"][..., 3])  # alpha untouched
    # only the beauty: depth, ids and Cryptomatte are as given
    assert np.array_equal(channels["Z"], layers["depth"])
    assert np.array_equal(channels["id.feather"], layers["feather_id"])
    assert all(np.array_equal(channels[n], a) for n, a in extra.items())
    header = OpenEXR.File(str(path), header_only=True).parts[0].header
    assert header["colorInteropID"] == "lin_ap1_scene" and _warnings(header) == 0
    assert OpenEXR.chromaticitiesToColorInteropID(header["chromaticities"]) == "lin_ap1_scene"
    np.testing.assert_allclose(header["chromaticities"], np.ravel(AP1), atol=1e-7)
    assert _oiio_parts(path)[0]["attributes"]["oiio:ColorSpace"] == ("string", "lin_ap1_scene")
    # previews (read_rgba: PNGs, contact sheets, report thumbnails) show it as the Rec.709 render it was
    np.testing.assert_allclose(read_rgba(path), layers["rgba"], atol=1e-6)


@pytest.mark.parametrize(
    "fps, frame, rate, code",
    [
        (24, 1001, Fraction(24), (0, 0, 41, 17)),
        (25, 90_000, Fraction(25), (1, 0, 0, 0)),
        (30, 1, Fraction(30), (0, 0, 0, 1)),
        (23.976, 1001, Fraction(24000, 1001), (0, 0, 41, 17)),  # counted at 24 frames a second
        (24000 / 1001, 1001, Fraction(24000, 1001), (0, 0, 41, 17)),
        (29.97, 1800, Fraction(30000, 1001), (0, 1, 0, 0)),  # non-drop-frame
        (24, -1, Fraction(24), (23, 59, 59, 23)),  # the day before
        (24, 24 * 86400 + 5, Fraction(24), (0, 0, 0, 5)),  # wraps at 24 hours
        (12.5, 10, Fraction(25, 2), None),  # no SMPTE time code at fractional rates but NTSC ones
        (60, 10, Fraction(60), None),  # nor above 30 (the frame field holds 0-29)
        (59.94, 10, Fraction(60000, 1001), None),
    ],
)
def test_frames_per_second_and_time_code(tmp_path, fps, frame, rate, code):
    path = tmp_path / "f.exr"
    _write(path, parts="multipart", fps=fps, frame=frame)
    parts = OpenEXR.File(str(path), header_only=True).parts
    for part in parts:  # every part, the same (timeCode is a shared attribute of multi-part files)
        assert part.header["framesPerSecond"] == rate
        if code is None:
            assert "timeCode" not in part.header
        else:
            tc = part.header["timeCode"]
            assert isinstance(tc, OpenEXR.TimeCode)
            assert (tc.hours, tc.minutes, tc.seconds, tc.frame) == code and not tc.dropFrame
    types = _attribute_types(path)
    assert types.count("framesPerSecond:rational") == len(parts)
    assert types.count("timeCode:timecode") == (0 if code is None else len(parts))
    for seen in _oiio_parts(path):
        assert seen["attributes"]["framesPerSecond"] == ("rational", (rate.numerator, rate.denominator))
        assert seen["attributes"]["timecode text"] == ("" if code is None else ":".join(f"{n:02d}" for n in code))


def test_no_fps_no_time_attributes(tmp_path):
    path = tmp_path / "f.exr"
    _write(path, frame=3)
    header = OpenEXR.File(str(path), header_only=True).parts[0].header
    assert "framesPerSecond" not in header and "timeCode" not in header


@pytest.mark.parametrize("compression", list(COMPRESSIONS))
def test_the_beauty_takes_the_compression_and_data_stays_zip(tmp_path, compression):
    path = tmp_path / "f.exr"
    layers, extra = _write(path, parts="multipart", compression=compression)
    parts = OpenEXR.File(str(path), header_only=True).parts
    assert parts[0].name() == "rgba" and parts[0].header["compression"] == COMPRESSIONS[compression]
    for part in parts[1:]:
        assert part.header["compression"] == OpenEXR.ZIP_COMPRESSION, part.name()
    seen = _oiio_parts(path)
    assert [p["attributes"]["compression"][1] for p in seen] == [compression] + ["zip"] * 5
    channels = read_exr(path)
    # the data round-trips bit for bit whatever the beauty's compression, and the Cryptomatte with it
    assert np.array_equal(channels["id.feather"], layers["feather_id"])
    assert np.array_equal(channels["Z"], layers["depth"])
    assert all(np.array_equal(channels[n], a) for n, a in extra.items())
    rgba = np.stack([channels[c] for c in "RGBA"], axis=-1)
    exact = layers["rgba"].astype(np.float16).astype(np.float32)
    if compression in ("dwaa", "dwab"):  # lossy colour, lossless alpha
        assert not np.array_equal(rgba[..., :3], exact[..., :3])
        np.testing.assert_allclose(rgba[..., :3], exact[..., :3], atol=0.1)
        assert np.array_equal(rgba[..., 3], exact[..., 3])
    else:
        assert np.array_equal(rgba, exact)


def test_a_single_part_file_takes_a_lossless_compression_whole_and_refuses_a_lossy_one(tmp_path):
    path = tmp_path / "f.exr"
    layers, _ = _write(path, compression="piz")
    (part,) = OpenEXR.File(str(path), header_only=True).parts
    assert part.header["compression"] == OpenEXR.PIZ_COMPRESSION
    assert np.array_equal(read_exr(path)["id.feather"], layers["feather_id"])
    before = path.read_bytes()
    text = raises_one_line(lambda: _write(path, compression="dwaa"), "f.exr", "compression", "dwaa", "multipart")
    assert "(Z, N.X, N.Y, ...)" in text and path.read_bytes() == before  # names the data; the old file is intact
    write_exr(path, {"rgba": layers["rgba"]}, compression="dwab")  # the beauty alone may be lossy
    assert OpenEXR.File(str(path), header_only=True).parts[0].header["compression"] == OpenEXR.DWAB_COMPRESSION
    raises_one_line(lambda: _write(path, compression="b44"), "f.exr", "compression", "'b44'", "zip, zips, piz")
    raises_one_line(lambda: _write(path, colorspace="srgb"), "f.exr", "colorspace", "'srgb'", "acescg")
    write = lambda: write_exr(path, {"rgba": layers["rgba"]}, metadata={"timeCode": "1"})  # noqa: E731
    raises_one_line(write, "f.exr", "metadata.timeCode", "reserved")


@pytest.mark.parametrize("parts", ["single", "multipart"])
def test_the_feather_id_channel_is_in_a_layer(tmp_path, parts):
    path = tmp_path / "f.exr"
    layers, _ = _write(path, parts=parts)
    names = [c for p in OpenEXR.File(str(path), separate_channels=True).parts for c in p.channels]
    assert "id.feather" in names and "feather_id" not in names
    # Nuke and OpenEXR's ChannelList::layers group a channel by the name before its last dot: every
    # channel of the frame but the beauty's R, G, B, A is in a layer
    assert {c for c in names if "." not in c} == {"R", "G", "B", "A", "Z"}
    assert any("id.feather" in p["channels"] for p in _oiio_parts(path))
    assert np.array_equal(read_exr(path)["id.feather"], layers["feather_id"])


def _job_dir(tmp_path, extra=""):
    from .test_exr_parts import JOB
    from .test_job import DATA

    (tmp_path / "octahedron.obj").write_bytes((DATA / "octahedron.obj").read_bytes())
    (tmp_path / "job.yaml").write_text(JOB + extra)
    return tmp_path / "job.yaml"


def test_job_fields_are_validated_in_one_line_and_hashed_only_when_set(tmp_path):
    from farmcoat.job import job_hash, load_job

    from .test_exr_parts import JOB

    job = _job_dir(tmp_path)
    plain = load_job(job)
    assert (plain.render.exr_compression, plain.render.colorspace) == ("zip", "lin_rec709_scene")
    job.write_text(JOB + "  exr_compression: zip\n  colorspace: lin_rec709_scene\n")
    assert job_hash(load_job(job)) == job_hash(plain)  # the defaults keep the hash of older jobs
    for line in ("  exr_compression: piz\n", "  colorspace: acescg\n"):
        job.write_text(JOB + line)
        assert job_hash(load_job(job)) != job_hash(plain), line
    at = len(JOB.splitlines()) + 1
    job.write_text(JOB + "  exr_compression: b44\n")
    text = raises_one_line(lambda: load_job(job), f"job.yaml:{at}: render.exr_compression", "b44")
    assert "dwaa" in text and "rle" in text
    job.write_text(JOB + "  colorspace: srgb\n")
    raises_one_line(lambda: load_job(job), f"job.yaml:{at}: render.colorspace", "srgb", "acescg")
    # lossy on a single-part file with AOVs (depth, feather_id, cryptomatte): refused, naming the way out
    job.write_text(JOB + "  exr_compression: dwaa\n")
    raises_one_line(lambda: load_job(job), "render.exr_compression", "dwaa is lossy", "exr_parts: multipart")
    job.write_text(JOB + "  exr_compression: dwab\n  exr_parts: multipart\n")
    assert load_job(job).render.exr_compression == "dwab"


def test_a_rendered_frame_carries_the_jobs_settings(tmp_path):
    pytest.importorskip("mitsuba")
    from farmcoat.runner import execute_frame

    extra = "  exr_parts: multipart\n  exr_compression: dwaa\n  colorspace: acescg\n"
    job = _job_dir(tmp_path, extra)
    job.write_text(job.read_text().replace("frames: 1\n", "frames: 1\nfps: 23.976\n"))
    outcome = execute_frame(job, 1, out_dir=tmp_path / "out")
    assert outcome.record["status"] == "done", outcome.record["error"]
    path = tmp_path / "out" / outcome.record["outputs"]["exr"]
    parts = OpenEXR.File(str(path), separate_channels=True).parts
    assert [p.name() for p in parts] == ["rgba", "depth", "id", "CryptoFeather", "CryptoCoat"]
    assert [p.header["compression"] for p in parts] == [OpenEXR.DWAA_COMPRESSION] + [OpenEXR.ZIP_COMPRESSION] * 4
    assert [p.header["colorInteropID"] for p in parts] == ["lin_ap1_scene"] + ["data"] * 4
    for part in parts:
        assert part.header["framesPerSecond"] == Fraction(24000, 1001)
        tc = part.header["timeCode"]
        assert (tc.hours, tc.minutes, tc.seconds, tc.frame) == (0, 0, 0, 1)
    assert list(parts[2].channels) == ["id.feather"]
