"""A renderer-neutral description of one frame's scene.

The coat pipeline builds a :class:`Scene` of plain numpy arrays; each renderer module
(``farmcoat.render.mitsuba``, ``farmcoat.render.povray``) translates it to its own format. Nothing
here imports a renderer.

Conventions: right-handed world, metres are whatever the mesh uses; colours are linear RGB in
[0, 1]; ``fov`` is the horizontal field of view in degrees; image size is ``width x height``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from farmcoat.camera import Camera


@dataclass
class Light:
    """One light.

    kind: ``constant`` (uniform environment, ``radiance``), ``envmap`` (``filename``, ``scale``),
    ``directional`` (``direction`` the light travels along, ``irradiance``) or ``area``
    (a square emitter of side ``size`` at ``position`` facing ``target``, ``radiance``).
    """

    kind: str = "constant"
    radiance: tuple = (1.0, 1.0, 1.0)
    irradiance: tuple = (3.0, 3.0, 3.0)
    direction: tuple = (0.0, -1.0, 0.0)
    filename: str | None = None
    scale: float = 1.0
    position: tuple = (0.0, 5.0, 0.0)
    target: tuple = (0.0, 0.0, 0.0)
    size: float = 1.0


@dataclass
class Material:
    """A surface material: kind ``principled``, ``diffuse`` or ``roughplastic``.

    ``variation`` in [0, 1] jitters the colour per feather (seeded by ``seed`` and the feather id),
    so a coat does not look like one flat sheet; 0 gives every feather ``colour`` exactly.

    Patterns across a feather, read from the mesh's ``uv`` (:mod:`farmcoat.templates`: ``u``
    across the vane, 0.5 on the rachis, ``v`` base to tip), for meshes that have one:
    ``tip_colour`` (None: none) blends in over the last ``tip_length`` of the feather (1: a
    gradient from base to tip); ``bars`` bands of ``bar_colour`` (None: ``colour`` at 40 %),
    ``bar_width`` of each period, chevrons pointing to the tip. Both are jittered per feather
    like ``colour``. ``outline`` > 0 softens and serrates the vane's edge over that fraction of
    the half width and ``barbs`` > 0 cuts that many barb stripes along each vane, their gaps
    ``barb_gap`` transparent: an opacity texture (:func:`farmcoat.render.colours.vane_opacity`).

    ``colour_map`` (H,W,3), when given, is a linear RGB texture over the mesh's ``uv`` that
    replaces ``colour`` (the body's colour map; feathers get theirs as ``MeshItem.base_colours``):
    row 0 at the top (v = 1), sampled as :mod:`farmcoat.render.texture` says.
    """

    kind: str = "diffuse"
    colour: tuple = (0.5, 0.5, 0.5)
    roughness: float = 0.5
    variation: float = 0.0
    seed: int = 0
    tip_colour: tuple | None = None
    tip_length: float = 0.25
    bars: int = 0
    bar_colour: tuple | None = None
    bar_width: float = 0.35
    outline: float = 0.0
    barbs: int = 0
    barb_gap: float = 0.5
    colour_map: np.ndarray | None = None

    @property
    def patterned(self) -> bool:
        """Whether the colour varies across a feather (tips or bars)."""
        return self.tip_colour is not None or self.bars > 0

    @property
    def cut(self) -> bool:
        """Whether the vane has an opacity texture (outline or barbs)."""
        return self.outline > 0 or self.barbs > 0


@dataclass
class MeshItem:
    """A triangle mesh to render. ``feather_id`` (one int per face, or None) names the feather a face
    belongs to; ``face_colours`` (F,3), when given, overrides the material colour per face;
    ``base_colours`` (F,3), when given, replaces the material's ``colour`` per face as the colour
    its feather's variation and patterns start from (the colour map or region at the feather's
    root); ``uv`` (V,2), when given, places each vertex on its feather's vane for the material's
    patterns (a coat's template uv, repeated per feather), or on the material's ``colour_map``
    (the body's uv); ``motion`` (V,2), when given, is each
    vertex's screen-space motion to the next frame in pixels (x right, y down, as
    :func:`farmcoat.camera.project` gives), for the ``motion`` AOV (None: no motion)."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    material: Material = field(default_factory=Material)
    feather_id: np.ndarray | None = None
    face_colours: np.ndarray | None = None
    base_colours: np.ndarray | None = None
    uv: np.ndarray | None = None
    motion: np.ndarray | None = None


@dataclass
class CurveItem:
    """Round curves to render (barbs, rachises, strands: :class:`farmcoat.barbs.Curves`):
    ``points`` (C,K,3) control points with ``radii`` (C,K), of ``basis`` ``bspline`` (uniform cubic)
    or ``linear``, each curve with ``segments`` segments; ``feather_id`` (C,) the feather of each
    curve (-1: none); ``colours`` linear RGB per curve (C,3) or per segment (C*segments,3), curve
    by curve (None: the material's colour). The material's patterns and alpha do not apply (the
    colours carry the patterns). ``motion`` (C,K,2), when given, is each control point's
    screen-space motion to the next frame in pixels, as :attr:`MeshItem.motion` is each vertex's
    (None: no motion); a point on a curve moves as the basis combines its control points' motion."""

    name: str
    points: np.ndarray
    radii: np.ndarray
    basis: str = "bspline"
    material: Material = field(default_factory=Material)
    feather_id: np.ndarray | None = None
    colours: np.ndarray | None = None
    motion: np.ndarray | None = None

    @property
    def segments(self) -> int:
        """Segments per curve: a uniform cubic B-spline of K points has K - 3, a polyline K - 1."""
        return int(self.points.shape[1]) - (3 if self.basis == "bspline" else 1)


@dataclass
class Scene:
    """Everything a renderer needs for one image."""

    meshes: list
    camera: Camera
    lights: list = field(default_factory=lambda: [Light()])
    width: int = 320
    height: int = 240
    spp: int = 16
    seed: int = 0
    integrator: str = "path"
    max_depth: int = 6
    aovs: tuple = ()  # any of "depth", "normal", "feather_id", "cryptomatte", "motion", "position"
    #: Cryptomatte object names: per feather id (``COAT/ID``) and the coat of each feather id
    feather_names: tuple = ()
    feather_coats: tuple = ()
    #: Cryptomatte sub-samples per pixel side (k x k samples a pixel, a box filter's weights)
    crypto_samples: int = 4
    #: round curves (:class:`CurveItem`) beside the meshes
    curves: list = field(default_factory=list)
