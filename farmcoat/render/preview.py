"""Display previews of rendered frames: tone-mapped PNGs, contact sheets and animated GIFs.

Frames are linear, premultiplied-alpha EXRs. A preview applies exposure 1 (no scaling), composites
over a mid-grey (linear 0.18) unless asked to keep alpha, clamps to [0, 1] and encodes with the
piecewise sRGB curve (IEC 61966-2-1), not a 2.2 power. Everything is written atomically.
"""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from farmcoat.errors import FarmcoatError
from farmcoat.fileio import atomic_path
from farmcoat.render.exr import colour_space, read_exr, to_rec709
from farmcoat.rundir import frame_label

MID_GREY = 0.18
_PAD = 4
_BACKDROP = (32, 32, 32)
_INK = (230, 230, 230)


def srgb_encode(linear) -> np.ndarray:
    """The sRGB transfer function of linear values, clamped to [0, 1] first (NaN -> 0)."""
    x = np.clip(np.nan_to_num(np.asarray(linear, dtype=np.float64), nan=0.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def _to_byte(x: np.ndarray) -> np.ndarray:
    return np.rint(x * 255.0).astype(np.uint8)


def tonemap(rgba, background: float | None = MID_GREY) -> np.ndarray:
    """(H,W,3|4) linear float -> uint8 sRGB.

    For RGBA (premultiplied) with ``background`` a linear grey level, the image is composited over
    it and (H,W,3) is returned; with ``background=None`` the alpha is kept: (H,W,4) with straight
    (un-premultiplied) colour, as PNG expects. RGB input gives (H,W,3).
    """
    a = np.asarray(rgba, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise FarmcoatError(f"preview: image: shape {a.shape} is not (H, W, 3) or (H, W, 4)")
    if a.shape[2] == 3:
        return _to_byte(srgb_encode(a))
    rgb, alpha = a[..., :3], np.clip(np.nan_to_num(a[..., 3:]), 0.0, 1.0)
    if background is not None:
        return _to_byte(srgb_encode(rgb + (1.0 - alpha) * background))
    straight = np.divide(rgb, alpha, out=np.zeros_like(rgb), where=alpha > 0)
    return np.concatenate([_to_byte(srgb_encode(straight)), _to_byte(alpha)], axis=2)


def read_rgba(path) -> np.ndarray:
    """(H,W,4) float32 premultiplied RGBA of an EXR frame in linear Rec.709 (converted from the
    colour space its header names, e.g. ACEScg; alpha 1 where the file has none)."""
    ch = read_exr(path)
    missing = [c for c in "RGB" if c not in ch]
    if missing:
        raise FarmcoatError(f"{path}: channels: no {', '.join(missing)} channel (found {', '.join(ch) or 'none'})")
    alpha = ch.get("A", np.ones_like(ch["R"]))
    return to_rec709(np.stack([ch["R"], ch["G"], ch["B"], alpha], axis=-1), colour_space(path))


def write_png(path, image) -> None:
    """Write a PNG atomically: a uint8 (H,W,3|4) image as is, a float one through :func:`tonemap`."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        image = tonemap(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise FarmcoatError(f"{path}: image: shape {image.shape} is not (H, W, 3) or (H, W, 4)")
    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")


def contact_sheet(images: list, labels: list, columns: int | None = None) -> np.ndarray:
    """(H2,W2,3) uint8 grid of (H,W,3) uint8 ``images``, each with its label centred beneath.

    ``columns`` defaults to ``ceil(sqrt(n))``. Every cell is as large as the largest image
    (smaller ones sit at its top-left); cells are ``4`` px apart on a dark backdrop, so
    ``W2 = columns * (W + 4) + 4`` and ``H2 = rows * (H + label height + 4) + 4``.
    """
    if not images:
        raise FarmcoatError("preview: images: no frames to put on a contact sheet")
    if len(labels) != len(images):
        raise FarmcoatError(f"preview: labels: {len(labels)} labels for {len(images)} images")
    for i, im in enumerate(images):
        if np.asarray(im).ndim != 3 or np.asarray(im).shape[2] != 3:
            raise FarmcoatError(f"preview: images[{i}]: shape {np.asarray(im).shape} is not (H, W, 3)")
    columns = columns or math.ceil(math.sqrt(len(images)))
    if columns < 1:
        raise FarmcoatError(f"preview: columns: {columns} is not a positive number")
    rows = math.ceil(len(images) / columns)
    h = max(np.asarray(im).shape[0] for im in images)
    w = max(np.asarray(im).shape[1] for im in images)
    font = ImageFont.load_default()
    label_h = font.getbbox("0123456789")[3] + _PAD
    sheet = Image.new("RGB", (columns * (w + _PAD) + _PAD, rows * (h + label_h + _PAD) + _PAD), _BACKDROP)
    draw = ImageDraw.Draw(sheet)
    for i, (im, label) in enumerate(zip(images, labels)):
        x = _PAD + (i % columns) * (w + _PAD)
        y = _PAD + (i // columns) * (h + label_h + _PAD)
        sheet.paste(Image.fromarray(np.asarray(im, dtype=np.uint8)), (x, y))
        draw.text((x + w / 2, y + h + label_h / 2), str(label), fill=_INK, font=font, anchor="mm")
    return np.asarray(sheet)


def write_contact_sheet(path, exr_paths, columns: int | None = None) -> None:
    """Tone-map the EXR frames and write their contact sheet, labelled by frame number, as a PNG."""
    images = [tonemap(read_rgba(p)) for p in exr_paths]
    write_png(path, contact_sheet(images, [frame_label(p) for p in exr_paths], columns))


def write_gif(path, exr_paths, fps: float = 24) -> None:
    """Write the tone-mapped EXR frames as a looping GIF at ``fps`` (GIF delays are whole 1/100 s).

    Each frame gets its own adaptive palette (deterministic median cut); like any GIF writer,
    Pillow folds a frame identical to the previous one into its delay.
    """
    if not exr_paths:
        raise FarmcoatError(f"{path}: frames: no EXR frames to animate")
    if not fps > 0:
        raise FarmcoatError(f"{path}: fps: {fps} is not positive")
    frames = [Image.fromarray(tonemap(read_rgba(p))) for p in exr_paths]
    with atomic_path(path) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=round(1000.0 / fps), loop=0)
