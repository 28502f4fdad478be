"""Motion vectors (pixels per frame, x right, y down) and the position AOV, and the EXR channel
namings (``openexr`` default, ``nuke``), read back with OpenEXR."""

from pathlib import Path

import numpy as np
import pytest

from farmcoat.camera import project
from farmcoat.errors import FarmcoatError
from farmcoat.job import load_job
from farmcoat.pipeline import Shot, frame_coat
from farmcoat.render.exr import read_exr, read_exr_header, write_exr
from farmcoat.render.frame import build_scene
from farmcoat.runner import execute_frame, motion_neighbour

pytest.importorskip("mitsuba")

SPOT = Path(__file__).resolve().parent.parent / "scenes" / "assets" / "spot.obj"
W, H = 64, 48
# Camera right at these settings: forward x up. Origin (0.9, 0.9, 1.3) -> target (0, 0.5, 0.5).
ORIGIN, TARGET = np.array([0.9, 0.9, 1.3]), np.array([0.0, 0.5, 0.5])
SHIFT = 0.03  # world units per frame the camera moves to its right (origin and target alike)

JOB = f"""
name: motiontest
frames: 1-3
output: out
seed: 3
body: {{mesh: {SPOT}}}
coats:
  - name: contour
    template: builtin:contour
    roots: {{every: 3}}
    field: {{n1: 0.5, n2: 0.04}}
    keys:
      - near: [0.0, 0.55, 0.0]
        curve: [{{frame: 1, direction: [0, 0, -1], length: 0.12}}]
render:
  width: {W}
  height: {H}
  spp: 1
  visible_only: VISIBLE
  aovs: [depth, normal, feather_id, motion, position]
  channel_names: NAMES
  camera: CAMERA
"""


def _right():
    forward = (TARGET - ORIGIN) / np.linalg.norm(TARGET - ORIGIN)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    return right / np.linalg.norm(right)


def _job(tmp_path, moving=True, visible=False, names="openexr"):
    if moving:
        end_o, end_t = ORIGIN + 2 * SHIFT * _right(), TARGET + 2 * SHIFT * _right()
        vec = lambda a, b: f"[{{frame: 1, value: {a.tolist()}}}, {{frame: 3, value: {b.tolist()}}}]"  # noqa: E731
        camera = f"{{origin: {vec(ORIGIN, end_o)}, target: {vec(TARGET, end_t)}, fov: 30}}"
    else:
        camera = f"{{origin: {ORIGIN.tolist()}, target: {TARGET.tolist()}, fov: 30}}"
    path = tmp_path / "job.yaml"
    text = JOB.replace("VISIBLE", "true" if visible else "false").replace("NAMES", names)
    path.write_text(text.replace("CAMERA", camera))
    return path


def _render(tmp_path, frame=1, **kw):
    job = _job(tmp_path, **kw)
    outcome = execute_frame(job, frame, out_dir=tmp_path / "out")
    assert outcome.record["status"] == "done", outcome.record["error"]
    return read_exr(tmp_path / "out" / outcome.record["outputs"]["exr"]), load_job(job)


def test_camera_motion_matches_the_projection_of_known_points(tmp_path):
    shot = Shot(load_job(_job(tmp_path, visible=True)))
    coats = frame_coat(shot, 1)
    neighbour = motion_neighbour(shot, 1, coats)
    assert neighbour is not None and neighbour[2] == 1
    cam1, cam2 = shot.camera(1), shot.camera(2)
    np.testing.assert_allclose(cam2.origin - cam1.origin, SHIFT * _right(), atol=1e-12)
    scene = build_scene(shot.job, coats, cam1, neighbour)
    body, coat = scene.meshes
    assert len(coat.vertices) == len(neighbour[0].grown[0].coat().vertices)  # culled: the same feathers
    for item in (body, coat):
        # The body is static and so is the coat: all motion is the camera's.
        want = project(cam2, W, H, item.vertices)[0] - project(cam1, W, H, item.vertices)[0]
        np.testing.assert_allclose(item.motion, want, atol=1e-9)
        # The camera moves right: what it sees moves left, by (shift / depth) x the focal length in pixels.
        depth = project(cam1, W, H, item.vertices)[1]
        focal = (W / 2) / np.tan(np.radians(30) / 2)
        np.testing.assert_allclose(item.motion[:, 0], -SHIFT * focal / depth, rtol=1e-9)
        np.testing.assert_allclose(item.motion[:, 1], 0.0, atol=1e-9)
    # Rendered: at every covered pixel the motion is that of the point seen there (its P).
    layers, job = _render(tmp_path, visible=True)
    assert {"motion.X", "motion.Y", "P.X", "P.Y", "P.Z", "Z"} <= set(layers)
    hit = layers["id.feather"] >= -0.5
    hit |= layers["Z"] < 1e3
    assert hit.mean() > 0.2
    P = np.stack([layers[f"P.{c}"] for c in "XYZ"], axis=-1)[hit]
    want = project(cam2, W, H, P)[0] - project(cam1, W, H, P)[0]
    got = np.stack([layers["motion.X"], layers["motion.Y"]], axis=-1)[hit]
    error = np.abs(got - want)
    assert np.median(error) < 0.01 and np.quantile(error, 0.99) < 0.05, error.max()
    assert (got[:, 0] < 0).all()
    assert (layers["motion.X"][~hit] == 0).all() and (layers["motion.Y"][~hit] == 0).all()
    # The position AOV is the hit point: its depth along the view axis is the Z pass.
    np.testing.assert_allclose(project(cam1, W, H, P)[1], layers["Z"][hit], rtol=1e-4, atol=1e-4)


def test_static_body_and_camera_give_zero_motion(tmp_path):
    layers, _ = _render(tmp_path, moving=False)
    assert (layers["Z"] < 1e3).mean() > 0.2
    assert (layers["motion.X"] == 0).all() and (layers["motion.Y"] == 0).all()


def test_last_frame_mirrors_the_previous_frame_and_a_static_body_looks_ahead(tmp_path):
    shot = Shot(load_job(_job(tmp_path)))
    coats = frame_coat(shot, 3)
    _, camera, step = motion_neighbour(shot, 3, coats)
    assert step == 1  # a static body has no last frame: the camera's track decides the next one
    np.testing.assert_allclose(camera.origin, shot.camera(4).origin)


def test_frame_coat_roots_bypasses_culling_and_keeps_vertex_order(tmp_path):
    shot = Shot(load_job(_job(tmp_path, visible=True)))
    seen = frame_coat(shot, 1)
    again = frame_coat(shot, 1, roots=[g.roots for g in seen.grown])
    np.testing.assert_array_equal(again.grown[0].roots, seen.grown[0].roots)
    assert again.grown[0].feathers.tobytes() == seen.grown[0].feathers.tobytes()
    # A chosen subset grows exactly those feathers of the full coat, in the order given.
    full = frame_coat(Shot(load_job(_job(tmp_path))), 2).grown[0]
    some = full.roots[::2]
    sub = frame_coat(shot, 2, roots=[some]).grown[0]
    np.testing.assert_array_equal(sub.roots, some)
    assert sub.feathers.tobytes() == full.feathers[::2].tobytes()
    with pytest.raises(FarmcoatError, match="roots"):
        frame_coat(shot, 1, roots=[])


def test_nuke_channel_names_read_back_with_openexr(tmp_path):
    layers, _ = _render(tmp_path, names="nuke")
    assert {"depth.Z", "N.X", "N.Y", "N.Z", "P.X", "P.Y", "P.Z", "motion.X", "motion.Y", "id.feather"} <= set(layers)
    assert "Z" not in layers
    header = read_exr_header(next((tmp_path / "out").rglob("*.exr")))
    for name in ("depth.Z", "P.X", "P.Y", "P.Z", "motion.X", "motion.Y"):
        assert header["channels"][name] == "float"


def test_write_exr_namings(tmp_path):
    rng = np.random.default_rng(0)
    layers = {
        "rgba": rng.random((4, 5, 4)),
        "depth": rng.random((4, 5)),
        "normal": rng.random((4, 5, 3)),
        "position": rng.random((4, 5, 3)),
        "motion": rng.random((4, 5, 2)) - 0.5,
    }
    write_exr(tmp_path / "a.exr", layers)  # the default: as before
    back = read_exr(tmp_path / "a.exr")
    assert set(back) == {"R", "G", "B", "A", "Z", "N.X", "N.Y", "N.Z", "P.X", "P.Y", "P.Z", "motion.X", "motion.Y"}
    write_exr(tmp_path / "n.exr", layers, names="nuke")
    nuke = read_exr(tmp_path / "n.exr")
    assert "depth.Z" in nuke and "Z" not in nuke
    np.testing.assert_array_equal(nuke["depth.Z"], layers["depth"].astype(np.float32))
    np.testing.assert_array_equal(nuke["motion.Y"], layers["motion"][:, :, 1].astype(np.float32))
    np.testing.assert_array_equal(nuke["P.Z"], layers["position"][:, :, 2].astype(np.float32))
    with pytest.raises(FarmcoatError, match="names"):
        write_exr(tmp_path / "x.exr", layers, names="blender")
    with pytest.raises(FarmcoatError, match="motion"):
        write_exr(tmp_path / "x.exr", {"motion": np.zeros((4, 5, 3))})
