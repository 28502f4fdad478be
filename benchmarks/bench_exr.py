"""Time EXR layouts and POV-Ray's AOV passes.

1. ``write_exr`` / ``read_exr`` of a 320x240 frame with rgba, depth, normal, feather_id and a
   CryptoFeather layer (23 channels), single-part and multi-part (best of 15).
2. ``povray.render`` of three balls of feathers over a body plane at 160x120, 16 spp, rgba alone,
   with depth, feather_id and position, and with cryptomatte too (best of 3)::

    .venv/bin/python benchmarks/bench_exr.py --threads 2

Measured 2026-12-15 (2-core machine, shared; one run, the EXR ranges over four)::

    exr single      write   66 ms (66-108)  read  19 ms (17-34)
    exr multipart   write   59 ms (59-98)   read  24 ms (19-41)
    povray rgba                            0.65 s
    povray + depth, feather_id, position   1.90 s
    povray + cryptomatte                   2.85 s

The two layouts cost about the same (the load of the shared machine moves them more than the
layout does). Each POV-Ray data pass costs a POV-Ray start, about 0.6 s here, most of it start-up
and parsing; the cryptomatte pass renders 16 times the pixels.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from farmcoat.render import cryptomatte, povray
from farmcoat.render.exr import read_exr, write_exr
from farmcoat.render.scene import Camera, Light, Material, MeshItem, Scene


def best(repeats: int, fn, *args, **kwargs) -> float:
    """The shortest of ``repeats`` timings of ``fn(*args, **kwargs)``, in seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn(*args, **kwargs)
        times.append(time.perf_counter() - start)
    return min(times)


def exr_layouts(directory: Path) -> None:
    h, w = 240, 320
    rng = np.random.default_rng(0)
    layers = {
        "rgba": rng.random((h, w, 4), dtype=np.float32),
        "depth": rng.random((h, w), dtype=np.float32),
        "normal": rng.random((h, w, 3), dtype=np.float32),
        "feather_id": rng.integers(0, 3000, (h, w)).astype(np.float32),
    }
    names = [f"coat/{i}" for i in range(3000)]
    extra, meta = cryptomatte.encode(rng.integers(-1, 3000, (h, w, 4)), names, "CryptoFeather")
    for parts in ("single", "multipart"):
        path = directory / f"{parts}.exr"
        write = best(15, write_exr, path, layers, metadata=meta, extra=extra, parts=parts)
        read = best(15, read_exr, path)
        print(f"exr {parts:10} write {write * 1000:4.0f} ms  read {read * 1000:3.0f} ms")


def balls(aovs: tuple) -> Scene:
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.35)
    meshes = [
        MeshItem(f"coat{i}", ball.vertices + c, ball.faces, Material(), feather_id=1000 * i + np.arange(320) // 80)
        for i, c in enumerate([[0.5, 0.3, 0.3], [-0.4, -0.2, -0.2], [0.0, 0.1, 0.0]])
    ]
    plane = np.array([[-3, -3, -1], [3, -3, -1], [3, 3, -1], [-3, 3, -1.0]])
    meshes.append(MeshItem("body", plane, np.array([[0, 1, 2], [0, 2, 3]]), Material()))
    cam = Camera(origin=np.array([0.5, 0.75, 2.0]), target=np.zeros(3), up=np.array([0.25, 1.0, 0.0]), fov=45.0)
    return Scene(meshes, cam, lights=[Light("constant")], width=160, height=120, spp=16, aovs=aovs)


def povray_passes(threads: int | None) -> None:
    for label, aovs in (
        ("rgba", ()),
        ("+ depth, feather_id, position", ("depth", "feather_id", "position")),
        ("+ cryptomatte", ("depth", "feather_id", "position", "cryptomatte")),
    ):
        print(f"povray {label:31} {best(3, povray.render, balls(aovs), threads=threads):.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        exr_layouts(Path(tmp))
    povray_passes(args.threads)


if __name__ == "__main__":
    main()
