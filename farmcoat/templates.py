"""Built-in feather templates, each of unit length along +y with its base vertex at the origin.

Every builder returns ``(vertices (J,3), faces)``; :meth:`farmcoat.Template.builtin` wraps them.
"""

from __future__ import annotations

import numpy as np


def _vane(rows: int, cols: int, width, cup: float, length: float = 1.0, z=None):
    """A single-sheet vane: a base vertex at the origin, then ``rows`` x ``cols`` grid rows along y.

    ``width(y)`` is the half width at height y in (0, 1]; ``cup`` bends the vane across its width
    (z = cup * x^2) so that neighbouring feathers overlap like shingles rather than cutting.
    """
    y = length * np.linspace(0, 1, rows + 1)[1:]
    u = np.linspace(-1, 1, cols)
    half = width(y / length)
    X = half[:, None] * u[None, :]
    Y = np.broadcast_to(y[:, None], X.shape)
    Z = cup * X**2 if z is None else z(X, Y)
    verts = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([X, Y, Z], axis=-1).reshape(-1, 3)])
    grid = 1 + np.arange(rows * cols).reshape(rows, cols)
    faces = [[0, grid[0, c + 1], grid[0, c]] for c in range(cols - 1)]
    a, b = grid[:-1, :-1].ravel(), grid[:-1, 1:].ravel()
    c, d = grid[1:, 1:].ravel(), grid[1:, :-1].ravel()
    faces += np.stack([a, b, c], axis=1).tolist() + np.stack([a, c, d], axis=1).tolist()
    return verts, np.asarray(faces, dtype=np.int64)


def contour() -> tuple[np.ndarray, np.ndarray]:
    """A body (contour) feather: a rounded, slightly cupped vane; 49 vertices like the paper's owl."""
    return _vane(6, 8, lambda y: 0.06 + 0.34 * np.sin(np.pi * np.clip(y, 0, 1) ** 0.8), cup=0.15)


def flight() -> tuple[np.ndarray, np.ndarray]:
    """A flight (remex) feather: long and narrow, with a slightly asymmetric vane."""
    return _vane(16, 4, lambda y: 0.03 + 0.11 * np.sin(np.pi * np.clip(y, 0, 1) ** 0.6), cup=0.3)


def _tube(radius, rings: int, sides: int, length: float = 1.0, bend=lambda y: 0.0 * y):
    """A closed tube along +y: base vertex at the origin, ``rings`` rings of ``sides`` vertices whose
    radius is ``radius(y)``, and a tip vertex at y = length (displaced in z by ``bend``)."""
    y = length * np.linspace(0, 1, rings + 2)[1:-1]
    theta = 2 * np.pi * np.arange(sides) / sides
    r = radius(y / length)
    X = r[:, None] * np.cos(theta)[None, :]
    Z = r[:, None] * np.sin(theta)[None, :] + bend(y / length)[:, None]
    Y = np.broadcast_to(y[:, None], X.shape)
    tip = [[0.0, length, float(bend(np.array([1.0]))[0])]]
    verts = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([X, Y, Z], -1).reshape(-1, 3), tip])
    ring = 1 + np.arange(rings * sides).reshape(rings, sides)
    nxt = np.roll(ring, -1, axis=1)
    faces = [[0, ring[0, k], nxt[0, k]] for k in range(sides)]
    a, b, c, d = ring[:-1].ravel(), nxt[:-1].ravel(), nxt[1:].ravel(), ring[1:].ravel()
    faces += np.stack([a, d, c], 1).tolist() + np.stack([a, c, b], 1).tolist()
    top = len(verts) - 1
    faces += [[ring[-1, k], top, nxt[-1, k]] for k in range(sides)]
    return verts, np.asarray(faces, dtype=np.int64)


def quill() -> tuple[np.ndarray, np.ndarray]:
    """A porcupine quill: a thick, tapering closed tube (real thickness, not a sheet)."""
    return _tube(lambda y: 0.035 * (1 - y) ** 0.7 + 0.004, rings=10, sides=6)


def clump() -> tuple[np.ndarray, np.ndarray]:
    """A fur clump: a fat tuft that tapers to a point and curls a little towards +z."""
    return _tube(lambda y: 0.12 * np.sin(np.pi * (0.15 + 0.85 * y)) ** 0.8 * (1 - y) ** 0.3 + 0.005,
                 rings=7, sides=7, bend=lambda y: 0.08 * y**2)


def scale() -> tuple[np.ndarray, np.ndarray]:
    """A fish or pine-cone scale: a rounded, domed plate with a thick (closed) edge."""
    rows, cols = 5, 7
    width = lambda y: 0.5 * np.sqrt(np.clip(1 - (1 - y) ** 2, 0, 1)) * (1.0 - 0.3 * y) + 0.05  # noqa: E731
    top_v, top_f = _vane(rows, cols, width, cup=0.0, length=1.0,
                         z=lambda X, Y: 0.06 + 0.08 * (1 - (X / 0.5) ** 2).clip(0) * np.sin(np.pi * Y))
    bot_v, bot_f = _vane(rows, cols, width, cup=0.0, length=1.0, z=lambda X, Y: 0.0 * X)
    n = len(top_v)
    # Bottom sheet shares the base vertex; its other vertices follow the top's, faces reversed.
    verts = np.concatenate([top_v, bot_v[1:]])
    remap = np.concatenate([[0], np.arange(n, 2 * n - 1)])
    faces = np.concatenate([top_f, remap[bot_f][:, ::-1]])
    grid_t = 1 + np.arange(rows * cols).reshape(rows, cols)
    grid_b = remap[grid_t]
    rim_t = np.concatenate([grid_t[:, 0], grid_t[-1, 1:], grid_t[::-1, -1][1:]])
    rim_b = np.concatenate([grid_b[:, 0], grid_b[-1, 1:], grid_b[::-1, -1][1:]])
    side = []
    for i in range(len(rim_t) - 1):
        side += [[rim_t[i], rim_b[i], rim_b[i + 1]], [rim_t[i], rim_b[i + 1], rim_t[i + 1]]]
    return verts, np.concatenate([faces, np.asarray(side, dtype=np.int64)])


#: Name -> builder of every built-in template.
BUILTINS = {"contour": contour, "flight": flight, "scale": scale, "quill": quill, "clump": clump}
