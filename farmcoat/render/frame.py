"""A job frame's coats as a renderer-neutral scene, rendered by the job's renderer to an EXR."""

from __future__ import annotations

import numpy as np

from ..camera import project
from ..job import MaterialSpec
from ..threads import env_threads
from .renderers import render_to_exr, renderer_of
from .scene import Camera, Light, Material, MeshItem, Scene

#: A coat without a material of its own: warm brown, each feather a little different.
_COAT_DEFAULT = MaterialSpec(type="diffuse", colour=(0.45, 0.32, 0.2), roughness=0.5, variation=0.15)


def _material(spec: MaterialSpec, seed: int) -> Material:
    optional = lambda c: None if c is None else tuple(c)  # noqa: E731
    return Material(
        kind=spec.type,
        colour=tuple(spec.colour),
        roughness=spec.roughness,
        variation=spec.variation,
        seed=seed,
        tip_colour=optional(spec.tip_colour),
        tip_length=spec.tip_length,
        bars=spec.bars,
        bar_colour=optional(spec.bar_colour),
        bar_width=spec.bar_width,
        outline=spec.outline,
        barbs=spec.barbs,
        barb_gap=spec.barb_gap,
    )


def _light(spec) -> Light:
    values = spec.model_dump()
    kind = values.pop("type")
    if "filename" in values:
        values["filename"] = str(values["filename"])
    return Light(kind=kind, **values)


def screen_motion(
    camera: Camera, width: int, height: int, points, next_camera: Camera, next_points, step: int = 1
) -> np.ndarray:
    """(V,2) screen-space motion in pixels per frame of points seen by ``camera`` that are at
    ``next_points`` seen by ``next_camera`` ``step`` frames later (-1: the frame before, so the
    motion is mirrored): ``(xy(next) - xy(now)) / step`` with :func:`farmcoat.camera.project`'s
    pixel coordinates (x right, y down). A point behind either camera gets 0 (no meaningful motion)."""
    now, z0 = project(camera, width, height, np.asarray(points, dtype=np.float64).reshape(-1, 3))
    then, z1 = project(next_camera, width, height, np.asarray(next_points, dtype=np.float64).reshape(-1, 3))
    motion = (then - now) / float(step)
    bad = ~((z0 > 0) & (z1 > 0) & np.isfinite(motion).all(axis=1))
    motion[bad] = 0.0
    return motion


def build_scene(job, coats, camera: Camera, neighbour=None) -> Scene:
    """The scene of one frame seen by ``camera``: the body, each coat as one mesh with per-face
    feather ids, unique across the frame's coats (as in :meth:`farmcoat.coat.Coat.concatenate`) for
    the feather_id AOV.

    ``neighbour`` (for the ``motion`` AOV): ``(coats, camera, step)`` of the frame ``step`` frames
    away (+1 the next, -1 the previous: the motion is mirrored), its coats grown for exactly this
    frame's feathers (``frame_coat(shot, t + step, roots=[g.roots for g in coats.grown])``) so the
    vertices correspond; each mesh gets its per-vertex motion (:func:`screen_motion`). None with
    ``motion`` asked: zero motion."""
    render = job.render
    want_motion = "motion" in render.aovs
    if neighbour is not None and want_motion:
        other, other_camera, step = neighbour

        def motion_of(points, next_points):
            return screen_motion(camera, render.width, render.height, points, other_camera, next_points, step)
    else:
        other = None
    body_motion = None
    if want_motion:
        body_motion = (
            motion_of(coats.vertices, other.vertices) if other is not None else np.zeros((len(coats.vertices), 2))
        )
    meshes = [
        MeshItem("body", coats.vertices, coats.faces, _material(render.body_material, job.seed), motion=body_motion)
    ]
    offset = 0
    names: list[str] = []
    owners: list[str] = []
    for index, grown in enumerate(coats.grown):
        coat = grown.coat()
        spec = render.coat_materials.get(grown.spec.name, _COAT_DEFAULT)
        material = _material(spec, job.seed + 1000 * (index + 1))
        uv = grown.spec.template.uv
        if uv is not None and (material.patterned or material.cut):
            uv = np.tile(uv, (len(grown.roots), 1))  # FIELD.md's order: template vertices per feather
        else:
            uv = None
        motion = None
        if want_motion:
            if other is not None:
                motion = motion_of(coat.vertices, other.grown[index].coat().vertices)
            else:
                motion = np.zeros((len(coat.vertices), 2))
        meshes.append(
            MeshItem(
                grown.spec.name,
                coat.vertices,
                coat.faces,
                material,
                feather_id=coat.feather_id + offset,
                uv=uv,
                motion=motion,
            )
        )
        offset += coat.id_count
        if "cryptomatte" in render.aovs:  # a feather is named by its coat and its id there, the same every frame
            names += [f"{grown.spec.name}/{i}" for i in range(coat.id_count)]
            owners += [grown.spec.name] * coat.id_count
    return Scene(
        meshes=meshes,
        camera=camera,
        lights=[_light(light) for light in render.lights],
        width=render.width,
        height=render.height,
        spp=render.spp,
        seed=job.seed + coats.frame,
        integrator=render.integrator,
        max_depth=render.max_depth,
        aovs=tuple(render.aovs),
        feather_names=tuple(names),
        feather_coats=tuple(owners),
    )


def render_frame_coats(job, coats, camera: Camera, paths: dict, threads=None, metadata=None, neighbour=None) -> dict:
    """Render a frame with the job's renderer to ``paths["exr"]`` (and a PNG preview on request).
    ``neighbour``: as for :func:`build_scene` (the motion AOV).

    Returns what the manifest records of the render (renderer, variant).
    """
    render = job.render
    renderer = renderer_of(render)
    meta = {"job": job.name, "frame": str(coats.frame), **(metadata or {})}
    layers = render_to_exr(
        renderer,
        build_scene(job, coats, camera, neighbour),
        paths["exr"],
        half=render.half,
        names=render.channel_names,
        threads=threads if threads is not None else env_threads(),
        metadata=meta,
    )
    if render.png:
        from .preview import tonemap, write_png

        write_png(paths["png"], tonemap(np.asarray(layers["rgba"])))
    return renderer.record()
