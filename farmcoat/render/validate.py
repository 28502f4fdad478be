"""Checks of a renderer-neutral :class:`~farmcoat.render.scene.Scene` before any renderer sees it.

Every renderer calls :func:`validate_scene` first, so a bad job fails with one line naming the
field instead of a renderer crash (Dr.Jit aborts, POV-Ray parse errors) deep in a farm worker.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from farmcoat.camera import finite_vector, validate_camera
from farmcoat.errors import FarmcoatError

AOVS = ("depth", "normal", "feather_id", "cryptomatte", "motion", "position")
INTEGRATORS = ("path", "direct")
LIGHTS = ("constant", "envmap", "directional", "area")
MATERIALS = ("principled", "diffuse", "roughplastic")
MAX_FEATHER_ID = 2**24 - 2  # ids (+1) are carried as float32, exact up to 2**24
#: Curve bases and the fewest control points a curve of each needs.
CURVE_BASES = {"bspline": 4, "linear": 2}


def _colour(value, where: str, upper: float | None = None) -> None:
    c = finite_vector(value, where)
    if (c < 0).any() or (upper is not None and (c > upper).any()):
        bound = f"in [0, {upper:g}]" if upper is not None else ">= 0"
        raise FarmcoatError(f"{where}: {tuple(c.tolist())} must be {bound}")


def _positive_int(value, where: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise FarmcoatError(f"{where}: {value!r} must be an integer >= 1")


def validate_light(light, where: str) -> None:
    if light.kind not in LIGHTS:
        raise FarmcoatError(f"{where}.kind: unknown light {light.kind!r} (valid: {', '.join(LIGHTS)})")
    if light.kind == "constant":
        _colour(light.radiance, f"{where}.radiance")
    elif light.kind == "envmap":
        if not light.filename or not Path(light.filename).is_file():
            raise FarmcoatError(f"{where}.filename: {light.filename!r} is not an image file")
        if not float(light.scale) >= 0:
            raise FarmcoatError(f"{where}.scale: {light.scale!r} must be >= 0")
    elif light.kind == "directional":
        _colour(light.irradiance, f"{where}.irradiance")
        if not np.linalg.norm(finite_vector(light.direction, f"{where}.direction")) > 0:
            raise FarmcoatError(f"{where}.direction: is the zero vector")
    else:
        _colour(light.radiance, f"{where}.radiance")
        p = finite_vector(light.position, f"{where}.position")
        if not np.linalg.norm(finite_vector(light.target, f"{where}.target") - p) > 0:
            raise FarmcoatError(f"{where}.target: equals the light position, so the light faces nowhere")
        if not float(light.size) > 0:
            raise FarmcoatError(f"{where}.size: {light.size!r} must be > 0")


def validate_material(material, where: str) -> None:
    if material.kind not in MATERIALS:
        raise FarmcoatError(f"{where}.kind: unknown material {material.kind!r} (valid: {', '.join(MATERIALS)})")
    _colour(material.colour, f"{where}.colour", upper=1.0)
    for name in ("roughness", "variation", "tip_length", "bar_width", "outline", "barb_gap"):
        value = getattr(material, name)
        if not 0 <= float(value) <= 1:
            raise FarmcoatError(f"{where}.{name}: {value!r} must be in [0, 1]")
    for name in ("tip_colour", "bar_colour"):
        if getattr(material, name) is not None:
            _colour(getattr(material, name), f"{where}.{name}", upper=1.0)
    for name, top in (("bars", 64), ("barbs", 512)):
        value = getattr(material, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= top:
            raise FarmcoatError(f"{where}.{name}: {value!r} must be an integer in 0..{top}")


def _feather_ids(feather_id, count: int, where: str) -> None:
    """``count`` integer feather ids in [-1, MAX_FEATHER_ID] (one per face or curve), or None."""
    if feather_id is None:
        return
    ids = np.asarray(feather_id)
    if ids.shape != (count,) or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
        raise FarmcoatError(f"{where}.feather_id: shape {ids.shape} of {ids.dtype} is not integer ({count},)")
    if ids.size and (ids.min() < -1 or ids.max() > MAX_FEATHER_ID):
        raise FarmcoatError(f"{where}.feather_id: ids must be in [-1, {MAX_FEATHER_ID}] (-1: no feather)")


def _motion(motion, shape: tuple, where: str) -> None:
    """Finite screen motion of ``shape`` (per vertex or control point, then x and y), or None."""
    if motion is None:
        return
    m = np.asarray(motion, dtype=np.float64)
    if m.shape != shape or not np.isfinite(m).all():
        raise FarmcoatError(f"{where}.motion: must be ({', '.join(str(n) for n in shape)}) finite values")


def validate_mesh(item, where: str) -> None:
    """Shapes, finiteness, face indices in range, per-face arrays of the right length."""
    v = np.asarray(item.vertices)
    f = np.asarray(item.faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise FarmcoatError(f"{where}.vertices: shape {v.shape} is not (N, 3)")
    if not np.isfinite(v).all():
        raise FarmcoatError(f"{where}.vertices: contains NaN or infinite values")
    if f.ndim != 2 or f.shape[1] != 3 or (f.size and not np.issubdtype(f.dtype, np.integer)):
        raise FarmcoatError(f"{where}.faces: shape {f.shape} of {f.dtype} is not integer (F, 3)")
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise FarmcoatError(f"{where}.faces: index out of range for {v.shape[0]} vertices")
    _feather_ids(item.feather_id, f.shape[0], where)
    if item.face_colours is not None:
        c = np.asarray(item.face_colours, dtype=np.float64)
        if c.shape != (f.shape[0], 3) or not np.isfinite(c).all() or (c < 0).any():
            raise FarmcoatError(f"{where}.face_colours: must be ({f.shape[0]}, 3) finite values >= 0")
    if item.base_colours is not None:
        c = np.asarray(item.base_colours, dtype=np.float64)
        if c.shape != (f.shape[0], 3) or not np.isfinite(c).all() or (c < 0).any():
            raise FarmcoatError(f"{where}.base_colours: must be ({f.shape[0]}, 3) finite values >= 0")
    if item.uv is not None:
        uv = np.asarray(item.uv, dtype=np.float64)
        if uv.shape != (v.shape[0], 2) or not np.isfinite(uv).all():
            raise FarmcoatError(f"{where}.uv: must be ({v.shape[0]}, 2) finite values")
    image = item.material.colour_map
    if image is not None:
        image = np.asarray(image, dtype=np.float64)
        if image.ndim != 3 or image.shape[2] != 3 or 0 in image.shape or not np.isfinite(image).all():
            raise FarmcoatError(f"{where}.material.colour_map: must be an (H, W, 3) image of finite values")
        if item.uv is None:
            raise FarmcoatError(f"{where}.uv: a material with a colour_map needs the mesh's uv")
    _motion(getattr(item, "motion", None), (v.shape[0], 2), where)
    validate_material(item.material, f"{where}.material")


def validate_curves(item, where: str) -> None:
    """Control points and radii of matching, finite shapes (enough points per curve for the basis),
    feather ids, colours and motion of the right lengths."""
    p = np.asarray(item.points)
    r = np.asarray(item.radii)
    if item.basis not in CURVE_BASES:
        raise FarmcoatError(f"{where}.basis: unknown {item.basis!r} (valid: {', '.join(CURVE_BASES)})")
    least = CURVE_BASES[item.basis]
    if p.ndim != 3 or p.shape[2] != 3 or p.shape[1] < least:
        raise FarmcoatError(f"{where}.points: shape {p.shape} is not (C, K, 3) with K >= {least} for {item.basis}")
    if r.shape != p.shape[:2]:
        raise FarmcoatError(f"{where}.radii: shape {r.shape} is not {p.shape[:2]}, one per control point")
    if not (np.isfinite(p).all() and np.isfinite(r).all()) or (r < 0).any():
        raise FarmcoatError(f"{where}: control points must be finite and radii finite and >= 0")
    _feather_ids(item.feather_id, p.shape[0], where)
    if item.colours is not None:
        c = np.asarray(item.colours, dtype=np.float64)
        rows = (p.shape[0], p.shape[0] * item.segments)
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] not in rows or not np.isfinite(c).all() or (c < 0).any():
            raise FarmcoatError(f"{where}.colours: must be ({rows[0]} or {rows[1]}, 3) finite values >= 0")
    _motion(getattr(item, "motion", None), (*p.shape[:2], 2), where)
    validate_material(item.material, f"{where}.material")


def validate_scene(scene, source: str = "scene") -> None:
    """Raise :class:`FarmcoatError` (one line, naming ``source`` and the field) for the first problem."""
    for name in ("width", "height", "spp"):
        _positive_int(getattr(scene, name), f"{source}: {name}")
    if isinstance(scene.seed, bool) or not isinstance(scene.seed, (int, np.integer)) or scene.seed < 0:
        raise FarmcoatError(f"{source}: seed: {scene.seed!r} must be an integer >= 0")
    _positive_int(scene.max_depth, f"{source}: max_depth")
    if scene.integrator not in INTEGRATORS:
        raise FarmcoatError(f"{source}: integrator: unknown {scene.integrator!r} (valid: {', '.join(INTEGRATORS)})")
    unknown = [a for a in scene.aovs if a not in AOVS]
    if unknown:
        raise FarmcoatError(f"{source}: aovs: unknown {', '.join(map(repr, unknown))} (valid: {', '.join(AOVS)})")
    validate_camera(scene.camera, source)
    for i, light in enumerate(scene.lights):
        validate_light(light, f"{source}: lights[{i}]")
    for i, item in enumerate(scene.meshes):
        validate_mesh(item, f"{source}: meshes[{i}] ({item.name})")
    for i, item in enumerate(scene.curves):
        validate_curves(item, f"{source}: curves[{i}] ({item.name})")
