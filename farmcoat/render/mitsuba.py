"""Mitsuba 3 renderer: :class:`~farmcoat.render.scene.Scene` -> Mitsuba scene -> numpy layers / EXR.

The only module that builds Mitsuba objects; Mitsuba itself is imported through
:mod:`farmcoat.render.variant`, which picks the variant and libLLVM first. Meshes are built in memory
with ``mi.Mesh`` (no temporary files).

Choices that matter downstream:

* **Reproducible pixels.** The film uses a box reconstruction filter: each pixel only receives its
  own samples, which Mitsuba sums in a fixed order, so the same scene gives the same pixels bit for
  bit on any thread count. (A Gaussian filter splats samples into neighbouring pixels with atomic
  adds whose order varies between threads, which changes the last bits from run to run.)
* **Transparent background.** Emitters are hidden from camera rays (``hide_emitters``): where no
  surface is seen, RGBA is 0, so frames composite over any plate. Lights still light the coat.
* **Thin feathers.** Every BSDF is wrapped in ``twosided`` so feather strips shade on both sides,
  and meshes get smooth area-weighted vertex normals (:func:`farmcoat.geometry.vertex_normals`).
* **Area lights** are emitting squares (meshes); like every emitter they are hidden from camera
  rays, in the colour pass and the data pass alike, but they do cast shadows.
* **Data AOVs** (``depth``, ``normal``, ``feather_id``) come from a second, cheap pass: one sample
  per pixel, box filter, through a small integrator that returns, for the first surface hit,
  the distance along the viewing axis (``depth``; ``camera.far`` where nothing is hit), the world
  shading normal (``normal``; 0 on background) and the face's feather id (``feather_id``; -1 on
  background and faces without a feather). Anti-aliasing these would blend ids and depths of
  neighbouring surfaces into values that exist nowhere in the scene, so each pixel holds the
  exact value of one point it covers. Mitsuba's own ``aov`` integrator cannot read mesh
  attributes and reports its ``shape_index`` as an internal registry id, so it is not used.
  ``position`` is the world position of that hit (0 on background); ``motion`` interpolates the
  ``vertex_farmcoat_motion`` vertex attribute (``MeshItem.motion``: pixels per frame, x right,
  y down) at the hit (0 on background).
* **Per-face colours** (``MeshItem.face_colours``, or ``Material.variation > 0`` through
  :func:`farmcoat.render.colours.feather_colours`) are a ``face_color`` face attribute read by a
  ``mesh_attribute`` texture, so 4000 feathers in one mesh cost one BSDF.
* **Colour maps.** A feather's base colour from the coat's colour map is per face
  (``MeshItem.base_colours``, jittered like the colour); the body's (``Material.colour_map``) is a
  ``bitmap`` texture over the body's uv.
* **Patterns across a feather** (``Material.tip_colour``, ``bars``, on a mesh with ``uv``) are
  ``blendbsdf`` s between the feather's colour and its tip and bar colours (face attributes,
  jittered per feather like the colour), weighted by small bitmaps over the vane's uv
  (:func:`farmcoat.render.colours.tip_weight`, ``bar_weight``); the vane's **outline and barbs**
  (``Material.outline``, ``barbs``) are a ``mask`` BSDF whose opacity is one bitmap
  (:func:`farmcoat.render.colours.vane_opacity`). Each is built once per material and shared by
  every feather of the coat. The data AOVs ignore the opacity (they see the cards).
* **Curves** (``Scene.curves``: barbs, rachises, strands) are ``bsplinecurve`` / ``linearcurve``
  shapes whose buffers are filled from numpy (:func:`build_curves`), coloured per curve or per
  segment by a one-texel-each bitmap over the curves' ``v``. Curves carry no attributes, so the
  data pass takes a curve hit's feather id from its segment (``prim_index``) through a table per
  curve shape, and its ``motion`` (``CurveItem.motion``, per control point) from a table of the
  control points' motion: the segment's control points combined by the curve's basis at the
  hit's parameter along the segment (the preliminary intersection's ``prim_uv.x``), as Mitsuba
  combines the points themselves (0 for curves without motion).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import numpy as np

from farmcoat.barbs import write_curve_file
from farmcoat.camera import camera_basis
from farmcoat.errors import FarmcoatError
from farmcoat.geometry import vertex_normals
from farmcoat.render import variant as _variant
from farmcoat.render.colours import bar_weight, blend_colours, face_colours, tip_weight, vane_opacity
from farmcoat.render.validate import validate_scene

# Per-face attribute of every mesh: feather id + 1 (0: no feather, -1: an area light's shape).
# Mitsuba wants the face_ prefix.
_FID = "face_farmcoat_fid"
_LIGHT_FID = -2
# Per-vertex screen-space motion (x, y, 0) in pixels per frame, for the motion AOV (vertex_ prefix).
_MOTION = "vertex_farmcoat_motion"


def _mi():
    """The mitsuba module with a variant set (``auto`` if none was chosen yet)."""
    import mitsuba as mi

    if mi.variant() is None:
        _variant.set_variant("auto")
    return mi


def _mitsuba_message(exc: Exception) -> str:
    """Mitsuba's messages carry a multi-line location prefix; keep the last non-empty line."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[-1] if lines else type(exc).__name__


def _rgb(value) -> dict:
    return {"type": "rgb", "value": [float(c) for c in value]}


_TEXTURE = (128, 256)  # width (u) x height (v) of the vane textures


def _bitmap_texture(image: np.ndarray) -> dict:
    """A bitmap texture over the vane's uv square; Mitsuba looks textures up with uv (0, 0) at the
    image's first row, so row 0 holds v = 0."""
    mi = _mi()
    bitmap = mi.Bitmap(np.ascontiguousarray(image[:, :, None], dtype=np.float32))
    return {"type": "bitmap", "bitmap": bitmap, "raw": True, "filter_type": "bilinear", "wrap_mode": "clamp"}


def _colour_map(image: np.ndarray) -> dict:
    """The bitmap texture of a colour map (linear RGB, row 0 at the top of the picture, v = 1),
    flipped since Mitsuba puts uv (0, 0) at the first row: bilinear and repeating, as
    :mod:`farmcoat.render.texture` samples it for the feathers."""
    mi = _mi()
    bitmap = mi.Bitmap(np.ascontiguousarray(image[::-1], dtype=np.float32))
    return {"type": "bitmap", "bitmap": bitmap, "raw": True, "filter_type": "bilinear", "wrap_mode": "repeat"}


def _weights(material) -> tuple:
    """The vane textures of a material, (bar weight, tip weight, opacity) images (None where
    unused); one per distinct setting, built once."""
    return _weight_images(
        material.tip_colour is not None,
        float(material.tip_length),
        int(material.bars),
        float(material.bar_width),
        float(material.outline),
        int(material.barbs),
        float(material.barb_gap),
    )


@functools.lru_cache(maxsize=64)
def _weight_images(
    tipped: bool, tip_length: float, bars: int, bar_width: float, outline: float, barbs: int, barb_gap: float
) -> tuple:
    from types import SimpleNamespace

    material = SimpleNamespace(
        tip_colour=(1.0, 1.0, 1.0) if tipped else None,
        tip_length=tip_length,
        bars=bars,
        bar_width=bar_width,
        outline=outline,
        barbs=barbs,
        barb_gap=barb_gap,
        cut=outline > 0 or barbs > 0,
    )
    w, h = _TEXTURE
    u = (np.arange(w) + 0.5) / w
    v = ((np.arange(h) + 0.5) / h)[:, None]
    bars = bar_weight(material, u[None, :], v) if material.bars > 0 else None
    tip = np.broadcast_to(tip_weight(material, v), (h, w)) if material.tip_colour is not None else None
    opacity = vane_opacity(material, w, h) if material.cut else None
    return bars, tip, opacity


#: Principled's specular on curves (its default, on cards, is 0.5): a round barb shows a highlight
#: at every orientation where a flat vane shows one at few, so at 0.5 dark barbs read grey (a
#: dark wing close-up as barbs was lighter than the same wing as cards; at 0.1 it matches them).
CURVE_SPECULAR = 0.1


def _surface(material, colour: dict, specular: float | None = None) -> dict:
    """The one-sided BSDF of ``material`` with the reflectance texture ``colour`` (``specular``:
    principled's, when not its default).

    ``roughness`` is Mitsuba's own parameter of each plugin: principled squares it into the GGX
    alpha, roughplastic takes it as the alpha directly."""
    if material.kind == "diffuse":
        return {"type": "diffuse", "reflectance": colour}
    if material.kind == "principled":
        bsdf = {"type": "principled", "base_color": colour, "roughness": float(material.roughness)}
        return bsdf if specular is None else {**bsdf, "specular": float(specular)}
    return {"type": "roughplastic", "diffuse_reflectance": colour, "alpha": max(float(material.roughness), 1e-3)}


def _bsdf(material, per_face: bool, textured: bool = False) -> dict:
    """Mitsuba BSDF dict; ``per_face`` reads the colour from the ``face_color`` attribute, a
    material with a ``colour_map`` from that bitmap over the mesh's uv.

    ``textured`` (a mesh with uv): bars and tips are ``blendbsdf`` s between the feather's colour
    and its bar and tip colours (face attributes ``face_bar``, ``face_tip``), weighted by bitmaps
    over the vane; an outline or barbs wrap it all in a ``mask`` with the vane's opacity bitmap.
    """
    if material.colour_map is not None:
        colour = _colour_map(material.colour_map)
    elif per_face:
        colour = {"type": "mesh_attribute", "name": "face_color"}
    else:
        colour = _rgb(material.colour)
    inner = _surface(material, colour)
    if textured:
        bars, tip, opacity = _weights(material)
        if bars is not None:
            inner = {
                "type": "blendbsdf",
                "weight": _bitmap_texture(bars),
                "bsdf_0": inner,
                "bsdf_1": _surface(material, {"type": "mesh_attribute", "name": "face_bar"}),
            }
        if tip is not None:
            inner = {
                "type": "blendbsdf",
                "weight": _bitmap_texture(tip),
                "bsdf_0": inner,
                "bsdf_1": _surface(material, {"type": "mesh_attribute", "name": "face_tip"}),
            }
    bsdf = {"type": "twosided", "bsdf": inner}
    if textured and material.cut:
        bsdf = {"type": "mask", "bsdf": bsdf, "opacity": _bitmap_texture(_weights(material)[2])}
    return bsdf


def _buffer(params, key: str, array: np.ndarray):
    """Assign ``array`` to a mesh buffer in whatever array type this variant uses."""
    params[key] = type(params[key])(np.ascontiguousarray(array).reshape(-1))


def build_mesh(
    name: str,
    vertices,
    faces,
    bsdf: dict | None = None,
    emitter: dict | None = None,
    fids=None,
    colours=None,
    uv=None,
    attributes=None,
    motion=None,
):
    """A ``mi.Mesh`` filled from numpy arrays, with the feather-id attribute every mesh carries
    (``fids``: feather id per face, -1 for none), an optional ``face_color`` attribute, optional
    texture coordinates ``uv`` (V,2), more face attributes (``attributes``: name -> (F,3)) and an
    optional ``vertex_farmcoat_motion`` vertex attribute (``motion``: (V,2) pixels per frame)."""
    mi = _mi()
    v = np.asarray(vertices, dtype=np.float32)
    f = np.asarray(faces, dtype=np.uint32)
    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = mi.load_dict(bsdf)
    if emitter is not None:
        props["emitter"] = mi.load_dict(emitter)
    mesh = mi.Mesh(name, len(v), len(f), props, has_vertex_normals=True, has_vertex_texcoords=uv is not None)
    params = mi.traverse(mesh)
    _buffer(params, "vertex_positions", v)
    if uv is not None:
        _buffer(params, "vertex_texcoords", np.asarray(uv, dtype=np.float32))
    normals = vertex_normals(v, f)
    normals[~normals.any(axis=1)] = (0.0, 0.0, 1.0)  # only degenerate faces around: any unit vector, not NaN
    _buffer(params, "vertex_normals", normals.astype(np.float32))
    _buffer(params, "faces", f)
    params.update()
    float_array = type(params["vertex_positions"])
    ids = np.full(len(f), -1) if fids is None else np.asarray(fids)
    mesh.add_attribute(_FID, 1, float_array((ids + 1).astype(np.float32)))
    if colours is not None:
        mesh.add_attribute("face_color", 3, float_array(np.asarray(colours, dtype=np.float32).reshape(-1)))
    for key, values in (attributes or {}).items():
        mesh.add_attribute(key, 3, float_array(np.asarray(values, dtype=np.float32).reshape(-1)))
    if motion is not None:
        m = np.zeros((len(v), 3), dtype=np.float32)
        m[:, :2] = np.asarray(motion, dtype=np.float32).reshape(len(v), 2)
        mesh.add_attribute(_MOTION, 3, float_array(m.reshape(-1)))
    return mesh


def _area_light(light, index: int, motion: bool = False):
    """A square mesh of side ``size`` at ``position`` whose emitting front faces ``target``."""
    p = np.asarray(light.position, dtype=np.float64)
    n = np.asarray(light.target, dtype=np.float64) - p
    n /= np.linalg.norm(n)
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)  # (a, b, n) right-handed, so counter-clockwise a -> b faces +n
    h = 0.5 * float(light.size)
    corners = p + h * np.array([-a - b, a - b, a + b, -a + b])
    return build_mesh(
        f"area_light_{index}",
        corners,
        [[0, 1, 2], [0, 2, 3]],
        fids=[_LIGHT_FID, _LIGHT_FID],
        bsdf={"type": "diffuse", "reflectance": _rgb((0, 0, 0))},
        emitter={"type": "area", "radiance": _rgb(light.radiance)},
        motion=np.zeros((4, 2)) if motion else None,
    )


def _light(light, index: int, motion: bool = False):
    if light.kind == "constant":
        return {"type": "constant", "radiance": _rgb(light.radiance)}
    if light.kind == "envmap":
        return {"type": "envmap", "filename": str(light.filename), "scale": float(light.scale)}
    if light.kind == "directional":
        return {
            "type": "directional",
            "direction": [float(c) for c in light.direction],
            "irradiance": _rgb(light.irradiance),
        }
    return _area_light(light, index, motion)


def _sensor(scene, spp: int, filter_type: str = "box") -> dict:
    mi = _mi()
    cam = scene.camera
    return {
        "type": "perspective",
        "fov": float(cam.fov),
        "fov_axis": "x",
        "near_clip": float(cam.near),
        "far_clip": float(cam.far),
        "to_world": mi.ScalarTransform4f().look_at(
            origin=[float(c) for c in cam.origin], target=[float(c) for c in cam.target], up=[float(c) for c in cam.up]
        ),
        "sampler": {"type": "independent", "sample_count": int(spp), "seed": int(scene.seed)},
        "film": {
            "type": "hdrfilm",
            "width": int(scene.width),
            "height": int(scene.height),
            "pixel_format": "rgba",
            "rfilter": {"type": filter_type},
        },
    }


def to_mitsuba_dict(scene) -> dict:
    """The Mitsuba 3 scene for ``scene`` as a dict for ``mi.load_dict`` (meshes as ``mi.Mesh``
    objects, so the variant must be set first; ``auto`` is set if none is)."""
    validate_scene(scene)
    integrator = {"type": scene.integrator, "hide_emitters": True}
    if scene.integrator == "path":
        integrator["max_depth"] = int(scene.max_depth)
    d = {"type": "scene", "integrator": integrator, "sensor": _sensor(scene, scene.spp)}
    motion = "motion" in scene.aovs  # then every mesh carries the motion attribute the data pass reads
    for i, light in enumerate(scene.lights):
        d[f"light_{i}"] = _light(light, i, motion)
    for i, item in enumerate(scene.meshes):
        if len(item.faces) == 0:
            continue  # an empty region of the coat: nothing to draw, and Mitsuba rejects it
        material = item.material
        textured = item.uv is not None and (material.patterned or material.cut)
        colours = face_colours(item)
        attributes = {}
        if textured and material.patterned:
            ids = np.zeros(len(item.faces), np.int64) if item.feather_id is None else item.feather_id
            tip, bar = blend_colours(material, ids, item.base_colours)
            attributes = {"face_tip": tip, "face_bar": bar}
            if colours is None:
                colours = face_colours(
                    dataclasses.replace(
                        item,
                        face_colours=np.repeat(
                            np.asarray(material.colour, dtype=np.float64).reshape(1, 3), len(item.faces), axis=0
                        ),
                    )
                )
        d[f"mesh_{i}"] = build_mesh(
            item.name,
            item.vertices,
            item.faces,
            bsdf=_bsdf(material, colours is not None, textured),
            fids=item.feather_id,
            colours=colours,
            uv=item.uv if textured or material.colour_map is not None else None,
            attributes=attributes,
            motion=(np.zeros((len(item.vertices), 2)) if item.motion is None else item.motion) if motion else None,
        )
    for i, item in enumerate(scene.curves):
        if len(item.points):  # Mitsuba refuses a curve shape without curves
            d[f"curves_{i}"] = build_curves(item)
    return d


#: Mitsuba's curve plugin of each basis.
_CURVE_PLUGINS = {"bspline": "bsplinecurve", "linear": "linearcurve"}


def build_curves(item):
    """A Mitsuba ``bsplinecurve`` / ``linearcurve`` shape of a :class:`~farmcoat.render.scene.CurveItem`.

    The plugins read their curves from a file when they are made. In the JIT variants they are
    made from a one-curve placeholder and their buffers (control points ``x y z radius``, each
    curve's segments) are then filled from numpy, which for a million curves saves writing and
    parsing a text file of tens of millions of lines; the scalar variant's arrays cannot be
    resized that way, so it reads the curves from a file (:func:`farmcoat.barbs.write_curve_file`).
    Colours per curve or per segment are a bitmap over the curves' ``v`` (Mitsuba's curves run
    ``v`` from 0 to 1 over their segments in order), one texel each, looked up nearest."""
    import tempfile
    from pathlib import Path

    mi = _mi()
    C, K = item.points.shape[:2]
    S = item.segments
    if item.colours is None:
        colour = _rgb(item.material.colour)
    else:
        texels = np.asarray(item.colours, dtype=np.float32).reshape(-1, 1, 3)
        colour = {
            "type": "bitmap",
            "bitmap": mi.Bitmap(np.ascontiguousarray(texels)),
            "raw": True,
            "filter_type": "nearest",
            "wrap_mode": "clamp",
        }
    import drjit as dr

    jit = dr.is_jit_v(mi.Float)
    with tempfile.TemporaryDirectory(prefix="farmcoat-curves-") as tmp:
        path = Path(tmp) / "curves.txt"
        if jit:
            path.write_text("".join(f"0 {y} 0 1\n" for y in range(4)), encoding="ascii")
        else:
            write_curve_file(path, item)
        shape = mi.load_dict(
            {
                "type": _CURVE_PLUGINS[item.basis],
                "filename": str(path),
                "bsdf": {"type": "twosided", "bsdf": _surface(item.material, colour, CURVE_SPECULAR)},
            }
        )
    if not jit:
        return shape
    params = mi.traverse(shape)
    control = np.concatenate([item.points, item.radii[..., None]], axis=-1).astype(np.float32)
    _buffer(params, "control_points", control)
    params["control_point_count"] = C * K
    _buffer(params, "segment_indices", (np.arange(C)[:, None] * K + np.arange(S)).astype(np.uint32))
    params.update()
    return shape


class _CurveTable(NamedTuple):
    """What the data pass looks up for a hit on one curve shape, curves having no attributes: the
    feather id + 1 of each curve (``ids``) and the flat ``x, y`` motion of each control point
    (``motion``; None: 0), in the variant's array type; ``segments`` and ``points`` per curve."""

    shape: object
    ids: object
    segments: int
    points: int
    basis: str
    motion: object


def _curve_weights(basis: str, t) -> tuple:
    """The weights of a curve segment's control points at its parameter ``t`` in [0, 1] (a float or
    a Dr.Jit array): a polyline's two ends, a uniform cubic B-spline's four points."""
    if basis == "linear":
        return (1.0 - t, t)
    s, t2 = 1.0 - t, t * t
    return (
        s * s * s / 6.0,
        (3.0 * t2 * t - 6.0 * t2 + 4.0) / 6.0,
        (-3.0 * t2 * t + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
        t2 * t / 6.0,
    )


@functools.cache
def _data_integrator_class(variant: str):
    """A SamplingIntegrator returning depth, normal and feather id of the first surface hit,
    looking through area-light shapes as ``hide_emitters`` does for colour (one class per
    variant, since the base class belongs to the active variant)."""
    mi = _mi()
    import drjit as dr

    jit = dr.is_jit_v(mi.Float)

    class DataIntegrator(mi.SamplingIntegrator):
        def __init__(self, origin, forward, far, lights: int, motion: bool = False, position: bool = False, curves=()):
            super().__init__(mi.Properties())
            self.origin = mi.ScalarPoint3f([float(c) for c in origin])
            self.forward = mi.ScalarVector3f([float(c) for c in forward])
            self.far = float(far)
            self.lights = lights
            self.motion, self.position = motion, position
            # curves carry no attributes, so a hit's id and motion come from its segment's curve
            table = (lambda a: mi.Float(a)) if jit else (lambda a: a)  # noqa: E731
            self.curves = []
            for shape, item in curves:
                ids = (np.full(len(item.points), -1) if item.feather_id is None else np.asarray(item.feather_id)) + 1
                moves = None
                if motion and item.motion is not None:
                    moves = table(np.asarray(item.motion, dtype=np.float32).reshape(-1))
                self.curves.append(
                    _CurveTable(
                        shape,
                        table(ids.astype(np.float32)),
                        item.segments,
                        int(item.points.shape[1]),
                        item.basis,
                        moves,
                    )
                )

        def aov_names(self):
            names = ["Z", "N.X", "N.Y", "N.Z", "fid"]
            if self.motion:
                names += ["motion.X", "motion.Y", "motion.Z"]
            if self.position:
                names += ["P.X", "P.Y", "P.Z"]
            return names

        @staticmethod
        def _curve_motion(curve, prim, t, on=True):
            """(x, y) motion at parameter ``t`` of segment ``prim`` of ``curve`` (a _CurveTable with
            motion): its control points' motion weighted as the basis weights the points."""
            first = (prim // curve.segments) * curve.points + prim % curve.segments
            if jit:
                get = lambda i: dr.gather(mi.Float, curve.motion, i, on)  # noqa: E731
            else:
                get = lambda i: float(curve.motion[i])  # noqa: E731
            weights = _curve_weights(curve.basis, t)
            return [sum(w * get(2 * (first + j) + k) for j, w in enumerate(weights)) for k in (0, 1)]

        def _motion(self, si, hit, t):
            """The screen motion at the hit: a mesh's interpolated vertex attribute, a curve's from its
            curve shape's table at the segment parameter ``t`` (0 on a curve without motion)."""
            if jit:
                m = dr.select(hit, si.shape.eval_attribute_3(_MOTION, si, hit), 0.0)  # 0 on curves
                for curve in self.curves:
                    if curve.motion is not None:
                        on = hit & (si.shape == mi.ShapePtr(curve.shape))
                        x, y = self._curve_motion(curve, si.prim_index, t, on)
                        m = dr.select(on, mi.Color3f(x, y, 0.0), m)
                return m
            if not hit:
                return mi.Color3f(0.0)  # a miss has no shape
            for curve in self.curves:
                if si.shape == curve.shape:
                    if curve.motion is None:
                        return mi.Color3f(0.0)
                    x, y = self._curve_motion(curve, si.prim_index, t)
                    return mi.Color3f(x, y, 0.0)
            return si.shape.eval_attribute_3(_MOTION, si, True)

        def _fid(self, si, hit):
            """The feather id + 1 of the shape hit (0: none; a curve's from its curve shape's table)."""
            if jit:
                fid = dr.select(hit, si.shape.eval_attribute_1(_FID, si, hit), 0.0)  # 0 on curves
                for curve in self.curves:
                    on = hit & (si.shape == mi.ShapePtr(curve.shape))
                    fid = dr.select(on, dr.gather(mi.Float, curve.ids, si.prim_index // curve.segments, on), fid)
                return fid
            if not hit:
                return 0.0  # a miss has no shape
            for curve in self.curves:
                if si.shape == curve.shape:
                    return float(curve.ids[si.prim_index // curve.segments])
            return si.shape.eval_attribute_1(_FID, si, True)

        def sample(self, scene, sampler, ray, medium=None, active=True):
            origin = ray.o
            for _ in range(self.lights):  # step past light shapes in front of the surface
                si = scene.ray_intersect(mi.Ray3f(origin, ray.d), active)
                light = si.is_valid() & (self._fid(si, si.is_valid()) < -0.5)
                origin = dr.select(light, si.spawn_ray(ray.d).o, origin)
            # preliminary first: its prim_uv.x is a curve hit's parameter along its segment
            pi = scene.ray_intersect_preliminary(mi.Ray3f(origin, ray.d), active)
            si = pi.compute_surface_interaction(mi.Ray3f(origin, ray.d))
            fid = self._fid(si, si.is_valid())
            hit = si.is_valid() & (fid > -0.5)
            z = dr.select(hit, dr.dot(si.p - self.origin, self.forward), self.far)
            n = dr.select(hit, si.sh_frame.n, 0.0)
            aovs = [z, n.x, n.y, n.z, dr.select(hit, fid, 0.0)]
            if self.motion:  # the vertices' (control points') motion interpolated at the hit
                m = self._motion(si, hit, pi.prim_uv.x)
                aovs += [dr.select(hit, m[0], 0.0), dr.select(hit, m[1], 0.0), mi.Float(0.0)]
            if self.position:
                aovs += [dr.select(hit, si.p.x, 0.0), dr.select(hit, si.p.y, 0.0), dr.select(hit, si.p.z, 0.0)]
            return mi.Spectrum(0.0), hit, aovs

    return DataIntegrator


def _data_pass(mi, mscene, scene, curves=()) -> dict[str, np.ndarray]:
    """The data AOVs; ``curves``: ``(shape, CurveItem)`` of each curve shape in ``mscene``."""
    _, _, forward = camera_basis(scene.camera)
    lights = sum(light.kind == "area" for light in scene.lights)
    motion, position = "motion" in scene.aovs, "position" in scene.aovs
    integrator = _data_integrator_class(mi.variant())(
        scene.camera.origin, forward, scene.camera.far, lights, motion=motion, position=position, curves=curves
    )
    sensor = mi.load_dict(_sensor(scene, 1))
    out = np.array(mi.render(mscene, sensor=sensor, integrator=integrator, spp=1, seed=int(scene.seed)))
    layers = {}
    if "depth" in scene.aovs:
        layers["depth"] = out[:, :, 4].astype(np.float32)
    if "normal" in scene.aovs:
        layers["normal"] = out[:, :, 5:8].astype(np.float32)
    if "feather_id" in scene.aovs:
        layers["feather_id"] = np.rint(out[:, :, 8]).astype(np.int32) - 1
    at = 9
    if motion:
        layers["motion"] = out[:, :, at : at + 2].astype(np.float32)
        at += 3
    if position:
        layers["position"] = out[:, :, at : at + 3].astype(np.float32)
    if "cryptomatte" in scene.aovs:
        layers["cryptomatte"] = _crypto_samples(mi, mscene, scene, integrator)
    return layers


def _crypto_samples(mi, mscene, scene, integrator) -> np.ndarray:
    """(H, W, k*k) feather ids (-1: none) of k x k jittered samples in every pixel: the data pass on a
    film k times finer, one sample per fine pixel (each a box-filter sample of its coarse pixel)."""
    k = int(scene.crypto_samples)
    fine = dataclasses.replace(scene, width=scene.width * k, height=scene.height * k)
    sensor = mi.load_dict(_sensor(fine, 1))
    out = np.array(mi.render(mscene, sensor=sensor, integrator=integrator, spp=1, seed=int(scene.seed) + 1))
    ids = np.rint(out[:, :, 8]).astype(np.int64) - 1
    H, W = scene.height, scene.width
    return ids.reshape(H, k, W, k).transpose(0, 2, 1, 3).reshape(H, W, k * k)


def render(scene, variant: str = "auto", threads: int | None = None) -> dict[str, np.ndarray]:
    """Render ``scene``: ``{"rgba": (H,W,4) float32}`` plus each AOV in ``scene.aovs``
    (``depth`` (H,W) float32, ``normal`` (H,W,3) float32, ``feather_id`` (H,W) int32).

    ``variant`` as for :func:`farmcoat.render.variant.choose_variant`; ``threads`` caps Dr.Jit's
    worker threads (None: all cores). Same scene, same pixels, whatever the thread count.
    """
    _variant.set_variant(variant)
    _variant.set_thread_count(threads)
    mi = _mi()
    try:
        d = to_mitsuba_dict(scene)
        mscene = mi.load_dict(d)
    except RuntimeError as exc:  # e.g. an envmap image Mitsuba cannot read
        raise FarmcoatError(f"scene: mitsuba: {_mitsuba_message(exc)}") from None
    rgba = np.array(mi.render(mscene, spp=int(scene.spp), seed=int(scene.seed)), dtype=np.float32)
    layers = {"rgba": rgba}
    if scene.aovs:
        curves = [(d[f"curves_{i}"], c) for i, c in enumerate(scene.curves) if f"curves_{i}" in d]
        layers.update(_data_pass(mi, mscene, scene, curves))
    return layers
