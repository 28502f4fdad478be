"""A frame's peak memory, estimated from the job alone, and the refusal of a frame that would not fit.

``farmcoat validate`` (every launcher, through :func:`farmcoat.runner.prepare_shot`) calls
:func:`check_budget`: a job whose frame would need more memory than the machine has is refused in
one line, with the estimate, before any work starts, instead of being killed (or swapping the
machine to a halt) mid-frame. The estimate is linear in what the job asks for:

    peak = BASE                                    interpreter, numpy/scipy, Mitsuba and its LLVM JIT
         + BODY_VERTEX x body vertices + BODY_FACE x body faces       field, orientation solve, scene
         + COAT_VERTEX x coat vertices + COAT_FACE x coat triangles   feathers, coat mesh, scene, BVH
         + CURVE_POINT x curve control points                         barbs and strands (render.lod)
         + pixels x (PIXEL + AOV_CHANNEL x AOV channels)              film, image, EXR and PNG buffers

where the coat has, per coat, (roots placed at rest) x (template vertices or triangles): an upper
bound, since culling to the camera only removes feathers. The curves are those of the feathers
the shot's level of detail draws as barbs (:meth:`farmcoat.pipeline.Shot.lod_levels`, exact:
one choice per shot), :func:`farmcoat.barbs.curve_counts` control points each. The coefficients
were measured with ``/usr/bin/time -v farmcoat run`` of one frame (peak RSS) on jobs/demo.yaml scaled up in template
size (x13 vertices), body size (x4), image size (x16) and AOVs, on the llvm_ad_rgb variant; they
fit those runs within a few percent, and round up. ``CURVE_POINT`` comes from
``benchmarks/bench_bird.py``: 1 M strands of 11 M control points peaked at 2.5 GiB (215 bytes a
point over the base), the bird's 149k barb curves of about 1.3 M points added 0.17 GiB to its
cards' 0.97 GiB less the 184k triangles they replaced (180 bytes a point).

The limit is this machine's memory (its physical memory, or its cgroup's limit when lower). To
validate or submit, on a small machine, a job meant for a bigger render node, set
``FARMCOAT_MAX_MEMORY_GIB`` to the memory a frame may use there (in GiB); it replaces the limit.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from .errors import FarmcoatError

#: Bytes: the fixed part, and per body vertex and face, per coat vertex and triangle, per pixel and
#: per pixel and AOV channel (see the module docstring).
BASE = 300 * 2**20
BODY_VERTEX, BODY_FACE = 400, 250
COAT_VERTEX, COAT_FACE = 160, 260
CURVE_POINT = 220
PIXEL, AOV_CHANNEL = 200, 20
AOV_CHANNELS = {"depth": 1, "normal": 3, "feather_id": 1}

ENV = "FARMCOAT_MAX_MEMORY_GIB"


def gib(n: float) -> str:
    """``n`` bytes in words: ``1.3 GiB``, ``380 MiB``."""
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.0f} MiB"


def estimate(shot) -> dict:
    """A frame's peak memory from the shot's job: ``{"total": bytes, "base", "body", "coats",
    "image": bytes, "coat_vertices", "coat_faces", "pixels": counts, "per_coat": [{"name",
    "feathers", "vertices", "faces", "bytes"}], "largest": field path of the biggest part}``."""
    job, body = shot.job, shot.body
    nv, nf = len(body.rest_vertices), len(body.faces)
    per_coat = []
    for i, coat in enumerate(job.coats):
        template = shot.templates[i]
        feathers = len(shot.root_indices[i])
        vertices, faces = feathers * len(template.vertices), feathers * len(template.faces)
        curves, points = _curves(shot, i)
        per_coat.append(
            {
                "name": coat.name,
                "feathers": feathers,
                "vertices": vertices,
                "faces": faces,
                "curves": curves,
                "curve_points": points,
                "bytes": COAT_VERTEX * vertices + COAT_FACE * faces + CURVE_POINT * points,
            }
        )
    render = job.render
    pixels = render.width * render.height if render is not None else 0
    channels = sum(AOV_CHANNELS.get(a, 1) for a in render.aovs) if render is not None else 0
    parts = {
        "base": BASE,
        "body": BODY_VERTEX * nv + BODY_FACE * nf,
        "coats": sum(c["bytes"] for c in per_coat),
        "image": pixels * (PIXEL + AOV_CHANNEL * channels),
    }
    biggest = max(("body", "coats", "image"), key=parts.get)
    if biggest == "coats":
        i = max(range(len(per_coat)), key=lambda k: per_coat[k]["bytes"])
        largest = ("coats", i, "template")
    elif biggest == "image":
        largest = ("render", "width")
    else:
        largest = ("body", "mesh")
    return {
        "total": sum(parts.values()),
        **parts,
        "coat_vertices": sum(c["vertices"] for c in per_coat),
        "coat_faces": sum(c["faces"] for c in per_coat),
        "curves": sum(c["curves"] for c in per_coat),
        "curve_points": sum(c["curve_points"] for c in per_coat),
        "pixels": pixels,
        "per_coat": per_coat,
        "largest": largest,
    }


def _curves(shot, coat_index: int) -> tuple[int, int]:
    """(curves, control points) of a coat's feathers drawn as barbs by ``render.lod`` (0, 0 without)."""
    from .barbs import curve_counts
    from .job import MaterialSpec
    from .lod import BARBS, curve_settings

    render, coat = shot.job.render, shot.job.coats[coat_index]
    levels = shot.lod_levels(coat_index)
    if levels is None:
        return 0, 0
    lod = render.lod[coat.name]
    barbs, coverage = curve_settings(lod, render.coat_materials.get(coat.name, MaterialSpec()))
    curves, points = curve_counts(shot.templates[coat_index], barbs, coverage, lod.curve)
    drawn = int((levels[shot.root_indices[coat_index]] == BARBS).sum())
    return drawn * curves, drawn * points


def _cgroup_limit() -> int | None:
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except (OSError, ValueError):
            continue
        if text.isdigit() and int(text) < 2**60:
            return int(text)
    return None


def memory_limit() -> tuple[int, str]:
    """``(bytes, what)``: the memory a frame may use here, and its name in messages."""
    given = os.environ.get(ENV)
    if given is not None and given.strip():
        try:
            value = float(given)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise FarmcoatError(f"{ENV}={given[:40]!r}: must be a number of GiB > 0, e.g. 64")
        return int(value * 2**30), f"{ENV}={given.strip()}"
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not a POSIX system: no limit known
        return 2**62, "no known limit"
    cgroup = _cgroup_limit()
    limit = min(physical, cgroup) if cgroup else physical
    return limit, f"this machine's {gib(limit)}"


def describe(shot) -> str:
    """One line for ``farmcoat info``: the estimate, its parts and the limit."""
    e = estimate(shot)
    limit, what = memory_limit()
    return (
        f"memory: about {gib(e['total'])} per frame (coats {e['coat_vertices']:,} vertices and "
        f"{e['coat_faces']:,} faces"
        + (f", {e['curves']:,} curves" if e["curves"] else "")
        + f": {gib(e['coats'])}; image {gib(e['image'])}; body {gib(e['body'])}; "
        f"base {gib(e['base'])}), limit {what}"
    )


def check_budget(shot) -> dict:
    """Refuse, in one line with the estimate, a job whose frame would not fit in memory here
    (:func:`memory_limit`); return the estimate."""
    e = estimate(shot)
    limit, what = memory_limit()
    if e["total"] > limit:
        job = shot.job
        render = job.render
        image = f"image {render.width}x{render.height}: {gib(e['image'])}; " if render is not None else ""
        raise job.error(
            f"a frame would need about {gib(e['total'])} of memory (coats: {e['coat_vertices']:,} vertices and "
            f"{e['coat_faces']:,} faces: {gib(e['coats'])}; {image}body: {gib(e['body'])}), more than {what}; "
            f"make it smaller, or for a bigger render node set {ENV} to its memory in GiB",
            *e["largest"],
        )
    return e
