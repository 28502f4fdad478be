"""The bird at 1280x720 with level of detail off and on, and a million strands as curves.

Each case runs in its own process, so that its peak memory (``ru_maxrss``) is its own:

* ``bird-off``, ``bird-on``: jobs/bird.yaml frame 12 at 1280x720 (``--spp``, 4 by default: 16
  takes four times as long on 2 cores), every coat drawn as cards (``off``) or by level of
  detail (``on``: ``alpha_px`` 48, ``barb_px`` 120 for every coat: at this camera the remiges,
  rectrices and the largest contour feathers and coverts become barbs, the smaller down plain
  cards). Printed: feathers, triangles, curves, the levels per coat, the coat time (the frame's
  coats and the scene built from them) and the render time.
* ``strands``: ``--strands`` fur clumps (builtin:clump) laid on a unit sphere as one strand curve
  each (:func:`farmcoat.barbs.feather_curves`), rendered at 1280x720: curves, control points,
  time to make the curves, render time, and the render time per curve.

    .venv/bin/python benchmarks/bench_bird.py                  # all three cases
    .venv/bin/python benchmarks/bench_bird.py --case strands --strands 1000000

Measured 2026-12-15 on the 2-core machine, shared, llvm_ad_rgb, 1280x720, 4 spp (16 spp would be
about four times the render times on 2 cores, so the default is 4):

    bird-off  25,208 feathers  2,279,736 triangles        0 curves  coat 3.9 s   render 25.4 s  peak 0.97 GiB
    bird-on   25,208 feathers  2,095,412 triangles  149,119 curves  coat 10.9 s  render 35.3 s  peak 1.14 GiB
              levels (card, alpha, barbs): down 5486/4277/0, contour 940/7936/887, coverts 248/4706/634,
              secondaries 0/0/32, primaries 0/0/32, rectrices 0/0/30
    strands   1,000,000 curves (11,000,000 control points)  curves made in 14.7 s
              render 73.9 s = 74 us a curve  peak 2.5 GiB

Later the same day, the machine quieter (load average 0.5-1.3), after two changes: numpy without
transparent huge pages in the children, as `farmcoat frame` now runs it (farmcoat.buffers: on these
virtual machines a huge page is faulted back in from the host at about 11 s a GiB), and the strands'
clumps laid in place into one output (numpy's fresh temporaries of this script had taken 27-31 s;
``lay_clumps_s``, ``make_curves_s`` is farmcoat.barbs.feather_curves alone):

    bird-off  coat 1.56 s   render 11.14 s  peak 0.86 GiB
    bird-on   coat 5.77 s   render 14.99 s  peak 1.12 GiB (the same levels)
    strands   clumps laid in 1.11 s, curves made in 5.04 s, render 25.16 s = 25 us a curve, peak 2.13 GiB

By turns, NUMPY_MADVISE_HUGEPAGE=1 (numpy's default) against 0: bird-off render 13.59-15.68 s
against 10.40-10.51 s (coat 1.63-2.41 s against 1.64-1.75 s), bird-on render 16.68 s against
13.97 s (coat 6.34 s against 5.87 s), strands render 28.83 s against 25.11 s. The curves' 3-6 s
vary with how much of the machine's memory is still warm: past about a GiB of fresh memory every
page costs about the same, small or huge.

``bird-on``'s coat time holds the shot's one-off work, paid by the first frame a process computes:
the level choice (the rest-pose field of each coat and six frames' sizes, about 1.4 s) and the barb
layouts of the five vaned templates (about 1-2 s); the rest is the barb curves and their colours.
The 149k curves in place of 184k triangles add 9.9 s of render (about 67 us a curve; the machine
is shared, so render times vary by 10-20 % from run to run).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from farmcoat import buffers

ROOT = Path(__file__).resolve().parents[1]
FRAME = 12
LOD = {"alpha_px": 48, "barb_px": 120}


def bird(lod: bool, spp: int, png: str | None = None) -> dict:
    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot, frame_coat
    from farmcoat.render import mitsuba
    from farmcoat.render.frame import build_scene

    base = load_job(ROOT / "jobs" / "bird.yaml")
    settings = {"render.width": 1280, "render.height": 720, "render.spp": spp}
    if lod:
        settings["render.lod"] = {coat.name: LOD for coat in base.coats}
    job = load_job(ROOT / "jobs" / "bird.yaml", overrides=settings)
    shot = Shot(job)
    t0 = time.perf_counter()
    coats = frame_coat(shot, FRAME)
    scene = build_scene(job, coats, shot.camera(FRAME))
    t1 = time.perf_counter()
    layers = mitsuba.render(scene, threads=2)
    t2 = time.perf_counter()
    _preview(layers, png)
    levels = {}
    if lod:
        for g, L in zip(coats.grown, coats.levels):
            levels[g.spec.name] = np.bincount(L, minlength=3).tolist()
    return {
        "feathers": int(sum(len(g.roots) for g in coats.grown)),
        "triangles": int(sum(len(m.faces) for m in scene.meshes)),
        "curves": int(sum(len(c.points) for c in scene.curves)),
        "levels (card, alpha, barbs)": levels,
        "coat_s": round(t1 - t0, 2),
        "render_s": round(t2 - t1, 2),
    }


def strands(count: int, spp: int, png: str | None = None) -> dict:
    from farmcoat.barbs import feather_curves
    from farmcoat.feather import Template
    from farmcoat.render import mitsuba
    from farmcoat.render.scene import Camera, CurveItem, Light, Material, MeshItem, Scene

    template = Template.builtin("clump")
    t0 = time.perf_counter()
    k = np.arange(count) + 0.5
    phi, z = k * np.pi * (3.0 - np.sqrt(5.0)), 1.0 - 2.0 * k / count  # golden-spiral roots
    r = np.sqrt(1.0 - z**2)
    normal = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    along = np.cross(normal, [0.0, 0.0, 1.0]) + 1e-9
    along /= np.linalg.norm(along, axis=1, keepdims=True)
    side = np.cross(along, normal)
    # the clump leans along the surface: length (+y) mostly along it, a little out
    frame = np.stack([side, 0.6 * along + 0.8 * normal, -0.6 * normal + 0.8 * along], axis=1)
    length = 0.04
    # (J,3) @ (M,3,3): each clump's template vertices in its frame, in place in one output whose
    # pages are faulted in at once (numpy's fresh temporaries took 27-31 s for this on 2 cores)
    feathers = np.matmul(template.vertices, frame, out=buffers.empty((count, len(template.vertices), 3)))
    feathers *= length
    feathers += normal[:, None]
    t_laid = time.perf_counter()
    curves = feather_curves(template, feathers, length, basis="bspline")["strands"]
    del feathers
    t1 = time.perf_counter()
    item = CurveItem(
        "fur", curves.points, curves.radii, curves.basis, Material("diffuse", (0.5, 0.36, 0.22)), curves.feather
    )
    body = MeshItem("body", *_sphere(0.999), Material("diffuse", (0.3, 0.22, 0.15)))
    scene = Scene(
        meshes=[body],
        camera=Camera(origin=np.array([0.0, 0.6, 3.2]), target=np.zeros(3), fov=40.0),
        lights=[Light("constant", radiance=(0.3, 0.33, 0.4)), Light("directional", direction=(-0.3, -1.0, -0.5))],
        width=1280,
        height=720,
        spp=spp,
        curves=[item],
    )
    t2 = time.perf_counter()
    layers = mitsuba.render(scene, threads=2)
    t3 = time.perf_counter()
    _preview(layers, png)
    return {
        "curves": len(curves),
        "control_points": int(curves.points.shape[0] * curves.points.shape[1]),
        "lay_clumps_s": round(t_laid - t0, 2),
        "make_curves_s": round(t1 - t_laid, 2),
        "render_s": round(t3 - t2, 2),
        "render_us_per_curve": round(1e6 * (t3 - t2) / len(curves), 3),
    }


def _preview(layers: dict, png: str | None) -> None:
    if png:
        from farmcoat.render.preview import tonemap, write_png

        write_png(png, tonemap(layers["rgba"]))


def _sphere(radius: float):
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def run_case(case: str, spp: int, count: int, png: str | None) -> dict:
    if case == "strands":
        out = strands(count, spp, png)
    else:
        out = bird(case == "bird-on", spp, png)
    out["peak_rss_gib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, 2)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--case", choices=["bird-off", "bird-on", "strands"], action="append")
    p.add_argument("--spp", type=int, default=4)
    p.add_argument("--strands", type=int, default=1_000_000)
    p.add_argument("--png", metavar="DIR", help="write each case's image to DIR/CASE.png")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    cases = args.case or ["bird-off", "bird-on", "strands"]
    if args.child:
        print(json.dumps(run_case(cases[0], args.spp, args.strands, args.png)))
        return
    buffers.small_pages_by_default()  # as `farmcoat frame` runs: the children's numpy in small pages
    for case in cases:
        command = [sys.executable, __file__, "--child", "--case", case, "--spp", str(args.spp)]
        if args.png:
            command += ["--png", str(Path(args.png) / f"{case}.png")]
        done = subprocess.run(command + ["--strands", str(args.strands)], capture_output=True, text=True, check=True)
        print(case, done.stdout.strip().splitlines()[-1], flush=True)


if __name__ == "__main__":
    main()
