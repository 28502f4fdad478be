"""A job frame's coats as a renderer-neutral scene, rendered by the job's renderer to an EXR."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..camera import project
from ..coat import Roots
from ..errors import FarmcoatError
from ..job import MaterialSpec
from ..threads import env_threads
from .curves import split_by_level
from .renderers import render_to_exr, renderer_of
from .scene import Camera, Light, Material, MeshItem, Scene
from .texture import read_texture, sample_bilinear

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


def colour_map(job, spec: MaterialSpec, *where) -> np.ndarray:
    """``(H, W, 3)`` linear RGB: the material's colour map mixed over its colour by
    ``colour_map_strength``. A file that is not a readable image raises the job's one-line error
    at ``where`` (the material's place in the job, e.g. ``("render", "body_material")``)."""
    try:
        image = read_texture(spec.colour_map)
    except FarmcoatError as exc:
        raise job.error(str(exc), *where, "colour_map") from None
    strength = float(spec.colour_map_strength)
    if strength == 1.0:
        return image
    colour = np.asarray(spec.colour, dtype=np.float64)
    return colour + strength * (image - colour)


def check_colour_maps(job) -> None:
    """Read every colour map of the job's materials once, so a bad file stops the job before its
    first frame (:func:`colour_map`'s error)."""
    if job.render is None:
        return
    for where, spec in job.render.materials().items():
        if spec.colour_map is not None:
            colour_map(job, spec, "render", *where)


def root_colours(job, spec: MaterialSpec, grown, texcoords, *where) -> np.ndarray | None:
    """``(M, 3)`` base colour of each feather of ``grown`` from its root alone (so culling and
    order never change it): the colour map at the root's uv on the body
    (:meth:`farmcoat.coat.Surface.vertex_uv` of ``texcoords``), then the colour of each colour
    region the root lies in (at rest), a later region over an earlier one. None when the material
    has neither."""
    if spec.colour_map is None and not spec.colour_regions:
        return None
    roots = grown.roots
    colours = np.repeat(np.asarray(spec.colour, dtype=np.float64).reshape(1, 3), len(roots), axis=0)
    if spec.colour_map is not None:
        if texcoords is None:
            raise job.error("the body has no texture coordinates to place the colour map on", *where, "colour_map")
        colours = sample_bilinear(colour_map(job, spec, *where), grown.surface.vertex_uv(texcoords)[roots])
    for painted in spec.colour_regions:
        r = painted.region
        region = Roots(region=tuple(r.indices) if r.indices else None, centre=r.near, radius=r.radius)
        colours[region.in_region(grown.surface, roots)] = painted.colour
    return colours


def split_at_seams(faces, texcoords) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A mesh cut along its UV seams for a renderer that takes one uv per vertex: ``(vertex,
    faces, uv)``, one new vertex per distinct (vertex, uv) of the face corners, ``vertex`` the
    original vertex of each (so positions, normals and motion carry over) and ``faces`` indexing
    them."""
    faces = np.asarray(faces, dtype=np.int64)
    uv = np.ascontiguousarray(texcoords, dtype=np.float64).reshape(-1, 2)
    corners = np.column_stack([faces.reshape(-1), uv.view(np.int64)])  # uv compared bit for bit
    keys, first, inverse = np.unique(corners, axis=0, return_index=True, return_inverse=True)
    return keys[:, 0], inverse.reshape(-1, 3), uv[first]


def _body(job, coats, motion) -> MeshItem:
    """The body's mesh; with a colour map, cut along its UV seams and textured."""
    spec = job.render.body_material
    material = _material(spec, job.seed)
    if spec.colour_map is None:
        return MeshItem("body", coats.vertices, coats.faces, material, motion=motion)
    if coats.texcoords is None:
        where = ("render", "body_material", "colour_map")
        raise job.error("the body has no texture coordinates to place the colour map on", *where)
    vertex, faces, uv = split_at_seams(coats.faces, coats.texcoords)
    material = dataclasses.replace(material, colour_map=colour_map(job, spec, "render", "body_material"))
    return MeshItem(
        "body", coats.vertices[vertex], faces, material, uv=uv, motion=None if motion is None else motion[vertex]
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


def render_seed(seed: int, frame: int) -> int:
    """The renderer's seed of ``frame``: the job's seed plus the frame, modulo 2**31 (Mitsuba's
    seeds are unsigned, and a frame before 0 is a frame too)."""
    return (int(seed) + int(frame)) % 2**31


def build_scene(job, coats, camera: Camera, neighbour=None) -> Scene:
    """The scene of one frame seen by ``camera``: the body, each coat as one mesh with per-face
    feather ids, unique across the frame's coats (as in :meth:`farmcoat.coat.Coat.concatenate`) for
    the feather_id AOV; a coat with ``render.lod`` as its cards, cards with alpha and barb curves
    (:func:`farmcoat.render.curves.split_by_level`, by the frame's ``levels``).

    ``neighbour`` (for the ``motion`` AOV): ``(coats, camera, step)`` of the frame ``step`` frames
    away (+1 the next, -1 the previous: the motion is mirrored), its coats grown for exactly this
    frame's feathers (``frame_coat(shot, t + step, roots=[g.roots for g in coats.grown])``) so the
    vertices correspond; each mesh gets its per-vertex motion (:func:`screen_motion`), each barb
    curve its per-control-point motion (its curves built on the neighbour's feathers too). None
    with ``motion`` asked: zero motion."""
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
    meshes = [_body(job, coats, body_motion)]
    curves: list = []
    offset = 0
    names: list[str] = []
    owners: list[str] = []
    for index, grown in enumerate(coats.grown):
        coat = grown.coat()
        spec = render.coat_materials.get(grown.spec.name, _COAT_DEFAULT)
        material = _material(spec, job.seed + 1000 * (index + 1))
        base = root_colours(job, spec, grown, coats.texcoords, "render", "coat_materials", grown.spec.name)
        if base is not None:  # per face: the colour of its feather's root
            feather = np.empty(grown.placed, dtype=np.int64)
            feather[grown.ids] = np.arange(len(grown.ids))
            base = base[feather[coat.feather_id]]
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
        item = MeshItem(
            grown.spec.name,
            coat.vertices,
            coat.faces,
            material,
            feather_id=coat.feather_id + offset,
            base_colours=base,
            uv=uv,
            motion=motion,
        )
        levels = coats.levels[index] if coats.levels else None
        if levels is None:
            meshes.append(item)
        else:  # render.lod: cards, cards with alpha and barb curves (farmcoat.lod)
            lod = render.lod[grown.spec.name]
            if other is None:
                cards, strands = split_by_level(item, grown, levels, lod)
            else:  # the curves on the neighbour's same feathers too, for their motion
                cards, strands = split_by_level(item, grown, levels, lod, other.grown[index].feathers, motion_of)
            meshes += cards
            curves += strands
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
        seed=render_seed(job.seed, coats.frame),
        integrator=render.integrator,
        max_depth=render.max_depth,
        aovs=tuple(render.aovs),
        feather_names=tuple(names),
        feather_coats=tuple(owners),
        curves=curves,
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
        threads=threads if threads is not None else env_threads(),
        metadata=meta,
        half=render.half,
        names=render.channel_names,
        parts=render.exr_parts,
        compression=render.exr_compression,
        colorspace=render.colorspace,
        fps=job.fps,
        frame=coats.frame,
    )
    if render.png:
        from .preview import tonemap, write_png

        write_png(paths["png"], tonemap(np.asarray(layers["rgba"])))
    return renderer.record()
