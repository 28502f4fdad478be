"""A whole frame of an owl-scale coat against a bare Mitsuba render of the same meshes.

The coat: 4234 contour feathers (49 vertices) on Spot subdivided once (11.7k vertices), rendered at
640 x 480 with 64 spp. "Whole frame" is what `farmcoat run` does for one frame (job loading, coat,
scene, render, AOV-free EXR write, PNG off); "bare" is `mi.load_dict` + `mi.render` of the very same
scene dict, as a user calling Mitsuba directly would pay. Also: what `visible_only` saves with a
close-up camera.

    .venv/bin/python benchmarks/bench_frame.py [--spp 64] [--width 640] [--height 480]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from farmcoat.coat import Surface
from farmcoat.job import load_job
from farmcoat.pipeline import Shot, frame_coat
from farmcoat.runner import execute_frame

ROOT = Path(__file__).resolve().parents[1]


def run_frame(job_path, frame):
    """One frame computed and rendered anew (never skipped as up to date); its record."""
    return execute_frame(job_path, frame, force=True).record


JOB = """name: owl
frames: 1
output: {out}
body: {{mesh: {mesh}}}
coats:
  - name: contour
    template: builtin:contour
    roots: {{count: 4234}}
    field: {{n1: 0.5, n2: 0.04, k1: 8, k2: 8, b: 0.01, neighbours: 10}}
    keys:
      - near: [0.0, 0.55, 0.0]
        curve: [{{frame: 1, direction: [0, 0, -1], length: 0.1}}]
      - near: [0.0, -0.08, 1.05]
        curve: [{{frame: 1, direction: [0, 0.3, -1], length: 0.05}}]
render:
  width: {width}
  height: {height}
  spp: {spp}
  visible_only: {visible}
  camera: {{origin: {origin}, target: {target}, fov: {fov}}}
  lights: [{{type: constant, radiance: [0.4, 0.4, 0.45]}}, {{type: directional, direction: [-0.5, -1, -0.4]}}]
"""

WIDE = {"origin": [2.6, 0.9, 2.2], "target": [0, 0.1, 0.1], "fov": 38}
CLOSE = {"origin": [0.6, 1.0, 1.4], "target": [0.0, 0.55, 0.6], "fov": 25}


def write_job(tmp: Path, name: str, visible: bool, camera: dict, args) -> Path:
    path = tmp / f"{name}.yaml"
    path.write_text(
        JOB.format(
            out=tmp / name,
            mesh=tmp / "owl.obj",
            width=args.width,
            height=args.height,
            spp=args.spp,
            visible=str(visible).lower(),
            **camera,
        )
    )
    return path


def bare_render(job_path: Path) -> float:
    """Seconds for mi.load_dict + mi.render of the frame's scene, built beforehand."""
    from farmcoat.render.frame import build_scene
    from farmcoat.render.mitsuba import to_mitsuba_dict
    from farmcoat.render.variant import set_variant

    job = load_job(job_path)
    shot = Shot(job)
    scene = build_scene(job, frame_coat(shot, 1), shot.camera(1))
    set_variant(job.render.variant)
    import mitsuba as mi

    scene_dict = to_mitsuba_dict(scene)
    t = time.perf_counter()
    # mi.render is lazy: converting the image forces the render itself.
    np.asarray(mi.render(mi.load_dict(scene_dict), spp=scene.spp, seed=scene.seed))
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        spot = trimesh.load(str(ROOT / "scenes/assets/spot.obj"), process=False, force="mesh")
        s = Surface(spot.vertices, spot.faces)
        V, F = trimesh.remesh.subdivide(s.vertices, s.faces)
        trimesh.Trimesh(V, F, process=False).export(tmp / "owl.obj")
        wide = write_job(tmp, "wide", False, WIDE, args)
        run_frame(wide, 1)  # warm-up: variant, JIT kernels, caches
        bare = min(bare_render(wide) for _ in range(2))
        records = [run_frame(wide, 1) for _ in range(2)]
        best = min(records, key=lambda r: r["seconds"])
        from farmcoat.render.variant import set_variant

        print(f"variant: {set_variant('auto')}; {args.width}x{args.height}, {args.spp} spp; body {len(V)} vertices")
        print(f"feathers: {best['feathers']['contour']['generated']} of 49 vertices")
        print(
            f"whole frame:        {best['seconds']:7.2f} s  (coat {best['coat_seconds']:.2f} s, "
            f"render+write {best['render_seconds']:.2f} s)"
        )
        print(f"bare Mitsuba:       {bare:7.2f} s  (load_dict + render of the same scene dict)")
        print(f"farmcoat overhead:  {100 * (best['seconds'] - bare) / bare:6.1f} %")
        for visible in (False, True):
            job = write_job(tmp, f"close-{visible}", visible, CLOSE, args)
            run_frame(job, 1)
            record = min((run_frame(job, 1) for _ in range(2)), key=lambda r: r["seconds"])
            count = record["feathers"]["contour"]
            print(
                f"close-up, visible_only={str(visible):5}: {count['generated']:5d} of {count['placed']} feathers, "
                f"coat {record['coat_seconds']:.2f} s, frame {record['seconds']:.2f} s"
            )


if __name__ == "__main__":
    main()
