import os

import numpy as np
import pytest
from PIL import Image

from farmcoat.errors import FarmcoatError
from farmcoat.render import preview
from farmcoat.render.exr import write_exr


def srgb(x):
    """IEC 61966-2-1, written out independently of the module."""
    x = min(max(x, 0.0), 1.0)
    return 12.92 * x if x <= 0.0031308 else 1.055 * x ** (1 / 2.4) - 0.055


def test_tonemap_follows_the_piecewise_srgb_curve():
    values = [0.0, 0.0031308, 0.5, 1.0, 2.0]
    img = np.array(values, dtype=np.float32)[None, :, None].repeat(3, axis=2)
    out = preview.tonemap(img)
    assert out.dtype == np.uint8 and out.shape == (1, 5, 3)
    assert out[0, :, 0].tolist() == [round(255 * srgb(v)) for v in values]
    assert out[0, 2, 0] == 188 != round(255 * 0.5 ** (1 / 2.2))  # not the 2.2 power (186)
    np.testing.assert_allclose(preview.srgb_encode(np.array(values)), [srgb(v) for v in values], rtol=1e-12)


def test_tonemap_composites_premultiplied_alpha_over_mid_grey():
    rgba = np.array([[[0.0, 0.0, 0.0, 0.0], [0.25, 0.25, 0.25, 0.5], [0.5, 0.5, 0.5, 1.0]]], np.float32)
    out = preview.tonemap(rgba)
    assert out.shape == (1, 3, 3)
    assert out[0, :, 1].tolist() == [round(255 * srgb(v)) for v in (0.18, 0.25 + 0.5 * 0.18, 0.5)]


def test_tonemap_can_keep_straight_alpha():
    rgba = np.array([[[0.0, 0.0, 0.0, 0.0], [0.25, 0.25, 0.25, 0.5]]], np.float32)
    out = preview.tonemap(rgba, background=None)
    assert out.shape == (1, 2, 4)
    assert out[0, 0].tolist() == [0, 0, 0, 0]
    assert out[0, 1].tolist() == [round(255 * srgb(0.5))] * 3 + [128]


def test_tonemap_rejects_a_bad_shape():
    with pytest.raises(FarmcoatError, match=r"shape \(4, 4\) is not \(H, W, 3\)"):
        preview.tonemap(np.zeros((4, 4)))


def test_write_png_is_atomic_and_tonemaps_floats(tmp_path):
    path = tmp_path / "a.png"
    preview.write_png(path, np.full((6, 8, 4), [0.5, 0.5, 0.5, 1.0], np.float32))
    assert os.listdir(tmp_path) == ["a.png"]
    assert np.asarray(Image.open(path)).tolist() == [[[188] * 3] * 8] * 6
    with pytest.raises(FarmcoatError, match="is not"):
        preview.write_png(tmp_path / "b.png", np.zeros((6, 8, 2), np.uint8))
    assert os.listdir(tmp_path) == ["a.png"]


def tiles(n, h=20, w=30):
    return [np.full((h, w, 3), 40 * (i + 1), np.uint8) for i in range(n)]


def test_contact_sheet_layout():
    sheet = preview.contact_sheet(tiles(5), [str(i) for i in range(5)])
    assert sheet.dtype == np.uint8
    cell_h = (sheet.shape[0] - 4) // 2  # 5 images -> 3 columns, 2 rows
    assert sheet.shape[1] == 3 * (30 + 4) + 4 and sheet.shape[0] == 2 * cell_h + 4
    assert cell_h >= 20 + 4 + 8  # room for a label
    # Image i sits at column i % 3, row i // 3.
    for i in range(5):
        x, y = 4 + (i % 3) * 34, 4 + (i // 3) * cell_h
        assert (sheet[y : y + 20, x : x + 30] == 40 * (i + 1)).all()
    # The label strip under each image carries ink; different labels draw differently.
    strips = [
        sheet[4 + 20 + (i // 3) * cell_h : (i // 3 + 1) * cell_h, 4 + (i % 3) * 34 : 4 + (i % 3) * 34 + 30]
        for i in range(5)
    ]
    assert all((s.max(axis=2) > 150).any() for s in strips)
    assert not np.array_equal(strips[0], strips[1])
    assert preview.contact_sheet(tiles(5), list("abcde"), columns=5).shape == (cell_h + 4, 5 * 34 + 4, 3)


def test_contact_sheet_bad_input():
    with pytest.raises(FarmcoatError, match="no frames"):
        preview.contact_sheet([], [])
    with pytest.raises(FarmcoatError, match="labels: 1 labels for 2 images"):
        preview.contact_sheet(tiles(2), ["a"])
    with pytest.raises(FarmcoatError, match=r"images\[0\]: shape"):
        preview.contact_sheet([np.zeros((4, 4), np.uint8)], ["a"])


def write_frames(tmp_path, n):
    paths = []
    for i in range(n):
        rgba = np.zeros((12, 16, 4), np.float32)
        rgba[:, : 4 * (i + 1)] = [0.8, 0.2, 0.1, 1.0]  # a bar growing frame by frame
        p = tmp_path / f"frame_{i + 1:04d}.exr"
        write_exr(p, {"rgba": rgba})
        paths.append(p)
    return paths


def test_frame_labels():
    assert preview.frame_label("out/frame_0012.exr") == "12"
    assert preview.frame_label("shot3_v2_0007.exr") == "7"
    assert preview.frame_label("beauty.exr") == "beauty"


def test_write_contact_sheet_from_exrs(tmp_path):
    paths = write_frames(tmp_path, 3)
    preview.write_contact_sheet(tmp_path / "sheet.png", paths, columns=3)
    sheet = np.asarray(Image.open(tmp_path / "sheet.png"))
    assert sheet.shape[1] == 3 * (16 + 4) + 4
    assert sheet[4, 4].tolist() == [round(255 * srgb(c)) for c in (0.8, 0.2, 0.1)]
    assert sheet[4, 4 + 4 + 1].tolist() == [round(255 * srgb(0.18))] * 3  # transparent -> grey in frame 1


def test_write_gif(tmp_path):
    paths = write_frames(tmp_path, 4)
    preview.write_gif(tmp_path / "a.gif", paths, fps=25)
    preview.write_gif(tmp_path / "b.gif", paths, fps=25)
    gif = Image.open(tmp_path / "a.gif")
    assert gif.n_frames == 4 and gif.info["loop"] == 0 and gif.info["duration"] == 40
    gif.seek(3)
    assert np.asarray(gif.convert("RGB"))[6, 15].tolist() == [round(255 * srgb(c)) for c in (0.8, 0.2, 0.1)]
    assert (tmp_path / "a.gif").read_bytes() == (tmp_path / "b.gif").read_bytes()  # deterministic


def test_write_gif_bad_input(tmp_path):
    with pytest.raises(FarmcoatError, match="no EXR frames"):
        preview.write_gif(tmp_path / "a.gif", [])
    with pytest.raises(FarmcoatError, match="fps: 0 is not positive"):
        preview.write_gif(tmp_path / "a.gif", write_frames(tmp_path, 1), fps=0)
    with pytest.raises(FarmcoatError, match="no such EXR file"):
        preview.write_gif(tmp_path / "a.gif", [tmp_path / "missing.exr"])
    assert not (tmp_path / "a.gif").exists()
