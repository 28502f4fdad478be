"""Coat quality of every example job in the three deform modes (field-line, rigid, levels; the table
of ../shared/LAYERS.md extended), closed bodies no job was tuned on, the wing fold frame by frame in
field and levels, and the time to measure the demo coat (farmcoat.measure).

Per job (its first frame, the whole coat: the render section and its camera culling are dropped, so
the POV-Ray job needs no povray): feathers; intersecting feather pairs for `deform: field`, `rigid`
and `levels`; % of feathers in a pair; % of feather vertices inside the body in the outer 3/4 of
each feather and in all of it; the worst penetration (feather lengths); bald %; the time of
`frame_coat` (best of 3) and, for levels, of the per-shot plans. Several coats: one row each, then
the pairs between them. The wing fold: pairs per frame (range over the frames), and pops (tip
motion in the root's skin frame, in feather lengths, frame to frame).

    .venv/bin/python benchmarks/bench_quality.py [--jobs demo,quills] [--frames 1-48] [--quick]
    .venv/bin/python benchmarks/bench_quality.py --max-stem 0.5 [--untangle] [--jobs ...]   # levels with max_stem only

After `untangle` (2026-12-15, afternoon; bench_quality.md's last table): L for the jobs with their own
levels settings (demo, spot, povray, wing fold contour) has 0 pairs and 0.00 % inside, bald 10.4-11.6 %
against field's 6.2-8.4 %; the wing fold's contour coat 0 pairs and no pop over 0.1 L in all 48 frames.

Figures on this machine (2 cores shared with other work), 2026-12-15, in full in
benchmarks/bench_quality.md (F: `deform: field`, R: `rigid`, L: `levels`). In short, pairs F / R / L:
demo 8007 / 9693 / 2693 (inside 1.34 / 21.3 / 0.20 %), bunny 15833 / 15611 / 2113, cow 10354 /
11717 / 7354, elephant 6905 / 11001 / 391, scales 533 / 1394 / 3, the bird's contour coat 243497 /
243974 / 38112, sphere, bumpy sphere, torus and random blob 3-14 / 10-25 / 0; the wing fold's
contour coat 8726-10551 pairs a frame and 188 pops over 0.1 L (max 1.70) for F, 415-810 and 26
(max 0.385) for L. Levels' frame_coat is 0.5-0.9x field's; its plans take 0.4-77 s once per shot
(timed as built later: 0.6-36 s, the bird's six 155 s).

    Before this session's changes to levels (same machine, 2026-12-15 morning): demo L 3786 pairs,
    0.15 % inside; the wing fold's contour coat in levels 466-1093 pairs a frame and 1.1-1.5 s a frame
    (the clearance's KD-tree pair search), pops not measured; the bird's six plans 415 s. The pops of
    field were measured in the coat's U, T frame then (179 over 0.1 L, max 1.70); in the skin frame
    they are 188, max 1.70: the metric change does not flatter field.

    Against ../shared/LAYERS.md: every field and rigid pair count, % in a pair and the demo's,
    quills' and scales' inside figures agree exactly; the bunny's inside 3.73 % (LAYERS.md 3.71 %).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import trimesh

from farmcoat import measure, quality

ROOT = Path(__file__).resolve().parents[1]
MODES = ("field", "rigid", "levels")
#: Table headers (F: deform field, the field-line feathers; R: deform rigid; L: deform levels).
H1 = (
    "| case | feathers | pairs F / R / L | in a pair F / L | inside 3/4 F / R / L | inside all F / L "
    "| depth F / L (L) | bald F / L | coat s F / L (plan s) |"
)
H2 = "| wing fold | feathers | pairs a frame | inside 3/4 | pop max (L) | pop p99 (L) | pops > 0.1 L | frames |"
H3 = "| body (not tuned for) | feathers | pairs F / R / L | inside all F / R / L | bald F / L |"


def first_frame(path: Path) -> int:
    from farmcoat.job import load_job

    return load_job(path, {"render": None}).frame_list()[0]


def coat_seconds(path: Path, frame: int, mode: str) -> tuple[float, float]:
    """(best of 3 frame_coat seconds, the shot's per-shot preparation: the levels plans, built
    anew with the disk cache off, since measuring the job has stored them) at ``frame``."""
    from farmcoat.diskcache import ENV
    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot, frame_coat
    from farmcoat.quality import deform_overrides

    job = load_job(path, {"render": None})
    job = load_job(path, {"render": None, **deform_overrides(job, mode)})
    shot = Shot(job, frames=[frame])
    before = os.environ.get(ENV)
    os.environ[ENV] = "off"
    try:
        t = time.perf_counter()
        for i in range(len(job.coats)):
            shot.plan(i)
        plan = time.perf_counter() - t
    finally:
        if before is None:
            del os.environ[ENV]
        else:
            os.environ[ENV] = before
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        frame_coat(shot, frame)
        best = min(best, time.perf_counter() - t)
    return best, plan


def job_rows(path: Path) -> list[str]:
    """Rows of the table for one job (frame: its first)."""
    frame = first_frame(path)
    q = {mode: quality.measure_job(path, frames=[frame], deform=mode)[0] for mode in MODES}
    (tf, _), (tl, plan) = coat_seconds(path, frame, "field"), coat_seconds(path, frame, "levels")
    rows = []
    for f, r, lv in zip(q["field"].coats, q["rigid"].coats, q["levels"].coats):
        rows.append(
            f"| {path.stem} / {f.name} (frame {frame}) | {f.feathers} | {f.pairs} / {r.pairs} / {lv.pairs} | "
            f"{f.feathers_in_pair_percent:.1f} / {lv.feathers_in_pair_percent:.1f} % | "
            f"{f.outer_inside_percent:.2f} / {r.outer_inside_percent:.1f} / {lv.outer_inside_percent:.2f} % | "
            f"{f.inside_percent:.2f} / {lv.inside_percent:.2f} % | {f.worst_depth:.3f} / {lv.worst_depth:.3f} | "
            f"{100 * q['field'].bald:.1f} / {100 * q['levels'].bald:.1f} % | {tf:.3f} / {tl:.3f} ({plan:.1f}) |"
        )
    for x, y, z in zip(q["field"].cross, q["rigid"].cross, q["levels"].cross):
        rows.append(
            f"| {path.stem} / {x['a']} x {x['b']} | - | {x['pairs']} / {y['pairs']} / {z['pairs']} "
            f"({x['shared_root_pairs']} / {y['shared_root_pairs']} / {z['shared_root_pairs']} shared root) "
            "| - | - | - | - | - | - |"
        )
    if q["field"].open:
        rows.append(f"| {path.stem}: the body is open ({q['field'].boundary_edges} boundary edges) | | | | | | | | |")
    return rows


def fold_rows(frames: list[int], mode: str, overrides: dict | None = None) -> list[str]:
    """The wing fold in one deform mode, frame by frame: per coat, pairs range and pops
    (``overrides``: ``--set`` values for the job, e.g. the field's cutoff)."""
    qs = quality.measure_job(ROOT / "jobs" / "wingfold.yaml", frames=frames, overrides=overrides, deform=mode)
    tag = {"field": "F", "rigid": "R", "levels": "L"}[mode]
    rows = []
    for i, name in enumerate(c.name for c in qs[0].coats):
        pairs = [q.coats[i].pairs for q in qs]
        inside = [q.coats[i].outer_inside_percent for q in qs]
        pops = [q.coats[i].pops for q in qs if q.coats[i].pops is not None]
        at = max((q for q in qs if q.coats[i].pops is not None), key=lambda q: q.coats[i].pops.max).frame
        rows.append(
            f"| {tag}: {name}, frames {frames[0]}-{frames[-1]} ({len(frames)}) | "
            f"{qs[0].coats[i].feathers} | "
            f"{min(pairs)}-{max(pairs)} | {min(inside):.2f}-{max(inside):.2f} % | "
            f"{max(p.max for p in pops):.3f} (frame {at}) | {max(p.p99 for p in pops):.3f} | "
            f"{sum(p.count for p in pops)} | {sum(1 for p in pops if p.count)} |"
        )
    cross = [q.cross[0]["pairs"] for q in qs] if qs[0].cross else []
    if cross:
        rows.append(
            f"| {tag}: {qs[0].cross[0]['a']} x {qs[0].cross[0]['b']} | - | {min(cross)}-{max(cross)} "
            "| - | - | - | - | - |"
        )
    bald = [100 * q.bald for q in qs]
    rows.append(
        f"| {tag}: bald {min(bald):.1f}-{max(bald):.1f} %; measured in "
        f"{sum(q.seconds for q in qs) / len(qs):.2f} s a frame | | | | | | | |"
    )
    return rows


def untuned_bodies() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Closed bodies no example job was tuned on: a sphere, a bumpy sphere, a torus, a random blob."""
    sphere = trimesh.creation.icosphere(subdivisions=3)
    V = sphere.vertices
    bumpy = V * (1 + 0.15 * np.sin(3 * V[:, :1]) * np.cos(2 * V[:, 1:2]))
    rng = np.random.default_rng(7)
    waves = sum(
        a * np.sin(V @ rng.normal(size=3) * k + rng.uniform(0, 6.3))
        for a, k in zip((0.25, 0.12, 0.06), (1.5, 3.0, 5.0))
    )
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.4, major_sections=48, minor_sections=24)
    return {
        "sphere": (V, sphere.faces),
        "bumpy sphere": (bumpy, sphere.faces),
        "torus": (torus.vertices, torus.faces),
        "random blob": (V * (1 + waves[:, None]), sphere.faces),
    }


def body_rows(count: int = 160) -> list[str]:
    """Each untuned body with ``count`` contour feathers from two keys, in the three modes."""
    from farmcoat.coat import CoatInputs, Roots, Surface, grow
    from farmcoat.feather import Template

    rows = []
    for name, (V, F) in untuned_bodies().items():
        surface = Surface(V, F)
        base = dict(
            template=Template.builtin("contour"),
            key_vertices=np.array([0, 40]),
            key_vectors=np.array([[0, 0, -1.0], [1.0, 0.2, 0.0]]),
            n1=0.3,
            n2=0.05,
            k1=8,
            k2=8,
            b=0.01,
            roots=Roots("count", count),
            scale=0.3,
        )
        figures = {}
        for mode in MODES:
            spec = CoatInputs(**base, deform=mode)
            g = grow(surface, spec)  # levels: grow builds the plan on this (rest) pose
            t = spec.template
            pairs = len(measure.feather_pairs(g.feathers, t.faces, t.base))
            outer = np.delete(np.arange(g.feathers.shape[1]), t.base)
            inside = 100 * measure.inside_fraction(V, F, g.feathers[:, outer].reshape(-1, 3))
            bound = float(np.ptp(g.feathers, axis=1).max())
            bald = 100 * measure.bald_fraction(V, F, [(g.feathers, t.faces)], bound)
            figures[mode] = (pairs, inside, bald, len(g.roots))
        f, r, lv = (figures[m] for m in MODES)
        rows.append(
            f"| {name} | {f[3]} | {f[0]} / {r[0]} / {lv[0]} | {f[1]:.2f} / {r[1]:.2f} / {lv[1]:.2f} % | "
            f"{f[2]:.1f} / {lv[2]:.1f} % |"
        )
    return rows


def stem_rows(path: Path, max_stem: float, untangle: bool = False) -> list[str]:
    """Rows for one job with every coat on ``deform: levels`` and ``max_stem`` (and ``untangle``):
    feathers kept of placed, pairs, inside, bald (its first frame)."""
    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot

    n = len(load_job(path, {"render": None}).coats)
    ov = {**{f"coats.{i}.deform": "levels" for i in range(n)}, **{f"coats.{i}.max_stem": max_stem for i in range(n)}}
    ov.update({f"coats.{i}.untangle": True for i in range(n) if untangle})
    frame = first_frame(path)
    q = quality.measure_job(path, frames=[frame], overrides=ov)[0]
    placed = Shot(load_job(path, {"render": None}), frames=[frame]).root_indices
    return [
        f"| {path.stem} / {c.name} (frame {frame}) | {c.feathers} of {len(p)} | {c.pairs} | "
        f"{c.inside_percent:.2f} % | {100 * q.bald:.1f} % |"
        for c, p in zip(q.coats, placed)
    ]


def demo_time(repeat: int = 3) -> tuple[float, int]:
    """Best of ``repeat`` measurements of the demo coat at frame 1 (the coat grown once)."""
    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot, frame_coat

    coats = frame_coat(Shot(load_job(ROOT / "jobs" / "demo.yaml", {"render": None}), frames=[1]), 1)
    measure.measure_frame(coats)  # compile, or load the cache
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        measure.measure_frame(coats)
        best = min(best, time.perf_counter() - t)
    return best, len(coats.grown[0].roots)


def main():
    from farmcoat.frameranges import parse_frames

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", help="comma-separated job names (default: every jobs/*.yaml)")
    ap.add_argument("--frames", default="1-48", help="the wing fold's frames (default 1-48)")
    ap.add_argument("--quick", action="store_true", help="the wing fold every 8th frame only, demo timed once")
    ap.add_argument("--max-stem", type=float, help="only the table of every coat on levels with this max_stem")
    ap.add_argument("--untangle", action="store_true", help="with --max-stem: and untangle: true")
    args = ap.parse_args()
    names = args.jobs.split(",") if args.jobs else sorted(p.stem for p in (ROOT / "jobs").glob("*.yaml"))
    if args.max_stem is not None:
        also = ", untangle" if args.untangle else ""
        print(f"| levels, max_stem {args.max_stem:g}{also} | feathers kept | pairs | inside | bald |")
        print("| --- | --- | --- | --- | --- |")
        for name in names:
            for row in stem_rows(ROOT / "jobs" / f"{name}.yaml", args.max_stem, args.untangle):
                print(row, flush=True)
        return
    t0 = time.perf_counter()
    t_demo, n_demo = demo_time(1 if args.quick else 3)
    print(f"{H1}")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in names:
        for row in job_rows(ROOT / "jobs" / f"{name}.yaml"):
            print(row, flush=True)
    print()
    print(f"{H3}")
    print("| --- | --- | --- | --- | --- |")
    for row in body_rows():
        print(row, flush=True)
    frames = parse_frames(args.frames)
    if args.quick:
        frames = frames[::8]
    print()
    print(f"{H2}")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for mode in ("field", "levels"):
        for row in fold_rows(frames, mode):
            print(row, flush=True)
    print()
    print(
        f"measuring the demo coat ({n_demo} feathers, frame 1): {t_demo:.2f} s (best of {1 if args.quick else 3}, "
        f"after compile); whole benchmark {time.perf_counter() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
