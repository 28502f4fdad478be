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
* **Per-face colours** (``MeshItem.face_colours``, or ``Material.variation > 0`` through
  :func:`farmcoat.render.colours.feather_colours`) are a ``face_color`` face attribute read by a
  ``mesh_attribute`` texture, so 4000 feathers in one mesh cost one BSDF.
"""

from __future__ import annotations

import functools

import numpy as np

from farmcoat.errors import FarmcoatError
from farmcoat.geometry import vertex_normals
from farmcoat.render import variant as _variant
from farmcoat.render.colours import face_colours
from farmcoat.render.validate import validate_scene
from farmcoat.camera import camera_basis

# Per-face attribute of every mesh: feather id + 1 (0: no feather, -1: an area light's shape).
# Mitsuba wants the face_ prefix.
_FID = "face_farmcoat_fid"
_LIGHT_FID = -2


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


def _bsdf(material, per_face: bool) -> dict:
    """Mitsuba BSDF dict; ``per_face`` reads the colour from the ``face_color`` attribute.

    ``roughness`` is Mitsuba's own parameter of each plugin: principled squares it into the GGX
    alpha, roughplastic takes it as the alpha directly.
    """
    colour = {"type": "mesh_attribute", "name": "face_color"} if per_face else _rgb(material.colour)
    if material.kind == "diffuse":
        inner = {"type": "diffuse", "reflectance": colour}
    elif material.kind == "principled":
        inner = {"type": "principled", "base_color": colour, "roughness": float(material.roughness)}
    else:
        inner = {"type": "roughplastic", "diffuse_reflectance": colour,
                 "alpha": max(float(material.roughness), 1e-3)}
    return {"type": "twosided", "bsdf": inner}


def _buffer(params, key: str, array: np.ndarray):
    """Assign ``array`` to a mesh buffer in whatever array type this variant uses."""
    params[key] = type(params[key])(np.ascontiguousarray(array).reshape(-1))


def build_mesh(name: str, vertices, faces, bsdf: dict | None = None, emitter: dict | None = None,
               fids=None, colours=None):
    """A ``mi.Mesh`` filled from numpy arrays, with the feather-id attribute every mesh carries
    (``fids``: feather id per face, -1 for none) and an optional ``face_color`` attribute."""
    mi = _mi()
    v = np.asarray(vertices, dtype=np.float32)
    f = np.asarray(faces, dtype=np.uint32)
    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = mi.load_dict(bsdf)
    if emitter is not None:
        props["emitter"] = mi.load_dict(emitter)
    mesh = mi.Mesh(name, len(v), len(f), props, has_vertex_normals=True)
    params = mi.traverse(mesh)
    _buffer(params, "vertex_positions", v)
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
    return mesh


def _area_light(light, index: int):
    """A square mesh of side ``size`` at ``position`` whose emitting front faces ``target``."""
    p = np.asarray(light.position, dtype=np.float64)
    n = np.asarray(light.target, dtype=np.float64) - p
    n /= np.linalg.norm(n)
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)  # (a, b, n) right-handed, so counter-clockwise a -> b faces +n
    h = 0.5 * float(light.size)
    corners = p + h * np.array([-a - b, a - b, a + b, -a + b])
    return build_mesh(f"area_light_{index}", corners, [[0, 1, 2], [0, 2, 3]], fids=[_LIGHT_FID, _LIGHT_FID],
                      bsdf={"type": "diffuse", "reflectance": _rgb((0, 0, 0))},
                      emitter={"type": "area", "radiance": _rgb(light.radiance)})


def _light(light, index: int):
    if light.kind == "constant":
        return {"type": "constant", "radiance": _rgb(light.radiance)}
    if light.kind == "envmap":
        return {"type": "envmap", "filename": str(light.filename), "scale": float(light.scale)}
    if light.kind == "directional":
        return {"type": "directional", "direction": [float(c) for c in light.direction],
                "irradiance": _rgb(light.irradiance)}
    return _area_light(light, index)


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
            origin=[float(c) for c in cam.origin], target=[float(c) for c in cam.target],
            up=[float(c) for c in cam.up]),
        "sampler": {"type": "independent", "sample_count": int(spp), "seed": int(scene.seed)},
        "film": {"type": "hdrfilm", "width": int(scene.width), "height": int(scene.height),
                 "pixel_format": "rgba", "rfilter": {"type": filter_type}},
    }


def to_mitsuba_dict(scene) -> dict:
    """The Mitsuba 3 scene for ``scene`` as a dict for ``mi.load_dict`` (meshes as ``mi.Mesh``
    objects, so the variant must be set first; ``auto`` is set if none is)."""
    validate_scene(scene)
    integrator = {"type": scene.integrator, "hide_emitters": True}
    if scene.integrator == "path":
        integrator["max_depth"] = int(scene.max_depth)
    d = {"type": "scene", "integrator": integrator, "sensor": _sensor(scene, scene.spp)}
    for i, light in enumerate(scene.lights):
        d[f"light_{i}"] = _light(light, i)
    for i, item in enumerate(scene.meshes):
        if len(item.faces) == 0:
            continue  # an empty region of the coat: nothing to draw, and Mitsuba rejects it
        colours = face_colours(item)
        d[f"mesh_{i}"] = build_mesh(item.name, item.vertices, item.faces,
                                    bsdf=_bsdf(item.material, colours is not None),
                                    fids=item.feather_id, colours=colours)
    return d


@functools.lru_cache(maxsize=None)
def _data_integrator_class(variant: str):
    """A SamplingIntegrator returning depth, normal and feather id of the first surface hit,
    looking through area-light shapes as ``hide_emitters`` does for colour (one class per
    variant, since the base class belongs to the active variant)."""
    mi = _mi()
    import drjit as dr

    jit = dr.is_jit_v(mi.Float)

    class DataIntegrator(mi.SamplingIntegrator):
        def __init__(self, origin, forward, far, lights: int):
            super().__init__(mi.Properties())
            self.origin = mi.ScalarPoint3f([float(c) for c in origin])
            self.forward = mi.ScalarVector3f([float(c) for c in forward])
            self.far = float(far)
            self.lights = lights

        def aov_names(self):
            return ["Z", "N.X", "N.Y", "N.Z", "fid"]

        @staticmethod
        def _fid(si, hit):
            if jit:
                return dr.select(hit, si.shape.eval_attribute_1(_FID, si, hit), 0.0)
            return si.shape.eval_attribute_1(_FID, si, True) if hit else 0.0  # a miss has no shape

        def sample(self, scene, sampler, ray, medium=None, active=True):
            origin = ray.o
            for _ in range(self.lights):  # step past light shapes in front of the surface
                si = scene.ray_intersect(mi.Ray3f(origin, ray.d), active)
                light = si.is_valid() & (self._fid(si, si.is_valid()) < -0.5)
                origin = dr.select(light, si.spawn_ray(ray.d).o, origin)
            si = scene.ray_intersect(mi.Ray3f(origin, ray.d), active)
            fid = self._fid(si, si.is_valid())
            hit = si.is_valid() & (fid > -0.5)
            z = dr.select(hit, dr.dot(si.p - self.origin, self.forward), self.far)
            n = dr.select(hit, si.sh_frame.n, 0.0)
            return mi.Spectrum(0.0), hit, [z, n.x, n.y, n.z, dr.select(hit, fid, 0.0)]

    return DataIntegrator


def _data_pass(mi, mscene, scene) -> dict[str, np.ndarray]:
    _, _, forward = camera_basis(scene.camera)
    lights = sum(light.kind == "area" for light in scene.lights)
    integrator = _data_integrator_class(mi.variant())(scene.camera.origin, forward, scene.camera.far, lights)
    sensor = mi.load_dict(_sensor(scene, 1))
    out = np.array(mi.render(mscene, sensor=sensor, integrator=integrator, spp=1, seed=int(scene.seed)))
    layers = {}
    if "depth" in scene.aovs:
        layers["depth"] = out[:, :, 4].astype(np.float32)
    if "normal" in scene.aovs:
        layers["normal"] = out[:, :, 5:8].astype(np.float32)
    if "feather_id" in scene.aovs:
        layers["feather_id"] = np.rint(out[:, :, 8]).astype(np.int32) - 1
    return layers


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
        mscene = mi.load_dict(to_mitsuba_dict(scene))
    except RuntimeError as exc:  # e.g. an envmap image Mitsuba cannot read
        raise FarmcoatError(f"scene: mitsuba: {_mitsuba_message(exc)}") from None
    rgba = np.array(mi.render(mscene, spp=int(scene.spp), seed=int(scene.seed)), dtype=np.float32)
    layers = {"rgba": rgba}
    if scene.aovs:
        layers.update(_data_pass(mi, mscene, scene))
    return layers
