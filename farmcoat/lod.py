"""Level of detail by camera (issue 12): each feather drawn as a card, a card with alpha, or barbs.

A feather's level comes from its projected size, the diameter in pixels of its bounding sphere
(FIELD.md's radius about the root) as the camera sees it: below ``alpha_px`` a plain card (its
material without the outline and barb stripes), from ``alpha_px`` a card with alpha (the
material as given), from ``barb_px`` barb curves (:mod:`farmcoat.barbs`). To keep the choice
from flickering, a shot takes for each feather its largest size over the shot's frames
(:meth:`farmcoat.pipeline.Shot.lod_levels`), so its level is the same at every frame and a pure
function of the job and the feather.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .barbs import DEFAULT_BARBS, DEFAULT_COVERAGE
from .camera import Camera, project, spheres_in_frustum
from .errors import FarmcoatError

if TYPE_CHECKING:  # the job's schema sits above this layer; only its fields are read here
    from .job import LodSpec, MaterialSpec

#: The levels, lowest first; a feather's level is an index into this tuple.
LEVELS = ("card", "alpha", "barbs")
CARD, ALPHA, BARBS = 0, 1, 2
#: The least share of the space between barbs a barb fills (a material whose barb_gap is 1).
MIN_COVERAGE = 0.05


def projected_size(
    camera: Camera, width: int, height: int, centres: ArrayLike, radii: ArrayLike
) -> NDArray[np.float64]:
    """(M,) the diameter in pixels of each sphere as ``camera`` sees it on a ``width`` x ``height``
    image: ``2 r f / z`` with ``f`` the focal length in pixels and ``z`` the centre's depth, no
    less than ``r`` (a sphere round the camera fills the view); 0 for a sphere wholly outside the
    view frustum."""
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    if r.shape != (len(c),) or not (np.isfinite(r).all() and (r >= 0).all()):
        raise FarmcoatError(f"lod: radii: need {len(c)} finite radii >= 0, got shape {r.shape}")
    _, z = project(camera, width, height, c)
    focal = 0.5 * width / np.tan(np.radians(0.5 * float(camera.fov)))
    size = 2.0 * r * focal / np.maximum(np.maximum(z, r), float(camera.near))
    return np.where(spheres_in_frustum(camera, width, height, c, r), size, 0.0)


def choose_levels(size: ArrayLike, alpha_px: float, barb_px: float | None = None) -> NDArray[np.int8]:
    """(M,) levels (:data:`CARD`, :data:`ALPHA`, :data:`BARBS`) of feathers of projected ``size``
    (pixels): alpha from ``alpha_px``, barbs from ``barb_px`` (None: never)."""
    s = np.asarray(size, dtype=np.float64).reshape(-1)
    top = np.inf if barb_px is None else float(barb_px)
    if not (0 <= float(alpha_px) <= top):
        raise FarmcoatError(f"lod: need 0 <= alpha_px <= barb_px (got {alpha_px!r} and {barb_px!r})")
    return ((s >= float(alpha_px)).astype(np.int8) + (s >= top).astype(np.int8)).astype(np.int8)


def curve_settings(lod: LodSpec, material: MaterialSpec) -> tuple[int, float]:
    """(barbs per vane, coverage) the barb level draws with, from a coat's ``render.lod`` entry and
    material: the lod's barbs, else the material's, else :data:`farmcoat.barbs.DEFAULT_BARBS`; the
    lod's ``barb_width``, else ``1 - barb_gap`` of a material with barbs, else
    :data:`farmcoat.barbs.DEFAULT_COVERAGE`."""
    barbs = lod.barbs or material.barbs or DEFAULT_BARBS
    if lod.barb_width is not None:
        return int(barbs), float(lod.barb_width)
    coverage = 1.0 - float(material.barb_gap) if material.barbs > 0 else DEFAULT_COVERAGE
    return int(barbs), max(coverage, MIN_COVERAGE)
