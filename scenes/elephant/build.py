"""Build scenes/elephant/elephant.glb from libigl's skinned elephant.

Sources (next to this script, from the libigl tutorial data): elephant.obj (rest mesh),
elephant.tgf (25 joints, 24 bones), elephant-weights.dmat (6034 x 24 weights) and
elephant-anim.dmat (457 frames of stacked LBS matrices).

Each bone becomes a joint node placed at its parent joint, parented to the bone whose child
joint that is; the inverse bind matrix undoes the rest placement. Frame f's LBS matrix A_b is
rigid, so the joint's world matrix is A_b @ rest_b and the local TRS is taken from
inverse(world_parent) @ world_b. All 24 weights of every vertex are kept (6 JOINTS/WEIGHTS sets,
largest first), so the glTF reproduces libigl's LBS to float32 precision. Animation "walk":
457 keys at 24 fps, frames 0..456, LINEAR. Deterministic: same sources, same bytes.

    .venv/bin/python scenes/elephant/build.py [--source DIR] [--out FILE]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pygltflib

from farmcoat.animation import load_body
from farmcoat.animation.gltf_write import GlbBuilder
from farmcoat.animation.libigl import bone_parents, lbs_deform, lbs_transforms, read_dmat, read_tgf
from farmcoat.animation.static import read_mesh
from farmcoat.animation.transforms import decompose

HERE = Path(__file__).resolve().parent
FPS = 24.0
RIGID_TOLERANCE = 1e-6


def translation(t: np.ndarray) -> np.ndarray:
    """4x4 translations ``(..., 4, 4)`` for vectors ``(..., 3)``."""
    m = np.broadcast_to(np.eye(4), t.shape[:-1] + (4, 4)).copy()
    m[..., :3, 3] = t
    return m


def bone_locals(heads: np.ndarray, parents: np.ndarray, anim: np.ndarray) -> np.ndarray:
    """Local matrices ``(frames, bones, 4, 4)`` of the joint nodes for every frame."""
    rest_world = translation(heads)
    world = np.einsum("fbij,bjk->fbik", np.stack([lbs_transforms(c) for c in anim.T]), rest_world)
    parent_world = np.where((parents >= 0)[None, :, None, None], world[:, parents], np.eye(4))
    return np.linalg.inv(parent_world) @ world


def build(source: Path, out: Path) -> dict:
    vertices, faces = read_mesh(source / "elephant.obj")
    joints, bones = read_tgf(source / "elephant.tgf")
    weights = read_dmat(source / "elephant-weights.dmat")
    anim = read_dmat(source / "elephant-anim.dmat")
    n_bones = len(bones)
    if weights.shape != (len(vertices), n_bones) or anim.shape[0] != 12 * n_bones:
        raise SystemExit(f"sizes disagree: {weights.shape=}, {anim.shape=}, {len(vertices)} vertices, {n_bones} bones")
    frame0 = lbs_transforms(anim[:, 0])
    if not np.array_equal(frame0, np.broadcast_to(np.eye(4), frame0.shape)):
        raise SystemExit("frame 0 of elephant-anim.dmat is not the identity")

    heads = joints[bones[:, 0]]
    parents = bone_parents(bones)
    local = bone_locals(heads, parents, anim)
    t, q, s, residual = decompose(local)
    # Quaternions q and -q are the same rotation; keep neighbours on one side for interpolation.
    flip = np.cumprod(np.where(np.sum(q[1:] * q[:-1], axis=-1) < 0, -1.0, 1.0), axis=0)
    q[1:] *= flip[..., None]
    max_scale = float(np.abs(s - 1).max())

    g = GlbBuilder(generator="farmcoat scenes/elephant/build.py")
    gl = g.gltf
    # Weights: clamp libigl's -1e-9 round-off, sort each vertex's bones by weight, 4 per set;
    # a slot without weight names joint 0, as glTF's validator wants.
    w = np.clip(weights, 0.0, None)
    order = np.argsort(-w, axis=1, kind="stable")
    w_sorted = np.take_along_axis(w, order, axis=1)
    order[w_sorted == 0] = 0
    attributes = pygltflib.Attributes(
        POSITION=g.add(vertices.astype(np.float32), target=pygltflib.ARRAY_BUFFER, bounds=True)
    )
    for k in range(0, n_bones, 4):
        joint_set = g.add(order[:, k:k + 4].astype(np.uint8), target=pygltflib.ARRAY_BUFFER)
        weight_set = g.add(w_sorted[:, k:k + 4].astype(np.float32), target=pygltflib.ARRAY_BUFFER)
        setattr(attributes, f"JOINTS_{k // 4}", joint_set)
        setattr(attributes, f"WEIGHTS_{k // 4}", weight_set)
    indices = g.add(faces.ravel().astype(np.uint16), target=pygltflib.ELEMENT_ARRAY_BUFFER)
    primitive = pygltflib.Primitive(attributes=attributes, indices=indices)
    gl.meshes = [pygltflib.Mesh(name="elephant", primitives=[primitive])]

    first_joint = 2
    gl.nodes = [
        pygltflib.Node(name="elephant", mesh=0, skin=0),
        pygltflib.Node(name="armature", children=[first_joint + b for b in np.flatnonzero(parents < 0).tolist()]),
    ]
    for b in range(n_bones):
        p, c = (int(x) + 1 for x in bones[b])
        gl.nodes.append(pygltflib.Node(
            name=f"bone_{b:02d}_joint{p}-joint{c}",
            translation=t[0, b].tolist(),
            children=[first_joint + k for k in np.flatnonzero(parents == b).tolist()],
        ))
    gl.skins = [pygltflib.Skin(
        name="elephant_skeleton", skeleton=1, joints=list(range(first_joint, first_joint + n_bones)),
        inverseBindMatrices=g.add(np.linalg.inv(translation(heads)).astype(np.float32)),
    )]
    gl.scenes = [pygltflib.Scene(nodes=[0, 1])]
    gl.scene = 0

    times = g.add((np.arange(anim.shape[1]) / FPS).astype(np.float32), bounds=True)
    samplers, channels = [], []
    paths = [("translation", t), ("rotation", q)] + ([("scale", s)] if max_scale > RIGID_TOLERANCE else [])
    for b in range(n_bones):
        for path, values in paths:
            samplers.append(pygltflib.AnimationSampler(input=times, output=g.add(values[:, b].astype(np.float32))))
            channels.append(pygltflib.AnimationChannel(
                sampler=len(samplers) - 1, target=pygltflib.AnimationChannelTarget(node=first_joint + b, path=path)))
    gl.animations = [pygltflib.Animation(name="walk", samplers=samplers, channels=channels)]
    g.save(out)

    # Check the file against libigl's LBS on every frame.
    body = load_body(out, animation="walk", fps=FPS)
    diagonal = float(np.linalg.norm(vertices.max(0) - vertices.min(0)))
    error = max(np.abs(body.vertices_at(f) - lbs_deform(vertices, weights, anim[:, f])).max()
                for f in range(anim.shape[1]))
    return {
        "file": str(out), "bytes": out.stat().st_size, "frames": anim.shape[1],
        "frame_range": body.frame_range, "worst_rigid_residual": residual, "max_scale_deviation": max_scale,
        "max_error_vs_lbs_over_diagonal": error / diagonal,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, default=HERE, help="folder with the libigl elephant files")
    parser.add_argument("--out", type=Path, default=HERE / "elephant.glb")
    args = parser.parse_args()
    for key, value in build(args.source, args.out).items():
        print(f"{key}: {value}")


if __name__ == "__main__":
    main()
