"""OpenEXR output and input for rendered frames (OpenEXR 3.x Python API).

Layers map to channels named the way compositors (Nuke, Blender, Natron) expect:

=============  ===================  ==========================================
layer          shape                channels (pixel type)
=============  ===================  ==========================================
``rgba``       (H, W, 4)            ``R``, ``G``, ``B``, ``A`` (half or float)
``rgb``        (H, W, 3)            ``R``, ``G``, ``B`` (half or float)
``depth``      (H, W)               ``Z`` (always float: half loses depth)
``normal``     (H, W, 3)            ``N.X``, ``N.Y``, ``N.Z`` (half or float)
``feather_id`` (H, W)               ``feather_id`` (always float: ids stay exact
                                    integers up to 2**24)
=============  ===================  ==========================================

Files are single-part scanline images with ZIP compression, written atomically. ``metadata``
becomes string header attributes (e.g. job name, frame, renderer) readable with
:func:`read_exr_header`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR

from farmcoat.errors import FarmcoatError
from farmcoat.fileio import atomic_path

# layer -> (channel names, number of components or 0 for a 2-D array, always stored as float32)
LAYERS = {
    "rgba": (("R", "G", "B", "A"), 4, False),
    "rgb": (("R", "G", "B"), 3, False),
    "depth": (("Z",), 0, True),
    "normal": (("N.X", "N.Y", "N.Z"), 3, False),
    "feather_id": (("feather_id",), 0, True),
}

# Header attributes OpenEXR manages itself; metadata must not clobber them.
_RESERVED = {
    "channels", "compression", "dataWindow", "displayWindow", "lineOrder", "pixelAspectRatio",
    "screenWindowCenter", "screenWindowWidth", "type", "tiles", "name", "version", "chunkCount",
}

_TYPE_NAMES = {np.dtype(np.float16): "half", np.dtype(np.float32): "float", np.dtype(np.uint32): "uint"}


def _layer_channels(name: str, array, half: bool, path) -> dict[str, np.ndarray]:
    """Split one layer into its named 2-D channel arrays, validating its shape."""
    if name not in LAYERS:
        raise FarmcoatError(f"{path}: layers: unknown layer {name!r} (valid: {', '.join(LAYERS)})")
    names, comps, always_float = LAYERS[name]
    array = np.asarray(array)
    expected = 2 if comps == 0 else 3
    if array.ndim != expected or (comps and array.shape[2] != comps):
        want = "(H, W)" if comps == 0 else f"(H, W, {comps})"
        raise FarmcoatError(f"{path}: layers.{name}: shape {array.shape} is not {want}")
    dtype = np.float32 if (always_float or not half) else np.float16
    if comps == 0:
        return {names[0]: np.ascontiguousarray(array, dtype=dtype)}
    return {c: np.ascontiguousarray(array[:, :, i], dtype=dtype) for i, c in enumerate(names)}


def write_exr(path, layers: dict, half: bool = True, metadata: dict | None = None) -> None:
    """Write ``layers`` (see the module table) to ``path`` as one ZIP-compressed EXR, atomically.

    ``half`` stores colour and normal channels as 16-bit floats; depth and feather ids are always
    32-bit. ``metadata`` (str -> str) becomes string header attributes.
    """
    if not layers:
        raise FarmcoatError(f"{path}: layers: nothing to write")
    channels: dict[str, np.ndarray] = {}
    for name, array in layers.items():
        channels.update(_layer_channels(name, array, half, path))
    if len({a.shape for a in channels.values()}) != 1:
        shapes = {n: a.shape for n, a in channels.items()}
        raise FarmcoatError(f"{path}: layers: channel sizes differ {shapes}")
    if 0 in next(iter(channels.values())).shape:
        raise FarmcoatError(f"{path}: layers: image is empty")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for key, value in (metadata or {}).items():
        if key in _RESERVED:
            raise FarmcoatError(f"{path}: metadata.{key}: reserved EXR attribute name")
        header[str(key)] = str(value)
    with atomic_path(path) as tmp:
        OpenEXR.File(header, channels).write(str(tmp))


def _open(path, header_only: bool = False):
    """Open an EXR, turning a missing or corrupt file into a one-line FarmcoatError."""
    p = Path(path)
    if not p.is_file():
        raise FarmcoatError(f"{path}: file: no such EXR file")
    try:
        return OpenEXR.File(str(p), separate_channels=True, header_only=header_only)
    except Exception as exc:  # OpenEXR raises RuntimeError with a multi-line C++ message
        raise FarmcoatError(f"{path}: file: not a readable EXR ({str(exc).splitlines()[0]})") from None


def read_exr(path) -> dict[str, np.ndarray]:
    """Read every channel of an EXR as ``{channel name: (H, W) float32}``."""
    f = _open(path)
    return {name: np.asarray(ch.pixels, dtype=np.float32) for name, ch in f.channels().items()}


def read_exr_header(path) -> dict:
    """Return ``{"width", "height", "channels": {name: "half"|"float"|"uint"}, "compression",
    "attributes": {name: str}}`` where ``attributes`` holds the string header attributes
    (the ``metadata`` given to :func:`write_exr`)."""
    f = _open(path)  # pixel types are only known once the pixels are read
    header = f.header()
    (x0, y0), (x1, y1) = header["dataWindow"]
    return {
        "width": int(x1 - x0 + 1),
        "height": int(y1 - y0 + 1),
        "channels": {n: _TYPE_NAMES.get(c.pixels.dtype, str(c.pixels.dtype)) for n, c in f.channels().items()},
        "compression": header["compression"].name,
        "attributes": {k: v for k, v in header.items() if isinstance(v, str) and k not in _RESERVED},
    }
