"""Colour maps: texture files read as linear RGB and sampled at uv, as Mitsuba's ``bitmap`` does.

Conventions (the same for the feathers, sampled here, and for the body, textured by the renderer):

* **Files.** EXR is linear RGB (channels ``R G B``, or ``Y`` for grey). Every other format Pillow
  reads (PNG, JPEG, ...) is taken as 8-bit sRGB and decoded to linear with the sRGB curve
  (:func:`srgb_to_linear`), as Mitsuba decodes an 8-bit bitmap; an alpha channel is ignored.
* **uv.** OBJ's: u runs right and v up the image, so ``(0, 0)`` is the bottom-left corner of the
  picture and the file's first row is at the top (``v = 1``). glTF's ``TEXCOORD_0`` runs v down;
  the body loader turns it round (:func:`farmcoat.animation.load_texcoords`).
* **Sampling.** Bilinear between texel centres, ``x = u W - 1/2`` and ``y = (1 - v) H - 1/2`` in
  texels from the top-left texel's centre, repeating outside [0, 1] (Mitsuba's ``bilinear``
  filter and ``repeat`` wrap mode), on the linear values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from farmcoat.errors import FarmcoatError

#: The most texels a colour map may have (8192 x 8192): a bigger file is a mistake, not a coat.
MAX_TEXELS = 1 << 26


def srgb_to_linear(values) -> np.ndarray:
    """The sRGB transfer function inverted (IEC 61966-2-1), for values in [0, 1]."""
    c = np.asarray(values, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _read_exr(path: Path) -> np.ndarray:
    from farmcoat.render.exr import read_exr

    channels = read_exr(path)
    names = [c for c in ("R", "G", "B") if c in channels]
    if len(names) == 3:
        rgb = np.stack([channels[c] for c in names], axis=-1)
    elif "Y" in channels:
        rgb = np.repeat(channels["Y"][:, :, None], 3, axis=-1)
    else:
        raise FarmcoatError(f"{path}: colour map: no R, G, B or Y channels (has {', '.join(sorted(channels))})")
    rgb = rgb.astype(np.float64)
    if not np.isfinite(rgb).all() or (rgb < 0).any():
        raise FarmcoatError(f"{path}: colour map: holds negative, NaN or infinite values")
    return rgb


def _read_image(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            if image.width * image.height > MAX_TEXELS:
                raise FarmcoatError(
                    f"{path}: colour map: {image.width}x{image.height} is more than {MAX_TEXELS:,} texels"
                )
            values = np.asarray(image.convert("RGB"), dtype=np.uint8)
    except FarmcoatError:
        raise
    except (OSError, ValueError, UnidentifiedImageError, Image.DecompressionBombError) as exc:
        reason = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise FarmcoatError(f"{path}: colour map: not a readable image ({reason})") from None
    return srgb_to_linear(np.arange(256) / 255.0)[values]  # one decode per 8-bit level, not per texel


def read_texture(path) -> np.ndarray:
    """``(H, W, 3)`` float64 linear RGB of a colour map file, row 0 at the top of the picture.

    A missing file, one that is not an image, or an EXR without colour raises a one-line
    :class:`FarmcoatError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FarmcoatError(f"{path}: colour map: file not found")
    return _read_exr(path) if path.suffix.lower() == ".exr" else _read_image(path)


def sample_bilinear(image, uv) -> np.ndarray:
    """``(N, 3)``: ``image`` (``(H, W, 3)``, row 0 at the top) at the points ``uv`` (``(N, 2)``),
    bilinear between texel centres and repeating (see the module docstring)."""
    image = np.asarray(image, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    h, w = image.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = (1.0 - uv[:, 1]) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    i0, j0 = x0.astype(np.int64) % w, y0.astype(np.int64) % h
    i1, j1 = (i0 + 1) % w, (j0 + 1) % h
    top = image[j0, i0] * (1.0 - fx) + image[j0, i1] * fx
    bottom = image[j1, i0] * (1.0 - fx) + image[j1, i1] * fx
    return top * (1.0 - fy) + bottom * fy
