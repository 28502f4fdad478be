"""Build scenes/pinecone/pinecone.obj: a pine-cone-like body whose vertices follow a phyllotactic spiral.

A closed egg-shaped surface of revolution, 12 units tall (read them as centimetres), widest a
third of the way up and slightly pointed at the apex, with 320 vertices placed as the scales of a
real cone are: vertex i sits at the height that leaves a fraction (i + 1/2) / 320 of the surface
area below it and turns by the golden angle (137.5 degrees) from vertex i - 1, so the vertices are
evenly spread and line up in the interlocking spirals of a pine cone. The solid is
convex, so its convex hull triangulates the vertices. Axes: +Y up the cone's axis, the base (where
the stalk would be) at y = 0, the apex at y = 12. Deterministic: same script, same bytes.

    .venv/bin/python scenes/pinecone/build.py [--out FILE]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from farmcoat.animation.static import write_obj

HERE = Path(__file__).resolve().parent
HEIGHT = 12.0
RADIUS = 3.6  # the widest section
COUNT = 320
GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def radius(t: np.ndarray) -> np.ndarray:
    """The radius at height fraction ``t`` in [0, 1]: rounded at the base, tapering to the apex."""
    p, q = 0.5, 0.85
    peak = p / (p + q)
    return RADIUS * (t**p * (1 - t) ** q) / (peak**p * (1 - peak) ** q)


def spiral_points() -> np.ndarray:
    """``COUNT`` points on the surface, evenly by area, along the golden-angle spiral."""
    t = np.linspace(0.0, 1.0, 20001)
    r = radius(t)
    y = HEIGHT * t
    # Area of the surface below each height: 2 pi r ds, by the trapezium rule.
    ds = np.hypot(np.diff(y), np.diff(r))
    area = np.concatenate([[0.0], np.cumsum(np.pi * (r[1:] + r[:-1]) * ds)])
    targets = (np.arange(COUNT) + 0.5) / COUNT * area[-1]
    ti = np.interp(targets, area, t)
    ri, angle = radius(ti), GOLDEN_ANGLE * np.arange(COUNT)
    return np.stack([ri * np.cos(angle), HEIGHT * ti, ri * np.sin(angle)], axis=1)


def pinecone_mesh() -> tuple[np.ndarray, np.ndarray]:
    vertices = spiral_points()
    hull = ConvexHull(vertices)
    if len(hull.vertices) != len(vertices):
        raise SystemExit("pinecone: the profile is not convex, some vertices are inside the hull")
    faces = hull.simplices.astype(np.int64)
    # Orient every triangle outwards (the hull's simplices come in either order).
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = np.einsum("ij,ij->i", normals, tri.mean(axis=1) - vertices.mean(axis=0)) < 0
    faces[inward] = faces[inward][:, ::-1]
    # A stable face order (Qhull's depends on its internals): each face starting at its lowest
    # index (a rotation, so the orientation is kept), then sorted.
    first = np.argmin(faces, axis=1)[:, None]
    faces = np.take_along_axis(faces, (first + np.arange(3)) % 3, axis=1)
    return vertices, faces[np.lexsort(faces.T[::-1])]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "pinecone.obj")
    args = parser.parse_args(argv)
    vertices, faces = pinecone_mesh()
    comment = f"pine-cone-like body, {len(vertices)} vertices on a golden-angle spiral, made by scenes/pinecone/build.py"
    write_obj(args.out, vertices, faces, comment)
    print(f"{args.out}: {len(vertices)} vertices, {len(faces)} faces, "
          f"extent {np.round(vertices.max(0) - vertices.min(0), 2).tolist()}")


if __name__ == "__main__":
    main()
