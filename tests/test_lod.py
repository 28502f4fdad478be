"""Level of detail by camera (farmcoat.lod, Shot.lod_levels) and barb curves in renders."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from farmcoat.barbs import feather_curves, write_curve_file
from farmcoat.camera import Camera
from farmcoat.errors import FarmcoatError
from farmcoat.feather import Template
from farmcoat.job import job_hash, load_job
from farmcoat.lod import ALPHA, BARBS, CARD, choose_levels, projected_size
from farmcoat.pipeline import Shot, frame_coat

ROOT = Path(__file__).resolve().parents[1]
WING = ROOT / "scenes" / "wing" / "wing.glb"

# The wing folding, seen by a camera that flies in from far away: the feathers' sizes on screen
# change a lot over the shot.
JOB = f"""
name: lodtest
frames: 1-48x6
output: out
body: {{mesh: {WING}, animation: fold}}
coats:
  - name: contour
    template: builtin:vane_contour
    roots: {{count: 150}}
    field: {{n1: 0.5, n2: 0.05, k1: 8, k2: 8, b: 0.01}}
    keys:
      - near: [0.2, 0.1, 0.0]
        curve: [{{frame: 1, direction: [0.3, 0, -1], length: 0.25}}]
      - near: [2.8, 0.05, -0.2]
        curve: [{{frame: 1, direction: [1, 0, -0.6], length: 0.3}}]
  - name: quills
    template: builtin:quill
    roots: {{count: 40}}
    field: {{n1: 0.5, n2: 0.05, k1: 8, k2: 8, b: 0.01}}
    keys:
      - near: [1.5, 0.0, -0.7]
        curve: [{{frame: 1, direction: [0.3, 0, -1], length: 0.4}}]
render:
  width: 48
  height: 36
  spp: 4
  aovs: [feather_id]
  camera:
    origin: [{{frame: 1, value: [1.5, 9.0, 1.0]}}, {{frame: 48, value: [1.5, 2.2, 0.2]}}]
    target: [1.5, 0.0, -0.3]
    fov: 40
  lights: [{{type: constant, radiance: [1, 1, 1]}}]
  coat_materials:
    contour:
      {{type: diffuse, colour: [0.6, 0.3, 0.1], variation: 0.2, tip_colour: [0.9, 0.9, 0.8], outline: 0.2,
       barbs: 12}}
  lod:
    contour: {{alpha_px: 13, barb_px: 18, barbs: 8}}
    quills: {{alpha_px: 0, barb_px: 20, curve: linear}}
"""


@pytest.fixture(scope="module")
def job_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("lod") / "job.yaml"
    path.write_text(JOB)
    return path


def test_projected_size_is_the_spheres_diameter_in_pixels():
    camera = Camera(origin=np.array([0.0, 0.0, 10.0]), target=np.zeros(3), fov=90.0)
    centres = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 5.0], [50.0, 0.0, 0.0], [0.0, 0.0, 20.0], [0.0, 0.0, 9.9]])
    size = projected_size(camera, 200, 100, centres, [1.0, 1.0, 1.0, 1.0, 1.0])
    focal = 100.0  # half the width over tan(45 degrees)
    assert size[0] == pytest.approx(2 * focal / 10) and size[1] == pytest.approx(2 * focal / 5)
    assert size[2] == 0 and size[3] == 0  # outside the view, behind the camera
    assert size[4] == pytest.approx(2 * focal)  # round the camera: as large as it gets
    with pytest.raises(FarmcoatError, match="radii"):
        projected_size(camera, 200, 100, centres, [1.0, -1.0, 1.0, 1.0, 1.0])


def test_levels_by_thresholds():
    levels = choose_levels([0, 3, 5, 9, 10, 100], alpha_px=5, barb_px=10)
    assert levels.tolist() == [CARD, CARD, ALPHA, ALPHA, BARBS, BARBS]
    assert choose_levels([0, 1e9], 0, None).tolist() == [ALPHA, ALPHA]
    with pytest.raises(FarmcoatError, match="alpha_px <= barb_px"):
        choose_levels([1.0], 10, 5)


@pytest.mark.slow
def test_a_feathers_level_is_the_same_at_every_frame_and_in_any_process(job_path):
    shot = Shot(load_job(job_path))
    frames = shot.job.frame_list()
    for i, coat in enumerate(shot.job.coats):
        levels = shot.lod_levels(i)
        roots = shot.root_indices[i]
        assert (levels[roots] >= 0).all() and (np.delete(levels, roots) == -1).all()
        seen = {}
        for frame in reversed(frames):  # any order
            got = frame_coat(shot, frame).levels[i]
            seen[frame] = got
            assert np.array_equal(got, levels[roots])
        # a shot made for one frame alone (another process) chooses the same
        alone = Shot(load_job(job_path), frames=[frames[2]])
        assert np.array_equal(frame_coat(alone, frames[2]).levels[i], seen[frames[2]])
        assert len(np.unique(levels[roots])) >= 2, coat.name  # the test job has feathers at several levels
    # the largest size over the shot: the camera ends close, so barbs where any frame is close
    assert (shot.lod_levels(0)[shot.root_indices[0]] == BARBS).any()


def test_sizes_follow_keys_that_grow_over_the_shot(job_path):
    """Feathers are sized by their largest key state, not the first frame's: quills whose key grows
    three times over the shot get the levels of quills that large throughout."""
    grown = {"frame": 43, "direction": [0.3, 0, -1], "length": 1.2}  # 43: the job's last frame
    growing = [{"frame": 1, "direction": [0.3, 0, -1], "length": 0.4}, grown]
    levels = {
        name: Shot(load_job(job_path, overrides={"coats.1.keys.0.curve": curve})).lod_levels(1)
        for name, curve in (("growing", growing), ("large", [{**grown, "frame": 1}]))
    }
    small = Shot(load_job(job_path)).lod_levels(1)
    assert np.array_equal(levels["growing"], levels["large"])
    assert (levels["growing"] == BARBS).sum() > (small == BARBS).sum()


def test_levels_do_not_depend_on_culling(job_path):
    narrow = {"render.camera.fov": 12}  # a narrow view, so that the cull drops feathers
    full = Shot(load_job(job_path, overrides=narrow))
    culled = Shot(load_job(job_path, overrides={**narrow, "render.visible_only": True}))
    frame = 48
    a, b = frame_coat(full, frame), frame_coat(culled, frame)
    for i in range(2):
        ids = b.grown[i].ids
        assert len(ids) < len(a.grown[i].ids)  # the cull dropped feathers
        assert np.array_equal(b.levels[i], a.levels[i][ids])


def test_the_job_option_and_its_errors(job_path, tmp_path):
    text = job_path.read_text()
    plain = tmp_path / "plain.yaml"
    plain.write_text(text.split("  lod:\n")[0])
    empty = tmp_path / "empty.yaml"
    empty.write_text(text.split("  lod:\n")[0] + "  lod: {}\n")
    assert job_hash(load_job(plain)) == job_hash(load_job(empty))  # no lod: the hash of a job without the field
    assert frame_coat(Shot(load_job(plain)), 1).levels == [None, None]
    cases = {
        "    contour: {alpha_px: 13, barb_px: 18, barbs: 8}": (
            "    contur: {alpha_px: 2}",
            r"render\.lod\.contur: no coat is named 'contur' \(did you mean 'contour'\?\)",
        ),
        "    quills: {alpha_px: 0, barb_px: 20, curve: linear}": (
            "    quills: {alpha_px: 9, barb_px: 3}",
            r"render\.lod\.quills\.alpha_px: alpha_px must not exceed barb_px \(9 > 3\)",
        ),
    }
    for old, (new, message) in cases.items():
        bad = tmp_path / "bad.yaml"
        bad.write_text(text.replace(old, new))
        with pytest.raises(FarmcoatError, match=message):
            load_job(bad)
    bad.write_text(text.replace("  width: 48", "  renderer: povray\n  width: 48"))
    with pytest.raises(FarmcoatError, match=r"render\.lod\.contour\.barb_px: barb curves need the mitsuba renderer"):
        load_job(bad)
    bad.write_text(text.replace("curve: linear", "curve: cubic"))
    with pytest.raises(FarmcoatError, match=r"render\.lod\.quills\.curve"):
        load_job(bad)


@pytest.mark.slow
def test_barb_level_feathers_render_as_curves_with_their_ids(job_path):
    from farmcoat.render import mitsuba
    from farmcoat.render.frame import build_scene

    job = load_job(job_path)
    shot = Shot(job)
    frame = 43
    coats = frame_coat(shot, frame)
    scene = build_scene(job, coats, shot.camera(frame))
    names = {c.name for c in scene.curves}
    assert names == {"contour/barbs", "contour/rachis", "quills/strands"}
    barbs = next(c for c in scene.curves if c.name == "contour/barbs")
    # their feather ids: the barb-level feathers of the coat, each with 2 x 8 barbs
    level = coats.levels[0]
    want = coats.grown[0].ids[level == BARBS]
    assert np.array_equal(np.unique(barbs.feather_id), np.sort(want))
    assert len(barbs.points) <= 16 * len(want) and barbs.colours.shape == (len(barbs.points) * barbs.segments, 3)
    # the cards of the other levels: the plain ones without the alpha, the alpha ones with it
    cards = [m for m in scene.meshes if m.name == "contour"]
    assert sorted(m.material.cut for m in cards) == sorted(
        {CARD: False, ALPHA: True}[lv] for lv in set(level) - {BARBS}
    )
    faces = sum(len(m.faces) for m in cards)
    assert faces == (level != BARBS).sum() * len(shot.templates[0].faces)
    layers = mitsuba.render(scene)
    fid = layers["feather_id"]
    # curves are drawn: pixels of barb-level feathers (barbs, and strands for the quills) carry their ids
    quill_ids = coats.grown[1].ids[coats.levels[1] == BARBS] + coats.grown[0].placed
    on_barbs = np.isin(fid, want)
    on_quills = np.isin(fid, quill_ids)
    assert on_barbs.sum() >= 10 and on_quills.sum() >= 3
    assert layers["rgba"][..., 3][on_barbs].mean() > 0.5  # thin barbs: most samples there hit them too
    # without the curves those pixels show something else
    bare = mitsuba.render(dataclasses.replace(scene, curves=[]))["feather_id"]
    assert not np.isin(bare, want).any() and not np.isin(bare, quill_ids).any()


@pytest.mark.slow
def test_mitsuba_reads_the_curve_file_as_the_scene_builds_the_curves(tmp_path):
    import mitsuba as mi

    from farmcoat.render.mitsuba import _mi, build_curves
    from farmcoat.render.scene import CurveItem, Material

    template = Template.builtin("covert")
    P = template.vertices[None] * 2.0 + np.array([-1.0, -1.0, 0.0])
    curves = feather_curves(template, P, 2.0, barbs=6)["barbs"]
    _mi()
    sensor = {
        "type": "perspective",
        "fov": 40,
        "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0]),
        "film": {"type": "hdrfilm", "width": 48, "height": 36, "rfilter": {"type": "box"}},
    }
    images = []
    path = write_curve_file(tmp_path / "barbs.txt", curves)
    for shape in (
        mi.load_dict({"type": "bsplinecurve", "filename": str(path)}),
        build_curves(CurveItem("barbs", curves.points, curves.radii, "bspline", Material())),
    ):
        scene = mi.load_dict(
            {
                "type": "scene",
                "integrator": {"type": "direct", "hide_emitters": True},
                "sensor": sensor,
                "c": shape,
                "l": {"type": "constant"},
            }
        )
        images.append(np.array(mi.render(scene, spp=4, seed=1)))
    covered = images[0][..., 0] > 0
    assert covered.sum() > 20
    assert np.allclose(images[0], images[1], atol=1e-5)


def test_bad_curves_in_a_scene_are_one_line():
    from farmcoat.render.povray import to_pov
    from farmcoat.render.scene import CurveItem, Scene
    from farmcoat.render.validate import validate_scene

    P = np.zeros((2, 5, 3))
    P[..., 1] = np.linspace(0, 1, 5)
    good = CurveItem("c", P, np.full((2, 5), 0.1), feather_id=np.array([0, 1]), colours=np.ones((2, 3)))
    camera = Camera(origin=np.array([0.0, 0.5, 4.0]), target=np.array([0.0, 0.5, 0.0]))
    validate_scene(Scene(meshes=[], camera=camera, curves=[good]))
    cases = [
        (dict(basis="cubic"), r"curves\[0\] \(c\)\.basis: unknown 'cubic'"),
        (dict(points=P[:, :3]), r"\.points: shape \(2, 3, 3\) is not \(C, K, 3\) with K >= 4 for bspline"),
        (dict(radii=np.ones((2, 4))), r"\.radii: shape \(2, 4\) is not \(2, 5\)"),
        (dict(radii=np.full((2, 5), -1.0)), "radii finite and >= 0"),
        (dict(feather_id=np.array([0])), r"\.feather_id: shape \(1,\)"),
        (dict(colours=np.ones((3, 3))), r"\.colours: must be \(2 or 4, 3\)"),
        (dict(motion=np.zeros((2, 4, 2))), r"\.motion: must be \(2, 5, 2\) finite values"),
        (dict(motion=np.full((2, 5, 2), np.nan)), r"\.motion: must be \(2, 5, 2\) finite values"),
    ]
    for change, message in cases:
        bad = dataclasses.replace(good, **change)
        with pytest.raises(FarmcoatError, match=message):
            validate_scene(Scene(meshes=[], camera=camera, curves=[bad]))
    with pytest.raises(FarmcoatError, match=r"POV-Ray draws no curves \(c\)"):
        to_pov(Scene(meshes=[], camera=camera, curves=[good]))


def test_barb_curves_go_to_usd_as_basis_curves(job_path, tmp_path):
    from pxr import Usd, UsdGeom

    from farmcoat.render.curves import coat_curves, job_curve_settings
    from farmcoat.usd import write_frame_usd

    job = load_job(job_path)
    coats = frame_coat(Shot(job), 43)
    barbs = coat_curves(coats, job_curve_settings(job))
    path = write_frame_usd(tmp_path / "f.usd", coats, exports=["barbs"], barbs=barbs)
    stage = Usd.Stage.Open(str(path))
    assert not stage.GetPrimAtPath("/Shot/Coats")  # only what was asked for
    tiers = len(np.unique(Template.builtin("quill").layer_of))  # a strand: one point a layer
    for coat, kind, curve_type, count in (("contour", "barbs", "cubic", 8), ("quills", "strands", "linear", tiers)):
        curves, ids = barbs[coat][kind]  # a barb: 6 points on the vane and a mirror point at each end
        prim = UsdGeom.BasisCurves(stage.GetPrimAtPath(f"/Shot/Barbs/{coat}/{kind}"))
        t = Usd.TimeCode(43)
        counts = np.asarray(prim.GetCurveVertexCountsAttr().Get(t))
        assert len(counts) == len(curves) and (counts == count).all()
        assert prim.GetTypeAttr().Get() == curve_type and prim.GetBasisAttr().Get() == "bspline"
        widths = np.asarray(prim.GetWidthsAttr().Get(t))
        assert prim.GetWidthsInterpolation() == "vertex"  # one width per control point
        # (for linear curves varying is the same size, and USD names that first)
        assert prim.ComputeInterpolationForSize(len(widths), t) == ("vertex" if curve_type == "cubic" else "varying")
        assert np.allclose(widths, 2 * curves.radii.reshape(-1), rtol=1e-6)
        assert np.allclose(np.asarray(prim.GetPointsAttr().Get(t)), curves.points.reshape(-1, 3), atol=1e-6)
        fid = UsdGeom.PrimvarsAPI(prim.GetPrim()).GetPrimvar("feather_id")
        assert fid.GetInterpolation() == "uniform" and np.array_equal(np.asarray(fid.Get(t)), ids)
    # the barb-level feathers only, with the frame's ids (the quills' offset by the contour's)
    assert set(np.unique(barbs["contour"]["barbs"][1])) == set(coats.grown[0].ids[coats.levels[0] == BARBS])
    assert barbs["quills"]["strands"][1].min() >= coats.grown[0].placed


@pytest.mark.slow
def test_scalar_and_llvm_variants_draw_the_same_curves_with_the_same_ids():
    from farmcoat.render import mitsuba
    from farmcoat.render.scene import CurveItem, Light, Material, Scene

    P = np.zeros((4, 6, 3))
    P[..., 1] = np.linspace(-1, 1, 6)
    P[..., 0] = np.linspace(-0.6, 0.6, 4)[:, None]
    colours = np.eye(4, 3) + 0.1
    item = CurveItem("c", P, np.full((4, 6), 0.1), material=Material(), feather_id=np.arange(4) + 5, colours=colours)
    scene = Scene(
        meshes=[],
        camera=Camera(origin=np.array([0.0, 0.0, 4.0]), target=np.zeros(3)),
        lights=[Light("constant")],
        width=24,
        height=18,
        spp=1,
        aovs=("feather_id", "motion"),
        curves=[item],
    )
    ids = {}
    for variant in ("scalar_rgb", "llvm_ad_rgb"):  # scalar reads the curves from a file, llvm from buffers
        layers = mitsuba.render(scene, variant=variant)
        ids[variant] = layers["feather_id"]
        assert not layers["motion"].any()  # curves without motion: 0
    for v, found in ids.items():
        assert set(np.unique(found)) == {-1, 5, 6, 7, 8}, v
    # the same curves, seen by different samples: nearly the same pixels
    assert (ids["scalar_rgb"] == ids["llvm_ad_rgb"]).mean() > 0.9


def test_a_coat_mesh_splits_by_level_with_its_arrays_and_colours():
    from types import SimpleNamespace

    from farmcoat.coat import Coat
    from farmcoat.job import LodSpec
    from farmcoat.render.colours import face_colours
    from farmcoat.render.curves import split_by_level
    from farmcoat.render.scene import Material, MeshItem

    template = Template.builtin("vane_contour")
    P = np.stack([template.vertices + [3.0 * m, 0, 0] for m in range(3)])
    coat = Coat.from_feathers(P, template, ids=[10, 11, 12], placed=13)
    T, J = len(template.faces), len(template.vertices)
    base = np.repeat(np.array([[0.2, 0.3, 0.4], [0.5, 0.1, 0.1], [0.1, 0.6, 0.2]]), T, axis=0)
    material = Material(colour=(0.5, 0.5, 0.5), variation=0.3, seed=7, outline=0.2, barbs=10, barb_gap=0.4)
    item = MeshItem(
        "c",
        coat.vertices,
        coat.faces,
        material,
        feather_id=coat.feather_id,
        base_colours=base,
        uv=np.tile(template.uv, (3, 1)),
        motion=np.arange(3 * J * 2, dtype=float).reshape(-1, 2),
    )
    grown = SimpleNamespace(
        spec=SimpleNamespace(template=template, scale=2.0),
        scales=np.array([1.0, 1.5, 0.5]),
        roots=np.arange(3),
        feathers=P,
    )
    meshes, curves = split_by_level(item, grown, np.array([2, 0, 1]), LodSpec())
    card, alpha = meshes  # the card level first, then the alpha level
    assert not card.material.cut and alpha.material.cut and alpha.material == material
    assert np.array_equal(card.vertices, P[1]) and np.array_equal(alpha.vertices, P[2])
    assert np.array_equal(card.faces, template.faces) and (card.feather_id == 11).all()
    assert np.array_equal(alpha.motion, item.motion[2 * J : 3 * J]) and np.array_equal(alpha.uv, template.uv)
    assert np.array_equal(alpha.base_colours, base[2 * T : 3 * T])
    # feather 10's barbs: 10 a vane (the material's), their colour the one its card would have had
    barbs = next(c for c in curves if c.name == "c/barbs")
    assert (barbs.feather_id == 10).all() and len(barbs.points) == 20
    assert np.allclose(barbs.colours, face_colours(item)[0])
    assert barbs.radii.max() == pytest.approx(feather_curves(template, P[:1], 2.0, 10, 0.6)["barbs"].radii.max())
    # a mesh with motion gives its curves motion: 0 alone, with the next frame's feathers their points' motion
    assert all(c.motion.shape == (*c.points.shape[:2], 2) and not c.motion.any() for c in curves)
    later = P + [0.5, -0.25, 1.0]
    _, moving = split_by_level(item, grown, np.array([2, 0, 1]), LodSpec(), later, lambda a, b: (b - a)[..., :2])
    for c in moving:
        np.testing.assert_allclose(c.motion, np.broadcast_to([0.5, -0.25], c.motion.shape), atol=1e-12)
    still = dataclasses.replace(item, motion=None)
    assert all(c.motion is None for c in split_by_level(still, grown, np.array([2, 0, 1]), LodSpec(), later)[1])


# -- motion vectors on curves -----------------------------------------------------------------------------
def _curve_points_and_motion(item, n=32):
    """``n`` points per segment along each curve of ``item`` and the motion there: its control
    points' combined by the basis (as the renderer draws the points), ((C, S*n, 3), (C, S*n, 2))."""
    t = (np.arange(n) + 0.5) / n
    if item.basis == "linear":
        w = np.stack([1 - t, t], axis=1)
    else:
        w = np.stack([(1 - t) ** 3, 3 * t**3 - 6 * t**2 + 4, -3 * t**3 + 3 * t**2 + 3 * t + 1, t**3], axis=1) / 6
    window = np.arange(item.segments)[:, None] + np.arange(w.shape[1])  # each segment's control points
    points = np.einsum("tk,cskd->cstd", w, np.asarray(item.points)[:, window])
    motion = np.einsum("tk,cskd->cstd", w, np.asarray(item.motion)[:, window])
    return points.reshape(len(item.points), -1, 3), motion.reshape(len(item.points), -1, 2)


@pytest.mark.parametrize("variant", ["llvm_ad_rgb", "scalar_rgb", pytest.param("cuda_ad_rgb", marks=pytest.mark.gpu)])
def test_a_curve_moved_by_a_known_amount_carries_that_motion(variant):
    """Two straight curves along x in the plane z = 0, seen square on: the neighbour frame has them
    stretched by ``s`` and shifted by ``(dx, dy)``, so a point at x moves f/d ((s - 1) x + dx)
    pixels right and f/d dy up (f the focal length in pixels, d the depth): along the curve the
    motion changes, so it is checked at each pixel against where the pixel's hit lies."""
    from farmcoat.render import mitsuba
    from farmcoat.render.frame import screen_motion
    from farmcoat.render.scene import CurveItem, Light, Scene
    from farmcoat.render.variant import cuda_status

    if variant.startswith("cuda") and not cuda_status()[0]:
        pytest.skip(f"no CUDA here: {cuda_status()[1]}")
    W, H, depth = 32, 24, 4.0
    camera = Camera(origin=np.array([0.0, 0.0, depth]), target=np.zeros(3), fov=40.0)
    pixels = (W / 2) / np.tan(np.radians(20.0)) / depth  # pixels per world unit at z = 0
    s, dx, dy = 1.2, 0.1, 0.05
    items = []
    for i, (basis, y) in enumerate((("linear", 0.45), ("bspline", -0.45))):
        P = np.zeros((1, 6, 3))
        P[0, :, 0], P[0, :, 1] = np.linspace(-1.0, 1.0, 6), y
        moved = P * [s, 1.0, 1.0] + [dx, dy, 0.0]
        motion = screen_motion(camera, W, H, P, camera, moved).reshape(1, 6, 2)
        items.append(CurveItem(basis, P, np.full((1, 6), 0.1), basis, feather_id=np.array([i]), motion=motion))
    ends = {0: (-1.0, 1.0), 1: (-0.6, 0.6)}  # the B-spline runs from its second to its last but one point
    scene = Scene(
        meshes=[],
        camera=camera,
        lights=[Light("constant")],
        width=W,
        height=H,
        spp=1,
        aovs=("feather_id", "motion", "position"),
        curves=items,
    )
    layers = mitsuba.render(scene, variant=variant)
    fid, motion, P = layers["feather_id"], layers["motion"], layers["position"]
    for i, (lo, hi) in ends.items():
        on = fid == i
        assert on.sum() >= 15, (i, on.sum())
        x = np.clip(P[on][:, 0], lo, hi)  # past a polyline's ends (its round caps) the motion is its end's
        np.testing.assert_allclose(motion[on][:, 0], pixels * ((s - 1) * x + dx), atol=2e-3)
        np.testing.assert_allclose(motion[on][:, 1], -pixels * dy, atol=2e-3)
    assert (motion[fid == -1] == 0).all()


@pytest.fixture(scope="module")
def moving_frame(job_path):
    """The job's frame 43 with the motion AOV, its coats and its neighbour frame (44)."""
    from farmcoat.runner import motion_neighbour

    job = load_job(job_path, overrides={"render.aovs": ["feather_id", "motion", "position"]})
    shot = Shot(job)
    coats = frame_coat(shot, 43)
    return job, shot, coats, motion_neighbour(shot, 43, coats)


def test_barb_curves_move_with_their_feathers(moving_frame):
    from scipy.ndimage import binary_dilation

    from farmcoat.camera import project
    from farmcoat.render import mitsuba
    from farmcoat.render.curves import job_curve_settings
    from farmcoat.render.frame import build_scene

    job, shot, coats, neighbour = moving_frame
    other, next_camera, step = neighbour
    camera = shot.camera(43)
    W, H = job.render.width, job.render.height
    scene = build_scene(job, coats, camera, neighbour)
    # each control point moves as its point does: the same curves on the neighbour's feathers, projected
    settings = job_curve_settings(job)
    for index, grown in enumerate(coats.grown):
        selected = coats.levels[index] == BARBS
        scales = grown.scales[grown.roots[selected]] * float(grown.spec.scale)
        later = feather_curves(
            grown.spec.template, other.grown[index].feathers[selected], scales, *settings[grown.spec.name]
        )
        for kind, curves in later.items():
            item = next(c for c in scene.curves if c.name == f"{grown.spec.name}/{kind}")
            now = project(camera, W, H, item.points.reshape(-1, 3))[0]
            then = project(next_camera, W, H, curves.points.reshape(-1, 3))[0]
            np.testing.assert_allclose(item.motion.reshape(-1, 2), (then - now) / step, atol=1e-9)
            assert np.abs(item.motion).max() > 0.5  # the wing folds and the camera flies in: a pixel or so
    # rendered: a curve pixel's motion is the motion at the nearest point on its feather's curves
    layers = mitsuba.render(scene)
    fid, motion, P = layers["feather_id"], layers["motion"], layers["position"]
    errors = []
    samples = [(c.feather_id, *_curve_points_and_motion(c)) for c in scene.curves]
    curve_ids = np.concatenate([ids for ids, _, _ in samples])
    on = np.isin(fid, curve_ids)
    assert on.sum() >= 20 and (np.abs(motion[on]).sum(axis=-1) > 0).all()
    for y, x in zip(*np.nonzero(on)):
        points = np.concatenate([p[ids == fid[y, x]].reshape(-1, 3) for ids, p, _ in samples])
        moves = np.concatenate([m[ids == fid[y, x]].reshape(-1, 2) for ids, _, m in samples])
        errors.append(np.abs(moves[np.linalg.norm(points - P[y, x], axis=1).argmin()] - motion[y, x]).max())
    assert np.median(errors) < 0.01 and max(errors) < 0.1, (np.median(errors), max(errors))
    # and much like the cards and body beside them (the same wing, moving alike)
    beside = binary_dilation(on, iterations=2) & ~on & (layers["position"] != 0).any(axis=-1)
    assert beside.sum() >= 20
    assert np.allclose(np.median(motion[on], axis=0), np.median(motion[beside], axis=0), atol=0.3)


def test_barb_curves_without_a_neighbour_do_not_move(moving_frame):
    from farmcoat.render import mitsuba
    from farmcoat.render.frame import build_scene

    job, shot, coats, _ = moving_frame
    scene = build_scene(job, coats, shot.camera(43))
    assert scene.curves and all(c.motion.shape == (*c.points.shape[:2], 2) and not c.motion.any() for c in scene.curves)
    layers = mitsuba.render(scene)
    assert np.isin(layers["feather_id"], np.concatenate([c.feather_id for c in scene.curves])).sum() >= 20
    assert not layers["motion"].any()


def test_the_memory_estimate_counts_the_barb_curves(job_path):
    """``validate``'s estimate holds the curves of the feathers the shot draws as barbs: none
    without ``render.lod``, every feather's with a level that makes all of them barbs."""
    from farmcoat.barbs import curve_counts
    from farmcoat.budget import CURVE_POINT, estimate
    from farmcoat.lod import curve_settings

    every = {"alpha_px": 0, "barb_px": 1e-6, "barbs": 8}
    shots = {
        "none": Shot(load_job(job_path, overrides={"render.lod": {}})),
        "all": Shot(load_job(job_path, overrides={"render.lod": {"contour": every}})),
    }
    e = {name: estimate(shot) for name, shot in shots.items()}
    assert e["none"]["curves"] == e["none"]["curve_points"] == 0
    shot = shots["all"]
    render = shot.job.render
    barbs, coverage = curve_settings(render.lod["contour"], render.coat_materials["contour"])
    assert barbs == 8
    curves, points = curve_counts(shot.templates[0], barbs, coverage, "bspline")
    seen = (shot.lod_levels(0)[shot.root_indices[0]] == BARBS).sum()
    assert 0 < seen <= len(shot.root_indices[0])
    contour = e["all"]["per_coat"][0]
    assert (contour["curves"], contour["curve_points"]) == (seen * curves, seen * points)
    assert e["all"]["coats"] - e["none"]["coats"] == CURVE_POINT * seen * points
