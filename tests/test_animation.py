"""Bodies over time: static meshes, sequences, glTF skin/morph/keyframes, the two scenes."""

from __future__ import annotations

import base64
import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh

from farmcoat.animation import Body, load_body
from farmcoat.animation.gltf_write import GlbBuilder
from farmcoat.animation.libigl import lbs_deform, read_dmat, read_tgf
from farmcoat.errors import FarmcoatError

ROOT = Path(__file__).resolve().parents[1]
ELEPHANT = ROOT / "scenes" / "elephant"
WING = ROOT / "scenes" / "wing"
FPS = 24.0


# -- helpers ------------------------------------------------------------------------------------


def rot_z(deg: float) -> list[float]:
    """glTF quaternion (x, y, z, w) for a rotation about +Z."""
    h = math.radians(deg) / 2
    return [0.0, 0.0, math.sin(h), math.cos(h)]


def strip_mesh(g: GlbBuilder, positions, *, joints=None, weights=None, targets=()) -> int:
    """Add a mesh whose triangles fan over ``positions``; return its index."""
    positions = np.asarray(positions, dtype=np.float32)
    tri = np.array([[0, i, i + 1] for i in range(1, len(positions) - 1)], dtype=np.uint16)
    attributes = pygltflib.Attributes(POSITION=g.add(positions, bounds=True))
    if joints is not None:
        attributes.JOINTS_0 = g.add(np.asarray(joints, dtype=np.uint8))
        attributes.WEIGHTS_0 = g.add(np.asarray(weights, dtype=np.float32))
    prim = pygltflib.Primitive(
        attributes=attributes, indices=g.add(tri.ravel()), targets=[{"POSITION": t} for t in targets]
    )
    g.gltf.meshes.append(pygltflib.Mesh(primitives=[prim]))
    return len(g.gltf.meshes) - 1


def add_animation(g: GlbBuilder, name: str, node: int, path: str, times, values, interpolation="LINEAR"):
    sampler = pygltflib.AnimationSampler(
        input=g.add(np.asarray(times, np.float32), bounds=True),
        output=g.add(np.asarray(values, np.float32)),
        interpolation=interpolation,
    )
    channel = pygltflib.AnimationChannel(sampler=0, target=pygltflib.AnimationChannelTarget(node=node, path=path))
    g.gltf.animations.append(pygltflib.Animation(name=name, samplers=[sampler], channels=[channel]))


def write_ply(path: Path, vertices, faces) -> None:
    trimesh.Trimesh(vertices, faces, process=False).export(path)


TRI_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.5]], dtype=float)
TRI_F = np.array([[0, 1, 2], [1, 3, 2]])


def moving_node_gltf(path: Path, interpolation: str, times, values, *, parent_matrix=None) -> None:
    """A mesh node (no skin) whose translation is animated, optionally under a matrix node."""
    g = GlbBuilder()
    mesh = strip_mesh(g, TRI_V)
    g.gltf.nodes = [pygltflib.Node(mesh=mesh)]
    roots = [0]
    if parent_matrix is not None:
        g.gltf.nodes.append(pygltflib.Node(matrix=list(parent_matrix), children=[0]))
        roots = [1]
    g.gltf.scenes = [pygltflib.Scene(nodes=roots)]
    add_animation(g, "move", 0, "translation", times, values, interpolation)
    g.save(path)


# -- static meshes and sequences ---------------------------------------------------------------


def test_static_obj_keeps_file_vertices(tmp_path):
    path = tmp_path / "quad.obj"
    # A UV seam would make trimesh split vertices unless the file's order is kept.
    path.write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvt 0.5 0.5\nf 1/1 2/2 3/3\nf 2/5 4/4 3/5\n"
    )
    body = load_body(path)
    assert isinstance(body, Body) and body.frame_range is None
    assert body.rest_vertices.shape == (4, 3) and body.faces.dtype == np.int64
    np.testing.assert_array_equal(body.rest_vertices[3], [1, 1, 0])
    np.testing.assert_array_equal(body.faces, [[0, 1, 2], [1, 3, 2]])
    np.testing.assert_array_equal(body.vertices_at(17.5), body.rest_vertices)


def test_static_vertex_count_matches_real_file():
    body = load_body(ELEPHANT / "elephant.obj")
    n_lines = sum(1 for line in (ELEPHANT / "elephant.obj").open() if line.startswith("v "))
    assert len(body.rest_vertices) == n_lines == 6034 and len(body.faces) == 12064


def test_static_stl_corners_are_merged(tmp_path):
    trimesh.Trimesh(TRI_V, TRI_F, process=False).export(tmp_path / "m.stl")
    body = load_body(tmp_path / "m.stl")
    assert len(body.rest_vertices) == 4 and len(body.faces) == 2
    np.testing.assert_allclose(np.sort(body.rest_vertices, axis=0), np.sort(TRI_V, axis=0))


def test_unreadable_mesh_file(tmp_path):
    (tmp_path / "broken.ply").write_bytes(b"ply\nformat nonsense\n")
    with pytest.raises(FarmcoatError, match="broken.ply: mesh: "):
        load_body(tmp_path / "broken.ply")


def test_missing_mesh_file(tmp_path):
    with pytest.raises(FarmcoatError, match="nope.ply: mesh: file not found"):
        load_body(tmp_path / "nope.ply")


def test_mesh_without_faces(tmp_path):
    path = tmp_path / "points.ply"
    trimesh.PointCloud(TRI_V).export(path)
    with pytest.raises(FarmcoatError, match="points.ply: mesh: has no faces"):
        load_body(path)


def test_animation_on_static_mesh_is_an_error(tmp_path):
    write_ply(tmp_path / "m.ply", TRI_V, TRI_F)
    with pytest.raises(FarmcoatError, match="not glTF"):
        load_body(tmp_path / "m.ply", animation="walk")


def test_sequence_frames_and_interpolation(tmp_path):
    for f in (1, 2, 3):
        write_ply(tmp_path / f"wing_{f:04d}.ply", TRI_V + [0.0, 0.0, f], TRI_F)
    body = load_body(tmp_path / "wing_0001.ply", sequence=str(tmp_path / "wing_{frame:04d}.ply"))
    assert body.frame_range == (1, 3)
    np.testing.assert_allclose(body.vertices_at(3), TRI_V + [0, 0, 3])
    np.testing.assert_allclose(body.vertices_at(1.25), TRI_V + [0, 0, 1.25])
    np.testing.assert_allclose(body.rest_vertices, TRI_V + [0, 0, 1])
    np.testing.assert_array_equal(body.faces, TRI_F)
    rest2 = load_body(None, sequence=str(tmp_path / "wing_{frame:04d}.ply"), rest_frame=2)
    np.testing.assert_allclose(rest2.rest_vertices, TRI_V + [0, 0, 2])


def test_sequence_missing_frame(tmp_path):
    for f in (1, 3):
        write_ply(tmp_path / f"s_{f:02d}.ply", TRI_V, TRI_F)
    body = load_body(None, sequence=str(tmp_path / "s_{frame:02d}.ply"))
    with pytest.raises(FarmcoatError, match=r"sequence frame 2: missing \(expected .*s_02\.ply\)"):
        body.vertices_at(2)


def test_sequence_vertex_count_mismatch(tmp_path):
    write_ply(tmp_path / "s_1.ply", TRI_V, TRI_F)
    write_ply(tmp_path / "s_2.ply", np.vstack([TRI_V, [[2, 2, 2]]]), np.vstack([TRI_F, [[3, 4, 2]]]))
    body = load_body(None, sequence=str(tmp_path / "s_{frame}.ply"))
    with pytest.raises(FarmcoatError, match="s_2.ply: sequence frame 2: has 5 vertices, the reference .* has 4"):
        body.vertices_at(2)


def test_sequence_face_mismatch(tmp_path):
    write_ply(tmp_path / "s_1.ply", TRI_V, TRI_F)
    write_ply(tmp_path / "s_2.ply", TRI_V, TRI_F[:, ::-1])
    body = load_body(None, sequence=str(tmp_path / "s_{frame}.ply"))
    with pytest.raises(FarmcoatError, match="s_2.ply: sequence frame 2: triangles differ"):
        body.vertices_at(2)


def test_sequence_without_files(tmp_path):
    with pytest.raises(FarmcoatError, match="no files match"):
        load_body(None, sequence=str(tmp_path / "none_{frame:03d}.ply"))


# -- glTF -------------------------------------------------------------------------------------


def two_joint_skin(path: Path) -> None:
    """Joint 0 at the origin, joint 1 at (1, 0, 0) rotating 0 -> 120 degrees about Z over 1 s.

    Vertex 0 (2, 0, 0) follows joint 1; vertex 1 (1.5, 0, 0) is shared half/half (stored as
    0.25 + 0.25, so the loader must normalise); vertex 2 (0, 1, 0) follows joint 0. The mesh
    node's own translation must be ignored because the mesh is skinned.
    """
    g = GlbBuilder()
    mesh = strip_mesh(
        g,
        [[2, 0, 0], [1.5, 0, 0], [0, 1, 0]],
        joints=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]],
        weights=[[1, 0, 0, 0], [0.25, 0.25, 0, 0], [1, 0, 0, 0]],
    )
    ibm = np.stack([np.eye(4), np.eye(4)])
    ibm[1, 0, 3] = -1.0
    g.gltf.nodes = [
        pygltflib.Node(mesh=mesh, skin=0, translation=[10.0, 0.0, 0.0]),
        pygltflib.Node(name="j0", children=[2]),
        pygltflib.Node(name="j1", translation=[1.0, 0.0, 0.0]),
    ]
    g.gltf.skins = [pygltflib.Skin(joints=[1, 2], inverseBindMatrices=g.add(ibm.astype(np.float32)))]
    g.gltf.scenes = [pygltflib.Scene(nodes=[0, 1])]
    add_animation(g, "bend", 2, "rotation", [0.0, 1.0], [rot_z(0), rot_z(120)])
    g.save(path)


def test_gltf_skin_linear_rotation_is_slerp(tmp_path):
    two_joint_skin(tmp_path / "skin.glb")
    body = load_body(tmp_path / "skin.glb")
    assert body.frame_range == (0, 24)
    np.testing.assert_allclose(body.rest_vertices, [[2, 0, 0], [1.5, 0, 0], [0, 1, 0]], atol=1e-7)
    # Frame 6 = 0.25 s: slerp gives 30 degrees (a normalised lerp would give about 27.8).
    a = math.radians(30)
    expected = [
        [1 + math.cos(a), math.sin(a), 0],
        [0.5 * 1.5 + 0.5 * (1 + 0.5 * math.cos(a)), 0.5 * 0.5 * math.sin(a), 0],
        [0, 1, 0],
    ]
    np.testing.assert_allclose(body.vertices_at(6), expected, atol=1e-6)
    # The last frame is the last key: 120 degrees.
    np.testing.assert_allclose(
        body.vertices_at(24)[0], [1 + math.cos(math.radians(120)), math.sin(math.radians(120)), 0], atol=1e-6
    )
    posed = load_body(tmp_path / "skin.glb", rest_frame=6)
    np.testing.assert_allclose(posed.rest_vertices, expected, atol=1e-6)


def test_gltf_step_translation_under_matrix_node(tmp_path):
    # Parent: scale 2 then translate (0, 0, 5), column-major as glTF stores it.
    parent = [2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 5, 1]
    moving_node_gltf(
        tmp_path / "step.glb", "STEP", [0.0, 1.0, 2.0], [[0, 0, 0], [1, 0, 0], [3, 0, 0]], parent_matrix=parent
    )
    body = load_body(tmp_path / "step.glb")
    for frame, shift in [(0, 0), (23, 0), (24, 1), (47, 1), (48, 3)]:
        np.testing.assert_allclose(body.vertices_at(frame), 2 * (TRI_V + [shift, 0, 0]) + [0, 0, 5], atol=1e-6)


def test_gltf_cubicspline_translation_is_hermite(tmp_path):
    # Keys at t = 0 and t = 2 (so the tangents are scaled by dt = 2): (in, value, out) per key.
    keys = np.array([[[0, 0, 0], [0, 0, 0], [1, 2, 0]], [[3, -1, 0], [4, 1, 0], [0, 0, 0]]], dtype=float)
    moving_node_gltf(tmp_path / "cubic.glb", "CUBICSPLINE", [0.0, 2.0], keys.reshape(-1, 3))
    body = load_body(tmp_path / "cubic.glb")
    assert body.frame_range == (0, 48)
    t, dt = 0.75, 2.0
    s = t / dt
    p = (
        (2 * s**3 - 3 * s**2 + 1) * keys[0, 1]
        + dt * (s**3 - 2 * s**2 + s) * keys[0, 2]
        + (-2 * s**3 + 3 * s**2) * keys[1, 1]
        + dt * (s**3 - s**2) * keys[1, 0]
    )
    np.testing.assert_allclose(body.vertices_at(t * FPS), TRI_V + p, atol=1e-6)
    np.testing.assert_allclose(body.vertices_at(48), TRI_V + keys[1, 1], atol=1e-6)


def morph_gltf(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Two morph targets: target 0 dense, target 1 sparse (only vertex 2 moves); mesh default
    weights (0.5, 0); weights animated (0, 0) -> (1, 0.5) over 1 s. Returns the deltas."""
    g = GlbBuilder()
    d0 = np.array([[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1]], dtype=np.float32)
    d1 = np.zeros((4, 3), np.float32)
    d1[2] = [0, 2, 0]
    dense = g.add(d0)
    idx, val = g.add(np.array([2], np.uint16)), g.add(d1[2:3])
    g.gltf.accessors.append(
        pygltflib.Accessor(
            componentType=pygltflib.FLOAT,
            count=4,
            type=pygltflib.VEC3,
            sparse=pygltflib.Sparse(
                count=1,
                indices=pygltflib.AccessorSparseIndices(
                    bufferView=g.gltf.accessors[idx].bufferView, componentType=pygltflib.UNSIGNED_SHORT
                ),
                values=pygltflib.AccessorSparseValues(bufferView=g.gltf.accessors[val].bufferView),
            ),
        )
    )
    mesh = strip_mesh(g, TRI_V, targets=[dense, len(g.gltf.accessors) - 1])
    g.gltf.meshes[mesh].weights = [0.5, 0.0]
    g.gltf.nodes = [pygltflib.Node(mesh=mesh)]
    g.gltf.scenes = [pygltflib.Scene(nodes=[0])]
    add_animation(g, "morph", 0, "weights", [0.0, 1.0], [0, 0, 1, 0.5])
    g.save(path)
    return d0, d1


def test_gltf_morph_targets_with_animated_weights(tmp_path):
    d0, d1 = morph_gltf(tmp_path / "morph.glb")
    body = load_body(tmp_path / "morph.glb")
    np.testing.assert_allclose(body.rest_vertices, TRI_V + 0.5 * d0, atol=1e-7)
    np.testing.assert_allclose(body.vertices_at(12), TRI_V + 0.5 * d0 + 0.25 * d1, atol=1e-7)


def test_gltf_node_weights_override_mesh_weights(tmp_path):
    d0, d1 = morph_gltf(tmp_path / "morph.gltf")
    doc = json.loads((tmp_path / "morph.gltf").read_text())
    assert doc["buffers"][0]["uri"].startswith("data:")
    doc["nodes"][0]["weights"] = [0.0, 1.0]
    doc["animations"] = []
    (tmp_path / "morph.gltf").write_text(json.dumps(doc))
    body = load_body(tmp_path / "morph.gltf")
    assert body.frame_range is None
    np.testing.assert_allclose(body.vertices_at(5), TRI_V + d1, atol=1e-7)


def test_gltf_mat4_accessor_is_column_major(tmp_path):
    # Inverse bind matrix written by hand, column-major: translation in elements 12..14.
    ibm = np.eye(4, dtype=np.float32).T.ravel().copy()
    ibm[12:15] = [0.0, -3.0, 0.0]
    g = GlbBuilder()
    mesh = strip_mesh(g, TRI_V + [0, 3, 0], joints=[[0, 0, 0, 0]] * 4, weights=[[1, 0, 0, 0]] * 4)
    g.gltf.nodes = [pygltflib.Node(mesh=mesh, skin=0), pygltflib.Node(translation=[0.0, 3.0, 0.0])]
    g.gltf.scenes = [pygltflib.Scene(nodes=[0, 1])]
    g.save(tmp_path / "m.gltf")
    doc = json.loads((tmp_path / "m.gltf").read_text())
    blob = base64.b64decode(doc["buffers"][0]["uri"].partition(",")[2])
    view = {"buffer": 0, "byteOffset": len(blob), "byteLength": 64}
    doc["bufferViews"].append(view)
    doc["accessors"].append(
        {"bufferView": len(doc["bufferViews"]) - 1, "componentType": 5126, "count": 1, "type": "MAT4"}
    )
    blob += ibm.tobytes()
    doc["buffers"][0] = {
        "byteLength": len(blob),
        "uri": "data:application/gltf-buffer;base64," + base64.b64encode(blob).decode(),
    }
    doc["skins"] = [{"joints": [1], "inverseBindMatrices": len(doc["accessors"]) - 1}]
    (tmp_path / "m.gltf").write_text(json.dumps(doc))
    # Joint at (0, 3, 0) times its inverse bind is the identity: vertices stay where they are.
    np.testing.assert_allclose(load_body(tmp_path / "m.gltf").vertices_at(0), TRI_V + [0, 3, 0], atol=1e-6)


def test_gltf_unknown_animation_lists_names(tmp_path):
    two_joint_skin(tmp_path / "skin.glb")
    with pytest.raises(FarmcoatError, match=r"skin.glb: animation: no animation named 'walk' \(available: 'bend'\)"):
        load_body(tmp_path / "skin.glb", animation="walk")


def test_gltf_frame_out_of_range(tmp_path):
    two_joint_skin(tmp_path / "skin.glb")
    body = load_body(tmp_path / "skin.glb", animation="bend")
    with pytest.raises(FarmcoatError, match=r"skin.glb: frame: 25 is outside the animation \(frames 0\.\.24\)"):
        body.vertices_at(25)


def test_gltf_animation_that_moves_no_mesh_needs_a_skin(tmp_path):
    g = GlbBuilder()
    mesh = strip_mesh(g, TRI_V)
    g.gltf.nodes = [pygltflib.Node(mesh=mesh), pygltflib.Node(name="bone")]
    g.gltf.scenes = [pygltflib.Scene(nodes=[0, 1])]
    add_animation(g, "wave", 1, "rotation", [0.0, 1.0], [rot_z(0), rot_z(90)])
    g.save(tmp_path / "noskin.glb")
    message = r"noskin.glb: animation 'wave': moves nodes \[1\] but no mesh follows them \(no mesh has a skin"
    with pytest.raises(FarmcoatError, match=message):
        load_body(tmp_path / "noskin.glb")


def test_gltf_missing_and_corrupt_files(tmp_path):
    with pytest.raises(FarmcoatError, match="gone.glb: glTF: file not found"):
        load_body(tmp_path / "gone.glb")
    (tmp_path / "bad.glb").write_bytes(b"not a glb at all")
    with pytest.raises(FarmcoatError, match="bad.glb: glTF: cannot parse"):
        load_body(tmp_path / "bad.glb")


def test_gltf_accessor_past_end_of_buffer(tmp_path):
    two_joint_skin(tmp_path / "skin.gltf")
    doc = json.loads((tmp_path / "skin.gltf").read_text())
    doc["accessors"][0]["count"] = 1000
    (tmp_path / "skin.gltf").write_text(json.dumps(doc))
    with pytest.raises(FarmcoatError, match=r"skin.gltf: accessors\[0\]: reads past the end"):
        load_body(tmp_path / "skin.gltf")


# -- libigl files ----------------------------------------------------------------------------


def test_read_dmat_text_and_binary(tmp_path):
    m = np.arange(6.0).reshape(2, 3) / 7
    (tmp_path / "t.dmat").write_text("3 2\n" + "\n".join(repr(float(v)) for v in m.ravel(order="F")) + "\n")
    (tmp_path / "b.dmat").write_bytes(b"0 0\n3 2\n" + m.ravel(order="F").astype("<f8").tobytes())
    np.testing.assert_array_equal(read_dmat(tmp_path / "t.dmat"), m)
    np.testing.assert_array_equal(read_dmat(tmp_path / "b.dmat"), m)


def test_read_dmat_too_few_values(tmp_path):
    (tmp_path / "short.dmat").write_text("3 2\n1 2 3\n")
    with pytest.raises(FarmcoatError, match="short.dmat: dmat: header says 2 x 3 but holds 3 values"):
        read_dmat(tmp_path / "short.dmat")


def test_read_tgf(tmp_path):
    (tmp_path / "s.tgf").write_text("1 0 0 0\n2 0 1 0\n3 1 1 0\n#\n1 2\n2 3\n#\n")
    joints, bones = read_tgf(tmp_path / "s.tgf")
    np.testing.assert_array_equal(joints, [[0, 0, 0], [0, 1, 0], [1, 1, 0]])
    np.testing.assert_array_equal(bones, [[0, 1], [1, 2]])
    (tmp_path / "bad.tgf").write_text("1 0 0 0\n#\n1 7\n#\n")
    with pytest.raises(FarmcoatError, match=r"bad.tgf: tgf bones \(line 3\): joint index out of 1..1"):
        read_tgf(tmp_path / "bad.tgf")


# -- scenes ------------------------------------------------------------------------------------


def test_elephant_glb_reproduces_libigl_lbs():
    rest = load_body(ELEPHANT / "elephant.obj").rest_vertices
    weights = read_dmat(ELEPHANT / "elephant-weights.dmat")
    anim = read_dmat(ELEPHANT / "elephant-anim.dmat")
    assert weights.shape == (6034, 24) and anim.shape == (288, 457)
    assert len(read_tgf(ELEPHANT / "elephant.tgf")[1]) == 24
    body = load_body(ELEPHANT / "elephant.glb", animation="walk")
    assert body.frame_range == (0, 456)
    np.testing.assert_array_equal(body.faces, load_body(ELEPHANT / "elephant.obj").faces)
    diagonal = np.linalg.norm(np.ptp(rest, axis=0))
    np.testing.assert_allclose(lbs_deform(rest, weights, anim[:, 0]), rest, atol=1e-12 * diagonal)
    assert np.abs(body.rest_vertices - rest).max() < 1e-6 * diagonal
    assert np.abs(body.vertices_at(0) - rest).max() < 1e-6 * diagonal
    for frame in (57, 228, 391, 456):
        expected = lbs_deform(rest, weights, anim[:, frame])
        assert np.abs(expected - rest).max() > 0.01 * diagonal  # the pose really differs
        assert np.abs(body.vertices_at(frame) - expected).max() < 1e-4 * diagonal


def test_wing_fold():
    body = load_body(WING / "wing.glb", animation="fold")
    assert body.frame_range == (1, 48)
    rest = body.rest_vertices
    assert 1000 < len(rest) < 5000
    mesh = trimesh.Trimesh(rest, body.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    span = np.ptp(rest[:, 0])
    frames = np.stack([body.vertices_at(f) for f in range(1, 49)])
    assert np.isfinite(frames).all()
    np.testing.assert_allclose(frames[0], rest, atol=1e-6)  # open at frame 1
    moved = np.linalg.norm(frames[-1] - frames[0], axis=1)
    x = rest[:, 0]
    assert moved[x > x.max() - 0.05 * span].min() > 0.5 * span  # the tip folds far
    assert moved[x < x.min() + 0.02 * span].max() < 0.1 * moved.max()  # the root barely moves
    # Smooth: bounded per-frame motion and bounded change of that motion.
    step = np.linalg.norm(np.diff(frames, axis=0), axis=2)
    accel = np.linalg.norm(np.diff(frames, 2, axis=0), axis=2)
    assert step.max() < 0.06 * span and accel.max() < 0.01 * span
    assert step[0].max() < 0.2 * step.max() and step[-1].max() < 0.2 * step.max()  # eased


def test_wing_build_is_reproducible(tmp_path):
    spec = importlib.util.spec_from_file_location("wing_build", WING / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.build(tmp_path / "wing.glb")
    assert (tmp_path / "wing.glb").read_bytes() == (WING / "wing.glb").read_bytes()
