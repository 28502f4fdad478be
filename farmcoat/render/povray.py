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
a 4 % dielectric coat. Near/far clipping has no POV-Ray counterpart. A body's colour map
becomes a colour per vertex (the map at the vertex's uv, interpolated across each triangle);
feathers are coloured per face as in Mitsuba.

AOVs (:data:`AOVS`) come from flat data passes as in Mitsuba, one ray through each pixel centre, no
lights, every surface emitting a pigment that encodes the data in a 16-bit PPM with file gamma 1
(exact integers, see :func:`data_pov`): ``feather_id``, ``depth`` (32 bits across two channels),
``position`` (the pixel's ray out to that depth) and ``cryptomatte`` (the ids pass on a finer
image). POV-Ray gives no ``normal`` or ``motion``: a render asking for them says so in one warning
line.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import numpy as np

from farmcoat.camera import camera_basis
from farmcoat.errors import EnvironmentFailure, FarmcoatError
from farmcoat.geometry import vertex_normals
from farmcoat.render.colours import face_colours
from farmcoat.render.exr import read_exr
from farmcoat.render.texture import sample_bilinear
from farmcoat.render.validate import validate_scene

_AREA_SAMPLES = 5  # area_light grid per side; no jitter, so renders are deterministic
#: The AOVs POV-Ray gives (from its data passes, :func:`data_pov`); it cannot give ``normal`` or ``motion``.
AOVS = ("depth", "feather_id", "position", "cryptomatte")
_LEVELS = 65535  # the largest value of a 16-bit image channel
# Data passes show each surface's pigment exactly: it emits it, and nothing else lights it.
_EMIT = "finish { ambient 0 diffuse 0 specular 0 phong 0 emission 1 }"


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
    mapped = item.material.colour_map is not None
    finish = f"F_mesh{index}"
    parts = [
        f"// {item.name}",
        f"#declare {finish} = {_finish(item.material)}",
        "mesh2 {",
        f"vertex_vectors {{ {v.shape[0]},\n{_vectors(v)} }}",
        f"normal_vectors {{ {v.shape[0]},\n{_vectors(vertex_normals(v, f))} }}",
    ]
    if colours is None and not mapped:
        parts.append(f"face_indices {{ {f.shape[0]},\n{_vectors(f, '<%d,%d,%d>')} }}")
        parts.append(f"texture {{ pigment {{ rgb {_vec(item.material.colour)} }} finish {{ {finish} }} }}")
    else:
        if mapped:
            # A colour per vertex, which POV-Ray interpolates across each triangle: the colour map
            # at the vertex's uv (detail finer than the mesh is lost).
            unique, which = np.unique(sample_bilinear(item.material.colour_map, item.uv), axis=0, return_inverse=True)
            which = which.reshape(-1)[f]
        else:
            # One texture per distinct colour: a coat has one colour per feather, not per face.
            unique, which = np.unique(colours, axis=0, return_inverse=True)
            which = which.reshape(-1, 1)
        textures = _vectors(unique, "texture { pigment { rgb <%.9g,%.9g,%.9g> } finish { " + finish + " } }")
        rows = np.column_stack([f, which])
        row = "<%d,%d,%d>" + ",%d" * which.shape[1]
        parts.append(f"texture_list {{ {unique.shape[0]},\n{textures} }}")
        parts.append(
            f"face_indices {{ {f.shape[0]},\n" + ",\n".join([row] * f.shape[0]) % tuple(rows.ravel().tolist()) + " }"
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
    if scene.curves:
        raise FarmcoatError(
            f"scene: curves: POV-Ray draws no curves ({scene.curves[0].name}); render them with mitsuba"
        )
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


def data_pov(scene, kind: str) -> str:
    """A POV-Ray scene whose pixels are data, not light, for a 16-bit PPM with antialiasing off (one
    ray through each pixel centre), file gamma 1 and no lights: every surface emits its pigment,
    whose blue is 1 (0: no surface). ``kind`` ``ids``: red and green hold the high and low 16 bits
    of the feather id + 1 of each face (0: a face without a feather); ``depth``: red + green / 65535
    is 65534 x the distance along the view axis / :func:`_depth_range`, each channel a function
    pigment of the hit point, so the depth has 32 bits (float32 precision once decoded)."""
    validate_scene(scene)
    if kind not in ("ids", "depth"):
        raise ValueError(f"data_pov: kind {kind!r} is not ids or depth")
    lines = ["#version 3.7;", "global_settings { assumed_gamma 1.0 }", _camera(scene)]
    if kind == "depth":
        _, _, forward = camera_basis(scene.camera)
        offset = float(forward @ np.asarray(scene.camera.origin, dtype=np.float64))
        scale = (_LEVELS - 1) / _depth_range(scene)
        fx, fy, fz = forward.tolist()
        channel = "[1 function {{ {} }} color_map {{ [0 rgb 0] [1 rgb {}] }}]"
        lines += [
            f"#declare F_u = function(x, y, z) {{ min(max((x * {fx:.17g} + y * {fy:.17g} + z * {fz:.17g} "
            f"- {offset:.17g}) * {scale:.17g}, 0), {_LEVELS - 1}) }};",
            # the mean of three pigments, each 3 x one channel
            "#declare T_data = texture { pigment { average pigment_map {",
            channel.format(f"floor(F_u(x, y, z)) / {_LEVELS}", "<3, 0, 0>"),
            channel.format("F_u(x, y, z) - floor(F_u(x, y, z))", "<0, 3, 0>"),
            "[1 rgb <0, 0, 3>] } } " + _EMIT + " }",
        ]
    for item in scene.meshes:
        faces = np.asarray(item.faces, dtype=np.int64).reshape(-1, 3)
        if len(faces) == 0:
            continue
        if kind == "depth":
            which, textures = np.zeros(len(faces), np.int64), "texture { T_data }"
        else:
            code = np.zeros(len(faces), np.int64) if item.feather_id is None else np.asarray(item.feather_id) + 1
            unique, which = np.unique(code.astype(np.int64), return_inverse=True)
            rgb = np.column_stack([unique >> 16, unique & 0xFFFF, np.full(len(unique), _LEVELS)]) / _LEVELS
            textures = _vectors(rgb, "texture { pigment { rgb <%.9g,%.9g,%.9g> } " + _EMIT + " }")
        lines.append(_face_textured(item.name, item.vertices, faces, textures, which.reshape(-1)))
    return "\n".join(lines) + "\n"


def _face_textured(name: str, vertices, faces: np.ndarray, textures: str, which: np.ndarray) -> str:
    """A ``mesh2`` whose face ``f`` wears texture ``which[f]`` of ``textures`` (texture statements
    separated by commas; ``which`` covers them all)."""
    v = np.asarray(vertices, dtype=np.float64)
    rows = np.column_stack([faces, which])
    return "\n".join(
        [
            f"// {name}",
            "mesh2 {",
            f"vertex_vectors {{ {v.shape[0]},\n{_vectors(v)} }}",
            f"texture_list {{ {int(which.max()) + 1},\n{textures} }}",
            f"face_indices {{ {faces.shape[0]},\n"
            + ",\n".join(["<%d,%d,%d>,%d"] * faces.shape[0]) % tuple(rows.ravel().tolist())
            + " }",
            "}",
        ]
    )


def _depth_range(scene) -> float:
    """The depth the depth pass spans: that of the farthest mesh vertex along the view axis (no
    surface lies farther), at most ``camera.far``, so its 32 bits cover only depths that occur."""
    _, _, forward = camera_basis(scene.camera)
    origin = np.asarray(scene.camera.origin, dtype=np.float64).reshape(1, 3)
    points = np.concatenate([np.asarray(m.vertices, dtype=np.float64).reshape(-1, 3) for m in scene.meshes] + [origin])
    deepest = float(((points - origin) @ forward).max())
    return min(max(deepest, float(scene.camera.near)), float(scene.camera.far))


_PPM_HEADER = re.compile(rb"P6(?:\s|#[^\n]*\n)+(\d+)(?:\s|#[^\n]*\n)+(\d+)(?:\s|#[^\n]*\n)+(\d+)\s")


def _read_ppm16(path: Path, width: int, height: int) -> np.ndarray:
    """(H, W, 3) uint16: the 16-bit binary PPM POV-Ray wrote (``+FP16``), or EnvironmentFailure."""
    data = path.read_bytes()
    m = _PPM_HEADER.match(data)
    if m is None or tuple(map(int, m.groups())) != (width, height, _LEVELS) or len(data) < m.end() + 6 * width * height:
        raise EnvironmentFailure(f"povray: render failed: {path.name} is not the {width}x{height} 16-bit PPM asked for")
    return np.frombuffer(data, ">u2", count=3 * width * height, offset=m.end()).reshape(height, width, 3)


def _decode_ids(image: np.ndarray) -> np.ndarray:
    """Feather ids (int64, -1: no feather or no surface) of an ``ids`` data pass."""
    code = (image[..., 0].astype(np.int64) << 16) | image[..., 1]
    return np.where(image[..., 2] > _LEVELS // 2, code - 1, -1)


def _decode_depth(image: np.ndarray, scene) -> tuple[np.ndarray, np.ndarray]:
    """(depth (float64, ``camera.far`` where nothing is hit), hit) of a ``depth`` data pass."""
    hit = image[..., 2] > _LEVELS // 2
    u = image[..., 0].astype(np.float64) + image[..., 1] / _LEVELS
    return np.where(hit, u * (_depth_range(scene) / (_LEVELS - 1)), float(scene.camera.far)), hit


def _positions(scene, depth: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 world position of each pixel's hit (0 where nothing is hit): the ray
    through the pixel centre (:func:`farmcoat.camera.project` inverted) out to its depth."""
    right, up, forward = camera_basis(scene.camera)
    w, h = scene.width, scene.height
    step = 2.0 * math.tan(math.radians(float(scene.camera.fov)) / 2.0) / w  # per unit depth; square pixels
    x = (np.arange(w) + 0.5 - w / 2.0) * step
    y = (h / 2.0 - np.arange(h) - 0.5) * step
    rays = forward + x[None, :, None] * right + y[:, None, None] * up
    points = np.asarray(scene.camera.origin, dtype=np.float64) + depth[..., None] * rays
    return np.where(hit[..., None], points, 0.0).astype(np.float32)


def _data_layers(scene, data) -> dict[str, np.ndarray]:
    """The AOVs of ``scene.aovs`` that POV-Ray gives, from the data passes ``data(kind, k)`` renders
    (:func:`data_pov`, ``k`` x ``k`` pixels for each pixel): the cryptomatte samples are the ids
    pass on a ``crypto_samples`` times finer image, as Mitsuba's."""
    want, layers = set(scene.aovs), {}
    if want & {"depth", "position"}:
        depth, hit = _decode_depth(data("depth"), scene)
        if "depth" in want:
            layers["depth"] = depth.astype(np.float32)
        if "position" in want:
            layers["position"] = _positions(scene, depth, hit)
    if "feather_id" in want:
        layers["feather_id"] = _decode_ids(data("ids")).astype(np.int32)
    if "cryptomatte" in want:
        k, w, h = int(scene.crypto_samples), scene.width, scene.height
        ids = _decode_ids(data("ids", k))
        layers["cryptomatte"] = ids.reshape(h, k, w, k).transpose(0, 2, 1, 3).reshape(h, w, k * k)
    return layers


def _run(exe: str, tmp: str, stem: str, text: str, output: str, options: list[str], timeout: float) -> Path:
    """Run POV-Ray headless on the scene ``text`` (written to ``stem.pov`` in ``tmp``) with ``options``
    (format, size, antialiasing, threads); returns the path of the image ``output`` it wrote."""
    Path(tmp, f"{stem}.pov").write_text(text, encoding="utf-8")
    cmd = [exe, f"+I{stem}.pov", f"+O{output}", *options, "-D", "-P", "-V"]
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
    out = Path(tmp, output)
    if proc.returncode != 0 or not out.is_file():
        error = _error_line(proc.stderr + proc.stdout)
        raise EnvironmentFailure(f"povray: render failed (exit {proc.returncode}): {error}")
    return out


def render(scene, povray: str | None = None, timeout: float = 600, threads: int | None = None) -> dict[str, np.ndarray]:
    """Render ``scene`` with POV-Ray: ``{"rgba": (H, W, 4) float32}`` (premultiplied alpha), plus
    each AOV of ``scene.aovs`` that POV-Ray gives (:data:`AOVS`, from the data passes of
    :func:`data_pov`, typed as Mitsuba's: ``depth`` and ``position`` float32, ``feather_id``
    int32, ``cryptomatte`` the per-sample feather ids); one warning line names those it cannot give.

    Runs ``povray`` headless (``-D``) in a private temporary directory, with POV-Ray's own EXR
    output and alpha; ``spp`` becomes a fixed supersampling grid (see :func:`_antialias`), so the
    pixels do not depend on ``threads`` (None: all cores).

    A render that runs past ``timeout``, exits with an error, writes no image or cannot be started
    raises :class:`EnvironmentFailure` (the farm retries it); a scene farmcoat cannot express in
    POV-Ray is bad input (:class:`FarmcoatError`, raised before POV-Ray runs).
    """
    exe = find_povray(povray)
    text = to_pov(scene)
    missing = [a for a in scene.aovs if a not in AOVS]
    if missing:
        warnings.warn(
            f"povray: aovs {', '.join(missing)} are not rendered by povray (it gives {', '.join(AOVS)}); "
            "writing the others",
            stacklevel=2,
        )
    more = [f"+WT{int(threads)}"] if threads else []
    with tempfile.TemporaryDirectory(prefix="farmcoat-pov-") as tmp:
        size = [f"+W{scene.width}", f"+H{scene.height}"]
        out = _run(exe, tmp, "scene", text, "out.exr", ["+FE", "+UA", *size, *_antialias(scene.spp), *more], timeout)
        try:
            channels = read_exr(out)
        except FarmcoatError as exc:  # POV-Ray wrote a broken image: the render failed, not the input
            raise EnvironmentFailure(f"povray: render failed: {exc}") from None
        layers = {"rgba": np.stack([channels[c] for c in "RGBA"], axis=-1).astype(np.float32)}
        texts: dict[str, str] = {}

        def data(kind: str, k: int = 1) -> np.ndarray:
            w, h = scene.width * k, scene.height * k
            if kind not in texts:
                texts[kind] = data_pov(scene, kind)
            options = ["+FP16", "File_Gamma=1.0", "-A", f"+W{w}", f"+H{h}", *more]
            return _read_ppm16(_run(exe, tmp, kind, texts[kind], f"{kind}.ppm", options, timeout), w, h)

        layers.update(_data_layers(scene, data))
    return layers
