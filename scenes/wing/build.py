"""Build scenes/wing/wing.glb: a skinned wing that folds, the paper's wing-fold case.

The wing is a closed surface of 2880 vertices: cambered NACA-style sections (4 % camber, 14 %
thick at the root, 9 % at the tip) along a tapered, slightly swept planform of span 3 that
rounds into a short tip; root and tip are capped. Axes: +Y up, span along +X, leading edge
towards +Z. Sections are spaced in proportion to the chord and points around a section by arc
length, so the triangles stay near equilateral (none worse than 0.24 in 4*sqrt(3)*area/sum(l^2)).

Three joints in a chain: shoulder (root, x = 0), elbow (x = 1.5) and wrist (x = 2.5), with
weights blended by smoothsteps across the elbow and the wrist. Animation "fold", 48 frames at
24 fps (keys at frames 1..48, LINEAR): the shoulder sweeps the wing back a little and lifts
it, the elbow hinges the outer wing up and over the inner wing (145 degrees about the chord
axis) and the wrist tucks the tip a further 25 degrees, all eased in and out, so the wing is
open at frame 1 and folded at frame 48. Deterministic: same script, same bytes.

    .venv/bin/python scenes/wing/build.py [--out FILE]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pygltflib
from scipy.spatial.transform import Rotation

from farmcoat.animation.gltf_write import GlbBuilder

HERE = Path(__file__).resolve().parent
SPAN = 3.0
JOINT_X = (0.0, 1.5, 2.5)  # shoulder, elbow, wrist
FPS = 24.0
FRAMES = np.arange(1, 49)
N_AROUND = 36  # points around each section (even)
N_SPAN = 80  # sections from root to tip


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def planform(u):
    """Chord, quarter-chord z and thickness ratio at span fraction ``u`` in [0, 1]."""
    chord = (1.0 - 0.45 * u) * (1.0 - 0.6 * u**6)  # tapers, then rounds into a short tip
    return chord, -0.25 * u, 0.14 - 0.05 * u


def section(xc, upper, thickness):
    """Height of a cambered NACA 4-digit section (camber 4 % at 40 %, closed trailing edge) at
    chord fraction ``xc``, on the upper (True) or lower surface, as a fraction of the chord."""
    m, p = 0.04, 0.4
    yt = 5 * thickness * (0.2969 * np.sqrt(xc) - 0.1260 * xc - 0.3516 * xc**2 + 0.2843 * xc**3 - 0.1036 * xc**4)
    yc = np.where(xc < p, m / p**2 * (2 * p * xc - xc**2), m / (1 - p) ** 2 * (1 - 2 * p + 2 * p * xc - xc**2))
    return yc + np.where(upper, yt, -yt)


def section_points(u: float) -> np.ndarray:
    """``N_AROUND`` points ``(y, z)`` around the section at span fraction ``u``, leading edge first,
    upper surface to the trailing edge, lower surface back; spaced mostly evenly by arc length,
    a little closer at the edges (blended with the cosine parameter)."""
    chord, quarter, thickness = planform(u)
    half = N_AROUND // 2
    xc = 0.5 * (1 - np.cos(np.linspace(0.0, np.pi, 2001)))
    points = []
    for upper in (True, False):
        curve = np.stack([chord * section(xc, upper, thickness), quarter + chord * (0.25 - xc)], -1)
        length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
        param = 0.75 * length / length[-1] + 0.25 * np.linspace(0.0, 1.0, len(xc))
        target = np.linspace(0.0, 1.0, half + 1)
        resampled = np.stack([np.interp(target, param, curve[:, i]) for i in range(2)], -1)
        points.append(resampled[:-1] if upper else resampled[::-1][:-1])
    return np.concatenate(points)


def span_stations() -> np.ndarray:
    """``N_SPAN`` span fractions from 0 to 1, spaced in proportion to the chord (measured along
    the trailing edge, which bends round into the tip) so triangles keep their shape as the
    wing narrows."""
    u = np.linspace(0.0, 1.0, 4001)
    chord = planform(u)[0]
    step = np.hypot(SPAN, 0.75 * np.gradient(chord, u)) / chord
    distance = np.concatenate([[0.0], np.cumsum(0.5 * (step[1:] + step[:-1]) * np.diff(u))])
    return np.interp(np.linspace(0.0, distance[-1], N_SPAN), distance, u)


def cap(first: int) -> np.ndarray:
    """Triangles closing the ring starting at vertex ``first``: strips joining upper point k to
    lower point N - k, which lie at about the same chord fraction."""
    half, k = N_AROUND // 2, np.arange(1, N_AROUND // 2 - 1)
    return first + np.concatenate([
        [[0, N_AROUND - 1, 1]],
        np.stack([k, N_AROUND - k, k + 1], -1),
        np.stack([k + 1, N_AROUND - k, N_AROUND - k - 1], -1),
        [[half - 1, half + 1, half]],
    ])


def wing_mesh() -> tuple[np.ndarray, np.ndarray]:
    """Vertices and outward-facing triangles of the closed wing surface."""
    u = span_stations()
    rings = np.stack([section_points(ui) for ui in u])  # (N_SPAN, N_AROUND, 2)
    x = np.broadcast_to(SPAN * u[:, None, None], rings.shape[:2] + (1,))
    vertices = np.concatenate([x, rings], -1).reshape(-1, 3)

    ring = np.arange(N_AROUND)
    nxt = (ring + 1) % N_AROUND
    i = np.arange(N_SPAN - 1)[:, None] * N_AROUND
    a, b, c, d = i + ring, i + nxt, i + N_AROUND + nxt, i + N_AROUND + ring
    sides = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], 1).reshape(-1, 3)
    # The tip cap runs the other way round from the root cap, facing the other way.
    faces = np.concatenate([cap(0), sides, cap((N_SPAN - 1) * N_AROUND)[:, ::-1]]).astype(np.int64)
    # Orient outwards: the divergence theorem gives a positive volume for outward triangles.
    tri = vertices[faces]
    if np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() < 0:
        faces = faces[:, ::-1].copy()
    return vertices, faces


def wing_weights(x: np.ndarray) -> np.ndarray:
    """Shoulder, elbow and wrist weights ``(V, 3)`` from the span coordinate."""
    elbow = smoothstep((x - (JOINT_X[1] - 0.2)) / 0.4)
    wrist = smoothstep((x - (JOINT_X[2] - 0.15)) / 0.3)
    return np.stack([1.0 - elbow, elbow * (1.0 - wrist), elbow * wrist], -1)


def fold_rotations() -> np.ndarray:
    """Joint rotations ``(frames, 3, 4)`` (glTF x, y, z, w) for frames 1..48."""
    e = smoothstep((FRAMES - FRAMES[0]) / (FRAMES[-1] - FRAMES[0]))[:, None]
    shoulder = Rotation.from_rotvec(np.radians(e * [0.0, 12.0, 0.0])) * Rotation.from_rotvec(
        np.radians(e * [0.0, 0.0, 10.0]))
    elbow = Rotation.from_rotvec(np.radians(e * [0.0, 0.0, 145.0]))
    wrist = Rotation.from_rotvec(np.radians(e * [0.0, 0.0, 25.0]))
    return np.stack([r.as_quat() for r in (shoulder, elbow, wrist)], 1)


def build(out: Path) -> dict:
    vertices, faces = wing_mesh()
    weights = wing_weights(vertices[:, 0])
    # Joints on the span line through the thickest part of the root section.
    joints = np.array([[x, 0.04 * planform(x / SPAN)[0], planform(x / SPAN)[1]] for x in JOINT_X])

    g = GlbBuilder(generator="farmcoat scenes/wing/build.py")
    gl = g.gltf
    attributes = pygltflib.Attributes(
        POSITION=g.add(vertices.astype(np.float32), target=pygltflib.ARRAY_BUFFER, bounds=True),
        # A slot without weight names joint 0, as glTF's validator wants.
        JOINTS_0=g.add(np.pad(np.where(weights > 0, [0, 1, 2], 0), ((0, 0), (0, 1))).astype(np.uint8),
                       target=pygltflib.ARRAY_BUFFER),
        WEIGHTS_0=g.add(np.pad(weights, ((0, 0), (0, 1))).astype(np.float32), target=pygltflib.ARRAY_BUFFER),
    )
    gl.materials = [pygltflib.Material(name="wing", pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
        baseColorFactor=[0.55, 0.5, 0.45, 1.0], metallicFactor=0.0, roughnessFactor=0.8))]
    gl.meshes = [pygltflib.Mesh(name="wing", primitives=[pygltflib.Primitive(
        attributes=attributes, material=0,
        indices=g.add(faces.ravel().astype(np.uint16), target=pygltflib.ELEMENT_ARRAY_BUFFER))])]
    gl.nodes = [
        pygltflib.Node(name="wing", mesh=0, skin=0),
        pygltflib.Node(name="armature", children=[2]),
        pygltflib.Node(name="shoulder", translation=joints[0].tolist(), children=[3]),
        pygltflib.Node(name="elbow", translation=(joints[1] - joints[0]).tolist(), children=[4]),
        pygltflib.Node(name="wrist", translation=(joints[2] - joints[1]).tolist()),
    ]
    inverse_bind = np.broadcast_to(np.eye(4), (3, 4, 4)).copy()
    inverse_bind[:, :3, 3] = -joints
    gl.skins = [pygltflib.Skin(name="wing_skeleton", skeleton=1, joints=[2, 3, 4],
                               inverseBindMatrices=g.add(inverse_bind.astype(np.float32)))]
    gl.scenes = [pygltflib.Scene(nodes=[0, 1])]
    gl.scene = 0

    times = g.add((FRAMES / FPS).astype(np.float32), bounds=True)
    rotations = fold_rotations()
    samplers = [pygltflib.AnimationSampler(input=times, output=g.add(rotations[:, j].astype(np.float32)))
                for j in range(3)]
    channels = [pygltflib.AnimationChannel(
        sampler=j, target=pygltflib.AnimationChannelTarget(node=2 + j, path="rotation")) for j in range(3)]
    gl.animations = [pygltflib.Animation(name="fold", samplers=samplers, channels=channels)]
    g.save(out)
    return {"file": str(out), "bytes": out.stat().st_size, "vertices": len(vertices), "faces": len(faces)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "wing.glb")
    for key, value in build(parser.parse_args().out).items():
        print(f"{key}: {value}")


if __name__ == "__main__":
    main()
