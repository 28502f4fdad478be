"""Make the README's pictures from finished runs of the example jobs.

docs/demo.png is frame 1 of the demo; docs/examples.png is a contact sheet of one frame of each
example, labelled with the job's name, led by the bird: frame 12 of its flap (the downstroke) and a
close-up of its left wing with every feather drawn as barb curves (``render.lod``: coverts over the
remiges, rachis and barbs). Run the jobs first (their preview settings, as committed; the wing
close-up is the bird's frame 12 seen from nearer):

    for j in demo wingfold elephant scales quills cow bunny povray spot; do
        .venv/bin/farmcoat run jobs/$j.yaml -j 2
    done
    .venv/bin/farmcoat run jobs/bird.yaml --frames 12
    B='{alpha_px: 0, barb_px: 0.000001}'    # every feather in view as barbs
    L="{down: $B, contour: $B, coverts: $B, secondaries: $B, primaries: $B, rectrices: $B}"
    .venv/bin/farmcoat run jobs/bird.yaml --frames 12 --out out/bird-wing-barbs --set render.visible_only=true \
        --set 'render.camera.origin=[2.75, 0.65, 1.25]' --set 'render.camera.target=[1.2, -0.45, -0.25]' \
        --set render.camera.fov=26 --set "render.lod=$L"
    .venv/bin/python docs/make_images.py

docs/colour-map.png is Spot's colour map (scenes/spot/spot_patches.png), her body textured with it
(jobs/spot.yaml with a single feather) and her coat coloured by it (``python docs/make_images.py
colour-map`` makes it alone):

    .venv/bin/farmcoat run jobs/spot.yaml
    .venv/bin/farmcoat run jobs/spot.yaml --out out/spot-body --set 'coats.0.roots={indices: [0]}'

docs/closeup-field-vs-levels.png is the demo's frame 1 seen close to Spot's flank, its coat on
``deform: field`` and as the job has it (``levels``, ``max_stem`` 0.5, ``untangle``); ``python
docs/make_images.py closeup`` makes it alone:
    C="--frames 1 --set render.camera.origin=[1.25,0.35,0.2] --set render.camera.target=[0.3,0,0.35]"
    C="$C --set render.camera.fov=22 --set render.width=400 --set render.height=320 --set render.spp=32"
    .venv/bin/farmcoat run jobs/demo.yaml $C --out out/demo-closeup-field \
        --set coats.0.deform=field --set coats.0.max_stem=null --set coats.0.untangle=false
    .venv/bin/farmcoat run jobs/demo.yaml $C --out out/demo-closeup-levels
docs/bird-flap.gif is the flap, every second frame, small and at 4 spp (about 10 s a frame on 2 cores):

    .venv/bin/farmcoat run jobs/bird.yaml --frames 1-48x2 -j 2 --out out/bird-flap \
        --set render.width=200 --set render.height=112 --set render.spp=4
    .venv/bin/farmcoat preview out/bird-flap --gif docs/bird-flap.gif --fps 12
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image

from farmcoat.render.preview import contact_sheet, read_rgba, tonemap, write_png

ROOT = Path(__file__).resolve().parents[1]
#: (job, frame) shown on the sheet, in order; a job "NAME/RUN" reads job NAME's frames from out/RUN.
SHEET = [
    ("bird", 12),
    ("bird/bird-wing-barbs", 12),
    ("demo", 1),
    ("wingfold", 21),
    ("wingfold", 48),
    ("elephant", 60),
    ("scales", 1),
    ("quills", 1),
    ("cow", 1),
    ("bunny", 1),
    ("povray", 1),
    ("spot", 1),
]


def frame_image(job: str, frame: int):
    name, _, run = job.partition("/")
    return tonemap(read_rgba(ROOT / "out" / (run or name) / "frames" / f"{name}.{frame:04d}.exr"))


def label(job: str, frame: int) -> str:
    named = {"bird/bird-wing-barbs": "bird, wing close-up: barb curves", "spot": "spot, colour map"}
    return named.get(job, f"{job}, frame {frame}")


def colour_map_sheet() -> None:
    coat = frame_image("spot", 1)
    height, width = coat.shape[:2]
    with Image.open(ROOT / "scenes" / "spot" / "spot_patches.png") as texture:
        square = np.asarray(texture.convert("RGB").resize((height, height), Image.Resampling.LANCZOS))
    flat = np.full_like(coat, 40)  # the texture centred in a frame-sized cell
    flat[:, (width - height) // 2 : (width - height) // 2 + height] = square
    images = [flat, frame_image("spot/spot-body", 1), coat]
    labels = ["spot_patches.png (uv)", "body: colour_map", "coat: colour under each root"]
    write_png(ROOT / "docs" / "colour-map.png", contact_sheet(images, labels, columns=3))


def closeup_sheet() -> None:
    images = [frame_image(f"demo/demo-closeup-{mode}", 1) for mode in ("field", "levels")]
    labels = ["deform: field (FIELD.md)", "deform: levels, max_stem 0.5, untangle (the demo)"]
    write_png(ROOT / "docs" / "closeup-field-vs-levels.png", contact_sheet(images, labels, columns=2))


def main() -> None:
    alone = {"colour-map": colour_map_sheet, "closeup": closeup_sheet}
    if len(sys.argv) == 2 and sys.argv[1] in alone:
        alone[sys.argv[1]]()
        return
    colour_map_sheet()
    closeup_sheet()
    write_png(ROOT / "docs" / "demo.png", frame_image("demo", 1))
    images = [frame_image(job, frame) for job, frame in SHEET]
    labels = [label(job, frame) for job, frame in SHEET]
    write_png(ROOT / "docs" / "examples.png", contact_sheet(images, labels, columns=3))


if __name__ == "__main__":
    main()
