"""Built-in feather templates, each of unit length along +y with its base vertex at the origin.

Every builder returns ``(vertices (J,3), faces)`` or ``(vertices, faces, uv)``;
:meth:`farmcoat.Template.builtin` wraps them. ``uv`` (J,2) are coordinates across the vane:
``u`` in [0, 1] from the outer edge (x < 0) through the rachis (0.5) to the inner edge, ``v`` in
[0, 1] from the base to the tip. Renderers use them for patterns across a feather (bars, tips,
the rachis, barb stripes, the alpha outline); they never change the deformation.

:func:`feather` is a shape family of vaned feathers (a rachis and two vanes) with parameters;
:data:`FAMILIES` holds its presets for the feathers of a bird, registered as built-ins too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any, NoReturn, cast

import numpy as np
from numpy.typing import NDArray

from .errors import FarmcoatError


def _vane(
    rows: int,
    cols: int,
    width: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    cup: float,
    length: float = 1.0,
    z: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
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


def _grid_uv(rows: int, cols: int) -> NDArray[np.float64]:
    """The uv of :func:`_vane`'s vertices: the base (0.5, 0), then the grid row by row."""
    v = np.linspace(0, 1, rows + 1)[1:]
    u = np.linspace(0, 1, cols)
    grid = np.stack(np.broadcast_arrays(u[None, :], v[:, None]), -1).reshape(-1, 2)
    return np.concatenate([[[0.5, 0.0]], grid])


def contour() -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """A body (contour) feather: a rounded, slightly cupped vane; 49 vertices like the paper's owl."""
    v, f = _vane(6, 8, lambda y: 0.06 + 0.34 * np.sin(np.pi * np.clip(y, 0, 1) ** 0.8), cup=0.15)
    return v, f, _grid_uv(6, 8)


def flight() -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """A flight (remex) feather: long and narrow, with a slightly asymmetric vane."""
    v, f = _vane(16, 4, lambda y: 0.03 + 0.11 * np.sin(np.pi * np.clip(y, 0, 1) ** 0.6), cup=0.3)
    return v, f, _grid_uv(16, 4)


# -- the vaned-feather family -----------------------------------------------------------------------
@dataclass(frozen=True)
class FeatherShape:
    """Parameters of :func:`feather` (lengths are fractions of the feather's length, 1 by default).

    ``width``: the widest full width of the two vanes together. ``profile``: how the width runs
    from base to tip, ``round`` (widest in the middle, a round tip: contour feathers, coverts),
    ``blade`` (widening fast, long and parallel, a rounded tip: remiges, rectrices) or ``fan``
    (widest near the tip: down). ``base_width``: the width at the base, as a fraction of
    ``width`` (the bare calamus when small). ``curvature``: the rachis bends sideways (towards
    +x) by this much at the tip; ``arch``: it bends down (-z, towards the body) by this much.
    ``cup``: the vanes curl up (+z) across the width, z = cup * x^2 / (width/2), so neighbours
    shingle. ``asymmetry`` in [0, 0.9): the outer vane (x < 0) is ``1 - asymmetry`` and the inner
    vane ``1 + asymmetry`` times half the width (flight feathers' narrow leading vane). ``notch``
    in [0, 1): the inner vane narrows by this fraction just past two thirds of the length (the
    emargination of outer primaries). ``split``: that many notches, ``split_depth`` deep, cut the
    tip evenly across the width (0: a whole tip; 1: a forked tip, split at the rachis).
    ``rachis``: the shaft's height above the vanes
    at the base (a ridge along the centre, tapering to the tip). ``rows`` x ``cols`` the grid
    (``cols`` odd, so one column is the rachis).
    """

    length: float = 1.0
    width: float = 0.6
    profile: str = "round"
    base_width: float = 0.15
    curvature: float = 0.0
    arch: float = 0.0
    cup: float = 0.08
    asymmetry: float = 0.0
    notch: float = 0.0
    split: int = 0
    split_depth: float = 0.12
    rachis: float = 0.01
    rows: int = 8
    cols: int = 9

    def check(self) -> FeatherShape:
        """Raise :class:`FarmcoatError` naming the first parameter out of range."""

        def bad(name: str, rule: str) -> NoReturn:
            raise FarmcoatError(f"template: {name} = {getattr(self, name)!r} must be {rule}")

        if not self.length > 0:
            bad("length", "> 0")
        if not self.width > 0:
            bad("width", "> 0")
        if self.profile not in PROFILES:
            bad("profile", "one of " + ", ".join(PROFILES))
        if not 0 <= self.base_width <= 1:
            bad("base_width", "in [0, 1]")
        if not 0 <= self.asymmetry < 0.9:
            bad("asymmetry", "in [0, 0.9)")
        if not 0 <= self.notch < 1:
            bad("notch", "in [0, 1)")
        if not (isinstance(self.split, (int, np.integer)) and 0 <= self.split <= 8):
            bad("split", "an integer in 0..8")
        if not 0 <= self.split_depth < 0.5:
            bad("split_depth", "in [0, 0.5)")
        if not (isinstance(self.rows, (int, np.integer)) and 2 <= self.rows <= 200):
            bad("rows", "an integer in 2..200")
        if not (isinstance(self.cols, (int, np.integer)) and 3 <= self.cols <= 201 and self.cols % 2 == 1):
            bad("cols", "an odd integer in 3..201")
        for name in ("curvature", "arch", "cup", "rachis"):
            if not np.isfinite(getattr(self, name)):
                bad(name, "finite")
        return self


def _profile(name: str, v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Relative width (max 1) at height v in [0, 1] along the feather."""
    if name == "round":
        w = np.sin(np.pi * np.clip(v, 0, 1) ** 0.8)
    elif name == "blade":
        w = np.clip(1.6 * v**0.5, 0, 1) * np.sqrt(np.clip(1 - v**6, 0, 1))
    else:  # fan
        w = np.sin(0.5 * np.pi * np.clip(v, 0, 1) ** 0.7) * np.sqrt(np.clip(1 - v**4, 0, 1))
    return cast("NDArray[np.float64]", w / max(w.max(), 1e-12) if w.size > 1 else w)


PROFILES = ("round", "blade", "fan")


def feather(
    shape: FeatherShape | None = None, **params: Any
) -> tuple[NDArray[np.float64], list[list[int]], NDArray[np.float64]]:
    """A vaned feather: ``(vertices, quad faces, uv)`` of a ``rows`` x ``cols`` grid over the two
    vanes and the rachis between them, plus the base vertex at the origin (FIELD.md: length +y,
    width x, thickness z; every vertex reachable from the base). ``params`` override ``shape``'s.
    """
    shape = replace(shape or FeatherShape(), **params).check()
    rows, cols, L = int(shape.rows), int(shape.cols), float(shape.length)
    v = np.linspace(0, 1, rows + 1)[1:]  # rows, base to tip (the base vertex is v = 0)
    u = np.linspace(-1, 1, cols)  # across: outer edge -1, rachis 0, inner edge +1
    half = 0.5 * shape.width * (shape.base_width + (1 - shape.base_width) * _profile(shape.profile, v))
    # Tip rounding: the last rows close in, so the outline ends in a round tip, not a square one.
    half = half * np.sqrt(np.clip(1 - np.clip((v - 0.9) / 0.1, 0, 1) ** 2, 0.04, 1))
    side = np.where(u < 0, 1 - shape.asymmetry, 1 + shape.asymmetry)
    inner = np.where(u > 0, 1.0, 0.0)
    notch = 1 - shape.notch * np.exp(-(((v - 0.7) / 0.08) ** 2))
    X = half[:, None] * u[None, :] * side[None, :] * (1 + inner[None, :] * (notch[:, None] - 1))
    Y = np.broadcast_to(L * v[:, None], X.shape).copy()
    if shape.split:
        # Notches at the tip: y shortened by a zig-zag across the width, growing towards the tip.
        teeth = 0.5 * (1 - np.cos(np.pi * shape.split * (u + 1)))  # 0 at each point, 1 mid-notch
        Y = Y * (1 - shape.split_depth * (teeth[None, :] * v[:, None] ** 6))
    centre = np.abs(u) < 1e-9
    Z = (
        shape.cup * X**2 / max(0.5 * shape.width, 1e-9)
        + shape.rachis * L * (1 - v[:, None]) * centre[None, :]
        - shape.arch * L * v[:, None] ** 2
    )
    X = X + shape.curvature * L * v[:, None] ** 2
    verts = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([X, Y, Z], -1).reshape(-1, 3)])
    grid = 1 + np.arange(rows * cols).reshape(rows, cols)
    fan = [[0, grid[0, c + 1], grid[0, c]] for c in range(cols - 1)]
    a, b = grid[:-1, :-1].ravel(), grid[:-1, 1:].ravel()
    c, d = grid[1:, 1:].ravel(), grid[1:, :-1].ravel()
    faces = fan + np.stack([a, b, c, d], 1).tolist()
    uv = np.concatenate(
        [[[0.5, 0.0]], np.stack(np.broadcast_arrays(0.5 * (u[None, :] + 1), v[:, None]), -1).reshape(-1, 2)]
    )
    return verts, faces, uv


#: Presets of :func:`feather` for a bird's feathers (each also a built-in template, by name).
FAMILIES = {
    "contour": FeatherShape(width=0.7, profile="round", base_width=0.2, cup=0.1, arch=0.04, rows=7, cols=9),
    "covert": FeatherShape(
        width=0.55, profile="round", base_width=0.25, cup=0.08, arch=0.05, asymmetry=0.1, rows=8, cols=9
    ),
    "primary": FeatherShape(
        width=0.2,
        profile="blade",
        base_width=0.3,
        curvature=0.05,
        arch=0.06,
        cup=0.02,
        asymmetry=0.5,
        notch=0.3,
        split=0,
        rachis=0.006,
        rows=16,
        cols=7,
    ),
    "secondary": FeatherShape(
        width=0.26,
        profile="blade",
        base_width=0.3,
        arch=0.05,
        cup=0.03,
        asymmetry=0.3,
        split=1,
        split_depth=0.06,
        rachis=0.006,
        rows=14,
        cols=7,
    ),
    "rectrix": FeatherShape(
        width=0.22, profile="blade", base_width=0.35, arch=0.03, cup=0.02, asymmetry=0.05, rachis=0.006, rows=14, cols=7
    ),
    "down": FeatherShape(
        width=0.9, profile="fan", base_width=0.05, cup=0.25, split=4, split_depth=0.3, rachis=0.0, rows=4, cols=9
    ),
}
#: Template names of the family presets (``builtin:vane_contour``, ``builtin:primary``, ...).
FAMILY_BUILTINS = {
    "vane_contour": "contour",
    "covert": "covert",
    "primary": "primary",
    "secondary": "secondary",
    "rectrix": "rectrix",
    "down": "down",
}


def family(name: str, **params: Any) -> tuple[NDArray[np.float64], list[list[int]], NDArray[np.float64]]:
    """The preset ``name`` of :data:`FAMILIES` with ``params`` (fields of :class:`FeatherShape`)
    on top."""
    if name not in FAMILIES:
        raise FarmcoatError(f"template: unknown family {name!r} (choose from {', '.join(FAMILIES)})")
    known = {f.name for f in fields(FeatherShape)}
    unknown = sorted(set(params) - known)
    if unknown:
        raise FarmcoatError(f"template: unknown parameter {unknown[0]!r} (valid: {', '.join(sorted(known))})")
    return feather(FAMILIES[name], **params)


def _tube(
    radius: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    rings: int,
    sides: int,
    length: float = 1.0,
    bend: Callable[[NDArray[np.float64]], NDArray[np.float64]] = lambda y: 0.0 * y,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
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


def quill() -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A porcupine quill: a thick, tapering closed tube (real thickness, not a sheet)."""
    return _tube(lambda y: 0.035 * (1 - y) ** 0.7 + 0.004, rings=10, sides=6)


def clump() -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A fur clump: a fat tuft that tapers to a point and curls a little towards +z."""
    return _tube(
        lambda y: 0.12 * np.sin(np.pi * (0.15 + 0.85 * y)) ** 0.8 * (1 - y) ** 0.3 + 0.005,
        rings=7,
        sides=7,
        bend=lambda y: 0.08 * y**2,
    )


def scale() -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A fish or pine-cone scale: a rounded, domed plate with a thick (closed) edge."""
    rows, cols = 5, 7
    width = lambda y: 0.5 * np.sqrt(np.clip(1 - (1 - y) ** 2, 0, 1)) * (1.0 - 0.3 * y) + 0.05  # noqa: E731
    top_v, top_f = _vane(
        rows,
        cols,
        width,
        cup=0.0,
        length=1.0,
        z=lambda X, Y: 0.06 + 0.08 * (1 - (X / 0.5) ** 2).clip(0) * np.sin(np.pi * Y),
    )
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
BUILTINS: dict[
    str,
    Callable[
        [],
        tuple[NDArray[np.float64], NDArray[np.int64]]
        | tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]
        | tuple[NDArray[np.float64], list[list[int]], NDArray[np.float64]],
    ],
] = {
    "contour": contour,
    "flight": flight,
    "scale": scale,
    "quill": quill,
    "clump": clump,
    **{
        name: cast(
            "Callable[[], tuple[NDArray[np.float64], list[list[int]], NDArray[np.float64]]]",
            lambda preset=preset: family(preset),
        )
        for name, preset in FAMILY_BUILTINS.items()
    },
}
