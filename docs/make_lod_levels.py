"""Make docs/lod-levels.png: the same bird frame at each level of detail (render.lod), side by side.

The bird's frame 12 seen close up (the wing close-up of docs/examples.png: coverts over the
remiges; below it, a narrower view of the same spot), every coat forced to one level: plain
cards, cards with alpha (the materials' outline and barb stripes), barb curves. Each label gives
the primitives drawn and the render time; the figures are printed too. About six minutes on 2
shared cores at the default 320x240, 16 spp:

    .venv/bin/python docs/make_lod_levels.py [--width 320 --height 240 --spp 16]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from farmcoat.job import load_job
from farmcoat.pipeline import Shot, frame_coat
from farmcoat.render import mitsuba
from farmcoat.render.frame import build_scene
from farmcoat.render.preview import contact_sheet, tonemap, write_png

ROOT = Path(__file__).resolve().parents[1]
FRAME = 12
CLOSE_UP = {
    "render.visible_only": True,
    "render.camera.origin": [2.75, 0.65, 1.25],
    "render.camera.target": [1.2, -0.45, -0.25],
    "render.camera.fov": 26,
}
#: The views, one row each: the wing close-up, and the middle of it three times nearer.
VIEWS = {"close-up": CLOSE_UP, "detail": {**CLOSE_UP, "render.camera.fov": 9}}
#: (alpha_px, barb_px) forcing every feather to one level: all cards, all alpha, all barbs (every
#: feather in view is bigger than a millionth of a pixel).
LEVELS = {"cards": (1e9, None), "alpha cards": (0.0, None), "barbs": (0.0, 1e-6)}


def render_level(name: str, width: int, height: int, spp: int, view: dict = CLOSE_UP):
    """(image, figures) of ``view`` (job overrides of the camera) with every coat at level ``name``."""
    alpha_px, barb_px = LEVELS[name]
    base = load_job(ROOT / "jobs" / "bird.yaml")
    lod = {coat.name: {"alpha_px": alpha_px, "barb_px": barb_px} for coat in base.coats}
    settings = {"render.width": width, "render.height": height, "render.spp": spp, "render.lod": lod}
    job = load_job(ROOT / "jobs" / "bird.yaml", overrides={**view, **settings})
    shot = Shot(job)
    t0 = time.perf_counter()
    coats = frame_coat(shot, FRAME)
    scene = build_scene(job, coats, shot.camera(FRAME))
    t1 = time.perf_counter()
    layers = mitsuba.render(scene)
    t2 = time.perf_counter()
    figures = {
        "triangles": sum(len(m.faces) for m in scene.meshes),
        "curves": sum(len(c.points) for c in scene.curves),
        "coat_s": t1 - t0,
        "render_s": t2 - t1,
    }
    return tonemap(layers["rgba"]), figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--spp", type=int, default=16)
    args = parser.parse_args()
    images, labels = [], []
    for view_name, view in VIEWS.items():
        for name in LEVELS:
            image, f = render_level(name, args.width, args.height, args.spp, view)
            print(
                f"{view_name:9s} {name:12s} {f['triangles']:>10,} triangles {f['curves']:>9,} curves  "
                f"coat+scene {f['coat_s']:5.1f} s  render {f['render_s']:5.1f} s"
            )
            images.append(image)
            labels.append(
                f"{name}: {f['triangles'] / 1e6:.2f}M tris, {f['curves'] / 1e3:.0f}k curves, {f['render_s']:.0f} s"
            )
    write_png(ROOT / "docs" / "lod-levels.png", contact_sheet(images, labels, columns=len(LEVELS)))


if __name__ == "__main__":
    main()
