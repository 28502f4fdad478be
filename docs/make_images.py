"""Make the README's pictures from finished runs of the example jobs.

docs/demo.png is frame 1 of the demo; docs/examples.png is a contact sheet of one frame of each
example, labelled with the job's name. Run the jobs first (their preview settings, as committed):

    for j in demo wingfold elephant scales quills cow bunny povray; do .venv/bin/farmcoat run jobs/$j.yaml -j 2; done
    .venv/bin/python docs/make_images.py
"""

from __future__ import annotations

from pathlib import Path

from farmcoat.render.preview import contact_sheet, read_rgba, tonemap, write_png

ROOT = Path(__file__).resolve().parents[1]
#: (job, frame) shown on the sheet, in order.
SHEET = [
    ("demo", 1),
    ("wingfold", 21),
    ("wingfold", 48),
    ("elephant", 60),
    ("scales", 1),
    ("quills", 1),
    ("cow", 1),
    ("bunny", 1),
    ("povray", 1),
]


def frame_image(job: str, frame: int):
    return tonemap(read_rgba(ROOT / "out" / job / "frames" / f"{job}.{frame:04d}.exr"))


def main() -> None:
    write_png(ROOT / "docs" / "demo.png", frame_image("demo", 1))
    images = [frame_image(job, frame) for job, frame in SHEET]
    labels = [f"{job}, frame {frame}" for job, frame in SHEET]
    write_png(ROOT / "docs" / "examples.png", contact_sheet(images, labels, columns=3))


if __name__ == "__main__":
    main()
