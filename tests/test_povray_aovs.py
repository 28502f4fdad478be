"""POV-Ray's AOVs (depth, feather_id, position, cryptomatte) from its flat 16-bit data passes: exact
on a plane, the same as Mitsuba's on a small scene, and one warning line for what it cannot give."""

import warnings

import numpy as np
import pytest
import trimesh
from scipy.ndimage import maximum_filter, minimum_filter

from farmcoat.errors import EnvironmentFailure
from farmcoat.render import povray
from farmcoat.render.exr import read_exr, read_exr_header
from farmcoat.render.renderers import PovRay, render_to_exr
from farmcoat.render.scene import Camera, Light, Material, MeshItem, Scene

pytestmark = [pytest.mark.povray, pytest.mark.skipif(povray.shutil.which("povray") is None, reason="needs POV-Ray")]

W, H = 40, 30
SLOPE = 0.3  # the tilted plane z = SLOPE * x


def tilted_plane():
    """A plane z = SLOPE x filling the view of a camera 3 above it, its two triangles feathers
    70000 (more than 16 bits) and 5."""
    x = np.array([-20.0, 20.0, 20.0, -20.0])
    y = np.array([-20.0, -20.0, 20.0, 20.0])
    v = np.column_stack([x, y, SLOPE * x])
    item = MeshItem("plane", v, np.array([[0, 1, 2], [0, 2, 3]]), Material(), feather_id=np.array([70000, 5]))
    cam = Camera(origin=np.array([0.0, 0.0, 3.0]), target=np.zeros(3), fov=60.0)
    return Scene([item], cam, width=W, height=H, spp=1, aovs=("depth", "feather_id", "position"))


def test_ids_depth_and_position_are_exact_on_a_plane():
    scene = tilted_plane()
    layers = povray.render(scene)
    assert layers["feather_id"].dtype == np.int32 and layers["depth"].dtype == np.float32
    assert set(np.unique(layers["feather_id"]).tolist()) == {5, 70000}  # every pixel one of the two
    # The ray through each pixel centre meets z = SLOPE x at the depth POV-Ray wrote.
    p = layers["position"].astype(np.float64)
    np.testing.assert_allclose(p[..., 2], SLOPE * p[..., 0], atol=2e-6)
    # The camera looks down -z with right +x and up +y; pixel centres as farmcoat.camera.project has them.
    step = 2 * np.tan(np.radians(30)) / W
    x = (np.arange(W) + 0.5 - W / 2) * step
    y = (H / 2 - np.arange(H) - 0.5) * step
    ray = np.stack(np.broadcast_arrays(x[None, :], y[:, None], -1.0), axis=-1)
    t = 3.0 / (SLOPE * ray[..., 0] - ray[..., 2])  # origin (0, 0, 3) + t ray on the plane
    np.testing.assert_allclose(layers["depth"], t, rtol=1e-6)  # depth: t along the unit forward axis
    # Each pixel shows the triangle its centre's hit lies in (the diagonal x = y splits them).
    inside = np.abs(p[..., 0] - p[..., 1]) > 1e-3
    expected = np.where(p[..., 0] > p[..., 1], 70000, 5)
    np.testing.assert_array_equal(layers["feather_id"][inside], expected[inside])


def ball_scene(aovs=("depth", "feather_id", "position")):
    """Three balls of four feathers each (ids past 2**16 on one) over a body plane."""
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.35)
    meshes = []
    for i, centre in enumerate([[0.5, 0.3, 0.3], [-0.4, -0.2, -0.2], [0.0, 0.1, 0.0]]):
        ids = 1000 * i + np.arange(len(ball.faces)) // 80 + (70000 if i == 2 else 0)
        meshes.append(MeshItem(f"coat{i}", ball.vertices + centre, ball.faces, Material(), feather_id=ids))
    v = np.array([[-3, -3, -1], [3, -3, -1], [3, 3, -1], [-3, 3, -1.0]])
    meshes.append(MeshItem("body", v, np.array([[0, 1, 2], [0, 2, 3]]), Material()))
    cam = Camera(origin=np.array([0.5, 0.75, 2.0]), target=np.zeros(3), up=np.array([0.25, 1.0, 0.0]), fov=45.0)
    return Scene(meshes, cam, lights=[Light("constant")], width=W, height=H, spp=1, aovs=aovs)


def _spread(a):
    """The range of ``a`` (H, W) over each pixel's 3 x 3 neighbourhood."""
    return maximum_filter(a, 3, mode="nearest") - minimum_filter(a, 3, mode="nearest")


def test_depth_ids_and_positions_agree_with_mitsuba():
    mitsuba = pytest.importorskip("farmcoat.render.mitsuba")
    scene = ball_scene()
    pov, mi = povray.render(scene), mitsuba.render(scene)
    # Mitsuba's one sample falls anywhere in its pixel, POV-Ray's ray through the centre: where a
    # pixel and its neighbours show one surface (the same feather, the body, or nothing) they agree.
    label = np.where(pov["depth"] < scene.camera.far, pov["feather_id"], -2)
    inner = _spread(label) == 0
    assert inner.sum() > 0.6 * W * H and len(np.unique(label[inner])) >= 10
    np.testing.assert_array_equal(pov["feather_id"][inner], mi["feather_id"][inner])
    assert (pov["feather_id"] != mi["feather_id"]).mean() < 0.06  # only along edges
    np.testing.assert_array_equal(pov["depth"][label == -2], mi["depth"][label == -2])  # far, nothing hit
    # Depth and position within what the surface spans round the pixel centre.
    depth_gap = np.abs(pov["depth"] - mi["depth"])
    assert (depth_gap[inner] <= _spread(pov["depth"])[inner] + 1e-5).all()
    assert np.median(depth_gap[inner & (label != -2)]) < 0.02
    position_gap = np.abs(pov["position"] - mi["position"])
    for axis in range(3):
        assert (position_gap[..., axis][inner] <= _spread(pov["position"][..., axis])[inner] + 1e-5).all()


def test_cryptomatte_from_the_ids_pass_on_a_finer_image(tmp_path):
    cryptomatte_api = pytest.importorskip("cryptomatte_api")
    scene = ball_scene(aovs=("feather_id", "cryptomatte"))
    ids = np.unique(np.concatenate([m.feather_id for m in scene.meshes if m.feather_id is not None]))
    scene.feather_names = tuple(f"coat/{i}" for i in range(int(ids.max()) + 1))
    scene.feather_coats = tuple("coat" if i < 70000 else "far" for i in range(int(ids.max()) + 1))
    layers = render_to_exr(PovRay(), scene, tmp_path / "f.exr")
    channels = read_exr(tmp_path / "f.exr")
    assert "CryptoFeather00.R" in channels and "CryptoCoat00.R" in channels
    assert read_exr_header(tmp_path / "f.exr")["attributes"]["renderer"] == "povray"
    fid = layers["feather_id"]
    mattes = {m.metadata().name(): m for m in cryptomatte_api.Cryptomatte.load(str(tmp_path / "f.exr"))}
    inner = _spread(fid) == 0
    for name in ("coat/1001", "coat/72003", "coat/0"):
        mask = mattes["CryptoFeather"].mask(name)
        here = fid == int(name.split("/")[1])
        assert here[inner].any(), name
        assert (mask[here & inner] == 1.0).all() and (mask[~here & inner] == 0.0).all(), name
        assert ((mask > 0) & (mask < 1)).any()  # soft edges from the 4 x 4 samples of each pixel
    coat = mattes["CryptoCoat"].mask("far")
    np.testing.assert_array_equal(coat[inner], (fid >= 70000)[inner].astype(np.float32))


def test_what_povray_cannot_give_is_one_warning_line(tmp_path):
    scene = ball_scene(aovs=("normal", "depth", "motion"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        render_to_exr(PovRay(), scene, tmp_path / "x.exr")
    (warning,) = [str(w.message) for w in caught]
    assert "\n" not in warning and warning.startswith("povray: aovs normal, motion are not rendered by povray")
    assert set(read_exr(tmp_path / "x.exr")) == {"R", "G", "B", "A", "Z"}  # depth is, the others are not
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing to say when every AOV asked for is given
        povray.render(ball_scene(aovs=("depth", "position", "feather_id")))


def test_a_broken_data_image_is_a_render_failure(tmp_path):
    image = tmp_path / "ids.ppm"
    for data in (b"", b"P6\n40 30\n255\n" + bytes(3600), b"P6\n# c\n40 30\n65535\n" + bytes(100)):
        image.write_bytes(data)
        with pytest.raises(EnvironmentFailure) as err:
            povray._read_ppm16(image, W, H)
        assert "ids.ppm is not the 40x30 16-bit PPM" in str(err.value) and "\n" not in str(err.value)
    image.write_bytes(b"P6\n# POV-Ray\n40 30\n65535\n" + np.arange(3600, dtype=">u2").tobytes())
    np.testing.assert_array_equal(povray._read_ppm16(image, W, H).ravel(), np.arange(3600))
