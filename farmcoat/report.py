"""Pictures of a golden check: FLIP heatmaps (PNG) and one self-contained HTML report.

For every frame the report shows golden | new | FLIP heatmap side by side with the metrics and
the verdict, worst frames first, under a summary. Images are embedded as base64 ``data:`` URIs
so the single ``report.html`` can be mailed or archived as a CI artefact; the full-resolution
heatmaps are also written beside it as ``<frame>.diff.png``.

Heatmaps map the FLIP error (0..1) through magma, a perceptually uniform colour map, from a
17-entry table sampled from its published 256-entry data (CC0, BIDS/colormap) and linearly
interpolated (within 2.5/255 of the full table). Golden and new thumbnails go through
:func:`farmcoat.render.preview.tonemap` (exposure 1, over mid-grey, sRGB), with NaN/Inf pixels
painted magenta.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
from pathlib import Path

import numpy as np
from PIL import Image

from farmcoat.fileio import atomic_write_text
from farmcoat.render.preview import tonemap, write_png
from farmcoat.results import CheckReport, FrameResult
from farmcoat.rundir import HEATMAP

THUMB_WIDTH = 480  # embedded images are at most this wide, so many-frame reports stay small
NONFINITE_RGB = (255, 0, 255)  # NaN/Inf pixels are painted magenta in the new image

_MAGMA = np.array(
    [
        (0.0015, 0.0005, 0.0139),
        (0.0396, 0.0311, 0.1335),
        (0.1131, 0.0655, 0.2768),
        (0.2117, 0.0620, 0.4186),
        (0.3167, 0.0717, 0.4854),
        (0.4147, 0.1104, 0.5047),
        (0.5128, 0.1482, 0.5076),
        (0.6136, 0.1818, 0.4985),
        (0.7164, 0.2150, 0.4753),
        (0.8169, 0.2559, 0.4365),
        (0.9043, 0.3196, 0.3881),
        (0.9609, 0.4183, 0.3596),
        (0.9867, 0.5356, 0.3822),
        (0.9961, 0.6537, 0.4462),
        (0.9969, 0.7696, 0.5349),
        (0.9924, 0.8843, 0.6401),
        (0.9871, 0.9914, 0.7495),
    ]
)
_MAGMA_AT = np.append(np.arange(0, 256, 16), 255) / 255.0
_LUT = np.round(
    255 * np.stack([np.interp(np.arange(256) / 255.0, _MAGMA_AT, _MAGMA[:, k]) for k in range(3)], axis=1)
).astype(np.uint8)


def magma(values: np.ndarray) -> np.ndarray:
    """Map values in [0, 1] (clipped; NaN -> 0) of any shape to uint8 RGB of shape ``(..., 3)``."""
    v = np.nan_to_num(np.asarray(values, np.float64), nan=0.0)
    return _LUT[np.round(np.clip(v, 0.0, 1.0) * 255).astype(np.intp)]


def _display(channels: dict | None) -> np.ndarray | None:
    """An image's colour as displayable uint8 RGB with NaN/Inf pixels marked; None without RGB."""
    if channels is None or not all(c in channels for c in "RGB"):
        return None
    rgba = np.stack([channels[c] for c in "RGB"] + [channels.get("A", np.ones_like(channels["R"]))], axis=2)
    out = tonemap(rgba)  # the same curve for golden and new: no auto-exposure hides a change
    out[~np.isfinite(rgba).all(axis=2)] = NONFINITE_RGB
    return out


def png_bytes(image: np.ndarray, max_width: int | None = None) -> bytes:
    """Encode uint8 RGB as PNG, box-downscaled to ``max_width`` if wider (aspect kept)."""
    img = Image.fromarray(np.ascontiguousarray(image), "RGB")
    if max_width and img.width > max_width:
        img = img.resize((max_width, max(1, round(img.height * max_width / img.width))), Image.Resampling.BOX)
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=False)
    return buf.getvalue()


def attach_images(result: FrameResult, new: dict | None, golden: dict | None, report_dir) -> FrameResult:
    """Write ``result``'s heatmap PNG into ``report_dir`` and return a copy of ``result`` holding
    the embedded thumbnails (``images``: role -> PNG bytes) and no error map (it can be large)."""
    images, heatmap_path = {}, None
    for role, channels in (("golden", golden), ("new", new)):
        shown = _display(channels)
        if shown is not None:
            images[role] = png_bytes(shown, THUMB_WIDTH)
    if result.error_map is not None:
        heat = magma(result.error_map)
        heatmap_path = Path(report_dir) / f"{Path(result.name).stem}{HEATMAP}"
        write_png(heatmap_path, heat)
        images["diff"] = png_bytes(heat, THUMB_WIDTH)
    return dataclasses.replace(result, error_map=None, images=images, heatmap=heatmap_path)


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;background:#fafafa;color:#222}
h1{margin:0 0 .3em} h2{font-size:1.1em;margin:0 0 .4em}
.badge{display:inline-block;padding:.1em .6em;border-radius:.8em;color:#fff;font-weight:bold;
font-size:.85em;text-transform:uppercase;margin-right:.5em}
.pass{background:#2e7d32} .warn{background:#ef8f00} .fail{background:#c62828}
table{border-collapse:collapse;margin:.4em 0} td,th{border:1px solid #ccc;padding:.2em .6em;text-align:right}
th{background:#eee} td.name{text-align:left}
section{background:#fff;border:1px solid #ddd;border-radius:6px;padding:1em;margin:1em 0}
.row{display:flex;gap:1em;flex-wrap:wrap} figure{margin:0;flex:1;min-width:160px;max-width:480px}
figure img{width:100%;image-rendering:pixelated;border:1px solid #ccc;background:#000}
figcaption{text-align:center;font-size:.9em;color:#555}
.missing{display:flex;align-items:center;justify-content:center;aspect-ratio:4/3;border:1px dashed #aaa;color:#888}
ul.msg{margin:.3em 0;color:#8a1c1c} .legend img{height:12px;width:256px;vertical-align:middle}
code{background:#eee;padding:0 .2em}
"""


def _fmt(value, spec: str) -> str:
    return "&ndash;" if value is None else format(value, spec)


def _metrics_cells(f: FrameResult) -> str:
    cells = [
        _fmt(f.flip, ".4f"),
        _fmt(f.rmse, ".3g"),
        _fmt(f.max_diff, ".3g"),
        _fmt(f.percent_fail, ".3g"),
        _fmt(f.percent_warn, ".3g"),
        str(f.nonfinite),
    ]
    return "".join(f"<td>{c}</td>" for c in cells)


_METRIC_HEADS = (
    "<th>FLIP mean</th><th>RMSE</th><th>max diff</th><th>% &gt; fail</th><th>% &gt; warn</th><th>NaN/Inf px</th>"
)


def _badge(verdict: str) -> str:
    return f'<span class="badge {verdict}">{verdict}</span>'


def _figure(png: bytes | None, caption: str) -> str:
    body = f'<img alt="{caption}" src="{_data_uri(png)}">' if png else '<div class="missing">not available</div>'
    return f"<figure>{body}<figcaption>{caption}</figcaption></figure>"


def _frame_section(index: int, f: FrameResult) -> str:
    esc = html.escape
    size = f" &middot; {f.size[0]}&times;{f.size[1]}" if f.size else ""
    msgs = "".join(f"<li>{esc(m)}</li>" for m in f.messages)
    heat = f" (<code>{esc(f.heatmap.name)}</code>)" if f.heatmap else ""
    return (
        f'<section id="frame-{index}"><h2>{_badge(f.verdict)}{esc(f.name)}{size}</h2>'
        + (f'<ul class="msg">{msgs}</ul>' if msgs else "")
        + f"<table><tr>{_METRIC_HEADS}</tr><tr>{_metrics_cells(f)}</tr></table>"
        + (f'<p class="quality">coat quality: {esc(f.quality["summary"])}</p>' if f.quality else "")
        + '<div class="row">'
        + _figure(f.images.get("golden"), "golden")
        + _figure(f.images.get("new"), "new")
        + _figure(f.images.get("diff"), f"FLIP error{heat}")
        + "</div></section>"
    )


def render_html(report: CheckReport) -> str:
    """The whole report as one self-contained HTML page."""
    esc = html.escape
    verdict = "pass" if report.passed else "fail"
    th = report.thresholds
    thresholds = ", ".join(f"{k} {v:g}" for k, v in th.as_dict().items())
    overview = "".join(
        f'<tr><td class="name">{_badge(f.verdict)}<a href="#frame-{i}">{esc(f.name)}</a></td>{_metrics_cells(f)}</tr>'
        for i, f in enumerate(report.frames)
    )
    legend = _data_uri(png_bytes(np.repeat(magma(np.linspace(0, 1, 256))[None], 12, axis=0)))
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>farmcoat check: {esc(report.summary())}</title><style>{_CSS}</style></head><body>"
        f"<h1>{_badge(verdict)}farmcoat check</h1>"
        f"<p><b>{esc(report.summary())}</b></p>"
        f"<p>new: <code>{esc(str(report.out_dir))}</code> &middot; "
        f"golden: <code>{esc(str(report.golden_dir))}</code></p>"
        f"<p>thresholds: {esc(thresholds)}</p>"
        f'<p class="legend">FLIP error: 0 <img alt="magma colour scale" src="{legend}"> 1</p>'
        f"<table><tr><th>frame (worst first)</th>{_METRIC_HEADS}</tr>{overview}</table>"
        + "".join(_frame_section(i, f) for i, f in enumerate(report.frames))
        + "</body></html>\n"
    )


def write_html(report: CheckReport, path) -> Path:
    """Write :func:`render_html` of ``report`` to ``path`` atomically; return the path."""
    path = Path(path)
    atomic_write_text(path, render_html(report))
    return path
