"""OpenEXR output and input for rendered frames (OpenEXR 3.x Python API).

Layers map to channels named the way compositors (Nuke, Blender, Natron) expect:

=============  ===================  ==========================================
layer          shape                channels (pixel type)
=============  ===================  ==========================================
``rgba``       (H, W, 4)            ``R``, ``G``, ``B``, ``A`` (half or float)
``rgb``        (H, W, 3)            ``R``, ``G``, ``B`` (half or float)
``depth``      (H, W)               ``Z`` (always float: half loses depth)
``normal``     (H, W, 3)            ``N.X``, ``N.Y``, ``N.Z`` (half or float)
``feather_id`` (H, W)               ``id.feather`` (always float: ids stay exact
                                    integers up to 2**24; layer ``id``, so Nuke
                                    does not file it under ``other``)
``position``   (H, W, 3)            ``P.X``, ``P.Y``, ``P.Z`` (always float: world
                                    position of the first hit)
``motion``     (H, W, 2)            ``motion.X``, ``motion.Y`` (always float:
                                    pixels per frame, x right, y down)
=============  ===================  ==========================================

``names="nuke"`` (:data:`NAMINGS`) writes depth as ``depth.Z`` instead, so Nuke shows a
``depth`` layer next to ``N``, ``P`` and ``motion``; the other channels are the same.

Files are scanline images written atomically: one part by default, or (``parts="multipart"``,
:data:`PARTS`) one part per layer, in the table's order, named ``rgba``, ``depth``, ``N``, ``P``,
``motion``, ``id``, then one part per Cryptomatte layer named as the layer (``CryptoFeather``
holding ``CryptoFeather00.R`` ...) and one per other extra channel layer. Channels keep their
single-part names in every part (as OpenEXR's ``SplitChannels`` does), so :func:`read_exr` returns
the same ``{channel: array}`` for both kinds of file and a multi-part frame compares with a
single-part golden. ``metadata`` becomes string header attributes (e.g. job name, frame, renderer)
readable with :func:`read_exr_header`; in a multi-part file every part carries it, except a
Cryptomatte layer's ``cryptomatte/<key>/`` attributes, which go in the first part (where Nuke reads
a file's metadata) and in that layer's own part.

What a compositor would otherwise set by hand (OpenEXR's standard attributes):

* compression (:data:`COMPRESSIONS`): the beauty's is chosen (``zip`` by default; ``dwaa`` and
  ``dwab`` are lossy); every data part (depth, normals, position, motion, ids, Cryptomatte) is
  ZIP, since a lossy codec would corrupt ids and hashes. A single-part file has one compression for
  all its channels, so a lossy one is refused there unless the file holds the beauty alone.
* colour (:data:`COLORSPACES`): the renders are linear Rec.709 (sRGB primaries, D65 white), written
  as such (``lin_rec709_scene``) or converted to ACEScg (``acescg``: the beauty's RGB times
  :func:`rgb_matrix` Rec.709 -> AP1, Bradford-adapted to the ACES white). The part holding the
  beauty gets ``chromaticities`` and the Color Interop Forum's ``colorInteropID``
  (``lin_rec709_scene`` or ``lin_ap1_scene``, also as ``oiio:ColorSpace`` for OpenImageIO); a
  multi-part file's data parts get ``colorInteropID`` ``data`` and no chromaticities.
* time (every part): ``framesPerSecond`` (a rational, :func:`frame_rate`) and ``timeCode`` (the
  frame's SMPTE time code, :func:`timecode`).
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
from fractions import Fraction
from pathlib import Path

import numpy as np
import OpenEXR

from farmcoat.errors import FarmcoatError
from farmcoat.fileio import atomic_path

# layer -> (channel names, number of components or 0 for a 2-D array, always stored as float32,
# its part in a multi-part file); the parts of a multi-part file follow this order
LAYERS = {
    "rgba": (("R", "G", "B", "A"), 4, False, "rgba"),
    "rgb": (("R", "G", "B"), 3, False, "rgba"),
    "depth": (("Z",), 0, True, "depth"),
    "normal": (("N.X", "N.Y", "N.Z"), 3, False, "N"),
    "position": (("P.X", "P.Y", "P.Z"), 3, True, "P"),
    "motion": (("motion.X", "motion.Y"), 2, True, "motion"),
    "feather_id": (("id.feather",), 0, True, "id"),
}

#: how a file is laid out: ``single`` (one part, every channel) or ``multipart`` (one part per layer)
PARTS = ("single", "multipart")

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
    # written from write_exr's settings
    "chromaticities",
    "colorInteropID",
    "oiio:ColorSpace",
    "framesPerSecond",
    "timeCode",
}

#: ``compression`` -> OpenEXR's compression of the beauty (data parts are always ZIP)
COMPRESSIONS = {
    "zip": OpenEXR.ZIP_COMPRESSION,
    "zips": OpenEXR.ZIPS_COMPRESSION,
    "piz": OpenEXR.PIZ_COMPRESSION,
    "dwaa": OpenEXR.DWAA_COMPRESSION,
    "dwab": OpenEXR.DWAB_COMPRESSION,
    "none": OpenEXR.NO_COMPRESSION,
    "rle": OpenEXR.RLE_COMPRESSION,
}
#: the lossy :data:`COMPRESSIONS` (DWA's DCT rounds every channel named R, G, B, Y, RY or BY)
LOSSY = ("dwaa", "dwab")

#: CIE xy of the red, green and blue primaries and the white point: ITU-R BT.709 with D65, the
#: space of every render (Mitsuba's RGB variants and POV-Ray take and give linear sRGB primaries)
REC709 = ((0.64, 0.33), (0.30, 0.60), (0.15, 0.06), (0.3127, 0.3290))
#: ACES AP1 primaries with the ACES white (ACEScg, Academy S-2014-004)
AP1 = ((0.713, 0.293), (0.165, 0.830), (0.128, 0.044), (0.32168, 0.33767))
#: ``colorspace`` -> (its Color Interop ID: OpenEXR's ``colorInteropID``, OCIO's alias), its primaries)
COLORSPACES = {"lin_rec709_scene": ("lin_rec709_scene", REC709), "acescg": ("lin_ap1_scene", AP1)}
_DATA = "data"  # the Color Interop ID of non-colour channels

# CIE XYZ -> cone responses (Bradford), the chromatic adaptation of OCIO's ACES configs
_BRADFORD = np.array([[0.8951, 0.2664, -0.1614], [-0.7502, 1.7135, 0.0367], [0.0389, -0.0685, 1.0296]])

_TYPE_NAMES = {np.dtype(np.float16): "half", np.dtype(np.float32): "float", np.dtype(np.uint32): "uint"}


def _xyz(xy) -> np.ndarray:
    """CIE XYZ with Y = 1 of a chromaticity (x, y)."""
    x, y = xy
    return np.array([x / y, 1.0, (1.0 - x - y) / y])


def _rgb_to_xyz(space) -> np.ndarray:
    """3x3 linear RGB -> XYZ of a space given as :data:`REC709` (its white at Y = 1)."""
    *primaries, white = space
    columns = np.column_stack([_xyz(p) for p in primaries])
    return columns * np.linalg.solve(columns, _xyz(white))


def rgb_matrix(source, target) -> np.ndarray:
    """3x3 matrix taking linear RGB in ``source`` to ``target`` (spaces as :data:`REC709`, e.g.
    :data:`AP1`), the white adapted with Bradford: ``rgb_target = M @ rgb_source``."""
    cones = _BRADFORD @ _xyz(source[3]), _BRADFORD @ _xyz(target[3])
    adapt = np.linalg.solve(_BRADFORD, np.diag(cones[1] / cones[0]) @ _BRADFORD)
    return np.linalg.solve(_rgb_to_xyz(target), adapt @ _rgb_to_xyz(source))


def _chromaticities(space) -> tuple[float, ...]:
    """A space's primaries and white as OpenEXR's ``chromaticities`` (red x, red y, ... white y)."""
    return tuple(float(c) for xy in space for c in xy)


def frame_rate(fps: float) -> Fraction | None:
    """``framesPerSecond`` of a frame rate: an NTSC rate (within 0.005 of n * 1000/1001, as 23.976,
    29.97 or 59.94 are written) as ``n*1000/1001``, any other as the nearest fraction with a
    denominator up to 1001 (24 -> 24/1, 12.5 -> 25/2); None where that is 0 or does not fit
    OpenEXR's 32-bit rational."""
    nominal = round(fps * 1.001)
    ntsc = Fraction(nominal * 1000, 1001)
    if nominal >= 1 and fps != round(fps) and abs(fps - ntsc) < 0.005:
        return ntsc
    rate = Fraction(fps).limit_denominator(1001)
    return rate if 0 < rate.numerator < 2**31 else None


def timecode(frame: int, rate: Fraction) -> OpenEXR.TimeCode | None:
    """The SMPTE time code (non-drop-frame) of ``frame``, counted from 00:00:00:00 at frame 0 and
    wrapping at 24 hours (so a frame before 0 is the day before's), at the rate's whole frames a
    second: the rate itself when whole, 24 or 30 for 23.976 or 29.97 (as SMPTE counts them). None
    for other fractional rates and rates over 30 (a time code's frame field holds 0-29)."""
    if rate.denominator == 1001 and rate.numerator % 1000 == 0:
        per_second = rate.numerator // 1000
    elif rate.denominator == 1:
        per_second = rate.numerator
    else:
        return None
    if not 1 <= per_second <= 30:
        return None
    seconds, frames = divmod(int(frame) % (per_second * 86400), per_second)
    code = OpenEXR.TimeCode()
    code.hours, code.minutes, code.seconds, code.frame = seconds // 3600, seconds // 60 % 60, seconds % 60, frames
    return code


def _layer_channels(name: str, array, half: bool, path, naming: str = "openexr") -> dict[str, np.ndarray]:
    """Split one layer into its named 2-D channel arrays, validating its shape."""
    if name not in LAYERS:
        raise FarmcoatError(f"{path}: layers: unknown layer {name!r} (valid: {', '.join(LAYERS)})")
    names, comps, always_float, _ = LAYERS[name]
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
    parts: str = "single",
    compression: str = "zip",
    colorspace: str = "lin_rec709_scene",
    fps: float | None = None,
    frame: int | None = None,
) -> None:
    """Write ``layers`` (see the module table) to ``path`` as one EXR, atomically.

    ``half`` stores colour and normal channels as 16-bit floats; depth and feather ids are always
    32-bit. ``metadata`` (str -> str) becomes string header attributes. ``extra`` adds channels by
    their full names, (H, W) float32 each (e.g. :func:`farmcoat.render.cryptomatte.encode`'s).
    ``names``: the channel naming, ``openexr`` or ``nuke`` (:data:`NAMINGS`). ``parts``: ``single``
    or ``multipart`` (:data:`PARTS`; the module docstring says what goes in which part).
    ``compression``: the beauty's (:data:`COMPRESSIONS`; data parts are ZIP). ``colorspace``: the
    beauty's (:data:`COLORSPACES`; the layers given are linear Rec.709). ``fps``: the frame rate
    (``framesPerSecond``) and, with ``frame``, the frame's ``timeCode``.
    """
    for field, what, value, valid in (
        ("names", "channel naming", names, NAMINGS),
        ("parts", "EXR layout", parts, PARTS),
        ("compression", "compression", compression, COMPRESSIONS),
        ("colorspace", "colour space", colorspace, COLORSPACES),
    ):
        if value not in valid:
            raise FarmcoatError(f"{path}: {field}: unknown {what} {value!r} (valid: {', '.join(valid)})")
    if not layers:
        raise FarmcoatError(f"{path}: layers: nothing to write")
    attributes: dict[str, str] = {}
    for key, value in (metadata or {}).items():
        if key in _RESERVED:
            raise FarmcoatError(f"{path}: metadata.{key}: reserved EXR attribute name")
        attributes[str(key)] = str(value)
    interop, space = COLORSPACES[colorspace]
    channels: dict[str, np.ndarray] = {}
    part_of: dict[str, str] = {}  # channel -> its part in a multi-part file
    for name, array in layers.items():
        if name in ("rgba", "rgb") and space != REC709:
            array = _converted(array, rgb_matrix(REC709, space))
        for channel, values in _layer_channels(name, array, half, path, names).items():
            if channel in channels:
                raise FarmcoatError(f"{path}: channels: {channel} is given twice")
            channels[channel], part_of[channel] = values, LAYERS[name][3]
    crypto = _cryptomatte_layers(attributes)
    for name, array in (extra or {}).items():
        if name in channels:
            raise FarmcoatError(f"{path}: channels: {name} is given twice")
        channels[str(name)] = np.ascontiguousarray(array, dtype=np.float32)
        part_of[str(name)] = _extra_part(str(name), crypto)
    if len({a.shape for a in channels.values()}) != 1:
        shapes = {n: a.shape for n, a in channels.items()}
        raise FarmcoatError(f"{path}: layers: channel sizes differ {shapes}")
    if 0 in next(iter(channels.values())).shape:
        raise FarmcoatError(f"{path}: layers: image is empty")
    data = [c for c, part in part_of.items() if part != "rgba"]
    if parts == "single" and compression in LOSSY and data:
        raise FarmcoatError(
            f"{path}: compression: {compression} is lossy and would round the data channels "
            f"({', '.join(data[:3])}{', ...' if len(data) > 3 else ''}) of a single-part EXR: "
            "write it multipart (data parts stay ZIP) or choose a lossless compression"
        )
    rate = None if fps is None else frame_rate(fps)
    timing: dict = {} if rate is None else {"framesPerSecond": rate}
    code = None if rate is None or frame is None else timecode(frame, rate)
    if code is not None:
        timing["timeCode"] = code
    colour = {"chromaticities": _chromaticities(space), "colorInteropID": interop, "oiio:ColorSpace": interop}
    not_colour = {"colorInteropID": _DATA, "oiio:ColorSpace": _DATA}

    def header(beauty: bool) -> dict:
        """What OpenEXR manages of a part holding the beauty or only data."""
        codec = COMPRESSIONS[compression] if beauty else OpenEXR.ZIP_COMPRESSION
        return {"compression": codec, "type": OpenEXR.scanlineimage, **timing, **(colour if beauty else not_colour)}

    with atomic_path(path) as tmp:
        if parts == "single":
            beauty = "rgba" in part_of.values()
            OpenEXR.File({**header(beauty), **attributes}, channels).write(str(tmp))
            return
        # Layer parts in the table's order, then the extra parts in the order they came.
        rank = {part: i for i, (*_, part) in enumerate(LAYERS.values())}
        order = sorted(dict.fromkeys(part_of.values()), key=lambda part: rank.get(part, len(rank)))
        common = {k: v for k, v in attributes.items() if not k.startswith(tuple(crypto.values()))}
        files = []
        for i, part in enumerate(order):
            own = {k: v for k, v in attributes.items() if part in crypto and k.startswith(crypto[part])}
            part_header = {**header(part == "rgba"), **(attributes if i == 0 else {**common, **own})}
            files.append(OpenEXR.Part(part_header, {c: a for c, a in channels.items() if part_of[c] == part}, part))
        OpenEXR.File(files).write(str(tmp))


def _converted(array, matrix: np.ndarray):
    """A colour layer (H, W, 3|4) with its RGB times ``matrix`` (alpha as it is: the colour is
    premultiplied, and a linear map commutes with that); anything else as it came, for
    :func:`_layer_channels` to refuse."""
    array = np.asarray(array)
    if array.ndim != 3 or array.shape[2] not in (3, 4):
        return array
    out = np.array(array, dtype=np.float32)
    out[..., :3] = np.asarray(array[..., :3], dtype=np.float64) @ matrix.T
    return out


def _cryptomatte_layers(attributes: dict[str, str]) -> dict[str, str]:
    """``{Cryptomatte layer name: the prefix of its attributes}`` (``cryptomatte/<key>/``) named in a header."""
    return {
        value: key[: -len("name")]
        for key, value in attributes.items()
        if key.startswith("cryptomatte/") and key.endswith("/name") and key.count("/") == 2
    }


def _extra_part(channel: str, crypto: dict[str, str]) -> str:
    """The part of an extra channel: its Cryptomatte layer (``CryptoFeather02.R`` -> ``CryptoFeather``)
    where the header names one, else its layer (the name before the last dot), else itself."""
    layer = channel.rsplit(".", 1)[0]
    if layer[:-2] in crypto and layer[-2:].isdigit():
        return layer[:-2]
    return layer


#: The largest image :func:`read_exr` accepts (pixels of the data window): 16384 x 8192.
MAX_PIXELS = 1 << 27
#: The most memory the decoded channels (float32) of one file may take.
MAX_DECODED_BYTES = 1 << 31
#: The largest header (attributes) read before giving up.
MAX_HEADER_BYTES = 1 << 24
#: The most parts of a multi-part file :func:`read_exr` accepts.
MAX_PARTS = 256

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
    """Check an EXR's structure before OpenEXR decodes anything: the header of every part, the
    data windows against :data:`MAX_PIXELS` / :data:`MAX_DECODED_BYTES` (the parts of a multi-part
    file must share one window) and, for scanline parts, the chunk offset tables and every chunk's
    leader against the file size (so a truncated or lying file is refused here, in one line,
    without a large allocation)."""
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
        multipart = bool(flags & _MULTIPART)
        if flags & _DEEP and not multipart:
            raise _bad(path, "file", "a deep EXR; farmcoat reads scanline or tiled images")
        limit = 255 if flags & _LONG_NAMES else 31
        buf = r.read(8, min(size - 8, MAX_HEADER_BYTES), "header")
        headers, at = [], 0
        while True:  # one header, or (multi-part) headers up to an empty one
            attrs, at = _attributes(buf, at, limit, path, f"parts[{len(headers)}].header" if multipart else "header")
            headers.append(attrs)
            if not multipart:
                break
            if at >= len(buf):
                raise _bad(path, "header", "truncated or larger than 16 MiB (no end of the part list)")
            if buf[at] == 0:
                at += 1
                break
            if len(headers) >= MAX_PARTS:
                raise _bad(path, "header", f"more than {MAX_PARTS} parts")
        parts = [
            _part(path, attrs, f"parts[{i}]." if multipart else "", multipart, flags) for i, attrs in enumerate(headers)
        ]
        width, height, window = parts[0]["width"], parts[0]["height"], parts[0]["window"]
        for i, part in enumerate(parts[1:], 1):
            if part["window"] != window:
                raise _bad(path, f"parts[{i}].header.dataWindow", f"{part['window']} differs from part 0's {window}")
        count = sum(len(part["channels"]) for part in parts)
        decoded = width * height * 4 * count
        if decoded > MAX_DECODED_BYTES:
            raise _bad(
                path,
                "header.channels",
                f"{count} channels of {width}x{height} need "
                f"{decoded / 2**30:.1f} GiB decoded, over the limit of {MAX_DECODED_BYTES / 2**30:.1f} GiB",
            )
        table = 8 + at
        first_chunk = table + 8 * sum(part["chunks"] for part in parts)
        for i, part in enumerate(parts):
            what = (
                f"the offset table of part {i} ({part['chunks']} chunks)"
                if multipart
                else (f"the offset table of {part['chunks']} chunks for {width}x{height}")
            )
            raw = r.read(table, 8 * part["chunks"], what)
            table += 8 * part["chunks"]
            if not part["tiled"]:  # tiles: OpenEXR checks them, under the caps above
                offsets = np.frombuffer(raw, "<u8").astype(np.int64, copy=False)
                _check_chunks(r, path, part, i if multipart else None, offsets, first_chunk)
    return {"width": width, "height": height}


def _attributes(buf: bytes, at: int, limit: int, path, where: str) -> tuple[dict, int]:
    """The attributes of one header starting at byte ``at`` of ``buf`` (name -> (type, bytes)) and
    the byte after its closing null byte."""
    attrs = {}
    while True:
        if at >= len(buf):
            raise _bad(path, where, "truncated or larger than 16 MiB (no end of the attribute list)")
        if buf[at] == 0:
            return attrs, at + 1
        name, at = _cstring(buf, at, limit, path, "an attribute name")
        kind, at = _cstring(buf, at, limit, path, f"the type of attribute {name!r}")
        if at + 4 > len(buf):
            raise _bad(path, f"{where}.{name}", "truncated")
        (length,) = struct.unpack_from("<i", buf, at)
        at += 4
        if length < 0 or at + length > len(buf):
            raise _bad(path, f"{where}.{name}", f"size {length} runs past the end of the file")
        attrs[name] = (kind, buf[at : at + length])
        at += length


def _part(path, attrs: dict, where: str, multipart: bool, flags: int) -> dict:
    """One part's header checked: its data window (against :data:`MAX_PIXELS`), channels,
    compression, storage and number of chunks (``where``: ``parts[i].`` in a multi-part file)."""
    for need in ("channels", "compression", "dataWindow", *(("type", "chunkCount") if multipart else ())):
        if need not in attrs:
            raise _bad(path, f"{where}header.{need}", "missing")
    kind, value = attrs["dataWindow"]
    if kind != "box2i" or len(value) != 16:
        raise _bad(path, f"{where}header.dataWindow", f"is a {kind} of {len(value)} bytes, not a box2i")
    x0, y0, x1, y1 = struct.unpack("<4i", value)
    width, height = x1 - x0 + 1, y1 - y0 + 1
    if width <= 0 or height <= 0:
        raise _bad(path, f"{where}header.dataWindow", f"({x0}, {y0})-({x1}, {y1}) is empty or inverted")
    channels = _channel_list(path, attrs["channels"], f"{where}header.channels")
    if width * height > MAX_PIXELS:
        raise _bad(
            path,
            f"{where}header.dataWindow",
            f"claims {width}x{height} = {width * height} pixels, over the limit of {MAX_PIXELS} pixels",
        )
    kind, value = attrs["compression"]
    if kind != "compression" or len(value) != 1 or value[0] not in _COMPRESSION:
        raise _bad(path, f"{where}header.compression", "unknown compression")
    compression = value[0]
    tiled = bool(flags & _TILED)
    chunks = -(-height // _COMPRESSION[compression][1])
    if multipart:
        kind, value = attrs["type"]
        storage = value.rstrip(b"\0").decode("latin-1")
        if kind != "string" or storage not in ("scanlineimage", "tiledimage"):
            raise _bad(path, f"{where}header.type", f"{storage!r}: farmcoat reads scanline or tiled images")
        tiled = storage == "tiledimage"
        kind, value = attrs["chunkCount"]
        (count,) = struct.unpack("<i", value) if kind == "int" and len(value) == 4 else (-1,)
        if count < 0 or (not tiled and count != chunks):
            raise _bad(path, f"{where}header.chunkCount", f"{count} is not the {chunks} chunks of {height} scanlines")
        chunks = count
    elif tiled:
        chunks = 0  # the offset table of a single-part tiled file is not read
    return {
        "window": (x0, y0, x1, y1),
        "width": width,
        "height": height,
        "channels": channels,
        "compression": compression,
        "tiled": tiled,
        "chunks": chunks,
    }


def _check_chunks(r: _Reader, path, part: dict, index: int | None, offsets: np.ndarray, first_chunk: int) -> None:
    """Every chunk of a scanline part lies in the file, holds scanlines of the data window and
    could decode to no more than its compression allows (``index``: the part's number in a
    multi-part file, whose chunks start with it; None for a single-part file)."""
    size, (_, y0, _, y1) = r.size, part["window"]
    width, height, chunks = part["width"], part["height"], part["chunks"]
    leader = 8 if index is None else 12
    in_part = "" if index is None else f" of part {index}"
    bad = np.flatnonzero((offsets < first_chunk) | (offsets > size - leader))
    if len(bad):
        raise _bad(
            path,
            "file",
            f"truncated or corrupt: chunk {int(bad[0])} of {chunks}{in_part} (offset "
            f"{int(offsets[bad[0]])}) lies outside the file's {size} bytes, for a {width}x{height} image",
        )
    packed = 0
    for i, offset in enumerate(offsets.tolist()):
        fields = struct.unpack("<iii" if leader == 12 else "<ii", r.read(offset, leader, f"chunk {i}"))
        number, (y, length) = (fields[0] if leader == 12 else index), fields[-2:]
        whose = "" if number == index else f"its part (it names part {number}), "
        if number != index or not y0 <= y <= y1 or length < 0 or offset + leader + length > size:
            raise _bad(
                path,
                "file",
                f"truncated or corrupt: chunk {i} of {chunks}{in_part} (scanline {y}, {length} "
                f"bytes at offset {offset}) does not fit {whose}the data window or the file's {size} bytes",
            )
        packed += length
    ratio = _MAX_RATIO.get(part["compression"])
    raw_bytes = width * height * sum(_PIXEL_BYTES[c] for c in part["channels"].values())
    if ratio and raw_bytes > ratio * max(packed, 1):
        raise _bad(
            path,
            "file",
            f"{width}x{height} with {len(part['channels'])} channels cannot come from "
            f"{packed} bytes of {_COMPRESSION[part['compression']][0]} data (lying header or truncated)",
        )


def _channel_list(path, attr, where: str = "header.channels") -> dict[str, int]:
    kind, value = attr
    if kind != "chlist":
        raise _bad(path, where, f"is a {kind}, not a chlist")
    out, at = {}, 0
    while True:
        if at >= len(value):
            raise _bad(path, where, "truncated channel list")
        if value[at] == 0:
            break
        name, at = _cstring(value, at, 255, path, "a channel name")
        if at + 16 > len(value):
            raise _bad(path, f"{where}.{name}", "truncated")
        pixel_type, _, _, _, _, xs, ys = struct.unpack_from("<iBBBBii", value, at)
        at += 16
        if pixel_type not in _PIXEL_BYTES:
            raise _bad(path, f"{where}.{name}", f"pixel type {pixel_type} is not uint, half or float")
        if xs != 1 or ys != 1:
            raise _bad(path, f"{where}.{name}", f"subsampling {xs}x{ys} is not supported")
        out[name] = pixel_type
    if not out:
        raise _bad(path, where, "no channels")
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
            channels = {}
            for i, part in enumerate(f.parts):  # a multi-part file's channels, as one image
                for name, ch in part.channels.items():
                    if name in channels:
                        raise _bad(path, f"parts[{i}].channels.{name}", "is also in an earlier part")
                    channels[name] = np.asarray(ch.pixels, dtype=np.float32)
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
    """Read every channel of an EXR as ``{channel name: (H, W) float32}``; the channels of every
    part of a multi-part file (whose parts must share one data window and have no channel name in
    common), so it reads like the single-part file with the same channels.

    A missing, truncated, corrupt or implausible file (a data window larger than the file could
    hold, or than :data:`MAX_PIXELS`) raises a one-line :class:`FarmcoatError` naming the file.
    """
    return _open(path)[1]


def read_exr_header(path) -> dict:
    """Return ``{"width", "height", "channels": {name: "half"|"float"|"uint"}, "compression",
    "attributes": {name: str}, "parts": [name, ...]}`` where ``attributes`` holds the string
    header attributes (the ``metadata`` given to :func:`write_exr`; of a multi-part file, those of
    every part, the first part's value where two differ) and ``parts`` names the parts of a
    multi-part file in order (empty for a single-part file)."""
    f, channels = _open(path)  # pixel types are only known once the pixels are read
    try:
        parts = list(f.parts)
        header = parts[0].header
        types = {n: _TYPE_NAMES.get(c.pixels.dtype, str(c.pixels.dtype)) for p in parts for n, c in p.channels.items()}
        attributes: dict[str, str] = {}
        for part in parts:
            for k, v in part.header.items():
                if isinstance(v, str) and k not in _RESERVED:
                    attributes.setdefault(k, v)
        names = [part.name() for part in parts] if len(parts) > 1 else []
    except Exception as exc:  # noqa: BLE001 - a header OpenEXR parsed but cannot describe
        raise _bad(path, "header", f"not readable ({_reason(exc, [])})") from None
    (x0, y0), (x1, y1) = header["dataWindow"]
    return {
        "width": int(x1 - x0 + 1),
        "height": int(y1 - y0 + 1),
        "channels": types,
        "compression": header["compression"].name,
        "attributes": attributes,
        "parts": names,
    }


def colour_space(path) -> str | None:
    """The ``colorInteropID`` of an EXR's first part (``lin_rec709_scene``, ``lin_ap1_scene``,
    ``data``, ...), None where the file does not say; a bad file raises :func:`read_exr`'s error."""
    f, _ = _open(path, header_only=True)
    value = f.parts[0].header.get("colorInteropID")
    return value if isinstance(value, str) else None


def to_rec709(rgba, interop: str | None) -> np.ndarray:
    """Colour (H, W, 3|4) of a file whose ``colorInteropID`` is ``interop`` in linear Rec.709, the
    space previews encode for display: converted from the :data:`COLORSPACES` it names, as it is
    for any other (Rec.709, data, none given)."""
    space = {name: primaries for name, primaries in COLORSPACES.values()}.get(interop or "", REC709)
    return np.asarray(rgba) if space == REC709 else _converted(rgba, rgb_matrix(space, REC709))
