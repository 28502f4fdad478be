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
``position``   (H, W, 3)            ``P.X``, ``P.Y``, ``P.Z`` (always float: world
                                    position of the first hit)
``motion``     (H, W, 2)            ``motion.X``, ``motion.Y`` (always float:
                                    pixels per frame, x right, y down)
=============  ===================  ==========================================

``names="nuke"`` (:data:`NAMINGS`) writes depth as ``depth.Z`` instead, so Nuke shows a
``depth`` layer next to ``N``, ``P`` and ``motion``; the other channels are the same.

Files are single-part scanline images with ZIP compression, written atomically. ``metadata``
becomes string header attributes (e.g. job name, frame, renderer) readable with
:func:`read_exr_header`.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import struct
import sys
import tempfile
import threading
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
    "position": (("P.X", "P.Y", "P.Z"), 3, True),
    "motion": (("motion.X", "motion.Y"), 2, True),
}

#: channel naming -> layer -> channel names replacing :data:`LAYERS`' (``openexr``: as LAYERS)
NAMINGS: dict[str, dict[str, tuple[str, ...]]] = {
    "openexr": {},
    "nuke": {"depth": ("depth.Z",)},
}

# Header attributes OpenEXR manages itself; metadata must not clobber them.
_RESERVED = {
    "channels",
    "compression",
    "dataWindow",
    "displayWindow",
    "lineOrder",
    "pixelAspectRatio",
    "screenWindowCenter",
    "screenWindowWidth",
    "type",
    "tiles",
    "name",
    "version",
    "chunkCount",
}

_TYPE_NAMES = {np.dtype(np.float16): "half", np.dtype(np.float32): "float", np.dtype(np.uint32): "uint"}


def _layer_channels(name: str, array, half: bool, path, naming: str = "openexr") -> dict[str, np.ndarray]:
    """Split one layer into its named 2-D channel arrays, validating its shape."""
    if name not in LAYERS:
        raise FarmcoatError(f"{path}: layers: unknown layer {name!r} (valid: {', '.join(LAYERS)})")
    names, comps, always_float = LAYERS[name]
    names = NAMINGS[naming].get(name, names)
    array = np.asarray(array)
    expected = 2 if comps == 0 else 3
    if array.ndim != expected or (comps and array.shape[2] != comps):
        want = "(H, W)" if comps == 0 else f"(H, W, {comps})"
        raise FarmcoatError(f"{path}: layers.{name}: shape {array.shape} is not {want}")
    dtype = np.float32 if (always_float or not half) else np.float16
    if comps == 0:
        return {names[0]: np.ascontiguousarray(array, dtype=dtype)}
    return {c: np.ascontiguousarray(array[:, :, i], dtype=dtype) for i, c in enumerate(names)}


def write_exr(
    path,
    layers: dict,
    half: bool = True,
    metadata: dict | None = None,
    extra: dict | None = None,
    names: str = "openexr",
) -> None:
    """Write ``layers`` (see the module table) to ``path`` as one ZIP-compressed EXR, atomically.

    ``half`` stores colour and normal channels as 16-bit floats; depth and feather ids are always
    32-bit. ``metadata`` (str -> str) becomes string header attributes. ``extra`` adds channels by
    their full names, (H, W) float32 each (e.g. :func:`farmcoat.render.cryptomatte.encode`'s).
    ``names``: the channel naming, ``openexr`` or ``nuke`` (:data:`NAMINGS`).
    """
    if names not in NAMINGS:
        raise FarmcoatError(f"{path}: names: unknown channel naming {names!r} (valid: {', '.join(NAMINGS)})")
    if not layers:
        raise FarmcoatError(f"{path}: layers: nothing to write")
    channels: dict[str, np.ndarray] = {}
    for name, array in layers.items():
        channels.update(_layer_channels(name, array, half, path, names))
    for name, array in (extra or {}).items():
        if name in channels:
            raise FarmcoatError(f"{path}: channels: {name} is given twice")
        channels[str(name)] = np.ascontiguousarray(array, dtype=np.float32)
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


#: The largest image :func:`read_exr` accepts (pixels of the data window): 16384 x 8192.
MAX_PIXELS = 1 << 27
#: The most memory the decoded channels (float32) of one file may take.
MAX_DECODED_BYTES = 1 << 31
#: The largest header (attributes) read before giving up.
MAX_HEADER_BYTES = 1 << 24

_MAGIC = 20000630
_TILED, _LONG_NAMES, _DEEP, _MULTIPART = 0x200, 0x400, 0x800, 0x1000
# compression code -> (name, scanlines per chunk)
_COMPRESSION = {
    0: ("NONE", 1),
    1: ("RLE", 1),
    2: ("ZIPS", 1),
    3: ("ZIP", 16),
    4: ("PIZ", 32),
    5: ("PXR24", 16),
    6: ("B44", 32),
    7: ("B44A", 32),
    8: ("DWAA", 32),
    9: ("DWAB", 256),
    10: ("HTJ2K256", 256),
    11: ("HTJ2K32", 32),
}
# Packed bytes can expand at most this much when decoded (deflate's bound is 1032:1; RLE's 64:1).
_MAX_RATIO = {0: 1, 1: 128, 2: 2048, 3: 2048}
_PIXEL_BYTES = {0: 4, 1: 2, 2: 4}  # uint, half, float
_QUIET = threading.Lock()


def _flush_c_stdio() -> None:
    """Flush C stdio buffers (OpenEXR's std::cout warnings go through them)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None).fflush(None)


def _bad(path, field: str, problem: str) -> FarmcoatError:
    return FarmcoatError(f"{path}: {field}: {problem}")


class _Reader:
    """Bounds-checked little-endian reads from the first bytes of a file."""

    def __init__(self, handle, path, size: int):
        self.handle, self.path, self.size = handle, path, size

    def read(self, at: int, n: int, what: str) -> bytes:
        if at < 0 or n < 0 or at + n > self.size:
            raise _bad(self.path, "file", f"truncated: {what} at byte {at} lies past the end ({self.size} bytes)")
        self.handle.seek(at)
        data = self.handle.read(n)
        if len(data) != n:
            raise _bad(self.path, "file", f"truncated: {what} at byte {at} lies past the end")
        return data


def _cstring(buf: bytes, at: int, limit: int, path, what: str) -> tuple[str, int]:
    end = buf.find(b"\0", at, at + limit + 1)
    if end < 0:
        raise _bad(path, "header", f"{what} is not a string of at most {limit} bytes (at byte {at})")
    return buf[at:end].decode("latin-1"), end + 1


def _scan_header(path, p: Path) -> dict:
    """Check an EXR's structure before OpenEXR decodes anything: the header, the data window
    against :data:`MAX_PIXELS` / :data:`MAX_DECODED_BYTES` and, for single-part scanline files,
    the chunk offset table and every chunk's leader against the file size (so a truncated or
    lying file is refused here, in one line, without a large allocation)."""
    size = p.stat().st_size
    with open(p, "rb") as handle:
        r = _Reader(handle, path, size)
        if size < 8:
            raise _bad(path, "file", f"not a readable EXR ({size} bytes, too short for the magic number)")
        magic, version = struct.unpack("<ii", r.read(0, 8, "magic number"))
        if magic != _MAGIC:
            raise _bad(path, "file", "not a readable EXR (wrong magic number)")
        flags = version & ~0xFF
        if version & 0xFF != 2:
            raise _bad(path, "file", f"not a readable EXR (format version {version & 0xFF} is not 2)")
        limit = 255 if flags & _LONG_NAMES else 31
        buf = r.read(8, min(size - 8, MAX_HEADER_BYTES), "header")
        attrs, at = {}, 0
        while True:
            if at >= len(buf):
                raise _bad(path, "header", "truncated or larger than 16 MiB (no end of the attribute list)")
            if buf[at] == 0:
                at += 1
                break
            name, at = _cstring(buf, at, limit, path, "an attribute name")
            kind, at = _cstring(buf, at, limit, path, f"the type of attribute {name!r}")
            if at + 4 > len(buf):
                raise _bad(path, f"header.{name}", "truncated")
            (length,) = struct.unpack_from("<i", buf, at)
            at += 4
            if length < 0 or at + length > len(buf):
                raise _bad(path, f"header.{name}", f"size {length} runs past the end of the file")
            attrs[name] = (kind, buf[at : at + length])
            at += length
        if flags & (_MULTIPART | _DEEP):
            kind = "multi-part" if flags & _MULTIPART else "deep"
            raise _bad(path, "file", f"a {kind} EXR; farmcoat reads single-part scanline or tiled images")
        for need in ("channels", "compression", "dataWindow"):
            if need not in attrs:
                raise _bad(path, f"header.{need}", "missing")
        kind, value = attrs["dataWindow"]
        if kind != "box2i" or len(value) != 16:
            raise _bad(path, "header.dataWindow", f"is a {kind} of {len(value)} bytes, not a box2i")
        x0, y0, x1, y1 = struct.unpack("<4i", value)
        width, height = x1 - x0 + 1, y1 - y0 + 1
        if width <= 0 or height <= 0:
            raise _bad(path, "header.dataWindow", f"({x0}, {y0})-({x1}, {y1}) is empty or inverted")
        channels = _channel_list(path, attrs["channels"])
        if width * height > MAX_PIXELS:
            raise _bad(
                path,
                "header.dataWindow",
                f"claims {width}x{height} = {width * height} pixels, over the limit of {MAX_PIXELS} pixels",
            )
        decoded = width * height * 4 * len(channels)
        if decoded > MAX_DECODED_BYTES:
            raise _bad(
                path,
                "header.channels",
                f"{len(channels)} channels of {width}x{height} need "
                f"{decoded / 2**30:.1f} GiB decoded, over the limit of {MAX_DECODED_BYTES / 2**30:.1f} GiB",
            )
        kind, value = attrs["compression"]
        if kind != "compression" or len(value) != 1 or value[0] not in _COMPRESSION:
            raise _bad(path, "header.compression", "unknown compression")
        compression = value[0]
        if flags & _TILED:
            return {"width": width, "height": height}  # tiles: OpenEXR checks them, under the caps above
        lines = _COMPRESSION[compression][1]
        chunks = -(-height // lines)
        table = 8 + at
        raw = r.read(table, 8 * chunks, f"the offset table of {chunks} chunks for {width}x{height}")
        offsets = np.frombuffer(raw, "<u8").astype(np.int64, copy=False) if chunks else np.zeros(0, np.int64)
        first_chunk = table + 8 * chunks
        bad = np.flatnonzero((offsets < first_chunk) | (offsets > size - 8))
        if len(bad):
            raise _bad(
                path,
                "file",
                f"truncated or corrupt: chunk {int(bad[0])} of {chunks} (offset "
                f"{int(offsets[bad[0]])}) lies outside the file's {size} bytes, for a {width}x{height} image",
            )
        packed = 0
        for i, offset in enumerate(offsets.tolist()):
            y, length = struct.unpack("<ii", r.read(offset, 8, f"chunk {i}"))
            if not y0 <= y <= y1 or length < 0 or offset + 8 + length > size:
                raise _bad(
                    path,
                    "file",
                    f"truncated or corrupt: chunk {i} of {chunks} (scanline {y}, {length} "
                    f"bytes at offset {offset}) does not fit the data window or the file's {size} bytes",
                )
            packed += length
        ratio = _MAX_RATIO.get(compression)
        raw_bytes = width * height * sum(_PIXEL_BYTES[c] for c in channels.values())
        if ratio and raw_bytes > ratio * max(packed, 1):
            raise _bad(
                path,
                "file",
                f"{width}x{height} with {len(channels)} channels cannot come from "
                f"{packed} bytes of {_COMPRESSION[compression][0]} data (lying header or truncated)",
            )
    return {"width": width, "height": height}


def _channel_list(path, attr) -> dict[str, int]:
    kind, value = attr
    if kind != "chlist":
        raise _bad(path, "header.channels", f"is a {kind}, not a chlist")
    out, at = {}, 0
    while True:
        if at >= len(value):
            raise _bad(path, "header.channels", "truncated channel list")
        if value[at] == 0:
            break
        name, at = _cstring(value, at, 255, path, "a channel name")
        if at + 16 > len(value):
            raise _bad(path, f"header.channels.{name}", "truncated")
        pixel_type, _, _, _, _, xs, ys = struct.unpack_from("<iBBBBii", value, at)
        at += 16
        if pixel_type not in _PIXEL_BYTES:
            raise _bad(path, f"header.channels.{name}", f"pixel type {pixel_type} is not uint, half or float")
        if xs != 1 or ys != 1:
            raise _bad(path, f"header.channels.{name}", f"subsampling {xs}x{ys} is not supported")
        out[name] = pixel_type
    if not out:
        raise _bad(path, "header.channels", "no channels")
    return out


@contextlib.contextmanager
def _quiet():
    """Capture what OpenEXR writes while it decodes (its binding prints warnings through Python's
    sys.stdout, its C++ core reports corrupt chunks on file descriptor 2) instead of letting it
    reach the terminal; yields a list that receives OpenEXR's lines. Anything else written
    meanwhile is passed on to stderr."""
    captured: list[str] = []
    with _QUIET:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        _flush_c_stdio()
        saved, texts = [], []
        py_out, py_err = io.StringIO(), io.StringIO()
        try:
            sink = tempfile.TemporaryFile()
        except OSError:
            sink = None
        try:
            if sink is not None:
                for fd in (1, 2):
                    try:
                        copy = os.dup(fd)
                    except OSError:
                        continue
                    saved.append((fd, copy))
                    os.dup2(sink.fileno(), fd)
            with contextlib.redirect_stdout(py_out), contextlib.redirect_stderr(py_err):
                yield captured
        finally:
            _flush_c_stdio()
            for fd, copy in saved:
                os.dup2(copy, fd)
                os.close(copy)
            if sink is not None:
                sink.seek(0)
                texts.append(sink.read().decode("utf-8", "replace"))
                sink.close()
            texts += [py_out.getvalue(), py_err.getvalue()]
            lines = [line for text in texts for line in text.splitlines()]
            theirs = [line for line in lines if "EXR_ERR" in line or line.startswith("Warning: Exception")]
            captured.extend(theirs)
            other = [line for line in lines if line not in theirs and line.strip()]
            if other:
                with contextlib.suppress(Exception):
                    sys.stderr.write("\n".join(other) + "\n")


def _reason(exc: BaseException, captured: list[str]) -> str:
    for line in captured:
        if "EXR_ERR" in line:
            return line.split(": ", 1)[-1].strip()
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _open(path, header_only: bool = False):
    """Open an EXR, turning a missing, truncated, lying or corrupt file into a one-line FarmcoatError.

    The structure is checked first (:func:`_scan_header`); then OpenEXR decodes it with its own
    console output captured, and (unless ``header_only``) every channel is read inside the try.
    Returns ``(file, channels)`` where channels is None for ``header_only``.
    """
    p = Path(path)
    if not p.is_file():
        raise FarmcoatError(f"{path}: file: no such EXR file")
    try:
        shape = _scan_header(path, p)
    except OSError as exc:
        raise _bad(path, "file", f"cannot read ({exc.strerror or exc})") from None
    with _quiet() as captured:
        try:
            f = OpenEXR.File(str(p), separate_channels=True, header_only=header_only)
            if header_only:
                return f, None
            channels = {name: np.asarray(ch.pixels, dtype=np.float32) for name, ch in f.channels().items()}
        except FarmcoatError:
            raise
        except Exception as exc:  # noqa: BLE001 (OpenEXR raises RuntimeError/ValueError with multi-line C++ messages)
            error = exc
        else:
            error = None
    if error is not None:
        raise _bad(path, "file", f"not a readable EXR ({_reason(error, captured)})") from None
    if captured:
        raise _bad(path, "file", f"not a readable EXR ({captured[0].split(': ', 1)[-1].strip()})")
    if not channels:
        raise _bad(path, "channels", "the file has no channels")
    if shape:
        want = (shape["height"], shape["width"])
        wrong = {n: a.shape for n, a in channels.items() if a.shape != want}
        if wrong:
            name, got = next(iter(wrong.items()))
            raise _bad(path, f"channels.{name}", f"decoded shape {got} is not the data window's {want}")
    return f, channels


def read_exr(path) -> dict[str, np.ndarray]:
    """Read every channel of an EXR as ``{channel name: (H, W) float32}``.

    A missing, truncated, corrupt or implausible file (a data window larger than the file could
    hold, or than :data:`MAX_PIXELS`) raises a one-line :class:`FarmcoatError` naming the file.
    """
    return _open(path)[1]


def read_exr_header(path) -> dict:
    """Return ``{"width", "height", "channels": {name: "half"|"float"|"uint"}, "compression",
    "attributes": {name: str}}`` where ``attributes`` holds the string header attributes
    (the ``metadata`` given to :func:`write_exr`)."""
    f, channels = _open(path)  # pixel types are only known once the pixels are read
    try:
        header = f.header()
        types = {n: _TYPE_NAMES.get(c.pixels.dtype, str(c.pixels.dtype)) for n, c in f.channels().items()}
    except Exception as exc:  # noqa: BLE001 - a header OpenEXR parsed but cannot describe
        raise _bad(path, "header", f"not readable ({_reason(exc, [])})") from None
    (x0, y0), (x1, y1) = header["dataWindow"]
    return {
        "width": int(x1 - x0 + 1),
        "height": int(y1 - y0 + 1),
        "channels": types,
        "compression": header["compression"].name,
        "attributes": {k: v for k, v in header.items() if isinstance(v, str) and k not in _RESERVED},
    }
