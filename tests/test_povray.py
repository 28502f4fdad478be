import math
import os
import stat

import numpy as np
import pytest
import trimesh

from farmcoat.camera import project
from farmcoat.errors import EnvironmentFailure, FarmcoatError
from farmcoat.render import povray
from farmcoat.render.colours import feather_colours
from farmcoat.render.exr import read_exr, read_exr_header, write_exr
from farmcoat.render.renderers import PovRay, render_to_exr
from farmcoat.render.scene import Camera, Light, Material, MeshItem, Scene

W, H = 64, 48
BLOB_CENTRES = np.array([[0.8, 0.5, 0.3], [-0.6, -0.3, -0.5], [0.1, 0.2, 0.0]])


def blob_scene(spp=4):
    """Three small pure red, green and blue balls off-centre, seen by a camera with a tilted up."""
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.12)
    meshes = [
        MeshItem(f"blob{i}", ball.vertices + c, ball.faces, Material(colour=tuple(np.eye(3)[i])))
        for i, c in enumerate(BLOB_CENTRES)
    ]
    cam = Camera(origin=np.array([1.0, 1.5, 4.0]), target=np.zeros(3), up=np.array([0.25, 1.0, 0.0]), fov=45.0)
    return Scene(meshes, cam, lights=[Light("constant", radiance=(1.0, 1.0, 1.0))], width=W, height=H, spp=spp)


def blob_centroids(rgba):
    """Coverage-weighted centroid (continuous pixel coordinates) of each pure-colour blob."""
    out = []
    for k in range(3):
        w = rgba[..., 3] * (rgba[..., k] > 0.5 * rgba[..., 3])
        ys, xs = np.nonzero(w)
        out.append([(xs + 0.5) @ w[ys, xs] / w[ys, xs].sum(), (ys + 0.5) @ w[ys, xs] / w[ys, xs].sum()])
    return np.array(out)


def quad_scene(material, light, size=50.0):
    """A large square in the z = 0 plane facing +z, filling the view of a camera above it."""
    v = np.array([[-size, -size, 0], [size, -size, 0], [size, size, 0], [-size, size, 0.0]])
    cam = Camera(origin=np.array([0.0, 0.0, 3.0]), target=np.zeros(3), fov=60.0)
    return Scene(
        [MeshItem("quad", v, np.array([[0, 1, 2], [0, 2, 3]]), material)],
        cam,
        lights=[light],
        width=32,
        height=24,
        spp=1,
    )


def fake_povray(tmp_path, body):
    exe = tmp_path / "povray"
    exe.write_text("#!/bin/sh\n" + body + "\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return str(exe)


def test_blobs_land_where_the_pinhole_projection_says(tmp_path):
    scene = blob_scene()
    rgba = povray.render(scene)["rgba"]
    expected, depth = project(scene.camera, W, H, BLOB_CENTRES)
    assert (depth > 0).all()
    np.testing.assert_allclose(blob_centroids(rgba), expected, atol=0.5)
    for k, (x, y) in enumerate(expected):  # the pixel holding each projected centre shows its blob
        np.testing.assert_allclose(rgba[int(y), int(x)], np.r_[np.eye(3)[k], 1.0], atol=1e-3)


def test_exr_written_with_transparent_background(tmp_path):
    path = tmp_path / "out" / "frame.exr"
    rgba = render_to_exr(PovRay(), blob_scene(), path)["rgba"]
    assert rgba.shape == (H, W, 4) and rgba.dtype == np.float32
    channels = read_exr(path)
    np.testing.assert_allclose(np.stack([channels[c] for c in "RGBA"], -1), rgba, atol=1e-3)
    assert read_exr_header(path)["attributes"]["renderer"] == "povray"
    assert rgba[0, 0].tolist() == [0, 0, 0, 0]  # background: nothing hit, like Mitsuba's hidden emitters
    assert os.listdir(path.parent) == ["frame.exr"]  # no temporary left behind


def test_render_is_deterministic_whatever_the_threads(tmp_path):
    a = povray.render(blob_scene(spp=9), threads=1)["rgba"]
    b = povray.render(blob_scene(spp=9), threads=4)["rgba"]
    np.testing.assert_array_equal(a, b)


def test_spp_becomes_supersampling(tmp_path):
    hard = povray.render(blob_scene(spp=1))["rgba"][..., 3]
    smooth = povray.render(blob_scene(spp=9))["rgba"][..., 3]
    assert set(np.unique(hard)) <= {0.0, 1.0}
    assert ((smooth > 0.05) & (smooth < 0.95)).sum() > 20  # edge pixels are partially covered


def test_directional_light_radiance_matches_lambert(tmp_path):
    # irradiance 3 at 30 degrees onto albedo 0.5: radiance 0.5 * 3 cos(30) / pi, as in Mitsuba.
    d = (math.sin(math.radians(30)), 0.0, -math.cos(math.radians(30)))
    scene = quad_scene(Material(colour=(0.5, 0.5, 0.5)), Light("directional", direction=d, irradiance=(3, 3, 3)))
    rgba = povray.render(scene)["rgba"]
    np.testing.assert_allclose(rgba[..., :3], 0.5 * 3 * math.cos(math.radians(30)) / math.pi, rtol=2e-3)


def test_constant_light_is_albedo_times_radiance(tmp_path):
    scene = quad_scene(Material(colour=(0.2, 0.4, 0.8)), Light("constant", radiance=(0.5, 1.0, 1.5)))
    rgba = povray.render(scene)["rgba"]
    np.testing.assert_allclose(rgba[..., :3], np.broadcast_to([0.1, 0.4, 1.2], (24, 32, 3)), rtol=2e-3)


def test_area_light_falls_off_like_a_lambertian_square(tmp_path):
    h, L, s = 2.0, 10.0, 0.5
    scene = quad_scene(
        Material(colour=(0.5, 0.5, 0.5)),
        Light("area", position=(0, 0, h), target=(0, 0, 0), size=s, radiance=(L, L, L)),
    )
    scene.camera = Camera(origin=np.array([0.0, 0.0, 1.0]), target=np.zeros(3), fov=90.0)
    rgba = povray.render(scene)["rgba"]
    xs = np.array([0.0, 0.5])
    (px, py) = project(scene.camera, 32, 24, np.stack([xs, 0 * xs, 0 * xs], 1))[0].T.astype(int)
    d2 = h * h + xs * xs
    cos = h / np.sqrt(d2)
    expected = 0.5 / math.pi * L * s * s * cos * cos / d2  # cosines at the emitter and at the plane
    np.testing.assert_allclose(rgba[py, px, 0], expected, rtol=0.05)
    # One-sided: turned away, it lights nothing.
    scene.lights = [Light("area", position=(0, 0, h), target=(0, 0, 2 * h), size=s, radiance=(L, L, L))]
    assert povray.render(scene)["rgba"][..., :3].max() == 0


def test_face_colours_and_feather_variation(tmp_path):
    scene = quad_scene(Material(colour=(0.5, 0.5, 0.5)), Light("constant", radiance=(1, 1, 1)))
    item = scene.meshes[0]
    # Face 0 is the lower-right triangle (below the diagonal y = x), face 1 the upper-left.
    item.face_colours = np.array([[0.9, 0.1, 0.1], [0.1, 0.1, 0.9]])
    rgba = povray.render(scene)["rgba"]
    np.testing.assert_allclose(rgba[20, 28, :3], [0.9, 0.1, 0.1], atol=2e-3)
    np.testing.assert_allclose(rgba[3, 3, :3], [0.1, 0.1, 0.9], atol=2e-3)
    item.face_colours = None
    item.material = Material(colour=(0.5, 0.5, 0.5), variation=0.8, seed=5)
    item.feather_id = np.array([7, 123])
    rgba = povray.render(scene)["rgba"]
    want = feather_colours(item.material, item.feather_id)
    np.testing.assert_allclose([rgba[20, 28, :3], rgba[3, 3, :3]], want, atol=2e-3)


def test_to_pov_camera_and_mesh2(tmp_path):
    scene = blob_scene()
    scene.meshes[0].vertices = np.vstack([scene.meshes[0].vertices, [[9.0, 9.0, 9.0]]])  # unused vertex
    text = povray.to_pov(scene)
    assert text.startswith("#version 3.7;")
    assert "right <-1.3333333333333333,0,0>" in text and "angle 45" in text
    assert "sky <0.25,1,0>" in text
    assert text.count("mesh2 {") == 3
    assert f"vertex_vectors {{ {len(scene.meshes[0].vertices)}," in text
    assert f"face_indices {{ {len(scene.meshes[0].faces)}," in text
    assert "texture_list" not in text  # plain colours need no per-face textures
    povray.render(scene)  # the unused vertex's zero normal is harmless


def test_per_feather_texture_list_has_one_texture_per_feather():
    scene = blob_scene()
    item = scene.meshes[0]
    item.material = Material(colour=(0.5, 0.5, 0.5), variation=0.5)
    item.feather_id = np.arange(len(item.faces)) % 7
    assert "texture_list { 7," in povray.to_pov(scene)


def test_missing_povray_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(FarmcoatError, match=r"povray not found on PATH: install Debian's povray \(apt-get"):
        povray.render(blob_scene())
    assert not (tmp_path / "x.exr").exists()


def test_named_povray_that_does_not_exist(tmp_path):
    with pytest.raises(FarmcoatError, match="povray: executable: .* not found"):
        povray.find_povray(str(tmp_path / "nope"))


def test_parse_error_reports_povray_line(tmp_path, monkeypatch):
    monkeypatch.setattr(povray, "to_pov", lambda scene: "#version 3.7;\nsphere { 0, 1 texture { pigmnt { rgb 1 } } }\n")
    with pytest.raises(EnvironmentFailure) as err:  # a failed render is retried, not bad input
        povray.render(blob_scene())
    message = str(err.value)
    assert "render failed (exit" in message and "Parse Error" in message and "pigmnt" in message
    assert "\n" not in message
    assert not (tmp_path / "x.exr").exists()


def test_timeout_is_respected(tmp_path):
    exe = fake_povray(tmp_path, "exec sleep 20")
    with pytest.raises(EnvironmentFailure, match="povray: timeout: render took longer than 0.5 s"):
        povray.render(blob_scene(), povray=exe, timeout=0.5)
    assert not (tmp_path / "x.exr").exists()


def test_zero_resolution_is_rejected_before_rendering(tmp_path):
    scene = blob_scene()
    scene.width = 0
    with pytest.raises(FarmcoatError, match="width: 0 must be an integer >= 1"):
        povray.render(scene)
    assert not (tmp_path / "x.exr").exists()


def test_envmap_becomes_its_mean_radiance(tmp_path):
    # Radiance 4 within 45 degrees of the zenith (the top quarter of the rows), else 0: the band
    # covers (1 - cos 45) / 2 of the sphere, so the mean is 4 (1 - cos 45) / 2 (a row mean: 1).
    env = np.zeros((64, 8, 3), np.float32)
    env[:16] = 4.0
    write_exr(tmp_path / "sky.exr", {"rgb": env}, half=False)
    scene = quad_scene(Material(colour=(0.5, 0.5, 0.5)), Light("envmap", filename=str(tmp_path / "sky.exr"), scale=2.0))
    rgba = povray.render(scene)["rgba"]
    np.testing.assert_allclose(rgba[..., :3], 0.5 * 2.0 * 4.0 * (1 - math.cos(math.pi / 4)) / 2, rtol=2e-3)


def test_envmap_must_be_exr(tmp_path):
    (tmp_path / "sky.hdr").write_bytes(b"#?RADIANCE\n")
    scene = blob_scene()
    scene.lights = [Light("envmap", filename=str(tmp_path / "sky.hdr"))]
    with pytest.raises(FarmcoatError, match=r"lights\[0\].filename: povray reads only .exr envmaps"):
        povray.to_pov(scene)


def test_aovs_warn_that_only_rgba_is_written(tmp_path):
    scene = blob_scene()
    scene.aovs = ("normal",)  # POV-Ray's other AOVs: tests/test_povray_aovs.py
    with pytest.warns(UserWarning, match="aovs normal are not rendered"):
        render_to_exr(PovRay(), scene, tmp_path / "x.exr")
    assert set(read_exr(tmp_path / "x.exr")) == {"R", "G", "B", "A"}


def test_framing_and_diffuse_shading_agree_with_mitsuba(tmp_path):
    mitsuba = pytest.importorskip("farmcoat.render.mitsuba")
    scene = blob_scene(spp=16)
    pov = povray.render(scene)["rgba"]
    mi = mitsuba.render(scene)["rgba"]
    np.testing.assert_allclose(blob_centroids(pov), blob_centroids(mi), atol=0.25)
    np.testing.assert_allclose(pov[..., 3].sum(), mi[..., 3].sum(), rtol=0.03)  # same coverage
    # A diffuse plane under a directional light: same radiance in both renderers.
    plane = quad_scene(
        Material(colour=(0.5, 0.5, 0.5)), Light("directional", direction=(0.5, 0.0, -1.0), irradiance=(3, 3, 3))
    )
    np.testing.assert_allclose(povray.render(plane)["rgba"], mitsuba.render(plane)["rgba"], rtol=3e-3)
