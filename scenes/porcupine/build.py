"""Build scenes/porcupine/porcupine.obj: a porcupine-like body at the scale of the paper's Figure 9.

The paper grew its porcupine's quills with n1 = 4, n2 = 15, k1 = k2 = 9; n2 is a distance in mesh
units, so the body here is about 57 units long (quills of 5 to 10 units are a tenth to a fifth of
it). The shape is the smooth union of a few ellipsoids (a humped body, a head, a blunt snout and
four stubby feet) cut flat underneath, as an implicit function. An icosphere of 2562 vertices is
projected onto it along rays from inside the body, then relaxed: each vertex moves a little
towards the mean of its neighbours within the surface and is put back on it, which evens out the
triangles (edges 0.5 to 4 units, 1.4 on average; the longest round the feet). Axes: +Y up, the head towards +X, the floor at y = -13.
Deterministic: same script, same bytes.

    .venv/bin/python scenes/porcupine/build.py [--out FILE]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import trimesh

from farmcoat.animation.static import write_obj

HERE = Path(__file__).resolve().parent
#: (centre, radii) of the ellipsoids, in mesh units.
PARTS = [
    ((-6.0, 2.0, 0.0), (20.0, 13.0, 14.0)),  # body, highest over the hips
    ((4.0, -0.5, 0.0), (12.0, 10.0, 11.5)),  # shoulders
    ((20.0, -2.0, 0.0), (7.0, 6.5, 6.5)),  # head
    ((27.0, -4.0, 0.0), (4.0, 3.0, 3.0)),  # snout
    ((10.0, -11.0, 7.5), (3.5, 3.5, 3.5)),  # feet
    ((10.0, -11.0, -7.5), (3.5, 3.5, 3.5)),
    ((-15.0, -11.0, 8.5), (4.0, 3.5, 3.5)),
    ((-15.0, -11.0, -8.5), (4.0, 3.5, 3.5)),
]
BLEND = 2.0  # smooth-union width
FLOOR = -13.0
CENTRE = np.array([0.0, -2.0, 0.0])  # inside the body: every ray from here meets the surface once
SUBDIVISIONS = 4
STRETCH = np.array([2.0, 1.0, 1.0])
RELAX_STEPS = 40


def _smooth_min(values: np.ndarray, k: float) -> np.ndarray:
    """-k log sum exp(-v / k) over the first axis: a smooth minimum (union of the parts)."""
    m = values.min(axis=0)
    return m - k * np.log(np.exp(-(values - m) / k).sum(axis=0))


def shape(p: np.ndarray) -> np.ndarray:
    """An approximately distance-like implicit function of points (M,3): < 0 inside the body."""
    parts = []
    for centre, radii in PARTS:
        q = (p - np.asarray(centre)) / np.asarray(radii)
        parts.append((np.linalg.norm(q, axis=1) - 1.0) * min(radii))
    body = _smooth_min(np.stack(parts), BLEND)
    below = FLOOR - p[:, 1]  # > 0 under the floor
    return -_smooth_min(np.stack([-body, -below]), 1.0)  # smooth maximum: cut the underside flat


def gradient(p: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Central-difference gradient of :func:`shape` at points (M,3)."""
    return np.stack([(shape(p + h * e) - shape(p - h * e)) / (2 * h) for e in np.eye(3)], axis=1)


def onto_surface(p: np.ndarray, steps: int = 4) -> np.ndarray:
    """Newton steps along the gradient, putting points (near the surface) on it."""
    for _ in range(steps):
        g = gradient(p)
        p = p - (shape(p) / np.einsum("ij,ij->i", g, g))[:, None] * g
    return p


def along_rays(directions: np.ndarray, far: float = 60.0, steps: int = 60) -> np.ndarray:
    """The surface point on each ray ``CENTRE + t * direction`` (bisection on t in [0, far])."""
    lo, hi = np.zeros(len(directions)), np.full(len(directions), far)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        inside = shape(CENTRE + mid[:, None] * directions) < 0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    return CENTRE + (0.5 * (lo + hi))[:, None] * directions


def relax(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Even out the triangles: tangential steps towards the neighbours' mean, then back onto the surface."""
    edges = trimesh.Trimesh(vertices, faces, process=False).edges_unique
    ends = np.concatenate([edges, edges[:, ::-1]])
    count = np.bincount(ends[:, 0], minlength=len(vertices))[:, None]
    v = vertices
    for _ in range(RELAX_STEPS):
        mean = np.zeros_like(v)
        np.add.at(mean, ends[:, 0], v[ends[:, 1]])
        step = mean / count - v
        n = gradient(v)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        step -= np.einsum("ij,ij->i", step, n)[:, None] * n
        v = onto_surface(v + 0.5 * step)
    return v


def porcupine_mesh() -> tuple[np.ndarray, np.ndarray]:
    """Vertices and outward-facing triangles of the body."""
    sphere = trimesh.creation.icosphere(subdivisions=SUBDIVISIONS)
    # Rays through an icosphere stretched to the body's proportions spread the vertices about
    # evenly from the start (rays through a round sphere would leave the snout sparse).
    directions = np.asarray(sphere.vertices, dtype=np.float64) * STRETCH
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    faces = np.asarray(sphere.faces, dtype=np.int64)
    vertices = relax(along_rays(directions), faces)
    # The icosphere's faces point outwards, and the projection keeps their order.
    normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    if (np.einsum("ij,ij->i", normals, gradient(vertices[faces].mean(axis=1))) <= 0).any():
        raise SystemExit("porcupine: a triangle folded over in the projection")
    return vertices, faces


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "porcupine.obj")
    args = parser.parse_args(argv)
    vertices, faces = porcupine_mesh()
    comment = f"porcupine-like body, {len(vertices)} vertices, made by scenes/porcupine/build.py"
    write_obj(args.out, vertices, faces, comment)
    print(f"{args.out}: {len(vertices)} vertices, {len(faces)} faces, "
          f"extent {np.round(vertices.max(0) - vertices.min(0), 1).tolist()}")


if __name__ == "__main__":
    main()
