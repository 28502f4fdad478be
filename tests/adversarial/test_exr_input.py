"""Issue 9 item 8: truncated or lying EXRs give one line (file and what is wrong) at read time,
before any large allocation, and the C library prints nothing of its own."""

from __future__ import annotations

import time

import numpy as np
import pytest

from farmcoat.render import exr
from farmcoat.render.exr import read_exr, read_exr_header

from .helpers import assert_cli_bad, exr_bytes, invoke, raises_one_line, set_data_window


@pytest.fixture
def valid(tmp_path):
    return exr_bytes(tmp_path, 64, 80)


@pytest.mark.parametrize("fraction", [0.5, 0.9, 0.99])
def test_truncated_exr_is_one_line(tmp_path, valid, capfd, fraction):
    path = tmp_path / "half.exr"
    path.write_bytes(valid[: int(len(valid) * fraction)])
    raises_one_line(lambda: read_exr(path), "half.exr")
    out, err = capfd.readouterr()
    assert out == "" and err == "", (out, err)  # OpenEXR's own warnings do not leak


def test_truncated_in_header_is_one_line(tmp_path, valid):
    path = tmp_path / "stub.exr"
    path.write_bytes(valid[:200])
    raises_one_line(lambda: read_exr(path), "stub.exr")
    raises_one_line(lambda: read_exr_header(path), "stub.exr")


def test_corrupt_pixel_data_is_one_line(tmp_path, valid, capfd):
    data = bytearray(valid)
    for i in np.random.default_rng(5).integers(len(data) // 2, len(data), 40):
        data[i] ^= 0xFF
    path = tmp_path / "flipped.exr"
    path.write_bytes(bytes(data))
    raises_one_line(lambda: read_exr(path), "flipped.exr")
    out, err = capfd.readouterr()
    assert out == "" and err == "", (out, err)


def test_lying_header_40000_square_is_refused_before_reading(tmp_path, valid, monkeypatch):
    path = tmp_path / "liar.exr"
    path.write_bytes(set_data_window(valid, 39999, 39999))
    opened = []
    real = exr.OpenEXR.File

    def spy(*args, **kwargs):
        opened.append(kwargs.get("header_only", False))
        return real(*args, **kwargs)

    monkeypatch.setattr(exr.OpenEXR, "File", spy)
    start = time.monotonic()
    text = raises_one_line(lambda: read_exr(path), "liar.exr", "40000")
    assert time.monotonic() - start < 5
    assert True not in [not h for h in opened], "pixels were read for a lying header"
    assert "dataWindow" in text or "pixels" in text


def test_lying_header_small_window_growth(tmp_path, valid):
    # 80x64 grown to 80x6400: the file has the chunks of 64 rows only.
    path = tmp_path / "tall.exr"
    path.write_bytes(set_data_window(valid, 79, 6399))
    raises_one_line(lambda: read_exr(path), "tall.exr")


def test_inverted_data_window(tmp_path, valid):
    path = tmp_path / "inverted.exr"
    path.write_bytes(set_data_window(valid, -5, -5, 10, 10))
    raises_one_line(lambda: read_exr(path), "inverted.exr")


def test_over_the_cap_is_refused(tmp_path, valid, monkeypatch):
    monkeypatch.setattr(exr, "MAX_PIXELS", 100)
    path = tmp_path / "big.exr"
    path.write_bytes(valid)
    raises_one_line(lambda: read_exr(path), "big.exr", "pixels")


def test_not_an_exr_and_empty(tmp_path):
    (tmp_path / "text.exr").write_text("hello\n")
    (tmp_path / "empty.exr").write_bytes(b"")
    raises_one_line(lambda: read_exr(tmp_path / "text.exr"), "text.exr")
    raises_one_line(lambda: read_exr(tmp_path / "empty.exr"), "empty.exr")


def test_valid_still_reads(tmp_path, valid):
    path = tmp_path / "ok.exr"
    path.write_bytes(valid)
    ch = read_exr(path)
    assert set(ch) == {"R", "G", "B", "A"} and ch["R"].shape == (64, 80)
    assert read_exr_header(path)["width"] == 80


def test_preview_cli_one_line_for_a_truncated_frame(tmp_path, valid):
    frames = tmp_path / "out" / "frames"
    frames.mkdir(parents=True)
    (frames / "shot.0001.exr").write_bytes(valid)
    (frames / "shot.0002.exr").write_bytes(valid[: len(valid) // 2])
    code, out, err = invoke("preview", tmp_path / "out", "--sheet", tmp_path / "sheet.png")
    assert_cli_bad(code, err, "shot.0002.exr")
    assert not (tmp_path / "sheet.png").exists()


def test_check_reports_one_line_per_bad_file(tmp_path, valid):
    from farmcoat.check import check_dirs

    frames, golden = tmp_path / "out" / "frames", tmp_path / "golden"
    frames.mkdir(parents=True)
    golden.mkdir()
    for name in ("a.0001.exr", "a.0002.exr", "a.0003.exr"):
        (golden / name).write_bytes(valid)
    (frames / "a.0001.exr").write_bytes(valid)
    (frames / "a.0002.exr").write_bytes(valid[: len(valid) // 2])
    (frames / "a.0003.exr").write_bytes(set_data_window(valid, 39999, 39999))
    report = check_dirs(tmp_path / "out", golden)
    by_name = {f.name: f for f in report.frames}
    assert by_name["a.0001.exr"].verdict == "pass"
    for name in ("a.0002.exr", "a.0003.exr"):
        assert by_name[name].verdict == "fail"
        assert len(by_name[name].messages) == 1 and name in by_name[name].messages[0]
        assert "\n" not in by_name[name].line()
