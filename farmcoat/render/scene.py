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
    """

    kind: str = "diffuse"
    colour: tuple = (0.5, 0.5, 0.5)
    roughness: float = 0.5
    variation: float = 0.0
    seed: int = 0


@dataclass
class MeshItem:
    """A triangle mesh to render. ``feather_id`` (one int per face, or None) names the feather a face
    belongs to; ``face_colours`` (F,3), when given, overrides the material colour per face."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    material: Material = field(default_factory=Material)
    feather_id: np.ndarray | None = None
    face_colours: np.ndarray | None = None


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
    aovs: tuple = ()  # any of "depth", "normal", "feather_id"
