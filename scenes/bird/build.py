"""Build scenes/bird/bird.glb: a skinned bird body that flaps, built from implicit primitives.

The body is one closed surface: the smooth union of a torso (ellipsoid), a neck (tapered capsule),
a head (sphere), a beak (tapered capsule), a fanned tail (flattened ellipsoid) and two wings, each
a flattened tapered tube along a shoulder-elbow-wrist-tip chain. The implicit function is sampled
on a grid of spacing ``H`` and meshed by surface nets (one vertex per cell the surface crosses, a
quad per crossing grid edge), then each vertex is moved by a few rounds of Laplacian smoothing,
each followed by Newton steps back onto the implicit surface. The result is watertight and
manifold, its triangles face outwards, and no triangle is flipped against the function's
gradient. Axes: +Y up, the head towards +Z, the left wing along +X (the wings are spread in the
rest pose).

Skinning: eleven joints, ``root`` (torso) with children ``neck`` -> ``head``, ``tail``, and on
each side ``shoulder`` -> ``elbow`` -> ``wrist``. Each vertex is weighted by distance to the bones
(the segments from each joint to its child, or to the beak, the tail's end, the wing tip),
``w ~ (d + 0.02)^-4``, the four largest kept and normalised; wing bones only weight their own side.

Animation "flap", 48 frames at 24 fps (keys at frames 1..48, LINEAR): two wingbeats and a fold.
Frames 1-12 the downstroke (shoulders from 50 degrees up to 35 down), 13-24 the upstroke with the
elbow and wrist half flexed so the hand comes up folded, 25-36 a second downstroke, 37-48 the
fold: the wings sweep back and the elbow and wrist flex them in against the body. The neck and
head turn the head 35 degrees to the bird's left and back over the shot. Deterministic: same
script, same bytes.

Root masks for the coats (``masks/NAME.npy``, one bool per vertex, read by ``roots: mask_file``):
``body`` (torso, neck, head and tail, without the beak and the wings), ``wings`` (|x| > 0.36),
``primaries`` (16 trailing-edge vertices per hand, |x| from 1.36 to 1.86), ``secondaries`` (16 per
arm, |x| from 0.42 to 1.3) and ``rectrices`` (30 vertices along the tail's back rim, overlapping).

    .venv/bin/python scenes/bird/build.py [--out FILE]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pygltflib
from scipy.spatial.transform import Rotation

from farmcoat.animation.gltf_write import GlbBuilder

HERE = Path(__file__).resolve().parent
FPS = 24.0
FRAMES = np.arange(1, 49)
H = 0.024  # grid spacing of the meshing
LO = np.array([-2.1, -0.62, -1.45])
HI = np.array([2.1, 0.92, 1.62])

# The skeleton at rest: joint positions (the left wing along +x; the right one is its mirror).
SHOULDER = np.array([0.26, 0.16, 0.28])
ELBOW = np.array([0.82, 0.19, 0.2])
WRIST = np.array([1.34, 0.19, 0.14])
TIP = np.array([1.9, 0.17, -0.02])
JOINTS = {
    "root": np.array([0.0, 0.0, 0.0]),
    "neck": np.array([0.0, 0.24, 0.6]),
    "head": np.array([0.0, 0.52, 0.88]),
    "tail": np.array([0.0, 0.02, -0.62]),
    "shoulder_l": SHOULDER, "elbow_l": ELBOW, "wrist_l": WRIST,
    "shoulder_r": SHOULDER * [-1, 1, 1], "elbow_r": ELBOW * [-1, 1, 1], "wrist_r": WRIST * [-1, 1, 1],
}
NAMES = list(JOINTS)
PARENT = {"root": None, "neck": "root", "head": "neck", "tail": "root", "shoulder_l": "root",
          "elbow_l": "shoulder_l", "wrist_l": "elbow_l", "shoulder_r": "root", "elbow_r": "shoulder_r",
          "wrist_r": "elbow_r"}
# The far end of each joint's bone (for the distance weights).
BONE_END = {"root": np.array([0.0, 0.05, 0.45]), "neck": JOINTS["head"], "head": np.array([0.0, 0.5, 1.28]),
            "tail": np.array([0.0, 0.06, -1.3]), "shoulder_l": ELBOW, "elbow_l": WRIST, "wrist_l": TIP,
            "shoulder_r": ELBOW * [-1, 1, 1], "elbow_r": WRIST * [-1, 1, 1], "wrist_r": TIP * [-1, 1, 1]}
BONE_START = {**JOINTS, "root": np.array([0.0, 0.0, -0.45])}


# -- the implicit body ------------------------------------------------------------------------------
def smin(a, b, k):
    """Polynomial smooth minimum (blend radius ``k``)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def ellipsoid(p, centre, radii):
    q = (p - centre) / radii
    k0 = np.linalg.norm(q, axis=-1)
    k1 = np.linalg.norm(q / radii, axis=-1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def tapered(p, a, b, ra, rb):
    """Distance-like function of a capsule from ``a`` (radius ``ra``) to ``b`` (radius ``rb``)."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1) - (ra + (rb - ra) * t)


def wing_segment(p, a, b, ta, tb, ca, cb, back):
    """A flattened tube from ``a`` to ``b``: an elliptic section of half thickness ``t`` (y) and half
    chord ``c`` (across, in the wing plane), centred ``back`` of the chord behind the bone."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    axis = ab / np.linalg.norm(ab)
    across = np.cross([0.0, 1.0, 0.0], axis)  # in the wing plane, perpendicular to the bone
    across /= np.linalg.norm(across)
    if across[2] > 0:
        across = -across  # pointing back, towards the trailing edge
    thick = ta + (tb - ta) * t
    chord = ca + (cb - ca) * t
    r = p - (a + t[..., None] * ab) - (back * chord)[..., None] * across
    y = r[..., 1]
    c = r @ across
    along = r @ axis  # not 0 beyond the ends only: a rounded end cap
    rho = np.sqrt((y / thick) ** 2 + (c / chord) ** 2 + (along / chord) ** 2)
    return (rho - 1.0) * thick


def wing(p, side):
    m = np.array([side, 1.0, 1.0])
    s, e, w, tip = SHOULDER * m, ELBOW * m, WRIST * m, TIP * m
    d = wing_segment(p, s, e, 0.085, 0.065, 0.2, 0.2, 0.45)
    d = smin(d, wing_segment(p, e, w, 0.065, 0.05, 0.2, 0.16, 0.45), 0.05)
    return smin(d, wing_segment(p, w, tip, 0.05, 0.042, 0.16, 0.07, 0.3), 0.05)


def body_function(p):
    """Negative inside the bird, positive outside (about the distance near the surface)."""
    d = ellipsoid(p, np.array([0.0, 0.0, 0.0]), np.array([0.34, 0.36, 0.68]))
    d = smin(d, tapered(p, np.array([0.0, 0.12, 0.5]), np.array([0.0, 0.44, 0.84]), 0.2, 0.14), 0.12)
    d = smin(d, ellipsoid(p, np.array([0.0, 0.54, 0.92]), np.array([0.19, 0.2, 0.23])), 0.08)
    d = smin(d, tapered(p, np.array([0.0, 0.5, 1.08]), np.array([0.0, 0.45, 1.3]), 0.075, 0.03), 0.04)
    tail = ellipsoid(p, np.array([0.0, 0.04, -0.88]), np.array([0.3, 0.055, 0.4]))
    d = smin(d, tail, 0.12)
    for side in (1.0, -1.0):
        d = smin(d, wing(p, side), 0.1)
    return d


def gradient(p, eps=1e-4):
    g = np.empty_like(p)
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = eps
        g[:, axis] = (body_function(p + step) - body_function(p - step)) / (2 * eps)
    return g


def project(p, steps=4):
    """Newton steps onto the zero set of the body function."""
    for _ in range(steps):
        g = gradient(p)
        p = p - (body_function(p) / np.maximum((g * g).sum(1), 1e-12))[:, None] * g
    return p


# -- surface nets --------------------------------------------------------------------------------------
def surface_nets():
    """Vertices and outward triangles of the body function's zero set."""
    axes = [np.arange(lo, hi + H / 2, H) for lo, hi in zip(LO, HI)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    f = body_function(grid.reshape(-1, 3)).reshape(grid.shape[:3])
    f[f == 0] = 1e-12  # no grid point on the surface: every crossing is strict
    inside = f < 0
    shape = np.array(f.shape)
    # A cell (i, j, k) is the cube from grid point (i, j, k) to (i+1, j+1, k+1).
    corners = [(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    cell_inside = np.stack([inside[a:shape[0] - 1 + a, b:shape[1] - 1 + b, c:shape[2] - 1 + c]
                            for a, b, c in corners])
    crossed = cell_inside.any(0) & ~cell_inside.all(0)
    cells = np.argwhere(crossed)
    index = np.full(crossed.shape, -1, dtype=np.int64)
    index[tuple(cells.T)] = np.arange(len(cells))
    # Cell vertex: the mean of its edges' crossing points.
    total = np.zeros((len(cells), 3))
    count = np.zeros(len(cells))
    for a, b in [(x, y) for x in range(8) for y in range(x + 1, 8)]:
        ca, cb = np.array(corners[a]), np.array(corners[b])
        if np.abs(ca - cb).sum() != 1:
            continue
        ia, ib = cells + ca, cells + cb
        fa, fb = f[tuple(ia.T)], f[tuple(ib.T)]
        hit = (fa < 0) != (fb < 0)
        t = fa[hit] / (fa[hit] - fb[hit])
        pa = LO + H * ia[hit]
        total[hit] += pa + t[:, None] * H * (cb - ca)
        count[hit] += 1
    vertices = total / count[:, None]
    # A quad per crossing grid edge, around the edge counter-clockwise seen from the outside.
    quads = []
    for axis in range(3):
        b, c = (axis + 1) % 3, (axis + 2) % 3
        step = np.zeros(3, dtype=np.int64)
        step[axis] = 1
        lo = inside[tuple(slice(0, n - 1) if d == axis else slice(None) for d, n in enumerate(shape))]
        hi = inside[tuple(slice(1, n) if d == axis else slice(None) for d, n in enumerate(shape))]
        edges = np.argwhere(lo != hi)
        # Edges on the grid's border have fewer than four cells; the body stays inside the grid.
        ok = (edges[:, b] > 0) & (edges[:, c] > 0) & (edges[:, b] < shape[b] - 1) & (edges[:, c] < shape[c] - 1)
        edges = edges[ok]
        around = []
        for db, dc in ((-1, -1), (0, -1), (0, 0), (-1, 0)):
            cell = edges.copy()
            cell[:, b] += db
            cell[:, c] += dc
            around.append(index[tuple(cell.T)])
        q = np.stack(around, 1)
        outward = lo[tuple(edges.T)]  # inside at the low end: the normal points along +axis
        q = np.where(outward[:, None], q, q[:, ::-1])
        quads.append(q)
    quads = np.concatenate(quads)
    assert (quads >= 0).all()
    return vertices, quads


def triangulate(vertices, quads):
    """Split each quad along its shorter diagonal."""
    d02 = np.linalg.norm(vertices[quads[:, 0]] - vertices[quads[:, 2]], axis=1)
    d13 = np.linalg.norm(vertices[quads[:, 1]] - vertices[quads[:, 3]], axis=1)
    short = (d02 <= d13)[:, None]
    a = np.where(short, quads[:, [0, 1, 2]], quads[:, [0, 1, 3]])
    b = np.where(short, quads[:, [0, 2, 3]], quads[:, [1, 2, 3]])
    return np.concatenate([a, b])


def smooth(vertices, faces, rounds=6, weight=0.5):
    """Laplacian smoothing (uniform weights), each round projected back onto the surface."""
    edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1), axis=0)
    n = len(vertices)
    degree = np.bincount(edges.ravel(), minlength=n).astype(np.float64)
    for _ in range(rounds):
        total = np.zeros_like(vertices)
        np.add.at(total, edges[:, 0], vertices[edges[:, 1]])
        np.add.at(total, edges[:, 1], vertices[edges[:, 0]])
        vertices = project(vertices + weight * (total / degree[:, None] - vertices))
    return vertices


def body_mesh():
    vertices, quads = surface_nets()
    vertices = project(vertices)
    faces = triangulate(vertices, quads)
    vertices = smooth(vertices, faces)
    faces = triangulate(vertices, quads)  # the diagonals again, for the smoothed positions
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flipped = int((np.einsum("ij,ij->i", normal, gradient(tri.mean(1))) <= 0).sum())
    if flipped:
        raise SystemExit(f"{flipped} triangles face into the body")
    return vertices, faces


# -- skinning and animation ------------------------------------------------------------------------
def segment_distance(p, a, b):
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def skin_weights(vertices):
    """(V, 4) joint indices and weights: inverse distance to the bones, four largest, normalised."""
    d = np.stack([segment_distance(vertices, BONE_START[n], BONE_END[n]) for n in NAMES], 1)
    w = (d + 0.02) ** -4.0
    for j, name in enumerate(NAMES):  # a wing bone only moves its own side
        if name.endswith("_l"):
            w[vertices[:, 0] < 0.05, j] = 0.0
        elif name.endswith("_r"):
            w[vertices[:, 0] > -0.05, j] = 0.0
    order = np.argsort(-w, axis=1, kind="stable")[:, :4]
    top = np.take_along_axis(w, order, axis=1)
    top /= top.sum(1, keepdims=True)
    top[top < 1e-3] = 0.0
    top /= top.sum(1, keepdims=True)
    order[top == 0] = 0
    return order.astype(np.uint8), top.astype(np.float32)


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def flap_angles():
    """Per frame: shoulder elevation, shoulder sweep back, elbow and wrist flexion (degrees, left
    wing) and the head's turn."""
    f = FRAMES.astype(np.float64)
    up, down = 50.0, -35.0
    elevation = np.empty_like(f)
    flex = np.zeros_like(f)
    sweep = np.zeros_like(f)
    for i, x in enumerate(f):
        if x <= 12:  # downstroke
            elevation[i] = up + (down - up) * smoothstep((x - 1) / 11)
        elif x <= 24:  # upstroke, flexed on the way
            u = (x - 12) / 12
            elevation[i] = down + (up - down) * smoothstep(u)
            flex[i] = np.sin(np.pi * u) * 0.55
        elif x <= 36:  # second downstroke
            elevation[i] = up + (down - up) * smoothstep((x - 24) / 12)
        else:  # fold
            u = smoothstep((x - 36) / 12)
            elevation[i] = down + (5.0 - down) * u
            flex[i] = u
            sweep[i] = u
    turn = 35.0 * np.sin(np.pi * (f - 1) / 47) ** 2
    return elevation, sweep * 25.0, flex * 75.0, flex * 95.0, turn


def rotations():
    """Joint rotations ``(frames, joints, 4)`` (glTF x, y, z, w)."""
    elevation, sweep, elbow, wrist, turn = flap_angles()
    q = np.zeros((len(FRAMES), len(NAMES), 4))
    q[..., 3] = 1.0
    for side, suffix in ((1.0, "_l"), (-1.0, "_r")):
        # Elevation about the body axis (+z lifts +x); sweep back about y; the elbow flexes the
        # forearm back and the wrist the hand further back, in the wing plane (about y).
        shoulder = (Rotation.from_rotvec(np.radians(side * elevation)[:, None] * [0.0, 0.0, 1.0])
                    * Rotation.from_rotvec(np.radians(side * sweep)[:, None] * [0.0, 1.0, 0.0]))
        q[:, NAMES.index("shoulder" + suffix)] = shoulder.as_quat()
        q[:, NAMES.index("elbow" + suffix)] = Rotation.from_rotvec(
            np.radians(side * elbow)[:, None] * [0.0, 1.0, 0.0]).as_quat()
        q[:, NAMES.index("wrist" + suffix)] = Rotation.from_rotvec(
            np.radians(side * wrist)[:, None] * [0.0, 1.0, 0.0]).as_quat()
    # The head turns to the bird's left (+x), the neck taking a third of it.
    q[:, NAMES.index("neck")] = Rotation.from_rotvec(np.radians(turn / 3)[:, None] * [0.0, 1.0, 0.0]).as_quat()
    q[:, NAMES.index("head")] = Rotation.from_rotvec(np.radians(2 * turn / 3)[:, None] * [0.0, 1.0, 0.0]).as_quat()
    # Neighbouring keys on one side of the quaternion sphere, for interpolation.
    flip = np.cumprod(np.where(np.sum(q[1:] * q[:-1], axis=-1) < 0, -1.0, 1.0), axis=0)
    q[1:] *= flip[..., None]
    return q


def _stations(vertices, candidates, coordinate, stations):
    """The candidate vertex nearest each station of ``coordinate`` (unique, in station order)."""
    idx = np.flatnonzero(candidates)
    picked = [int(idx[np.argmin(np.abs(coordinate[idx] - s))]) for s in stations]
    return list(dict.fromkeys(picked))


def root_masks(vertices, faces) -> dict:
    """The masks of the coats' roots (see the module's docstring)."""
    from farmcoat.geometry import vertex_normals

    normals = vertex_normals(vertices, faces)
    x = vertices[:, 0]
    wings = np.abs(x) > 0.36
    beak = vertices[:, 2] > 1.12
    trailing = wings & (normals[:, 2] < -0.8)
    masks = {"body": ~wings & ~beak, "wings": wings}
    for name, stations in (("primaries", np.linspace(1.36, 1.86, 16)), ("secondaries", np.linspace(0.42, 1.3, 16))):
        mask = np.zeros(len(vertices), dtype=bool)
        for side in (1.0, -1.0):
            mask[_stations(vertices, trailing & (side * x > 0), side * x, stations)] = True
        masks[name] = mask
    rim = (vertices[:, 2] < -1.05) & (np.abs(vertices[:, 1] - 0.04) < 0.04) & (normals[:, 2] < -0.3)
    masks["rectrices"] = np.zeros(len(vertices), dtype=bool)
    masks["rectrices"][_stations(vertices, rim, x, np.linspace(-0.23, 0.23, 30))] = True
    return masks


def build(out: Path, masks: Path | None = None) -> dict:
    vertices, faces = body_mesh()
    joints, weights = skin_weights(vertices)

    g = GlbBuilder(generator="farmcoat scenes/bird/build.py")
    gl = g.gltf
    attributes = pygltflib.Attributes(
        POSITION=g.add(vertices.astype(np.float32), target=pygltflib.ARRAY_BUFFER, bounds=True),
        JOINTS_0=g.add(joints, target=pygltflib.ARRAY_BUFFER),
        WEIGHTS_0=g.add(weights, target=pygltflib.ARRAY_BUFFER),
    )
    gl.materials = [pygltflib.Material(name="bird", pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
        baseColorFactor=[0.45, 0.38, 0.3, 1.0], metallicFactor=0.0, roughnessFactor=0.8))]
    gl.meshes = [pygltflib.Mesh(name="bird", primitives=[pygltflib.Primitive(
        attributes=attributes, material=0,
        indices=g.add(faces.ravel().astype(np.uint16), target=pygltflib.ELEMENT_ARRAY_BUFFER))])]
    first = 2  # node of the first joint
    node = {name: first + i for i, name in enumerate(NAMES)}
    gl.nodes = [pygltflib.Node(name="bird", mesh=0, skin=0), pygltflib.Node(name="armature", children=[node["root"]])]
    for name in NAMES:
        parent = PARENT[name]
        local = JOINTS[name] - (JOINTS[parent] if parent else 0.0)
        gl.nodes.append(pygltflib.Node(name=name, translation=local.tolist(),
                                       children=[node[c] for c in NAMES if PARENT[c] == name]))
    inverse_bind = np.broadcast_to(np.eye(4), (len(NAMES), 4, 4)).copy()
    inverse_bind[:, :3, 3] = -np.array([JOINTS[n] for n in NAMES])
    gl.skins = [pygltflib.Skin(name="bird_skeleton", skeleton=1, joints=[node[n] for n in NAMES],
                               inverseBindMatrices=g.add(inverse_bind.astype(np.float32)))]
    gl.scenes = [pygltflib.Scene(nodes=[0, 1])]
    gl.scene = 0

    times = g.add((FRAMES / FPS).astype(np.float32), bounds=True)
    q = rotations()
    moving = [j for j, n in enumerate(NAMES) if not np.allclose(q[:, j], [0, 0, 0, 1])]
    samplers = [pygltflib.AnimationSampler(input=times, output=g.add(q[:, j].astype(np.float32))) for j in moving]
    channels = [pygltflib.AnimationChannel(sampler=i, target=pygltflib.AnimationChannelTarget(
        node=node[NAMES[j]], path="rotation")) for i, j in enumerate(moving)]
    gl.animations = [pygltflib.Animation(name="flap", samplers=samplers, channels=channels)]
    g.save(out)
    # The masks are of the stored (float32) vertices, which every reader of the file sees.
    stored = vertices.astype(np.float32).astype(np.float64)
    counts = {}
    folder = out.parent / "masks" if masks is None else masks
    folder.mkdir(parents=True, exist_ok=True)
    for name, mask in root_masks(stored, faces).items():
        np.save(folder / f"{name}.npy", mask)
        counts[name] = int(mask.sum())
    return {"file": str(out), "bytes": out.stat().st_size, "vertices": len(vertices), "faces": len(faces),
            "mask vertices": counts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "bird.glb")
    parser.add_argument("--masks", type=Path, default=None, help="folder of the root masks (default: masks/ beside --out)")
    args = parser.parse_args()
    for key, value in build(args.out, args.masks).items():
        print(f"{key}: {value}")


if __name__ == "__main__":
    main()
