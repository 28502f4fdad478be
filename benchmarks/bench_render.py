"""Time a coat-sized Mitsuba render: variant start-up, scene build and rendering, separately.

The scene is a synthetic coat: ``--feathers`` small curved ``rows x cols`` grid meshes (default 4000
feathers of 7 x 7 = 49 vertices, 72 triangles each, merged into one mesh with per-face feather ids)
standing on a sphere body, lit by a sky and a sun::

    .venv/bin/python benchmarks/bench_render.py                      # 640x480, 64 spp, llvm_ad_rgb
    .venv/bin/python benchmarks/bench_render.py --spp 16 --threads 2 --aovs
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
import trimesh

from farmcoat.render import mitsuba as fm
from farmcoat.render.scene import Camera, Light, Material, MeshItem, Scene
from farmcoat.render.variant import set_thread_count, set_variant


def coat(feathers: int, rows: int = 7, cols: int = 7, seed: int = 0) -> MeshItem:
    """``feathers`` curved grid feathers on the unit sphere, one mesh with per-face feather ids."""
    rng = np.random.default_rng(seed)
    k = np.arange(feathers) + 0.5
    phi, z = k * np.pi * (3.0 - np.sqrt(5.0)), 1.0 - 2.0 * k / feathers  # golden-spiral roots
    r = np.sqrt(1.0 - z**2)
    normal = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    tangent = np.cross(normal, [0.0, 0.0, 1.0]) + 1e-9
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    side = np.cross(normal, tangent)
    u = np.linspace(0.0, 1.0, rows)[:, None]  # along the feather
    v = np.linspace(-0.5, 0.5, cols)[None, :]  # across it
    length = 0.25 * (1 + 0.2 * rng.standard_normal(feathers))
    lift = 0.3 * u**2  # feathers curl away from the body towards their tip
    local = (u * length[:, None, None])[..., None] * (tangent[:, None, None] * 0.95 + normal[:, None, None] * 0.3)
    local = local + (0.06 * v * (1 - 0.5 * u))[None, ..., None] * side[:, None, None]
    local = local + (lift * length[:, None, None])[..., None] * normal[:, None, None]
    vertices = (normal[:, None, None] * 1.001 + local).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    a = (i * cols + j).ravel()
    quad = np.stack([a, a + cols, a + cols + 1, a, a + cols + 1, a + 1], axis=1).reshape(-1, 3)
    faces = (quad[None] + (np.arange(feathers) * rows * cols)[:, None, None]).reshape(-1, 3)
    ids = np.repeat(np.arange(feathers), len(quad))
    return MeshItem(
        "coat",
        vertices,
        faces,
        Material("principled", (0.45, 0.3, 0.15), roughness=0.6, variation=0.3, seed=seed),
        feather_id=ids,
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--feathers", type=int, default=4000)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--variant", default="llvm_ad_rgb")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--aovs", action="store_true", help="also time the depth/normal/feather_id pass")
    args = p.parse_args()

    t0 = time.perf_counter()
    variant = set_variant(args.variant)
    set_thread_count(args.threads)
    import drjit as dr
    import mitsuba as mi

    t_variant = time.perf_counter() - t0

    body = trimesh.creation.icosphere(subdivisions=5)
    feathers = coat(args.feathers)
    scene = Scene(
        [MeshItem("body", body.vertices, body.faces, Material("diffuse", (0.3, 0.2, 0.1))), feathers],
        Camera(np.array([0.0, 0.6, 3.4]), np.array([0.0, 0.0, 0.0]), fov=45.0),
        lights=[Light("constant", radiance=(0.4, 0.45, 0.5)), Light("directional", direction=(-1, -1, -1))],
        width=args.width,
        height=args.height,
        spp=args.spp,
        aovs=("depth", "normal", "feather_id") if args.aovs else (),
    )
    triangles = sum(len(m.faces) for m in scene.meshes)

    t0 = time.perf_counter()
    d = fm.to_mitsuba_dict(scene)
    t_dict = time.perf_counter() - t0
    t0 = time.perf_counter()
    mscene = mi.load_dict(d)
    t_load = time.perf_counter() - t0

    timings = []
    for _ in range(2):  # the first render includes compiling the kernel, the second reuses it
        t0 = time.perf_counter()
        img = np.array(mi.render(mscene, spp=scene.spp, seed=scene.seed))
        timings.append(time.perf_counter() - t0)

    print(f"variant          {variant} ({dr.thread_count()} threads)")
    print(
        f"scene            {args.feathers} feathers + body = {triangles} triangles, "
        f"{args.width}x{args.height}, {args.spp} spp"
    )
    print(f"variant init     {t_variant:8.3f} s")
    print(f"to_mitsuba_dict  {t_dict:8.3f} s")
    print(f"load_dict        {t_load:8.3f} s")
    print(f"render (1st)     {timings[0]:8.3f} s")
    print(
        f"render (2nd)     {timings[1]:8.3f} s   "
        f"{args.width * args.height * args.spp / timings[1] / 1e6:.2f} M samples/s"
    )
    print(f"peak memory      {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:8.0f} MiB")
    print(f"coverage         {float((img[..., 3] > 0).mean()):.2f} of pixels")
    if args.aovs:
        t0 = time.perf_counter()
        layers = fm._data_pass(mi, mscene, scene)
        t_data = time.perf_counter() - t0
        print(f"data pass        {t_data:8.3f} s   ({len(np.unique(layers['feather_id'])) - 1} feathers seen)")


if __name__ == "__main__":
    main()
