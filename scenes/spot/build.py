"""Build scenes/spot/spot_patches.png: black-and-white cow patches for Spot, drawn in her UV space.

Spot (scenes/assets/spot.obj) comes with texture coordinates but no texture. The patches are a
function of the 3D point on her surface, not of uv: every texel inside one of her UV triangles is
mapped through its barycentric coordinates back to the point of the body it covers, so the patches
run on unbroken across the UV seams. A point is black inside one of ``PATCHES`` blobs: balls round
vertices picked by a fixed seed, their edges made irregular by a few plane waves. Texels no
triangle covers take the nearest covered texel's colour, so bilinear lookups at a chart's edge do
not pick up the background. The PNG is 8-bit sRGB, as the colour map reads it. Deterministic:
same script, same bytes.

    .venv/bin/python scenes/spot/build.py [--out FILE] [--size 512]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image
from scipy import ndimage

from farmcoat.animation.static import read_mesh, read_texcoords
from farmcoat.fileio import atomic_path

HERE = Path(__file__).resolve().parent
MESH = HERE.parent / "assets" / "spot.obj"
PATCHES = 26
SEED = 7
WHITE = (236, 231, 222)  # sRGB, 8 bit
BLACK = (28, 24, 22)


def surface_points(size: int) -> tuple[np.ndarray, np.ndarray]:
    """``(size, size, 3)`` the body point each texel covers (row 0 at the top, v = 1) and a
    ``(size, size)`` mask of the covered texels. uv outside [0, 1] wraps, as the lookup repeats."""
    vertices, faces = read_mesh(MESH)
    uv = read_texcoords(MESH)
    points = np.zeros((size, size, 3))
    covered = np.zeros((size, size), dtype=bool)
    # texel coordinates with texel centres at integers + 0.5: x = u size, y = (1 - v) size
    xy = np.stack([uv[..., 0] * size, (1.0 - uv[..., 1]) * size], axis=-1)
    for face, (a, b, c) in zip(faces, xy):
        lo = np.floor(np.minimum(np.minimum(a, b), c) - 0.5).astype(int)
        hi = np.ceil(np.maximum(np.maximum(a, b), c) + 0.5).astype(int)
        gx, gy = np.meshgrid(np.arange(lo[0], hi[0]) + 0.5, np.arange(lo[1], hi[1]) + 0.5)
        p = np.stack([gx.ravel(), gy.ravel()], axis=1)
        d = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
        if d == 0:
            continue
        w0 = ((b[1] - c[1]) * (p[:, 0] - c[0]) + (c[0] - b[0]) * (p[:, 1] - c[1])) / d
        w1 = ((c[1] - a[1]) * (p[:, 0] - c[0]) + (a[0] - c[0]) * (p[:, 1] - c[1])) / d
        w = np.stack([w0, w1, 1.0 - w0 - w1], axis=1)
        # a small tolerance closes the hairline gaps between neighbouring triangles
        inside = (w >= -1e-3).all(axis=1)
        i = np.floor(p[inside, 0]).astype(int) % size
        j = np.floor(p[inside, 1]).astype(int) % size
        points[j, i] = w[inside] @ vertices[face]
        covered[j, i] = True
    return points, covered


def patch_mask(points: np.ndarray) -> np.ndarray:
    """How black each point is, in [0, 1]: inside a blob, with a soft edge a few texels wide."""
    vertices, _ = read_mesh(MESH)
    rng = np.random.default_rng(SEED)
    centres = vertices[rng.choice(len(vertices), PATCHES, replace=False)]
    radii = rng.uniform(0.07, 0.17, PATCHES)
    waves = rng.normal(size=(4, 3))
    waves *= rng.uniform(12.0, 30.0, (4, 1)) / np.linalg.norm(waves, axis=1, keepdims=True)
    phases = rng.uniform(0.0, 2 * np.pi, 4)
    p = points.reshape(-1, 3)
    wobble = 0.12 * np.sin(p @ waves.T + phases).sum(axis=1)
    distance = np.linalg.norm(p[:, None, :] - centres[None, :, :], axis=2) / radii[None, :]
    field = distance.min(axis=1) + wobble
    return np.clip((1.05 - field) / 0.1, 0.0, 1.0).reshape(points.shape[:2])


def build(size: int) -> np.ndarray:
    """The ``(size, size, 3)`` uint8 sRGB image."""
    points, covered = surface_points(size)
    black = patch_mask(points)
    # Texels no triangle covers copy their nearest covered texel (ties: scipy's fixed order).
    _, (rows, cols) = ndimage.distance_transform_edt(~covered, return_indices=True)
    black = black[rows, cols]
    colour = np.asarray(WHITE, float) + black[..., None] * (np.asarray(BLACK, float) - np.asarray(WHITE, float))
    return np.round(colour).astype(np.uint8)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "spot_patches.png")
    parser.add_argument("--size", type=int, default=512)
    args = parser.parse_args()
    image = build(args.size)
    with atomic_path(args.out, suffix=".png") as tmp:
        Image.fromarray(image, "RGB").save(tmp, format="PNG", optimize=True)
    print(f"{args.out}: {args.size}x{args.size}, {args.out.stat().st_size:,} bytes")


if __name__ == "__main__":
    main()
