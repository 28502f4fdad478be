"""POV-Ray 3.7 as a second renderer: :class:`~farmcoat.render.scene.Scene` -> ``.pov`` -> EXR.

Framing matches Mitsuba (see :mod:`farmcoat.render.visible`): POV-Ray is left-handed, so the camera
is given ``right -x*aspect``; with ``look_at`` POV-Ray then keeps that handedness and builds
``right = forward x sky`` in our right-handed world, so every point lands on the same pixel in both
renderers and geometry is passed through unchanged.

Radiometry is matched to Mitsuba where POV-Ray's model allows it (a diffuse surface gets the same
unshadowed radiance): a ``constant`` light becomes ``ambient_light`` (without Mitsuba's ambient
occlusion; the background stays transparent, like Mitsuba's hidden emitters); a ``directional``
light of irradiance ``E`` becomes a ``parallel`` light of colour ``E / pi``; an ``area`` light of
radiance ``L`` and side ``s`` becomes a 5 x 5 ``area_light`` of colour ``L / 2`` with ``fade_power 2``
and ``fade_distance s / sqrt(pi)`` (POV-Ray's ``2 / (1 + (d / fade_distance)^2)`` then equals
``L s^2 / (pi d^2)`` far away and never exceeds ``L`` close up) and a cosine-weighted one-sided
``spotlight`` emission; an ``envmap`` (EXR) becomes the ``ambient_light`` of its solid-angle mean
radiance (directionless). Highlights of ``principled`` and ``roughplastic`` are a Blinn-Phong fit of
a 4 % dielectric coat. Near/far clipping and AOVs have no POV-Ray counterpart.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import numpy as np

from farmcoat.errors import EnvironmentFailure, FarmcoatError
from farmcoat.geometry import vertex_normals
from farmcoat.render.colours import face_colours
from farmcoat.render.exr import read_exr
from farmcoat.render.validate import validate_scene

_AREA_SAMPLES = 5  # area_light grid per side; no jitter, so renders are deterministic


def find_povray(povray: str | None = None) -> str:
    """Return the povray executable: ``povray`` if given (a path or a name on PATH), else PATH's."""
    found = shutil.which(povray or "povray")
    if found is None:
        if povray:
            raise FarmcoatError(f"povray: executable: {povray!r} not found or not executable")
        raise FarmcoatError("povray not found on PATH: install Debian's povray (apt-get install povray)")
    return found


def _vectors(array, fmt: str = "<%.9g,%.9g,%.9g>") -> str:
    """Format an (N,3) array as POV-Ray's comma-separated vector list, in one C-level format call."""
    a = np.asarray(array, dtype=np.float64).reshape(-1, 3)
    return ",\n".join([fmt] * a.shape[0]) % tuple(a.ravel().tolist())


def _vec(v) -> str:
    return _vectors(np.asarray(v, dtype=np.float64).reshape(1, 3))


def _finish(material) -> str:
    """POV-Ray finish for a material: Lambert diffuse, plus a Blinn-Phong highlight for the coated kinds."""
    if material.kind == "diffuse":
        return "finish { ambient 1 diffuse 1 specular 0 phong 0 }"
    # Mitsuba's principled squares its roughness into the GGX alpha; roughplastic takes alpha directly.
    r = float(material.roughness)
    alpha = max(r * r if material.kind == "principled" else r, 0.02)
    # A GGX lobe of width alpha ~ Blinn exponent 2 / alpha^2 - 2; its peak with Fresnel 0.04 is
    # 0.04 / (4 alpha^2) times POV-Ray's (irradiance / pi) light colour.
    exponent = max(2.0 / alpha**2 - 2.0, 1.0)
    return (
        f"finish {{ ambient 1 diffuse 1 phong 0 specular {min(0.01 / alpha**2, 1.0):.6g} "
        f"roughness {min(max(1.0 / exponent, 5e-4), 1.0):.6g} }}"
    )


def _mesh(item, index: int) -> str:
    """One ``mesh2`` object (empty string for a mesh without faces)."""
    v = np.asarray(item.vertices, dtype=np.float64)
    f = np.asarray(item.faces, dtype=np.int64)
    if f.shape[0] == 0:
        return ""
    colours = face_colours(item)
    finish = f"F_mesh{index}"
    parts = [
        f"// {item.name}",
        f"#declare {finish} = {_finish(item.material)}",
        "mesh2 {",
        f"vertex_vectors {{ {v.shape[0]},\n{_vectors(v)} }}",
        f"normal_vectors {{ {v.shape[0]},\n{_vectors(vertex_normals(v, f))} }}",
    ]
    if colours is None:
        parts.append(f"face_indices {{ {f.shape[0]},\n{_vectors(f, '<%d,%d,%d>')} }}")
        parts.append(f"texture {{ pigment {{ rgb {_vec(item.material.colour)} }} finish {{ {finish} }} }}")
    else:
        # One texture per distinct colour: a coat has one colour per feather, not per face.
        unique, which = np.unique(colours, axis=0, return_inverse=True)
        textures = _vectors(unique, "texture { pigment { rgb <%.9g,%.9g,%.9g> } finish { " + finish + " } }")
        rows = np.column_stack([f, which.reshape(-1)])
        parts.append(f"texture_list {{ {unique.shape[0]},\n{textures} }}")
        parts.append(
            f"face_indices {{ {f.shape[0]},\n"
            + ",\n".join(["<%d,%d,%d>,%d"] * f.shape[0]) % tuple(rows.ravel().tolist())
            + " }"
        )
    parts.append("}")
    return "\n".join(parts)


def _bounds(scene) -> tuple[np.ndarray, float]:
    """Centre and radius of a sphere around all meshes and the camera (placement of far lights)."""
    pts = [np.asarray(m.vertices, dtype=np.float64).reshape(-1, 3) for m in scene.meshes]
    pts.append(np.asarray(scene.camera.origin, dtype=np.float64).reshape(1, 3))
    pts = np.concatenate(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (lo + hi) / 2.0, float(np.linalg.norm(hi - lo)) / 2.0 + 1.0


def _perpendicular(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to unit ``n`` and to each other."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = np.cross(n, helper)
    a /= np.linalg.norm(a)
    return a, np.cross(n, a)


def _envmap_mean(light, where: str) -> np.ndarray:
    """Solid-angle mean radiance of a latitude-longitude EXR environment, times its scale."""
    if Path(light.filename).suffix.lower() != ".exr":
        raise FarmcoatError(f"{where}.filename: povray reads only .exr envmaps, not {light.filename!r}")
    channels = read_exr(light.filename)
    if not all(c in channels for c in "RGB"):
        raise FarmcoatError(f"{where}.filename: {light.filename!r} has no R, G, B channels")
    rgb = np.stack([channels[c] for c in "RGB"], axis=-1).astype(np.float64)
    rows = rgb.shape[0]
    weight = np.sin((np.arange(rows) + 0.5) * math.pi / rows)  # each row's share of the sphere
    return float(light.scale) * np.einsum("i,ijc->c", weight, rgb) / (weight.sum() * rgb.shape[1])


def _lights(scene) -> tuple[np.ndarray, list[str]]:
    """(summed constant radiance, light_source statements)."""
    ambient = np.zeros(3)
    sources = []
    centre, radius = _bounds(scene)
    for i, light in enumerate(scene.lights):
        if light.kind == "constant":
            ambient += np.asarray(light.radiance, dtype=np.float64)
        elif light.kind == "directional":
            d = np.asarray(light.direction, dtype=np.float64)
            d /= np.linalg.norm(d)
            far = centre - d * 4.0 * radius  # a parallel light only lights what lies beyond it
            colour = np.asarray(light.irradiance, dtype=np.float64) / math.pi
            sources.append(f"light_source {{ {_vec(far)} rgb {_vec(colour)} parallel point_at {_vec(centre)} }}")
        elif light.kind == "area":
            p = np.asarray(light.position, dtype=np.float64)
            n = np.asarray(light.target, dtype=np.float64) - p
            a, b = _perpendicular(n / np.linalg.norm(n))
            colour = np.asarray(light.radiance, dtype=np.float64) / 2.0
            sources.append(
                f"light_source {{ {_vec(p)} rgb {_vec(colour)}\n"
                f"  spotlight point_at {_vec(light.target)} radius 90 falloff 90 tightness 1\n"
                f"  area_light {_vec(a * light.size)}, {_vec(b * light.size)}, {_AREA_SAMPLES}, {_AREA_SAMPLES}\n"
                f"  fade_distance {light.size / math.sqrt(math.pi):.9g} fade_power 2 }}"
            )
        else:  # envmap: validate_scene has rejected every other kind
            ambient += _envmap_mean(light, f"scene: lights[{i}]")
    return ambient, sources


def _camera(scene) -> str:
    cam = scene.camera
    aspect = scene.width / scene.height
    # right -x*aspect makes POV-Ray right-handed; `angle` (set after `right`) is the horizontal fov.
    return (
        f"camera {{ perspective location {_vec(cam.origin)}\n"
        f"  right <{-aspect:.17g},0,0> up <0,1,0> angle {float(cam.fov):.17g}\n"
        f"  sky {_vec(cam.up)} look_at {_vec(cam.target)} }}"
    )


def to_pov(scene) -> str:
    """A complete POV-Ray 3.7 scene for ``scene`` (linear colour, see the module docstring).

    The scene is validated first (:func:`~farmcoat.render.validate.validate_scene`).
    """
    validate_scene(scene)
    ambient, sources = _lights(scene)
    header = [
        "#version 3.7;",
        f"global_settings {{ assumed_gamma 1.0 max_trace_level {int(scene.max_depth)} "
        f"ambient_light rgb {_vec(ambient)} }}",
        _camera(scene),
    ]
    meshes = [_mesh(item, i) for i, item in enumerate(scene.meshes)]
    return "\n".join(header + sources + [m for m in meshes if m]) + "\n"


def _error_line(output: str) -> str:
    """The most specific error POV-Ray printed, its wrapped continuation lines joined."""
    lines = output.splitlines()
    for i in range(len(lines) - 1, -1, -1):
        if "Error" in lines[i]:
            text = [lines[i].strip()]
            for line in lines[i + 1 :]:
                if not line.startswith(" ") or line.startswith("  "):
                    break
                text.append(line.strip())
            return " ".join(text)
    rest = [line.strip() for line in lines if line.strip()]
    return rest[-1] if rest else "no output"


def _antialias(spp: int) -> list[str]:
    """Fixed-grid supersampling: ``round(sqrt(spp))``^2 unjittered rays in every pixel."""
    n = min(max(round(math.sqrt(spp)), 1), 9)
    return ["-A"] if n == 1 else ["+A0.0", "+AM1", f"+R{n}", "-J"]


def render(scene, povray: str | None = None, timeout: float = 600, threads: int | None = None) -> dict[str, np.ndarray]:
    """Render ``scene`` with POV-Ray: ``{"rgba": (H, W, 4) float32}`` (premultiplied alpha).

    Runs ``povray`` headless (``-D``) in a private temporary directory, with POV-Ray's own EXR
    output and alpha; ``spp`` becomes a fixed supersampling grid (see :func:`_antialias`), so the
    pixels do not depend on ``threads`` (None: all cores).

    A render that runs past ``timeout``, exits with an error, writes no image or cannot be started
    raises :class:`EnvironmentFailure` (the farm retries it); a scene farmcoat cannot express in
    POV-Ray is bad input (:class:`FarmcoatError`, raised before POV-Ray runs).
    """
    exe = find_povray(povray)
    text = to_pov(scene)
    if scene.aovs:
        warnings.warn(f"povray: aovs {list(scene.aovs)} are not rendered by povray; writing RGBA only", stacklevel=2)
    with tempfile.TemporaryDirectory(prefix="farmcoat-pov-") as tmp:
        Path(tmp, "scene.pov").write_text(text, encoding="utf-8")
        cmd = [
            exe,
            "+Iscene.pov",
            "+Oout.exr",
            "+FE",
            "+UA",
            f"+W{scene.width}",
            f"+H{scene.height}",
            "-D",
            "-P",
            "-V",
            *_antialias(scene.spp),
            *([f"+WT{int(threads)}"] if threads else []),
        ]
        try:
            proc = subprocess.run(
                cmd,
                cwd=tmp,
                capture_output=True,
                text=True,
                timeout=timeout,
                stdin=subprocess.DEVNULL,
                errors="replace",
            )
        except subprocess.TimeoutExpired:
            raise EnvironmentFailure(f"povray: timeout: render took longer than {timeout:g} s") from None
        except OSError as exc:
            raise EnvironmentFailure(f"povray: {exe}: cannot run ({exc.strerror or exc})") from None
        out = Path(tmp, "out.exr")
        if proc.returncode != 0 or not out.is_file():
            error = _error_line(proc.stderr + proc.stdout)
            raise EnvironmentFailure(f"povray: render failed (exit {proc.returncode}): {error}")
        try:
            channels = read_exr(out)
        except FarmcoatError as exc:  # POV-Ray wrote a broken image: the render failed, not the input
            raise EnvironmentFailure(f"povray: render failed: {exc}") from None
    return {"rgba": np.stack([channels[c] for c in "RGBA"], axis=-1).astype(np.float32)}
