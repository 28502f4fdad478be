import dataclasses

import numpy as np
import pytest
import trimesh

from farmcoat.camera import project
from farmcoat.errors import FarmcoatError
from farmcoat.render import mitsuba as fm
from farmcoat.render.colours import feather_colours
from farmcoat.render.exr import read_exr, read_exr_header
from farmcoat.render.renderers import Mitsuba, render_to_exr
from farmcoat.render.scene import Camera, Light, Material, MeshItem, Scene

W, H = 64, 48
RED = Material("diffuse", (0.9, 0.05, 0.05))


def _sphere(name, centre=(0.0, 0.0, 0.0), radius=1.0, material=RED, **kw) -> MeshItem:
    s = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    return MeshItem(name, s.vertices + np.asarray(centre), s.faces, material, **kw)


def _scene(meshes, lights=None, **kw) -> Scene:
    camera = Camera(np.array([0.0, 0.0, 4.0]), np.array([0.0, 0.0, 0.0]), fov=40.0)
    return Scene(meshes, camera, lights=lights or [Light("constant")], width=W, height=H, spp=4, **kw)


def _pixel(scene, point):
    ((x, y),) = project(scene.camera, scene.width, scene.height, np.asarray([point], float))[0]
    return int(y), int(x)


@pytest.fixture(scope="module")
def sphere_scene():
    return _scene([_sphere("ball")], aovs=("depth", "normal", "feather_id"))


@pytest.fixture(scope="module")
def sphere(sphere_scene):
    return fm.render(sphere_scene)


def test_layers_and_types(sphere):
    assert sphere["rgba"].shape == (H, W, 4) and sphere["rgba"].dtype == np.float32
    assert sphere["depth"].shape == (H, W) and sphere["normal"].shape == (H, W, 3)
    assert sphere["feather_id"].shape == (H, W) and sphere["feather_id"].dtype == np.int32


def test_red_sphere_centre_and_transparent_corners(sphere):
    r, g, b, a = sphere["rgba"][H // 2, W // 2]
    assert r > 0.5 and r > 5 * g and r > 5 * b and a == 1.0
    for y, x in [(0, 0), (0, W - 1), (H - 1, 0), (H - 1, W - 1)]:
        assert np.all(sphere["rgba"][y, x] == 0.0)  # background: no colour, alpha 0


def test_diffuse_sphere_under_unit_sky_shows_its_albedo(sphere):
    # A convex Lambertian surface under a uniform sky of radiance 1 reflects exactly its albedo.
    centre = sphere["rgba"][H // 2 - 4 : H // 2 + 4, W // 2 - 4 : W // 2 + 4, :3].mean(axis=(0, 1))
    np.testing.assert_allclose(centre, RED.colour, atol=0.06)


def test_depth_normal_id_at_centre_and_background(sphere, sphere_scene):
    assert sphere["depth"][H // 2, W // 2] == pytest.approx(3.0, abs=0.02)  # camera 4 from a unit sphere
    assert sphere["depth"][0, 0] == sphere_scene.camera.far
    np.testing.assert_allclose(sphere["normal"][H // 2, W // 2], [0, 0, 1], atol=0.05)
    assert np.all(sphere["normal"][0, 0] == 0)
    assert set(np.unique(sphere["feather_id"])) == {-1}  # no feather ids given: none anywhere


def test_deterministic_same_process(sphere, sphere_scene):
    again = fm.render(sphere_scene)
    for name, layer in sphere.items():
        assert np.array_equal(layer, again[name]), name


def test_thread_count_does_not_change_pixels(sphere, sphere_scene):
    import drjit as dr

    before = dr.thread_count()
    try:
        one = fm.render(sphere_scene, threads=1)
    finally:
        dr.set_thread_count(before)
    assert np.array_equal(one["rgba"], sphere["rgba"])


def test_feather_ids_of_two_separated_meshes():
    left = _sphere("left", (-1.1, 0, 0), 0.6)
    right = _sphere("right", (1.1, 0, 0), 0.6)
    left.feather_id = np.full(len(left.faces), 3)
    right.feather_id = np.full(len(right.faces), 11)
    body = _sphere("body", (0, 1.3, -1), 0.4)  # no feather ids: -1
    scene = _scene([left, right, body], aovs=("feather_id",))
    out = fm.render(scene)
    ids = out["feather_id"]
    assert ids[_pixel(scene, (-1.1, 0, 0.6))] == 3
    assert ids[_pixel(scene, (1.1, 0, 0.6))] == 11
    assert ids[_pixel(scene, (0, 1.3, -0.6))] == -1
    assert ids[0, 0] == -1
    assert set(np.unique(ids)) == {-1, 3, 11}  # exact ids only: nothing blended at the edges
    assert "depth" not in out and "normal" not in out


def test_per_face_feather_ids_survive_large_values():
    ball = _sphere("ball")
    ball.feather_id = np.arange(len(ball.faces)) + 1_000_000
    out = fm.render(_scene([ball], aovs=("feather_id",)))
    seen = np.unique(out["feather_id"])
    assert seen[0] == -1 and np.isin(seen[1:], ball.feather_id).all() and len(seen) > 100


def test_face_colours_override_material():
    ball = _sphere("ball")
    ball.face_colours = np.tile([0.05, 0.05, 0.9], (len(ball.faces), 1))
    r, g, b, _ = fm.render(_scene([ball]))["rgba"][H // 2, W // 2]
    assert b > 5 * r and b > 5 * g


def test_variation_colours_each_feather_as_colours_module_says():
    material = Material("diffuse", (0.6, 0.5, 0.4), variation=0.9, seed=5)
    left, right = _sphere("l", (-1.1, 0, 0), 0.6, material), _sphere("r", (1.1, 0, 0), 0.6, material)
    left.feather_id, right.feather_id = np.full(len(left.faces), 2), np.full(len(right.faces), 9)
    scene = _scene([left, right])
    expected = feather_colours(material, np.array([2, 9]))
    assert not np.allclose(expected[0], expected[1], atol=0.05)  # the seed gives distinct feathers
    np.testing.assert_array_equal(fm.face_colours(left), np.repeat(expected[:1], len(left.faces), axis=0))
    rgba = fm.render(scene)["rgba"]
    for point, colour in [((-1.1, 0, 0.6), expected[0]), ((1.1, 0, 0.6), expected[1])]:
        y, x = _pixel(scene, point)
        np.testing.assert_allclose(rgba[y - 2 : y + 3, x - 2 : x + 3, :3].mean(axis=(0, 1)), colour, atol=0.06)


@pytest.mark.parametrize("kind", ["principled", "roughplastic"])
def test_other_materials_render_their_colour(kind):
    ball = _sphere("ball", material=Material(kind, (0.1, 0.8, 0.1), roughness=0.4))
    r, g, b, a = fm.render(_scene([ball]))["rgba"][H // 2, W // 2]
    assert g > 3 * r and g > 3 * b and a == 1.0


def test_area_light_emits_towards_its_target():
    towards = Light("area", radiance=(8, 8, 8), position=(0, 0, 3), target=(0, 0, 0), size=1.0)
    away = dataclasses.replace(towards, target=(0, 0, 6))
    lit = fm.render(_scene([_sphere("ball")], lights=[towards]))["rgba"][H // 2, W // 2]
    dark = fm.render(_scene([_sphere("ball")], lights=[away]))["rgba"][H // 2, W // 2]
    assert lit[0] > 0.3 and dark[0] == 0.0 and dark[3] == 1.0


def test_light_shapes_are_invisible_to_camera_and_data_pass():
    # A big emitter square between camera and ball, emitting away from the ball: colour and data
    # passes both look through it (hide_emitters), though it still shadows the ball.
    ball = _sphere("ball", radius=0.5)
    ball.feather_id = np.full(len(ball.faces), 5)
    screen = Light("area", radiance=(5, 5, 5), position=(0, 0, 2), target=(0, 0, 5), size=3.0)
    scene = _scene([ball], lights=[screen, Light("constant")], aovs=("depth", "feather_id"))
    out = fm.render(scene)
    assert out["feather_id"][H // 2, W // 2] == 5
    assert out["depth"][H // 2, W // 2] == pytest.approx(3.5, abs=0.02)
    y, x = _pixel(scene, (0.6, 0.0, 2.0))  # on the square, beside the ball
    assert out["feather_id"][y, x] == -1 and out["depth"][y, x] == scene.camera.far
    assert np.all(out["rgba"][y, x] == 0.0)


def test_directional_light_matches_lambert():
    sun = Light("directional", direction=(0, 0, -1), irradiance=(2, 2, 2))
    r = fm.render(_scene([_sphere("ball")], lights=[sun]))["rgba"][H // 2, W // 2, 0]
    assert r == pytest.approx(RED.colour[0] * 2 / np.pi, rel=0.05)  # albedo * E / pi, facing the sun


def test_to_mitsuba_dict_translates_scene(sphere_scene):
    scene = dataclasses.replace(
        sphere_scene, seed=7, max_depth=3, lights=[Light("constant", radiance=(0.5, 0.5, 0.5)), Light("area")]
    )
    d = fm.to_mitsuba_dict(scene)
    assert d["integrator"] == {"type": "path", "hide_emitters": True, "max_depth": 3}
    s = d["sensor"]
    assert (s["type"], s["fov"], s["fov_axis"]) == ("perspective", 40.0, "x")
    assert (s["film"]["width"], s["film"]["height"], s["film"]["pixel_format"]) == (W, H, "rgba")
    assert s["sampler"] == {"type": "independent", "sample_count": 4, "seed": 7}
    assert d["light_0"] == {"type": "constant", "radiance": {"type": "rgb", "value": [0.5, 0.5, 0.5]}}
    assert type(d["light_1"]).__name__ == "Mesh" and d["light_1"].emitter() is not None
    mesh = d["mesh_0"]
    assert mesh.face_count() == len(sphere_scene.meshes[0].faces)
    np.testing.assert_allclose(
        np.array(fm._mi().traverse(mesh)["vertex_positions"]).reshape(-1, 3), sphere_scene.meshes[0].vertices, atol=1e-6
    )


def test_empty_mesh_is_skipped():
    empty = MeshItem("empty", np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    out = fm.render(_scene([empty, _sphere("ball")]))
    assert out["rgba"][H // 2, W // 2, 3] == 1.0


def test_render_to_exr(tmp_path, sphere_scene):
    path = tmp_path / "frame.exr"
    layers = render_to_exr(Mitsuba(), sphere_scene, path, metadata={"job": "test"})
    ch = read_exr(path)
    assert {"R", "G", "B", "A", "Z", "N.X", "N.Y", "N.Z", "id.feather"} <= set(ch)
    np.testing.assert_allclose(ch["R"], layers["rgba"][:, :, 0], rtol=1e-3, atol=1e-3)
    assert np.array_equal(ch["Z"], layers["depth"])
    assert np.array_equal(ch["id.feather"], layers["feather_id"].astype(np.float32))
    attrs = read_exr_header(path)["attributes"]
    assert attrs["renderer"] == "mitsuba" and attrs["job"] == "test" and attrs["variant"].endswith("_rgb")
    assert [p.name for p in tmp_path.iterdir()] == ["frame.exr"]


def test_unknown_variant_is_refused(sphere_scene):
    with pytest.raises(FarmcoatError, match="variant: unknown 'gpu'"):
        fm.render(sphere_scene, variant="gpu")


def test_zero_resolution_is_refused_before_rendering(sphere_scene):
    with pytest.raises(FarmcoatError, match="scene: width: 0 must be an integer >= 1"):
        fm.render(dataclasses.replace(sphere_scene, width=0))


def test_zero_spp_is_refused(sphere_scene):
    with pytest.raises(FarmcoatError, match="scene: spp: 0 must be an integer >= 1"):
        fm.render(dataclasses.replace(sphere_scene, spp=0))


def test_camera_on_target_is_refused(sphere_scene):
    camera = dataclasses.replace(sphere_scene.camera, target=sphere_scene.camera.origin.copy())
    with pytest.raises(FarmcoatError, match="camera.target: equals camera.origin"):
        fm.render(dataclasses.replace(sphere_scene, camera=camera))


def test_bad_threads_are_refused(sphere_scene):
    with pytest.raises(FarmcoatError, match="threads: 0 must be >= 1"):
        fm.render(sphere_scene, threads=0)


def test_unreadable_envmap_is_one_line(tmp_path, sphere_scene):
    bad = tmp_path / "sky.exr"
    bad.write_bytes(b"not an image" * 10)
    with pytest.raises(FarmcoatError, match="scene: mitsuba: .*envmap") as info:
        fm.render(dataclasses.replace(sphere_scene, lights=[Light("envmap", filename=str(bad))]))
    assert "\n" not in str(info.value)


# -- vane shading (issue 12): patterns from the template's uv, outline and barbs through a mask ----
def _card(material, **kw) -> MeshItem:
    """A flat vaned feather (builtin:covert) facing the camera, 2.4 long, base at y = -1.2."""
    from farmcoat.feather import Template

    tpl = Template.builtin("covert")
    vertices = tpl.vertices * [2.4, 2.4, 0.0] + [0.0, -1.2, 0.0]
    return MeshItem(
        "card", vertices, tpl.faces, material, feather_id=np.zeros(len(tpl.faces), np.int64), uv=tpl.uv, **kw
    )


def _flat(meshes):
    return dataclasses.replace(_scene(meshes), spp=16, max_depth=3)


def test_default_materials_build_the_same_bsdf_as_before():
    per_face = {"type": "mesh_attribute", "name": "face_color"}
    assert fm._bsdf(Material("principled", (0.5, 0.4, 0.3)), per_face=True) == {
        "type": "twosided",
        "bsdf": {"type": "principled", "base_color": per_face, "roughness": 0.5},
    }
    # A mesh with uv but a plain material is not textured.
    d = fm.to_mitsuba_dict(_flat([_card(Material("diffuse", (0.5, 0.5, 0.5)))]))
    assert d["mesh_0"].has_vertex_texcoords() is False


def test_tip_colour_shows_at_the_tip_and_the_base_colour_at_the_base():
    base, tip = (0.1, 0.6, 0.1), (0.9, 0.1, 0.1)
    scene = _flat([_card(Material("diffuse", base, tip_colour=tip, tip_length=0.3))])
    rgba = fm.render(scene)["rgba"]
    near_tip, near_base = rgba[_pixel(scene, (0.0, 1.0, 0.0))], rgba[_pixel(scene, (0.0, -0.6, 0.0))]
    assert near_tip[0] > 3 * near_tip[1]  # red at the tip (uv v = 1 at the image's top)
    assert near_base[1] > 3 * near_base[0]  # green at the base
    np.testing.assert_allclose(near_base[:3], base, atol=0.06)


def test_bars_alternate_along_the_vane():
    barred = Material("diffuse", (0.8, 0.8, 0.8), bars=3, bar_colour=(0.05, 0.05, 0.05))
    scene = dataclasses.replace(_flat([_card(barred)]), width=48, height=96)
    rgba = fm.render(scene)["rgba"]
    column = [rgba[_pixel(scene, (0.0, y, 0.0))][0] for y in np.linspace(-0.9, 1.0, 60)]
    dark = np.asarray(column) < 0.3
    assert 2 <= np.count_nonzero(np.diff(dark.astype(int)) == 1) <= 4  # three bands, give or take the ends


def test_barbs_and_outline_let_the_background_through():
    # A red card in front of a green wall: where the vane is cut, the wall shows. (Mitsuba's alpha
    # counts the card's first hit whatever its opacity, so the colour is what tells.)
    wall = MeshItem(
        "wall",
        np.array([[-3.0, -3, -0.5], [3, -3, -0.5], [3, 3, -0.5], [-3, 3, -0.5]]),
        np.array([[0, 1, 2], [0, 2, 3]]),
        Material("diffuse", (0.05, 0.8, 0.05)),
    )
    red = (0.8, 0.05, 0.05)
    scene = _flat([_card(Material("diffuse", red)), wall])
    solid = fm.render(scene)["rgba"]
    cut = fm.render(_flat([_card(Material("diffuse", red, outline=0.3, barbs=20, barb_gap=1.0)), wall]))["rgba"]
    card = solid[..., 0] > solid[..., 1]  # the card's pixels when it is solid
    assert card.sum() > 100
    # The barbs are finer than a pixel here: the card's pixels mix red and the wall's green.
    through = (cut[..., 1][card].mean() - solid[..., 1][card].mean()) / 0.8
    assert 0.1 < through < 0.7, through
    assert cut[..., 0][card].mean() < 0.9 * solid[..., 0][card].mean()
    # The rachis stays opaque.
    y, x = _pixel(scene, (0.0, 0.0, 0.0))
    assert cut[y, x, 0] > cut[y, x, 1]


def test_pattern_fields_are_validated():
    for material, message in (
        (Material(bars=-1), "bars"),
        (Material(barb_gap=2.0), "barb_gap"),
        (Material(tip_colour=(2.0, 0.0, 0.0)), "tip_colour"),
    ):
        with pytest.raises(FarmcoatError, match=message):
            fm.to_mitsuba_dict(_flat([_card(material)]))
    with pytest.raises(FarmcoatError, match="uv"):
        fm.to_mitsuba_dict(_flat([dataclasses.replace(_card(Material(bars=2)), uv=np.zeros((3, 2)))]))
