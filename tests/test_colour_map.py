"""Colour maps and colour regions: each feather's base colour from the texture under its root (or the
region it grows in), the body textured with the same map, and the bad inputs around them."""

import dataclasses
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from PIL import Image

from farmcoat.animation import load_texcoords
from farmcoat.animation.gltf_write import GlbBuilder
from farmcoat.errors import FarmcoatError
from farmcoat.job import job_hash, load_job
from farmcoat.pipeline import Shot, frame_coat
from farmcoat.render.colours import face_colours
from farmcoat.render.frame import build_scene, split_at_seams
from farmcoat.render.scene import Camera, Material, MeshItem, Scene
from farmcoat.render.texture import read_texture, sample_bilinear, srgb_to_linear
from farmcoat.render.validate import validate_scene
from farmcoat.runner import prepare_shot

ROOT = Path(__file__).resolve().parents[1]

#: The 2x2 test texture, 8-bit sRGB, row 0 at the top of the picture.
TEXELS = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], dtype=np.uint8)
#: The grid's uv: u and v of vertex column i / row j. With a 2x2 texture, 0.25 and 0.75 are texel
#: centres, 0.5 halfway between two and 0 halfway between the last and (repeating) the first.
GRID_U = [0.0, 0.25, 0.5, 0.75]
SEAM_U = 0.9  # the uv that the faces right of column 2 give its vertices
#: Bilinear weights (first, second texel) along u (columns 0, 1) and v (rows 0 = top, 1).
U_WEIGHTS = {0.0: (0.5, 0.5), 0.25: (1.0, 0.0), 0.5: (0.5, 0.5), 0.75: (0.0, 1.0)}
V_WEIGHTS = {0.0: (0.5, 0.5), 0.25: (0.0, 1.0), 0.5: (0.5, 0.5), 0.75: (1.0, 0.0)}


def srgb_decoded(texels):
    """The IEC 61966-2-1 curve, written out here on its own."""
    c = np.asarray(texels, dtype=np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def expected(u, v):
    lin = srgb_decoded(TEXELS)
    (a, b), (c, d) = V_WEIGHTS[v], U_WEIGHTS[u]
    return a * (c * lin[0, 0] + d * lin[0, 1]) + b * (c * lin[1, 0] + d * lin[1, 1])


def grid():
    """A 4x4 grid of vertices in the plane z = 0 (vertex 4 j + i at x = i, y = j), 18 triangles."""
    vertices = np.array([[i, j, 0.0] for j in range(4) for i in range(4)])
    faces = []
    for j in range(3):
        for i in range(3):
            a, b, c, d = 4 * j + i, 4 * j + i + 1, 4 * (j + 1) + i + 1, 4 * (j + 1) + i
            faces += [[a, b, c], [a, c, d]]
    return vertices, np.array(faces)


def write_grid_obj(path, uv=True):
    """The grid as an OBJ with a UV seam down column 2: faces left of it give its vertices
    u = 0.5 (they come first), faces right of it u = SEAM_U."""
    vertices, faces = grid()
    lines = [f"v {x} {y} {z}" for x, y, z in vertices]
    if uv:
        lines += [f"vt {GRID_U[i]} {GRID_U[j]}" for j in range(4) for i in range(4)]
        lines += [f"vt {SEAM_U} {GRID_U[j]}" for j in range(4)]  # vt 17..20
    for j, f in enumerate(faces):
        right = (j // 2) % 3 == 2  # the quad of columns 2-3
        corners = []
        for k in f:
            t = 17 + k // 4 if right and k % 4 == 2 else k + 1
            corners.append(f"{k + 1}/{t}" if uv else f"{k + 1}")
        lines.append("f " + " ".join(corners))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_png(path, texels=TEXELS):
    Image.fromarray(np.asarray(texels, dtype=np.uint8), "RGB").save(path)
    return path


JOB = """name: tex
frames: 1
output: out
seed: 5
body: {mesh: grid.obj}
coats:
  - name: c
    template: builtin:contour
    field: {n1: 0.3, n2: 0.5}
    keys:
      - vertex: 0
        curve: [{frame: 1, direction: [1, 1, 0], length: 0.5}]
render:
  width: 16
  height: 12
  spp: 1
  camera: {origin: [1.5, 1.5, 6], target: [1.5, 1.5, 0]}
  coat_materials:
    c:
      colour: [0.2, 0.3, 0.4]
      colour_map: tex.png
"""


@pytest.fixture
def job_dir(tmp_path):
    write_grid_obj(tmp_path / "grid.obj")
    write_png(tmp_path / "tex.png")
    (tmp_path / "job.yaml").write_text(JOB)
    return tmp_path


def write_job(job_dir, old="", new="", name="job.yaml"):
    assert old in JOB, old
    path = job_dir / name
    path.write_text(JOB.replace(old, new, 1))
    return path


def root_colours_of(job, shot, frame_coats=None):
    """{feather id: its faces' colours (all equal)} of the coat in the frame's scene."""
    coats = frame_coat(shot, 1) if frame_coats is None else frame_coats
    item = build_scene(job, coats, shot.camera(1)).meshes[1]
    colours = face_colours(item)
    out = {}
    for fid in np.unique(item.feather_id):
        rows = colours[item.feather_id == fid]
        assert (rows == rows[0]).all()  # one colour per feather
        out[int(fid)] = rows[0]
    return out


# -- the texture ------------------------------------------------------------------------------------


def test_an_8bit_png_reads_as_linear_srgb_and_samples_bilinearly(tmp_path):
    image = read_texture(write_png(tmp_path / "t.png"))
    np.testing.assert_allclose(image, srgb_decoded(TEXELS), rtol=0, atol=1e-15)
    assert srgb_to_linear(0.5) == pytest.approx(0.21404114, abs=1e-8)
    for u in GRID_U:
        for v in GRID_U:
            np.testing.assert_allclose(sample_bilinear(image, [[u, v]])[0], expected(u, v), rtol=1e-12, atol=1e-15)
    # repeating: a whole period away is the same point
    np.testing.assert_allclose(sample_bilinear(image, [[1.25, -0.25]]), sample_bilinear(image, [[0.25, 0.75]]))


def test_an_exr_colour_map_is_linear(tmp_path):
    from farmcoat.render.exr import write_exr

    rgb = np.array([[[0.5, 2.0, 0.25], [0.0, 0.125, 1.0]]], dtype=np.float32)
    write_exr(tmp_path / "t.exr", {"rgba": np.concatenate([rgb, np.ones((1, 2, 1), np.float32)], axis=-1)}, half=False)
    np.testing.assert_array_equal(read_texture(tmp_path / "t.exr"), rgb.astype(np.float64))


# -- feathers: the colour under the root ------------------------------------------------------------


def test_each_feather_takes_the_texture_at_its_root(job_dir):
    job = load_job(job_dir / "job.yaml")
    shot = Shot(job)
    roots = shot.root_indices[0]
    assert len(roots) == 16
    colours = root_colours_of(job, shot)
    assert sorted(colours) == list(range(16))
    for fid, root in enumerate(roots):
        body_vertex = shot.surface.original[root]
        i, j = body_vertex % 4, body_vertex // 4
        # column 2 lies on the seam: its first corner is in a face left of it, u = 0.5 (not SEAM_U)
        np.testing.assert_allclose(colours[fid], expected(GRID_U[i], GRID_U[j]), rtol=1e-12, atol=1e-15)


def test_strength_mixes_the_map_over_the_colour(job_dir):
    path = write_job(
        job_dir, "      colour_map: tex.png\n", "      colour_map: tex.png\n      colour_map_strength: 0.25\n"
    )
    job = load_job(path)
    shot = Shot(job)
    colours = root_colours_of(job, shot)
    root = shot.surface.original[shot.root_indices[0][5]]
    want = 0.75 * np.array([0.2, 0.3, 0.4]) + 0.25 * expected(GRID_U[root % 4], GRID_U[root // 4])
    np.testing.assert_allclose(colours[5], want, rtol=1e-12)


def test_root_colours_do_not_change_with_culling_or_order(job_dir):
    path = write_job(job_dir, "      colour_map: tex.png\n", "      colour_map: tex.png\n      variation: 0.4\n")
    job = load_job(path)
    shot = Shot(job)
    coats = frame_coat(shot, 1)
    full = root_colours_of(job, shot, coats)
    assert len({tuple(c) for c in full.values()}) > 8  # the variation is on top of the map

    def changed(grown, keep):
        return dataclasses.replace(grown, roots=grown.roots[keep], feathers=grown.feathers[keep], ids=grown.ids[keep])

    grown = coats.grown[0]
    for keep in (np.arange(16)[::-1], np.array([3, 9, 14, 0]), np.arange(16)[np.arange(16) % 3 != 1]):
        other = dataclasses.replace(coats, grown=[changed(grown, keep)])
        part = root_colours_of(job, shot, other)
        assert sorted(part) == sorted(grown.ids[keep].tolist())
        for fid, colour in part.items():
            np.testing.assert_array_equal(colour, full[fid])
    # and the camera's own cull: a view of the grid's left side keeps fewer feathers, same colours
    culled = load_job(
        path,
        {
            "render.visible_only": True,
            "render.camera.origin": [0.3, 1.5, 1.2],
            "render.camera.target": [0.3, 1.5, 0.0],
            "render.camera.fov": 30,
        },
    )
    cshot = Shot(culled)
    seen = root_colours_of(culled, cshot)
    assert 0 < len(seen) < 16
    for fid, colour in seen.items():
        np.testing.assert_array_equal(colour, full[fid])


REGIONS = """      colour_regions:
        - {region: {near: [0, 0, 0], radius: 1.1}, colour: [1, 0, 1]}
        - {region: {indices: [0, 15]}, colour: [0, 1, 1]}
"""


def test_colour_regions_paint_over_the_map_in_order(job_dir):
    path = write_job(job_dir, "      colour_map: tex.png\n", "      colour_map: tex.png\n" + REGIONS)
    job = load_job(path)
    shot = Shot(job)
    colours = root_colours_of(job, shot)
    for fid, root in enumerate(shot.root_indices[0]):
        v = int(shot.surface.original[root])
        if v in (0, 15):  # the later region wins
            want = [0, 1, 1]
        elif v in (1, 4):  # within 1.1 of the origin
            want = [1, 0, 1]
        else:
            want = expected(GRID_U[v % 4], GRID_U[v // 4])
        np.testing.assert_allclose(colours[fid], want, rtol=1e-12, atol=1e-15)


def test_colour_regions_alone_colour_over_the_material_colour(job_dir):
    path = write_job(job_dir, "      colour_map: tex.png\n", REGIONS)
    job = load_job(path)
    assert job.render.coat_materials["c"].colour_map is None
    shot = Shot(job)
    assert shot.texcoords is None  # no map: the mesh's uv is not needed
    colours = root_colours_of(job, shot)
    for fid, root in enumerate(shot.root_indices[0]):
        v = int(shot.surface.original[root])
        want = [0, 1, 1] if v in (0, 15) else [1, 0, 1] if v in (1, 4) else [0.2, 0.3, 0.4]
        np.testing.assert_array_equal(colours[fid], want)


def test_a_gltf_body_gives_its_texcoord_0_with_v_up(job_dir):
    vertices, faces = grid()
    uv = np.array([[GRID_U[i], GRID_U[j]] for j in range(4) for i in range(4)])
    g = GlbBuilder()
    attributes = pygltflib.Attributes(
        POSITION=g.add(vertices.astype(np.float32), bounds=True),
        TEXCOORD_0=g.add(np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]).astype(np.float32)),  # glTF: v down
    )
    prim = pygltflib.Primitive(attributes=attributes, indices=g.add(faces.astype(np.uint16).ravel()))
    g.gltf.meshes.append(pygltflib.Mesh(primitives=[prim]))
    g.gltf.nodes = [pygltflib.Node(mesh=0)]
    g.gltf.scenes = [pygltflib.Scene(nodes=[0])]
    g.gltf.scene = 0
    g.save(job_dir / "grid.glb")
    np.testing.assert_allclose(load_texcoords(job_dir / "grid.glb"), uv[faces], atol=1e-7)
    job = load_job(write_job(job_dir, "mesh: grid.obj", "mesh: grid.glb"))
    shot = Shot(job)
    colours = root_colours_of(job, shot)
    for fid, root in enumerate(shot.root_indices[0]):
        v = int(shot.surface.original[root])
        np.testing.assert_allclose(colours[fid], expected(GRID_U[v % 4], GRID_U[v // 4]), atol=1e-7)


# -- the body -----------------------------------------------------------------------------------------


def test_the_body_is_cut_at_its_seams_and_textured(job_dir):
    path = write_job(job_dir, "  coat_materials:", "  body_material: {colour_map: tex.png}\n  coat_materials:")
    job = load_job(path)
    shot = Shot(job)
    body = build_scene(job, frame_coat(shot, 1), shot.camera(1)).meshes[0]
    assert len(body.vertices) == 16 + 4  # column 2 twice: once for each side of the seam
    np.testing.assert_array_equal(body.material.colour_map, srgb_decoded(TEXELS))
    # every corner keeps the uv its face gives it
    np.testing.assert_array_equal(body.uv[body.faces], shot.texcoords)
    np.testing.assert_array_equal(body.vertices[body.faces], shot.body.rest_vertices[shot.body.faces])
    assert (shot.texcoords[..., 0] == SEAM_U).sum() == 9  # the corners on column 2 of the 6 faces right of it


def test_split_at_seams_keeps_shared_uvs_shared():
    faces = np.array([[0, 1, 2], [2, 1, 3]])
    texcoords = np.array([[[0, 0], [1, 0], [0, 1]], [[0, 1], [1, 0], [1, 1]]], dtype=float)
    vertex, f, uv = split_at_seams(faces, texcoords)
    assert vertex.tolist() == [0, 1, 2, 3] and (f == faces).all()
    texcoords[1, 0] = [0.5, 1]  # vertex 2 now has two uvs
    vertex, f, uv = split_at_seams(faces, texcoords)
    assert vertex.tolist() == [0, 1, 2, 2, 3]
    np.testing.assert_array_equal(uv[f], texcoords)


# -- the renderers --------------------------------------------------------------------------------------


def _textured_quad():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    uv = vertices[:, :2].copy()
    return vertices, faces, uv


def test_mitsuba_reads_the_body_map_as_the_feathers_sampler_does():
    mi = pytest.importorskip("mitsuba")
    from farmcoat.render import mitsuba as fm

    fm._mi()
    image = srgb_decoded(np.random.default_rng(3).integers(0, 256, (5, 7, 3)))
    texture = mi.load_dict(fm._colour_map(image))
    rng = np.random.default_rng(4)
    uv = rng.uniform(-0.5, 1.5, (64, 2))
    si = mi.SurfaceInteraction3f()
    si.uv = mi.Point2f(uv[:, 0].astype(np.float32), uv[:, 1].astype(np.float32))
    got = np.asarray(texture.eval(si)).T  # (3, N) lanes
    np.testing.assert_allclose(got, sample_bilinear(image, uv.astype(np.float32)), atol=1e-5)


def test_mitsuba_and_our_sampler_agree_with_mitsubas_own_obj_and_png_reader(tmp_path):
    mi = pytest.importorskip("mitsuba")
    from farmcoat.render import mitsuba as fm

    fm._mi()
    obj = write_grid_obj(tmp_path / "grid.obj")
    rng = np.random.default_rng(5)
    png = write_png(tmp_path / "t.png", rng.integers(0, 256, (6, 5, 3)))
    # Mitsuba's obj loader turns v round for its bitmaps; the colour map does the same
    shape = mi.load_dict({"type": "obj", "filename": str(obj)})
    texture = mi.load_dict({"type": "bitmap", "filename": str(png)})
    uv = rng.uniform(0.05, 0.95, (50, 2))
    si = mi.SurfaceInteraction3f()
    si.uv = mi.Point2f(uv[:, 0].astype(np.float32), (1.0 - uv[:, 1]).astype(np.float32))
    theirs = np.asarray(texture.eval(si)).T
    np.testing.assert_allclose(theirs, sample_bilinear(read_texture(png), uv), atol=2e-3)
    # and the obj's texcoords as Mitsuba reads them are ours with v turned round
    params = mi.traverse(shape)
    theirs_uv = np.asarray(params["vertex_texcoords"], dtype=np.float64).reshape(-1, 2)
    ours = load_texcoords(obj).reshape(-1, 2)
    assert {(round(u, 5), round(v, 5)) for u, v in theirs_uv.tolist()} == {
        (round(u, 5), round(1.0 - v, 5)) for u, v in ours.tolist()
    }


def pov_rgb(colour) -> str:
    return "rgb <{:.9g},{:.9g},{:.9g}>".format(*colour)


def test_povray_colours_the_mapped_body_per_vertex():
    from farmcoat.render.povray import to_pov

    vertices, faces, uv = _textured_quad()
    image = srgb_decoded(TEXELS)
    item = MeshItem("body", vertices, faces, Material(colour_map=image), uv=uv)
    cam = Camera(origin=np.array([0.5, 0.5, 3.0]), target=np.array([0.5, 0.5, 0.0]), up=np.array([0, 1.0, 0]))
    text = to_pov(Scene(meshes=[item], camera=cam, width=8, height=8, spp=1))
    unique, which = np.unique(sample_bilinear(image, uv), axis=0, return_inverse=True)
    for c in unique:
        assert pov_rgb(c) in text
    assert "<0,1,2>,{},{},{}".format(*which.reshape(-1)[[0, 1, 2]]) in text  # a texture per corner


def test_both_renderers_get_the_same_feather_colours_from_the_scene(job_dir):
    job = load_job(
        write_job(job_dir, "      colour_map: tex.png\n", "      colour_map: tex.png\n      variation: 0.3\n")
    )
    shot = Shot(job)
    item = build_scene(job, frame_coat(shot, 1), shot.camera(1)).meshes[1]
    from farmcoat.render.povray import to_pov

    text = to_pov(build_scene(job, frame_coat(shot, 1), shot.camera(1)))
    for c in np.unique(face_colours(item), axis=0):
        assert pov_rgb(c) in text


# -- bad input ------------------------------------------------------------------------------------------


def one_line(exc_info):
    message = str(exc_info.value)
    assert "\n" not in message
    return message


def line_of(snippet):
    return JOB[: JOB.index(snippet)].count("\n") + 1


def test_a_missing_colour_map_names_the_file_field_and_line(job_dir):
    path = write_job(job_dir, "colour_map: tex.png", "colour_map: nowhere.png")
    with pytest.raises(FarmcoatError) as info:
        load_job(path)
    message = one_line(info)
    assert f"job.yaml:{line_of('colour_map: tex.png')}:" in message
    assert "render.coat_materials.c.colour_map" in message and "nowhere.png" in message


def test_a_colour_map_that_is_no_image_names_the_file_field_and_line(job_dir):
    (job_dir / "tex.png").write_text("not a picture\n")
    with pytest.raises(FarmcoatError) as info:
        prepare_shot(job_dir / "job.yaml")
    message = one_line(info)
    assert f"job.yaml:{line_of('colour_map: tex.png')}:" in message
    assert (
        "render.coat_materials.c.colour_map" in message and "tex.png" in message and "not a readable image" in message
    )


def test_farmcoat_validate_refuses_a_bad_colour_map_in_one_line(job_dir):
    from click.testing import CliRunner

    from farmcoat.cli import main

    (job_dir / "tex.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    result = CliRunner().invoke(main, ["validate", str(job_dir / "job.yaml")], catch_exceptions=False)
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 2 and len(lines) == 1, result.output
    assert "Traceback" not in result.output
    assert "render.coat_materials.c.colour_map" in lines[0] and "tex.png: colour map: not a readable image" in lines[0]


def test_an_exr_without_colour_is_refused(tmp_path):
    from farmcoat.render.exr import write_exr

    write_exr(tmp_path / "z.exr", {"depth": np.ones((2, 2), np.float32)})
    with pytest.raises(FarmcoatError, match=r"z.exr: colour map: no R, G, B or Y channels"):
        read_texture(tmp_path / "z.exr")


def test_a_body_without_uv_names_the_mesh_field_and_line(job_dir):
    write_grid_obj(job_dir / "grid.obj", uv=False)
    with pytest.raises(FarmcoatError) as info:
        Shot(load_job(job_dir / "job.yaml"))
    message = one_line(info)
    assert f"job.yaml:{line_of('colour_map: tex.png')}:" in message
    assert "render.coat_materials.c.colour_map" in message and "grid.obj has no texture coordinates" in message


def test_colour_regions_on_the_body_are_refused(job_dir):
    path = write_job(
        job_dir,
        "  coat_materials:",
        "  body_material:\n    colour_regions: [{region: {indices: [0]}, colour: [1, 0, 0]}]\n  coat_materials:",
    )
    with pytest.raises(FarmcoatError) as info:
        load_job(path)
    message = one_line(info)
    assert "render.body_material.colour_regions" in message and "the body takes a colour_map" in message


def test_a_strength_without_a_map_is_refused(job_dir):
    path = write_job(job_dir, "      colour_map: tex.png\n", "      colour_map_strength: 0.5\n")
    with pytest.raises(FarmcoatError, match=r"colour_map_strength: needs a colour_map"):
        load_job(path)


def test_a_colour_region_vertex_out_of_range_names_its_line(job_dir):
    path = write_job(
        job_dir, "      colour_map: tex.png\n", "      colour_regions: [{region: {indices: [99]}, colour: [1, 0, 0]}]\n"
    )
    with pytest.raises(FarmcoatError) as info:
        Shot(load_job(path))
    message = one_line(info)
    assert "render.coat_materials.c.colour_regions[0].region.indices" in message and "99 is out of range" in message


def test_scene_checks_base_colours_and_a_map_without_uv():
    vertices, faces, uv = _textured_quad()
    cam = Camera(origin=np.array([0.5, 0.5, 3.0]), target=np.array([0.5, 0.5, 0.0]), up=np.array([0, 1.0, 0]))
    bad = MeshItem("m", vertices, faces, base_colours=np.ones((3, 3)))
    with pytest.raises(FarmcoatError, match=r"base_colours: must be \(2, 3\)"):
        validate_scene(Scene(meshes=[bad], camera=cam))
    unplaced = MeshItem("m", vertices, faces, Material(colour_map=np.ones((2, 2, 3))))
    with pytest.raises(FarmcoatError, match=r"uv: a material with a colour_map needs the mesh's uv"):
        validate_scene(Scene(meshes=[unplaced], camera=cam))


# -- the job hash -----------------------------------------------------------------------------------------


def test_the_texture_is_part_of_the_job_hash(job_dir):
    before = job_hash(load_job(job_dir / "job.yaml"))
    write_png(job_dir / "tex.png", TEXELS[::-1])
    assert job_hash(load_job(job_dir / "job.yaml")) != before
    plain = job_hash(load_job(write_job(job_dir, "      colour_map: tex.png\n", "", name="plain.yaml")))
    defaults = job_hash(
        load_job(
            write_job(
                job_dir,
                "      colour_map: tex.png\n",
                "      colour_map_strength: 1.0\n      colour_regions: []\n",
                name="defaults.yaml",
            )
        )
    )
    assert plain == defaults  # the new fields at their defaults leave a job's hash as it was
