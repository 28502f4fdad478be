"""Golden-image checks: metrics, verdicts, the HTML report, bless, and the pytest helper.

Every image here is a real EXR written with farmcoat.render.exr.write_exr (half floats, as
renders are stored) into tmp_path.
"""

import hashlib
import io
import json
import math
import re

import flip_evaluator
import numpy as np
import pytest
from PIL import Image

from farmcoat.check import Thresholds, bless, check_dirs, compare_images, flip_exposures, thresholds_for
from farmcoat.errors import FarmcoatError
from farmcoat.render.exr import read_exr, write_exr
from farmcoat.report import magma
from farmcoat.testing import assert_frames_match

pytest_plugins = ["pytester"]

H, W = 60, 80
WARN_AT_HALF_PERCENT = Thresholds(warn=0.005)  # so that a 1% brightness change warns


def scene(h=H, w=W):
    """A small 'render': a disc of striped colour (values in 0..0.9) on a black background."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    r = np.hypot(x - w / 2, y - h / 2)
    mask = (r < 0.4 * min(h, w)).astype(np.float32)
    stripes = 0.5 + 0.4 * np.sin(x * 0.9 + 0.3 * y)
    rgb = np.stack([0.8 * stripes, 0.5 * stripes + 0.1 + 0.1 * np.cos(0.3 * y), 0.3 + 0.2 * np.sin(0.5 * r)], axis=2)
    return np.concatenate([rgb * mask[..., None], mask[..., None]], axis=2)


def brighter(rgba, factor):
    return np.concatenate([rgba[..., :3] * factor, rgba[..., 3:]], axis=2)


def put(folder, name, rgba, **layers):
    folder.mkdir(parents=True, exist_ok=True)
    write_exr(folder / name, {"rgba": rgba, **layers})
    return folder / name


def pair(tmp_path, new, golden, name="bird.0001.exr"):
    """OUT/frames/<name> = new, GOLD/<name> = golden; returns (out_dir, golden_dir)."""
    out, gold = tmp_path / "out", tmp_path / "gold"
    put(out / "frames", name, new)
    put(gold, name, golden)
    return out, gold


def only(report):
    assert len(report.frames) == 1
    return report.frames[0]


# --- metrics and verdicts -------------------------------------------------------------------


def test_identical_frames_pass_with_flip_zero(tmp_path):
    out, gold = pair(tmp_path, scene(), scene())
    report = check_dirs(out, gold)
    f = only(report)
    assert f.verdict == "pass" and f.messages == []
    assert f.flip == 0.0 and f.rmse == 0.0 and f.max_diff == 0.0 and f.percent_fail == 0.0
    assert report.passed and report.exit_code == 0


def test_small_render_noise_passes(tmp_path):
    rng = np.random.default_rng(7)
    img = scene()
    noisy = brighter(img, 1 + rng.normal(0, 0.001, img.shape[:2] + (3,)))  # Monte-Carlo-like relative noise
    f = only(check_dirs(*pair(tmp_path, noisy.astype(np.float32), img)))
    assert f.verdict == "pass", f.line()
    assert 0 < f.flip < Thresholds().flip
    assert 0 < f.max_diff < Thresholds().warn


def test_one_pixel_shift_fails(tmp_path):
    img = scene()
    f = only(check_dirs(*pair(tmp_path, np.roll(img, 1, axis=1), img)))
    assert f.verdict == "fail"
    assert any("% of pixels differ by more than 0.02" in m for m in f.messages), f.messages
    assert any(m.startswith("FLIP mean") for m in f.messages), f.messages
    assert f.percent_fail > 10


def test_five_percent_brighter_fails_but_one_percent_only_warns(tmp_path):
    img = scene()
    th = Thresholds(fail=0.02, failpercent=0.1, warn=0.005, flip=0.01)
    five = compare_images(
        read_exr(put(tmp_path / "a", "x.exr", brighter(img, 1.05))), read_exr(put(tmp_path / "g", "x.exr", img)), th
    )
    one = compare_images(
        read_exr(put(tmp_path / "b", "x.exr", brighter(img, 1.01))), read_exr(tmp_path / "g" / "x.exr"), th
    )
    assert five.verdict == "fail" and five.flip > 0.01
    assert one.verdict == "warn" and one.flip < 0.01
    assert "warn 0.005" in one.messages[0]
    # the measured change is about the 5% asked for (brightest channel 0.72 -> 0.036)
    assert 0.03 < five.max_diff < 0.04


def test_flip_threshold_alone_fails_a_frame(tmp_path):
    img = scene()
    loose_pixels = Thresholds(fail=1.0, warn=1.0, hardfail=1.0, flip=0.01)
    f = compare_images(
        read_exr(put(tmp_path / "a", "x.exr", brighter(img, 1.05))),
        read_exr(put(tmp_path / "g", "x.exr", img)),
        loose_pixels,
    )
    assert f.verdict == "fail" and f.messages == [f"FLIP mean {f.flip:.4f} exceeds 0.01"]


def test_hardfail_fails_on_one_pixel(tmp_path):
    img = scene()
    bad = img.copy()
    bad[30, 40, 0] += 0.5
    th = Thresholds(failpercent=5.0, warnpercent=5.0, flip=1.0, hardfail=0.25)
    f = compare_images(read_exr(put(tmp_path / "a", "x.exr", bad)), read_exr(put(tmp_path / "g", "x.exr", img)), th)
    assert f.verdict == "fail" and f.messages == ["1 pixels differ by more than hardfail 0.25 (max 0.5)"]
    assert (
        compare_images(
            read_exr(tmp_path / "a" / "x.exr"),
            read_exr(tmp_path / "g" / "x.exr"),
            Thresholds(failpercent=5.0, warnpercent=5.0, flip=1.0, hardfail=math.inf),
        ).verdict
        == "pass"
    )


def test_rmse_and_max_diff_values(tmp_path):
    img = scene()
    other = img.copy()
    other[:10, :, :3] += 0.25  # exactly representable in half for these values? measure via files
    new = read_exr(put(tmp_path / "a", "x.exr", other))
    golden = read_exr(put(tmp_path / "g", "x.exr", img))
    f = compare_images(new, golden, Thresholds())
    d = np.stack([new[c] - golden[c] for c in "RGBA"], axis=2).astype(np.float64)
    assert f.rmse == pytest.approx(np.sqrt(np.mean(d**2)))
    assert f.max_diff == pytest.approx(np.abs(d).max())
    assert f.percent_fail == pytest.approx(100 * 10 / H)


def test_nan_and_inf_in_new_frame_fail_with_count(tmp_path):
    img = scene()
    bad = img.copy()
    bad[1, 2, 0] = np.nan
    bad[3, 4, 1] = np.inf
    bad[3, 4, 2] = np.nan  # same pixel: counted once
    f = only(check_dirs(*pair(tmp_path, bad, img)))
    assert f.verdict == "fail" and f.nonfinite == 2
    assert "new image has 2 pixels with NaN/Inf in R, G, B, A" in f.messages
    thumb = np.asarray(Image.open(io.BytesIO(f.images["new"])))
    assert tuple(thumb[1, 2]) == tuple(thumb[3, 4]) == (255, 0, 255)  # marked in the report
    assert tuple(np.asarray(Image.open(io.BytesIO(f.images["golden"])))[1, 2]) != (255, 0, 255)


def test_black_frames_do_not_crash_flip(tmp_path):
    black = np.zeros((H, W, 4), np.float32)
    assert only(check_dirs(*pair(tmp_path / "a", black, black))).verdict == "pass"
    lit = only(check_dirs(*pair(tmp_path / "b", scene(), black)))
    assert lit.verdict == "fail" and lit.flip > 0.1
    # peak luminance below FLT_EPSILON (6e-8, the smallest half) made FLIP exit the process
    faint = np.full((H, W, 4), 6e-8, np.float32)
    assert only(check_dirs(*pair(tmp_path / "c", faint, faint))).verdict == "pass"
    assert only(check_dirs(*pair(tmp_path / "d", scene(), faint))).flip > 0.1


@pytest.mark.parametrize("shape", [(7, 9), (6, 8)])  # odd and even pixel counts (median convention)
def test_flip_exposures_are_the_library_defaults_on_lit_frames(shape):
    rgb = np.random.default_rng(0).random(shape + (3,)).astype(np.float32) ** 3
    _, _, used = flip_evaluator.evaluate(rgb, rgb, "HDR", applyMagma=False)
    ours = flip_exposures(rgb)
    assert ours["startExposure"] == pytest.approx(used["startExposure"], abs=1e-5)
    assert ours["stopExposure"] == pytest.approx(used["stopExposure"], abs=1e-5)


def test_mostly_black_frames_take_the_median_over_lit_pixels(tmp_path):
    img = scene()[..., :3]
    y = img.astype(np.float64) @ [0.2126, 0.7152, 0.0722]
    assert np.median(y) == 0  # the disc covers under half the frame
    _, _, used = flip_evaluator.evaluate(img, img, "HDR", applyMagma=False)
    assert used["stopExposure"] > 24  # what FLIP alone would sweep to
    ours = flip_exposures(img)
    assert ours["startExposure"] == pytest.approx(used["startExposure"], abs=1e-5)
    lit = np.sort(y[y > 0])
    assert ours["stopExposure"] == pytest.approx(np.log2(2 ** used["startExposure"] * y.max() / lit[lit.size // 2]))
    # so an invisible lift of the black background no longer reads as a large perceptual error
    lifted = scene()
    lifted[..., :3] += 1e-5
    f = only(check_dirs(*pair(tmp_path, lifted, scene())))
    assert f.verdict == "pass" and f.flip < 0.002


def test_missing_golden_for_new_frame_fails(tmp_path):
    out, gold = pair(tmp_path, scene(), scene())
    put(out / "frames", "bird.0002.exr", scene())
    report = check_dirs(out, gold)
    f = report.frames[0]
    assert f.name == "bird.0002.exr" and f.verdict == "fail"
    assert f.messages == [f"no golden {gold / 'bird.0002.exr'} for this new frame (bless it if intended)"]
    assert report.exit_code == 1


def test_missing_new_frame_for_golden_fails(tmp_path):
    out, gold = pair(tmp_path, scene(), scene())
    put(gold, "bird.0002.exr", scene())
    f = check_dirs(out, gold).frames[0]
    assert f.name == "bird.0002.exr" and f.verdict == "fail"
    assert f.messages == [f"new frame {out / 'frames' / 'bird.0002.exr'} is missing (its golden exists)"]


def test_size_mismatch_fails(tmp_path):
    f = only(check_dirs(*pair(tmp_path, scene(30, 40), scene())))
    assert f.verdict == "fail" and f.messages == ["size 40x30 differs from golden 80x60"]
    assert f.flip is None


def test_channel_mismatch_lists_channels(tmp_path):
    out, gold = tmp_path / "out", tmp_path / "gold"
    put(out / "frames", "x.exr", scene(), depth=np.ones((H, W)))
    put(gold, "x.exr", scene(), normal=np.zeros((H, W, 3)))
    f = only(check_dirs(out, gold))
    assert f.verdict == "fail"
    assert f.messages[0] == "channel sets differ: new lacks N.X, N.Y, N.Z; golden lacks Z"
    assert f.flip == 0.0  # colour still compared, for the report


def test_unreadable_file_fails_the_frame(tmp_path):
    out, gold = pair(tmp_path, scene(), scene())
    (out / "frames" / "bird.0001.exr").write_bytes(b"not an exr at all")
    f = only(check_dirs(out, gold))
    assert f.verdict == "fail" and "not a readable EXR" in f.messages[0]


def test_temporaries_of_writes_in_progress_are_ignored(tmp_path):
    out, gold = pair(tmp_path, scene(), scene())
    (out / "frames" / ".bird.0002.exr.abc.tmp.exr").write_bytes(b"half written")
    assert [f.name for f in check_dirs(out, gold).frames] == ["bird.0001.exr"]


def test_frames_sorted_worst_first_and_exit_codes(tmp_path):
    img = scene()
    out, gold = tmp_path / "out", tmp_path / "gold"
    for name, new in [
        ("a.exr", img),
        ("b.exr", brighter(img, 1.01)),
        ("c.exr", np.roll(img, 1, 1)),
        ("d.exr", brighter(img, 1.05)),
    ]:
        put(out / "frames", name, new)
        put(gold, name, img)
    report = check_dirs(out, gold, WARN_AT_HALF_PERCENT)
    assert [f.name for f in report.frames] == ["c.exr", "d.exr", "b.exr", "a.exr"]
    assert [f.verdict for f in report.frames] == ["fail", "fail", "warn", "pass"]
    assert report.exit_code == 1 and report.summary() == "FAIL: 4 frames, 2 failed, 1 warned, 1 passed"
    for name in ("c.exr", "d.exr"):
        (out / "frames" / name).unlink()
        (gold / name).unlink()
    warned = check_dirs(out, gold, WARN_AT_HALF_PERCENT)
    assert warned.counts["warn"] == 1 and warned.passed and warned.exit_code == 0  # a warning does not fail the run


# --- bad input (exit code 2 in the CLI) ---------------------------------------------------------


def test_missing_frames_dir_is_bad_input(tmp_path):
    (tmp_path / "gold").mkdir()
    with pytest.raises(FarmcoatError, match=r"out/frames: folder: not found"):
        check_dirs(tmp_path / "out", tmp_path / "gold")


def test_missing_golden_dir_is_bad_input(tmp_path):
    put(tmp_path / "out" / "frames", "x.exr", scene())
    with pytest.raises(FarmcoatError, match=r"nowhere: folder: golden directory not found"):
        check_dirs(tmp_path / "out", tmp_path / "nowhere")


def test_nothing_to_compare_is_bad_input(tmp_path):
    (tmp_path / "out" / "frames").mkdir(parents=True)
    (tmp_path / "gold").mkdir()
    with pytest.raises(FarmcoatError, match="no EXR frames here nor in"):
        check_dirs(tmp_path / "out", tmp_path / "gold")


def test_unknown_threshold_is_bad_input():
    with pytest.raises(FarmcoatError, match=r"^job.yaml: check: failpercnt: unknown threshold \(valid: fail, "):
        Thresholds.from_mapping({"failpercnt": 1}, where="job.yaml: check")


def test_negative_threshold_is_bad_input():
    with pytest.raises(FarmcoatError, match=r"^command line: fail: must be >= 0 \(got -0.1\)$"):
        Thresholds.from_mapping({"fail": -0.1}, where="command line")


def test_percent_over_100_is_bad_input():
    with pytest.raises(FarmcoatError, match=r"warnpercent: is a percentage, must be <= 100 \(got 150\)"):
        Thresholds.from_mapping({"warnpercent": 150})


def test_non_number_threshold_is_bad_input():
    with pytest.raises(FarmcoatError, match=r"flip: must be a number \(got 'low'\)"):
        Thresholds.from_mapping({"flip": "low"})


def test_flip_threshold_above_one_is_bad_input():
    with pytest.raises(FarmcoatError, match=r"flip: FLIP errors lie in \[0, 1\]"):
        Thresholds(flip=2.0)


def test_thresholds_out_of_order_are_bad_input():
    with pytest.raises(
        FarmcoatError,
        match=r"^command line: warn, fail, hardfail: need warn <= fail <= hardfail "
        r"\(got 0.05, 0.02, 0.5\)$",
    ):
        Thresholds.from_mapping({"warn": 0.05}, where="command line")


def test_check_section_must_be_a_mapping():
    with pytest.raises(FarmcoatError, match=r"^job.yaml: check: must be a mapping"):
        Thresholds.from_mapping([0.1], where="job.yaml: check")


def test_thresholds_from_manifest_then_overrides(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"frames": {}, "check": {"fail": 0.1, "flip": 0.05}}))
    th = thresholds_for(tmp_path, {"flip": 0.2, "warn": None})
    assert (th.fail, th.flip, th.warn, th.hardfail) == (0.1, 0.2, Thresholds().warn, Thresholds().hardfail)
    (tmp_path / "manifest.json").write_text(json.dumps({"frames": {}, "check": {"fial": 0.1}}))
    with pytest.raises(FarmcoatError, match=r"manifest.json: check: fial: unknown threshold"):
        thresholds_for(tmp_path)


# --- report ----------------------------------------------------------------------------------


def test_html_report_is_self_contained_and_worst_first(tmp_path):
    img = scene()
    out, gold = tmp_path / "out", tmp_path / "gold"
    for name, new in [
        ("good.0001.exr", img),
        ("shifted.0001.exr", np.roll(img, 1, 0)),
        ("dim.0001.exr", brighter(img, 0.99)),
    ]:
        put(out / "frames", name, new)
        put(gold, name, img)
    put(gold, "lost.0001.exr", img)
    report = check_dirs(out, gold, WARN_AT_HALF_PERCENT)
    assert report.report_path == out / "check" / "report.html"
    text = report.report_path.read_text()
    assert "http://" not in text and "https://" not in text
    sources = re.findall(r'src="([^"]*)"', text)
    assert sources and all(s.startswith("data:image/png;base64,") for s in sources)
    # every frame has its section, and sections appear worst first
    heads = re.findall(r'<section id="frame-\d+"><h2><span class="badge (\w+)">\w+</span>([^<&]+)', text)
    heads = [(v, n.strip()) for v, n in heads]
    assert [n for _, n in heads] == [f.name for f in report.frames]
    assert [n for _, n in heads] == ["lost.0001.exr", "shifted.0001.exr", "dim.0001.exr", "good.0001.exr"]
    assert [v for v, _ in heads] == ["fail", "fail", "warn", "pass"]
    assert "FAIL: 4 frames, 2 failed, 1 warned, 1 passed" in text
    # 3 measured frames x (golden, new, diff) + golden-only thumbnail of the lost frame + legend
    assert len(sources) == 3 * 3 + 1 + 1
    assert not list((out / "check").glob(".*"))  # no temporaries left


def test_heatmap_png_written_per_frame(tmp_path):
    img = scene()
    out, gold = pair(tmp_path, np.roll(img, 1, 1), img)
    f = only(check_dirs(out, gold, report_dir=tmp_path / "rep"))
    assert f.heatmap == tmp_path / "rep" / "bird.0001.diff.png"
    heat = np.asarray(Image.open(f.heatmap))
    assert heat.shape == (H, W, 3)
    # black background (FLIP 0) maps to magma's darkest colour; the shifted stripes do not
    assert tuple(heat[0, 0]) == tuple(magma(0.0)) and heat.reshape(-1, 3).max() > 128


def test_magma_matches_published_table():
    # values from the published 256-entry magma table (BIDS/colormap), at and between anchors
    published = {
        0: (0.001462, 0.000466, 0.013866),
        100: (0.531507, 0.154739, 0.506895),
        128: (0.716387, 0.214982, 0.475290),
        200: (0.992196, 0.587502, 0.406299),
        255: (0.987053, 0.991438, 0.749504),
    }
    for i, rgb in published.items():
        got = magma(np.float64(i / 255)).astype(int)
        assert np.abs(got - np.round(np.array(rgb) * 255)).max() <= 3, (i, got)
    luminance = magma(np.linspace(0, 1, 256)).astype(float) @ [0.2126, 0.7152, 0.0722]
    assert np.all(np.diff(luminance) > -1)  # brightens monotonically, up to 8-bit rounding


# --- bless -----------------------------------------------------------------------------------


def run_dir(tmp_path, frames):
    """A run folder like `farmcoat run` writes: frames/*.exr and manifest.json.

    ``frames``: {number: (status, image or None)}.
    """
    out = tmp_path / "run"
    entries = {}
    for n, (status, img) in frames.items():
        rel = f"frames/bird.{n:04d}.exr"
        if img is not None:
            put(out / "frames", f"bird.{n:04d}.exr", img)
        entry = {"status": status, "outputs": {"exr": rel}, "seconds": 1.0, "error": None}
        if status != "done":
            entry = {"status": status, "error": "mitsuba: out of memory"}
        entries[str(n)] = entry
    manifest = {
        "job": "bird",
        "job_hash": "ab" * 32,
        "farmcoat": "0.1.0",
        "variant": "llvm_ad_rgb",
        "spp": 16,
        "seed": 3,
        "frames": entries,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "manifest.json").write_text(json.dumps(manifest))
    return out


def test_bless_refuses_failed_frame(tmp_path):
    out = run_dir(tmp_path, {1: ("done", scene()), 2: ("failed", None)})
    with pytest.raises(FarmcoatError, match=r"refusing to bless.*frame 2: status 'failed': mitsuba: out of memory"):
        bless(out, tmp_path / "gold")
    assert not (tmp_path / "gold").exists()  # nothing half-blessed


def test_bless_refuses_nan_frame(tmp_path):
    bad = scene()
    bad[5, 5, 1] = np.nan
    out = run_dir(tmp_path, {1: ("done", scene()), 2: ("done", bad)})
    with pytest.raises(FarmcoatError, match=r"frame 2: bird.0002.exr has 1 pixels with NaN/Inf"):
        bless(out, tmp_path / "gold")
    assert not (tmp_path / "gold").exists()


def test_bless_refuses_missing_exr(tmp_path):
    out = run_dir(tmp_path, {1: ("done", None)})
    with pytest.raises(FarmcoatError, match=r"frame 1: .*bird.0001.exr is missing"):
        bless(out, tmp_path / "gold")


def test_bless_refuses_unknown_frame_and_missing_manifest(tmp_path):
    out = run_dir(tmp_path, {1: ("done", scene())})
    with pytest.raises(FarmcoatError, match=r"manifest.json: frames: 7 not in this run"):
        bless(out, tmp_path / "gold", frames=[7])
    with pytest.raises(FarmcoatError, match=r"nothing/manifest.json: file: not found"):
        bless(tmp_path / "nothing", tmp_path / "gold")


def test_bless_writes_metadata_and_blessed_goldens_check_clean(tmp_path):
    out = run_dir(tmp_path, {1: ("done", scene()), 2: ("done", brighter(scene(), 0.5))})
    gold = tmp_path / "gold"
    written = bless(out, gold, metadata={"note": "approved by art"})
    assert written == [gold / "bird.0001.exr", gold / "bird.0002.exr"]
    meta = json.loads((gold / "golden.json").read_text())
    assert {k: meta[k] for k in ("job", "job_hash", "farmcoat", "variant", "spp", "seed", "note")} == {
        "job": "bird",
        "job_hash": "ab" * 32,
        "farmcoat": "0.1.0",
        "variant": "llvm_ad_rgb",
        "spp": 16,
        "seed": 3,
        "note": "approved by art",
    }
    for path in written:
        assert path.read_bytes() == (out / "frames" / path.name).read_bytes()
        record = meta["frames"][path.name]
        assert record["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert [meta["frames"][p.name]["frame"] for p in written] == [1, 2]
    report = check_dirs(out, gold)
    assert report.exit_code == 0 and all(f.verdict == "pass" and f.flip == 0.0 for f in report.frames)


def test_bless_selected_frames_skips_a_failed_one(tmp_path):
    out = run_dir(tmp_path, {1: ("done", scene()), 2: ("failed", None), 3: ("done", scene())})
    written = bless(out, tmp_path / "gold", frames=[1, 3])
    assert [p.name for p in written] == ["bird.0001.exr", "bird.0003.exr"]
    assert sorted(json.loads((tmp_path / "gold" / "golden.json").read_text())["frames"]) == [p.name for p in written]


# --- farmcoat.testing --------------------------------------------------------------------------


def test_assert_frames_match_passes_and_fails_with_report_path(tmp_path):
    img = scene()
    out, gold = pair(tmp_path, img, img)
    assert assert_frames_match(out, gold).passed
    put(out / "frames", "bird.0001.exr", np.roll(img, 1, 1))
    with pytest.raises(AssertionError) as info:
        assert_frames_match(out, gold)
    lines = str(info.value).splitlines()
    assert lines[0].startswith("FAIL: 1 frames, 1 failed")
    assert lines[1].startswith("FAIL bird.0001.exr: flip ")
    assert lines[-1] == f"report: {out / 'check' / 'report.html'}"


def test_golden_check_fixture_as_plugin(tmp_path, pytester):
    img = scene()
    out, gold = pair(tmp_path, img, img)
    put(tmp_path / "bad" / "frames", "bird.0001.exr", brighter(img, 1.05))
    pytester.makeconftest('pytest_plugins = ["farmcoat.testing"]\n')
    pytester.makepyfile(f"""
        def test_same(golden_check):
            assert golden_check({str(out)!r}, {str(gold)!r}).passed

        def test_changed(golden_check):
            golden_check({str(tmp_path / "bad")!r}, {str(gold)!r})
    """)
    result = pytester.runpytest_inprocess("-q", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(
        ["*FAIL bird.0001.exr: flip*", f"*report: {tmp_path / 'bad' / 'check' / 'report.html'}*"]
    )
