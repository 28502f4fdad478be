"""A coat by level of detail (:mod:`farmcoat.lod`): its plain cards, its cards with alpha and its
barb curves, from the coat's one mesh.

The coat's :class:`~farmcoat.render.scene.MeshItem` holds its feathers in FIELD.md's order (each
feather's template vertices and faces together), so a feather's faces and vertices are sliced
out whole, with every per-face and per-vertex array that goes with them. Feathers at the barb
level become :class:`~farmcoat.render.scene.CurveItem` s (:func:`farmcoat.barbs.feather_curves`)
coloured as their cards would be: the base colour of the feather (its root's, or the material's)
jittered per feather, with tips and bars taken at the middle of each curve segment.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..barbs import DEFAULT_BARBS, DEFAULT_COVERAGE, Curves, feather_curves
from ..job import LodSpec, MaterialSpec
from ..lod import ALPHA, BARBS, CARD, curve_settings
from .colours import feather_colours, pattern_colours
from .scene import CurveItem, MeshItem

#: The MeshItem arrays with one row per face, and with one row per vertex (besides faces, vertices).
FACE_ARRAYS = ("feather_id", "face_colours", "base_colours")
VERTEX_ARRAYS = ("uv", "motion")


def feathers_of(item: MeshItem, selected: np.ndarray, vertices: int, faces: int, material=None) -> MeshItem:
    """The feathers ``selected`` (indices) of a coat's mesh ``item`` whose feathers have
    ``vertices`` vertices and ``faces`` faces each, with ``material`` (default: the item's)."""
    n = len(selected)
    vidx = (selected[:, None] * vertices + np.arange(vertices)).reshape(-1)
    fidx = (selected[:, None] * faces + np.arange(faces)).reshape(-1)
    shift = (vertices * (np.arange(n) - selected))[:, None, None]  # each feather's vertices move to slot i
    F = (np.asarray(item.faces)[fidx].reshape(n, faces, 3) + shift).reshape(-1, 3)
    arrays = {name: getattr(item, name) for name in FACE_ARRAYS + VERTEX_ARRAYS if getattr(item, name) is not None}
    rows = {name: np.asarray(a)[fidx if name in FACE_ARRAYS else vidx] for name, a in arrays.items()}
    return dataclasses.replace(
        item, vertices=np.asarray(item.vertices)[vidx], faces=F, material=material or item.material, **rows
    )


def _curve_colours(item: MeshItem, first_face: np.ndarray, curves) -> np.ndarray | None:
    """Linear RGB per segment (patterned material) or per curve of ``curves``, whose feathers'
    first faces in ``item`` are ``first_face``; None when every curve takes the material colour."""
    material = item.material
    if item.face_colours is not None:
        return np.asarray(item.face_colours, dtype=np.float64)[first_face[curves.feather]]
    ids = np.zeros(len(first_face), np.int64) if item.feather_id is None else np.asarray(item.feather_id)[first_face]
    base = None if item.base_colours is None else np.asarray(item.base_colours, dtype=np.float64)[first_face]
    if material.patterned:
        feather = np.repeat(curves.feather, curves.segments)
        return pattern_colours(material, ids, curves.segment_uv.reshape(-1, 2), base, feather=feather)
    if base is not None or material.variation > 0:
        return feather_colours(material, ids, base)[curves.feather]
    return None


def split_by_level(
    item: MeshItem, grown, levels: np.ndarray, lod, next_feathers=None, motion_of=None
) -> tuple[list[MeshItem], list[CurveItem]]:
    """A coat's mesh ``item`` (of the grown coat ``grown``) as the meshes of its card-level
    feathers (the material without outline and barbs) and alpha-level feathers (the material as
    it is), and the curves of its barb-level ones (``levels``: one per feather, as
    :attr:`farmcoat.pipeline.FrameCoats.levels` has them; ``lod``: the coat's ``render.lod``).

    An ``item`` with ``motion`` gives its curves motion too: with ``next_feathers`` (M,J,3), the
    same feathers at the neighbour frame, the curves are built on those as well (their control
    points correspond one to one, being fixed combinations of the vertices) and
    ``motion_of(points, next_points)`` gives each control point's (N,2) screen motion
    (:func:`farmcoat.render.frame.screen_motion`); without them the motion is 0, as for meshes."""
    template = grown.spec.template
    J, T = len(template.vertices), len(template.faces)
    levels = np.asarray(levels)
    plain = dataclasses.replace(item.material, outline=0.0, barbs=0)
    meshes = []
    for level, material in ((CARD, plain), (ALPHA, item.material)):
        selected = np.flatnonzero(levels == level)
        if len(selected):
            meshes.append(feathers_of(item, selected, J, T, material))
    selected = np.flatnonzero(levels == BARBS)
    if not len(selected):
        return meshes, []
    barbs, coverage = curve_settings(lod, item.material)
    scales = grown.scales[grown.roots[selected]] * float(grown.spec.scale)
    found = feather_curves(template, grown.feathers[selected], scales, barbs, coverage, lod.curve)
    moved = None
    if item.motion is not None and next_feathers is not None:
        moved = feather_curves(template, np.asarray(next_feathers)[selected], scales, barbs, coverage, lod.curve)
    first_face = selected * T
    items = []
    for kind, curves in found.items():
        fid = None if item.feather_id is None else np.asarray(item.feather_id)[first_face[curves.feather]]
        motion = None
        if moved is not None:
            motion = motion_of(curves.points, moved[kind].points).reshape(*curves.points.shape[:2], 2)
        elif item.motion is not None:
            motion = np.zeros((*curves.points.shape[:2], 2))
        items.append(
            CurveItem(
                f"{item.name}/{kind}",
                curves.points,
                curves.radii,
                curves.basis,
                item.material,
                feather_id=fid,
                colours=_curve_colours(item, first_face, curves),
                motion=motion,
            )
        )
    return meshes, items


def job_curve_settings(job) -> dict[str, tuple[int, float, str]]:
    """Per coat of ``job``: (barbs per vane, coverage, basis) its curves are made with, from its
    ``render.lod`` entry (:func:`curve_settings`; a coat without one as an empty entry would
    give) and its material."""
    render = job.render
    out = {}
    for coat in job.coats:
        lod = render.lod.get(coat.name, LodSpec()) if render is not None else LodSpec()
        material = render.coat_materials.get(coat.name, MaterialSpec()) if render is not None else MaterialSpec()
        out[coat.name] = (*curve_settings(lod, material), lod.curve)
    return out


def coat_curves(coats, settings: dict | None = None) -> dict[str, dict[str, tuple[Curves, np.ndarray]]]:
    """Per coat of a frame's ``coats`` (:class:`farmcoat.pipeline.FrameCoats`), per kind of curve
    (:func:`farmcoat.barbs.feather_curves`): the curves of its barb-level feathers (every feather
    of a coat without levels) and the feather id of each, numbered as
    :meth:`farmcoat.coat.Coat.concatenate` numbers the frame's feathers.
    ``settings``: :func:`job_curve_settings` (default: 32 barbs filling 0.6, B-splines)."""
    out = {}
    offset = 0
    for index, grown in enumerate(coats.grown):
        levels = coats.levels[index] if coats.levels else None
        selected = np.arange(len(grown.roots)) if levels is None else np.flatnonzero(np.asarray(levels) == BARBS)
        barbs, coverage, basis = (settings or {}).get(grown.spec.name, (DEFAULT_BARBS, DEFAULT_COVERAGE, "bspline"))
        if len(selected):
            scales = grown.scales[grown.roots[selected]] * float(grown.spec.scale)
            found = feather_curves(grown.spec.template, grown.feathers[selected], scales, barbs, coverage, basis)
            ids = offset + grown.ids[selected]
            out[grown.spec.name] = {kind: (c, ids[c.feather]) for kind, c in found.items()}
        offset += grown.placed
    return out
