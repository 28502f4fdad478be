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
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(camera.up, dtype=np.float64))
    right /= np.linalg.norm(right)
    return right, np.cross(right, forward), forward


def _camera_space(camera: Camera, points: ArrayLike) -> NDArray[np.float64]:
    """(M,3) world points -> (M,3) camera coordinates (right, up, forward)."""
    right, up, forward = camera_basis(camera)
    d = np.asarray(points, dtype=np.float64).reshape(-1, 3) - np.asarray(camera.origin, dtype=np.float64)
    return d @ np.stack([right, up, forward], axis=1)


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
