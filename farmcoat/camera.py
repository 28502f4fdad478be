"""The camera: a pinhole looking from ``origin`` at ``target``, its projection and view-frustum culling.

The convention is Mitsuba 3's perspective sensor with a look-at transform and ``fov_axis="x"``:
the camera looks from ``origin`` towards ``target``; image right is ``forward x up`` (right-handed
world), image up is the component of ``up`` orthogonal to ``forward``; ``fov`` is the horizontal
field of view in degrees; continuous pixel coordinates put ``(0, 0)`` at the top-left corner of the
image, so pixel ``(i, j)`` covers ``[i, i + 1) x [j, j + 1)`` and its centre is ``(i + .5, j + .5)``.
Depth is the distance along the viewing axis (Mitsuba clips at planes ``z = near`` and ``z = far``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from farmcoat.errors import FarmcoatError
from farmcoat.geometry import times_columns, vector_length


@dataclass
class Camera:
    """A pinhole camera looking from ``origin`` at ``target`` with ``up`` roughly up."""

    origin: np.ndarray
    target: np.ndarray
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    fov: float = 40.0
    near: float = 1e-3
    far: float = 1e4


def finite_vector(value: ArrayLike, where: str) -> NDArray[np.float64]:
    """``value`` as a (3,) float array; one-line error naming ``where`` unless it is three finite numbers."""
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise FarmcoatError(f"{where}: {value!r} is not three finite numbers")
    return v


def validate_camera(camera: Any, source: str = "scene") -> None:
    """Origin != target, up neither zero nor parallel to the view direction, 0 < fov < 180."""
    origin = finite_vector(camera.origin, f"{source}: camera.origin")
    target = finite_vector(camera.target, f"{source}: camera.target")
    up = finite_vector(camera.up, f"{source}: camera.up")
    forward = target - origin
    if not np.linalg.norm(forward) > 0:
        raise FarmcoatError(f"{source}: camera.target: equals camera.origin, so there is no view direction")
    if not np.linalg.norm(up) > 0:
        raise FarmcoatError(f"{source}: camera.up: is the zero vector")
    sine = np.linalg.norm(np.cross(forward, up)) / (np.linalg.norm(forward) * np.linalg.norm(up))
    if not sine > 1e-6:
        raise FarmcoatError(f"{source}: camera.up: is parallel to the view direction (origin -> target)")
    if not 0 < float(camera.fov) < 180:
        raise FarmcoatError(f"{source}: camera.fov: {camera.fov!r} must be between 0 and 180 degrees")
    if not 0 < float(camera.near) < float(camera.far):
        raise FarmcoatError(f"{source}: camera.near: {camera.near!r} must be > 0 and < camera.far ({camera.far!r})")


def camera_basis(camera: Camera) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Return unit ``(right, up, forward)`` world vectors of a valid ``camera`` (see the module docstring)."""
    validate_camera(camera)
    forward = np.asarray(camera.target, dtype=np.float64) - np.asarray(camera.origin, dtype=np.float64)
    forward /= vector_length(forward)  # (not np.linalg.norm, BLAS's: a level of detail compares these bits)
    right = np.cross(forward, np.asarray(camera.up, dtype=np.float64))
    right /= vector_length(right)
    return right, np.cross(right, forward), forward


def _camera_space(camera: Camera, points: ArrayLike) -> NDArray[np.float64]:
    """(M,3) world points -> (M,3) camera coordinates (right, up, forward)."""
    right, up, forward = camera_basis(camera)
    d = np.asarray(points, dtype=np.float64).reshape(-1, 3) - np.asarray(camera.origin, dtype=np.float64)
    return times_columns(d, np.stack([right, up, forward], axis=1))


def _tangents(camera: Camera, width: int, height: int) -> tuple[float, float]:
    """Tangents of the horizontal and vertical half field of view."""
    tx = np.tan(np.radians(camera.fov) / 2.0)
    return tx, tx * height / width


def project(
    camera: Camera, width: int, height: int, points: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Project (M,3) world points to (M,2) continuous pixel coordinates ``(x, y)`` and (M,) depth.

    Pixel coordinates are only meaningful where depth > 0 (in front of the camera); a point at depth
    0 maps to infinity.
    """
    c = _camera_space(camera, points)
    tx, _ = _tangents(camera, width, height)
    with np.errstate(divide="ignore", invalid="ignore"):
        # Both axes scale by width / 2: pixels are square and the fov is horizontal.
        s = (width / 2.0) / (c[:, 2] * tx)
        xy = np.stack([width / 2.0 + c[:, 0] * s, height / 2.0 - c[:, 1] * s], axis=1)
    return xy, c[:, 2]


def spheres_in_frustum(
    camera: Camera, width: int, height: int, centres: ArrayLike, radii: ArrayLike, margin: float = 0.0
) -> NDArray[np.bool_]:
    """(M,) bool: True where a sphere meets the view frustum.

    The frustum is bounded by the planes ``z = camera.near`` and ``z = camera.far`` and by four side
    planes through the camera origin whose half-angle tangents are widened by ``margin`` (0.1 = 10 %
    wider), so objects just out of frame that may cast shadows into it are kept. The test is the
    signed distance of each centre to each of the six planes against the radius: conservative (a
    sphere that meets the frustum is never dropped; one near a frustum edge may be kept needlessly).
    """
    c = _camera_space(camera, centres)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    if r.shape[0] != c.shape[0]:
        raise FarmcoatError(f"visible: radii: {r.shape[0]} radii for {c.shape[0]} centres")
    if not margin >= 0:
        raise FarmcoatError(f"visible: margin: {margin} is negative; culling would drop visible feathers")
    tx, ty = _tangents(camera, width, height)
    tx, ty = tx * (1.0 + margin), ty * (1.0 + margin)
    x, y, z = c.T
    # Side plane |x| = tx * z has unit normal (1, 0, -tx) / sqrt(1 + tx^2); likewise for y.
    inside = (np.abs(x) - tx * z) <= r * np.hypot(1.0, tx)
    inside &= (np.abs(y) - ty * z) <= r * np.hypot(1.0, ty)
    inside &= (z >= camera.near - r) & (z <= camera.far + r)
    return np.asarray(inside, dtype=bool)


# -- shadow-aware culling ----------------------------------------------------------------------------
#: A light as culling sees it: ``kind`` ``constant``/``envmap`` (light from everywhere), ``directional``
#: (``direction`` the light travels along) or ``area`` (a square of side ``size`` at ``position``
#: facing ``target``); ``power`` its share of the light, any common unit (irradiance it gives a
#: surface facing it), only compared between lights. :func:`cull_light` builds one from any object
#: with those attributes (``farmcoat.render.scene.Light`` or the job's light specs).
@dataclass(frozen=True)
class CullLight:
    kind: str
    direction: tuple = (0.0, -1.0, 0.0)
    position: tuple = (0.0, 5.0, 0.0)
    target: tuple = (0.0, 0.0, 0.0)
    size: float = 1.0
    power: float = 1.0


#: Ambient occlusion (constant/envmap light) is taken from spheres within this many of their own
#: radii of the receiving region (a feather's shadow on the sky falls off as (radius / distance)^2);
#: ``AMBIENT_REACH_DOMINANT`` when such light is more than ``AMBIENT_ALL_SHARE`` of the lights' power.
#: Measured on close-ups of the demo at the goldens' settings (tests/test_goldens.py): with its sun
#: (ambient 34 %) 1.0 passes the golden check; lit by a constant light alone, 2.0 passes on the
#: head and not on the flank (43 px over 0.04, FLIP 0.0029; 6.0 passes there but keeps 84 % of the
#: feathers and 12.0 all): indirect light and occlusion from further away are not bounded here.
AMBIENT_ALL_SHARE = 0.5
AMBIENT_REACH = 1.0
AMBIENT_REACH_DOMINANT = 2.0


def cull_light(light: Any) -> CullLight:
    """A :class:`CullLight` from a render-scene ``Light`` (``kind``) or a job light spec (``type``)."""
    kind = getattr(light, "kind", None) or light.type
    mean = float(np.mean(getattr(light, "radiance", (1.0, 1.0, 1.0))))
    if kind == "constant":
        return CullLight(kind, power=np.pi * mean)
    if kind == "envmap":  # the map's mean is unknown here: take it as 1, times its scale
        return CullLight(kind, power=np.pi * float(getattr(light, "scale", 1.0)))
    if kind == "directional":
        return CullLight(kind, direction=tuple(light.direction), power=float(np.mean(light.irradiance)))
    if kind == "area":
        d = np.linalg.norm(np.subtract(light.position, light.target))
        power = mean * float(light.size) ** 2 / max(d * d, 1e-12)  # a small square's irradiance at its target
        return CullLight(
            kind, position=tuple(light.position), target=tuple(light.target), size=float(light.size), power=power
        )
    raise FarmcoatError(f"visible: lights: unknown light kind {kind!r}")


#: The receiving region is cut into this many tiles across the image (and in proportion down it),
#: each capped at the deepest body hit it sees; each tile's depth comes from this many samples across.
CULL_TILES = 8
CULL_SAMPLES = 16


def _depth_buffer(
    camera: Camera, tx: float, ty: float, nx: int, ny: int, vertices: ArrayLike, faces: ArrayLike
) -> NDArray[np.float64]:
    """(ny, nx) depth of the first hit of the triangles (an opaque occluder) at sample points spread
    over ``[-tx, tx] x [-ty, ty]`` (tangents, +y up, row 0 at the top); inf where none is hit.
    Triangles reaching behind the near plane are skipped (their samples read deeper: conservative)."""
    c = _camera_space(camera, vertices)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return _raster(c, f, float(camera.near), tx, ty, nx, ny)


def _raster(
    c: NDArray[np.float64], f: NDArray[np.int64], near: float, tx: float, ty: float, nx: int, ny: int
) -> NDArray[np.float64]:
    from numba import njit

    global _RASTER
    if _RASTER is None:
        _RASTER = njit(cache=True)(_raster_kernel)
    out = np.full((ny, nx), np.inf)
    _RASTER(c, f, near, tx, ty, out)
    return out


def _raster_kernel(c: Any, f: Any, near: float, tx: float, ty: float, out: Any) -> None:  # pragma: no cover
    ny, nx = out.shape
    for t in range(f.shape[0]):
        a, b, d = f[t, 0], f[t, 1], f[t, 2]
        za, zb, zd = c[a, 2], c[b, 2], c[d, 2]
        if za <= near or zb <= near or zd <= near:
            continue
        # sample (i, j) sits at u = -tx + (i + .5) * 2tx / nx, v = ty - (j + .5) * 2ty / ny
        ua, va = (c[a, 0] / za + tx) * nx / (2 * tx) - 0.5, (ty - c[a, 1] / za) * ny / (2 * ty) - 0.5
        ub, vb = (c[b, 0] / zb + tx) * nx / (2 * tx) - 0.5, (ty - c[b, 1] / zb) * ny / (2 * ty) - 0.5
        ud, vd = (c[d, 0] / zd + tx) * nx / (2 * tx) - 0.5, (ty - c[d, 1] / zd) * ny / (2 * ty) - 0.5
        area = (ub - ua) * (vd - va) - (ud - ua) * (vb - va)
        if area == 0.0:
            continue
        i0, i1 = max(int(np.ceil(min(ua, ub, ud))), 0), min(int(np.floor(max(ua, ub, ud))), nx - 1)
        j0, j1 = max(int(np.ceil(min(va, vb, vd))), 0), min(int(np.floor(max(va, vb, vd))), ny - 1)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                w0 = ((ub - i) * (vd - j) - (ud - i) * (vb - j)) / area
                w1 = ((ud - i) * (va - j) - (ua - i) * (vd - j)) / area
                w2 = 1.0 - w0 - w1
                if w0 < 0 or w1 < 0 or w2 < 0:
                    continue
                z = 1.0 / (w0 / za + w1 / zb + w2 / zd)  # perspective-correct depth
                if z < out[j, i]:
                    out[j, i] = z


_RASTER: Any = None


def _tile_regions(
    camera: Camera,
    width: int,
    height: int,
    margin: float,
    bounds: ArrayLike | None,
    occluder: tuple | None,
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """The receiving region as convex pieces, world planes ``n . p <= h`` (unit ``n`` (P,3), ``h``
    (P,)) each: the frustum widened by ``margin``, cut by ``bounds`` ((2,3) box), in tiles, each tile
    capped at the deepest first hit of the opaque ``occluder`` ``(vertices, faces)`` among its
    samples and the ring of samples round it (the far plane where any of them misses)."""
    right, up, forward = camera_basis(camera)
    B = np.stack([right, up, forward], axis=1)
    o = np.asarray(camera.origin, dtype=np.float64)
    tx, ty = _tangents(camera, width, height)
    tx, ty = tx * (1.0 + margin), ty * (1.0 + margin)
    nxt = CULL_TILES if occluder is not None else 1
    nyt = max(1, round(nxt * height / width)) if occluder is not None else 1
    far = np.full((nyt, nxt), float(camera.far))
    if occluder is not None:
        s = CULL_SAMPLES
        depth = _depth_buffer(camera, tx, ty, nxt * s, nyt * s, *occluder)
        depth = np.pad(depth, 1, mode="edge")
        for j in range(nyt):
            for i in range(nxt):
                far[j, i] = min(far[j, i], 1.001 * depth[j * s : (j + 1) * s + 2, i * s : (i + 1) * s + 2].max())
    extra_n: list = []
    extra_h: list = []
    if bounds is not None:
        lo, hi = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
        for axis in range(3):
            e = np.eye(3)[axis]
            extra_n += [e, -e]
            extra_h += [hi[axis], -lo[axis]]
    us = np.linspace(-tx, tx, nxt + 1)
    vs = np.linspace(ty, -ty, nyt + 1)
    pieces = []
    for j in range(nyt):
        for i in range(nxt):
            u0, u1, v1, v0 = us[i], us[i + 1], vs[j], vs[j + 1]
            cam = [(1.0, 0.0, -u1), (-1.0, 0.0, u0), (0.0, 1.0, -v1), (0.0, -1.0, v0)]
            n_c = [np.asarray(n) / np.linalg.norm(n) for n in cam]
            normals = [B @ n for n in n_c] + [-forward, forward]
            offsets = [float(n @ o) for n in normals[:4]]
            offsets += [-(camera.near + float(forward @ o)), float(far[j, i] + forward @ o)]
            pieces.append((np.asarray(normals + extra_n), np.asarray(offsets + extra_h)))
    return pieces


def _corners(normals: NDArray[np.float64], offsets: NDArray[np.float64]) -> NDArray[np.float64]:
    """The vertices (K,3) of the convex polytope ``normals @ p <= offsets`` (empty when it is)."""
    from itertools import combinations

    triples = np.array(list(combinations(range(len(normals)), 3)))
    A = normals[triples]
    ok = np.abs(np.linalg.det(A)) > 1e-12
    p = np.linalg.solve(A[ok], offsets[triples[ok]][..., None])[..., 0]
    scale = 1.0 + np.abs(offsets).max()
    inside = (p @ normals.T - offsets <= 1e-9 * scale).all(axis=1)
    return np.asarray(p[inside], dtype=np.float64)


#: Directions of the k-DOP (26 support planes) that bounds each hull as well as its own facets: the
#: facet planes alone, each moved out by the radius, reach far past a hull's sharp edges.
_DOP = np.array(
    [(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if (x, y, z) != (0, 0, 0)], float
)
_DOP /= np.linalg.norm(_DOP, axis=1)[:, None]


def _hull_test(
    points: NDArray[np.float64], centres: NDArray[np.float64], radii: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """(M,) bool: spheres meeting the convex hull of ``points``, conservatively: each facet's plane and
    each k-DOP support plane against the radius. Flat or degenerate hulls keep everything."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        eq = ConvexHull(points).equations  # n . x + d <= 0 inside, n unit
    except (QhullError, ValueError):
        return np.ones(len(centres), dtype=bool)
    eq = np.vstack([eq, np.column_stack([_DOP, -(points @ _DOP.T).max(axis=0)])])
    return np.asarray(((centres @ eq[:, :3].T + eq[:, 3]) <= radii[:, None]).all(axis=1), dtype=bool)


def _square(light: CullLight) -> NDArray[np.float64]:
    """The four corners of an area light's square (as the renderers build it)."""
    p = np.asarray(light.position, dtype=np.float64)
    n = np.asarray(light.target, dtype=np.float64) - p
    n /= np.linalg.norm(n)
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    h = 0.5 * float(light.size)
    return p + h * np.array([-a - b, a - b, a + b, -a + b])


def spheres_casting_into_frustum(
    camera: Camera,
    width: int,
    height: int,
    centres: ArrayLike,
    radii: ArrayLike,
    lights: Any = (),
    margin: float = 0.0,
    reach: float | None = None,
    bounds: ArrayLike | None = None,
    occluder: tuple | None = None,
) -> NDArray[np.bool_]:
    """(M,) bool: True where a sphere meets the view frustum or can shadow what it sees.

    The receivers lie in the frustum of :func:`spheres_in_frustum` (widened by ``margin``), cut by
    ``bounds`` ((2,3) box holding everything that can be seen, e.g. the body grown by its feathers;
    None: up to the far plane) and, when an opaque ``occluder`` ``(vertices, faces)`` (the body) is
    given, no deeper than it: the image is cut into tiles (:data:`CULL_TILES` across), each capped at
    the deepest first hit of the occluder among :data:`CULL_SAMPLES` squared samples and the ring
    round them (+0.1 %). Each tile is a convex piece ``R``; a sphere is kept when it meets the frustum
    or, for some piece and light (``CullLight`` or anything :func:`cull_light` reads),

    - directional: ``R`` swept back against the light's travel for ``reach`` (default: ``bounds``'
      diagonal; a caster further away than that lies outside the box), the hull of ``R`` and
      ``R - reach * direction``;
    - area: the union of the segments from each point of ``R`` to the light's square, which for two
      convex sets is the hull of ``R`` and the square;
    - constant/envmap: ``R`` grown by :data:`AMBIENT_REACH` times the sphere's radius (ambient
      occlusion from near the view), :data:`AMBIENT_REACH_DOMINANT` times when such light is more
      than :data:`AMBIENT_ALL_SHARE` of the lights' total ``power``.

    Each test is of the sphere against a hull's facet planes, so it is conservative: a sphere that
    meets a region is never dropped. The limits: the occluder's depth is sampled (a gap in it
    narrower than the samples' spacing that shows something deeper is missed), and indirect light
    from dropped feathers, and ambient occlusion from beyond the ambient reach, are not covered.
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    keep = spheres_in_frustum(camera, width, height, c, r, margin=margin)
    if len(c) == 0:
        return keep
    lights = [light if isinstance(light, CullLight) else cull_light(light) for light in lights]
    total = sum(max(light.power, 0.0) for light in lights)
    ambient = sum(max(light.power, 0.0) for light in lights if light.kind in ("constant", "envmap"))
    ambient_reach = AMBIENT_REACH_DOMINANT if total > 0 and ambient > AMBIENT_ALL_SHARE * total else AMBIENT_REACH
    if reach is None:
        box = np.asarray(bounds, dtype=np.float64).reshape(2, 3) if bounds is not None else None
        reach = float(np.linalg.norm(box[1] - box[0])) if box is not None else float(camera.far)
    if not reach >= 0:
        raise FarmcoatError(f"visible: reach: {reach} is negative; culling would drop shadowing feathers")
    for normals, offsets in _tile_regions(camera, width, height, margin, bounds, occluder):
        region = _corners(normals, offsets)
        if len(region) == 0:  # this tile sees nothing inside the bounds
            continue
        rest = ~keep
        if not rest.any():
            break
        cr, rr = c[rest], r[rest]
        hit = np.zeros(len(cr), dtype=bool)
        for light in lights:
            if light.kind in ("constant", "envmap"):
                hit |= _hull_test(region, cr, (1.0 + ambient_reach) * rr)
            elif light.kind == "directional":
                d = np.asarray(light.direction, dtype=np.float64)
                d = d / np.linalg.norm(d)
                hit |= _hull_test(np.vstack([region, region - reach * d]), cr, rr)
            elif light.kind == "area":
                hit |= _hull_test(np.vstack([region, _square(light)]), cr, rr)
            else:
                raise FarmcoatError(f"visible: lights: unknown light kind {light.kind!r}")
        keep[rest] = hit
    return keep
