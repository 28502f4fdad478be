"""Coat quality of every example job, field-line against rigid placement (../shared/LAYERS.md's table),
the wing fold frame by frame, and the time to measure the demo coat (farmcoat.measure).

Per job (its first frame, the whole coat: the render section and its camera culling are dropped, so
the POV-Ray job needs no povray): feathers, intersecting feather pairs for `deform: field` and
`deform: rigid`, % of feathers in a pair (field), % of feather vertices inside the body in the outer
3/4 of each feather (field / rigid), bald % (field). Several coats: one row each, then the pairs
between them. The wing fold: field-line pairs per frame (range over the frames), and pops (tip
motion in the root frame, in feather lengths, frame to frame).

    .venv/bin/python benchmarks/bench_quality.py [--jobs demo,quills] [--frames 1-48] [--quick]

Figures on this machine (2 cores shared with other work), 2026-12-15; F: `deform: field`
(field-line), R: `deform: rigid`, L: feather lengths:

    | case | feathers | pairs F | pairs R | in a pair F | inside 3/4 F / R | inside all F / R | depth F (L) | bald F |
    | --- | --- | --- | --- | --- | --- | --- | --- | --- |
    | bunny / fur (frame 1) | 5095 | 15833 | 15611 | 97.4 % | 3.73 % / 31.0 % | 7.93 % / 33.2 % | 0.901 | 11.1 % |
    | bunny: the body is open (223 boundary edges) | | | | | | | | |
    | cow / contour (frame 1) | 2903 | 10354 | 11717 | 90.1 % | 2.03 % / 26.0 % | 2.69 % / 25.6 % | 0.581 | 4.5 % |
    | demo / contour (frame 1) | 2930 | 8007 | 9693 | 79.5 % | 0.97 % / 22.5 % | 1.34 % / 21.3 % | 0.190 | 8.4 % |
    | elephant / fur (frame 0) | 6034 | 6905 | 11001 | 68.9 % | 0.10 % / 28.8 % | 2.95 % / 31.0 % | 0.104 | 37.7 % |
    | povray / contour (frame 1) | 2930 | 8007 | 9693 | 79.5 % | 0.97 % / 22.5 % | 1.34 % / 21.3 % | 0.190 | 8.4 % |
    | quills / quills (frame 1) | 967 | 0 | 1192 | 0.0 % | 0.00 % / 8.9 % | 0.00 % / 13.9 % | 0.000 | 41.4 % |
    | quills / fur (frame 1) | 2562 | 631 | 2013 | 20.3 % | 2.78 % / 26.4 % | 6.79 % / 28.9 % | 0.097 | 41.4 % |
    | quills / quills x fur | - | 826 (0 shared root) | 4337 (852) | - | - | - | - | - |
    | scales / scales (frame 1) | 320 | 533 | 1394 | 92.2 % | 0.00 % / 0.0 % | 0.00 % / 0.0 % | 0.000 | 1.9 % |
    | wingfold / contour (frame 1) | 2880 | 10551 | 19257 | 83.2 % | 0.00 % / 16.5 % | 0.00 % / 14.6 % | 0.000 | 6.2 % |
    | wingfold / flight (frame 1) | 39 | 12 | 96 | 48.7 % | 0.00 % / 0.0 % | 0.00 % / 0.0 % | 0.000 | 6.2 % |
    | wingfold / contour x flight | - | 384 (0 shared root) | 284 (39) | - | - | - | - | - |

    | wing fold, F | feathers | pairs a frame | inside 3/4 | pop max (L) | pop p99 (L) | pops > 0.1 L | frames |
    | --- | --- | --- | --- | --- | --- | --- | --- |
    | wingfold / contour, frames 1-48 (48) | 2880 | 8726-10551 | 0.00-0.71 % | 1.702 (frame 43) | 0.040 | 179 | 39 |
    | wingfold / flight, frames 1-48 (48) | 39 | 2-58 | 0.00-0.00 % | 0.157 (frame 10) | 0.143 | 7 | 5 |
    | wingfold / contour x flight | - | 283-384 | - | - | - | - | - |
    | wingfold: bald 6.0-6.2 %; measured in 0.81 s a frame | | | | | | | |

    measuring the demo coat (2930 feathers, frame 1): 1.07 s (best of 3, after compile); whole benchmark 89 s

    Against ../shared/LAYERS.md: every pair count, % in a pair and the demo's, quills' and scales'
    inside figures agree exactly; the bunny's inside 3.73 % (LAYERS.md 3.71 %). Pops are defined
    here as tip motion in the root frame over 0.1 feather lengths (LAYERS.md: over 5x the usual
    step and 0.05 lengths: 147, up to 0.69), so those figures differ by definition. The demo coat
    measured in 0.57-1.07 s over several runs (other work sharing the cores); the first call of a
    fresh checkout compiles the kernels for about 20-40 s.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from farmcoat import measure, quality

ROOT = Path(__file__).resolve().parents[1]
#: Table headers (F: deform field, the field-line feathers; R: deform rigid).
H1 = (
    "| case | feathers | pairs F | pairs R | in a pair F | inside 3/4 F / R | inside all F / R | depth F (L) | bald F |"
)
H2 = "| wing fold, F | feathers | pairs a frame | inside 3/4 | pop max (L) | pop p99 (L) | pops > 0.1 L | frames |"


def first_frame(path: Path) -> int:
    from farmcoat.job import load_job

    return load_job(path, {"render": None}).frame_list()[0]


def job_rows(path: Path) -> list[str]:
    """Rows of the table for one job (frame: its first)."""
    frame = first_frame(path)
    field = quality.measure_job(path, frames=[frame], deform="field")[0]
    rigid = quality.measure_job(path, frames=[frame], deform="rigid")[0]
    rows = []
    for f, r in zip(field.coats, rigid.coats):
        rows.append(
            f"| {path.stem} / {f.name} (frame {frame}) | {f.feathers} | {f.pairs} | {r.pairs} | "
            f"{f.feathers_in_pair_percent:.1f} % | "
            f"{f.outer_inside_percent:.2f} % / {r.outer_inside_percent:.1f} % | "
            f"{f.inside_percent:.2f} % / {r.inside_percent:.1f} % | {f.worst_depth:.3f} | "
            f"{100 * field.bald:.1f} % |"
        )
    for x, y in zip(field.cross, rigid.cross):
        rows.append(
            f"| {path.stem} / {x['a']} x {x['b']} | - | {x['pairs']} ({x['shared_root_pairs']} shared root) | "
            f"{y['pairs']} ({y['shared_root_pairs']}) | - | - | - | - | - |"
        )
    if field.open:
        rows.append(f"| {path.stem}: the body is open ({field.boundary_edges} boundary edges) | | | | | | | | |")
    return rows


def fold_rows(frames: list[int]) -> list[str]:
    """The wing fold, field-line, frame by frame: per coat, pairs range and pops."""
    qs = quality.measure_job(ROOT / "jobs" / "wingfold.yaml", frames=frames, deform="field")
    rows = []
    for i, name in enumerate(c.name for c in qs[0].coats):
        pairs = [q.coats[i].pairs for q in qs]
        inside = [q.coats[i].outer_inside_percent for q in qs]
        pops = [q.coats[i].pops for q in qs if q.coats[i].pops is not None]
        at = max((q for q in qs if q.coats[i].pops is not None), key=lambda q: q.coats[i].pops.max).frame
        rows.append(
            f"| wingfold / {name}, frames {frames[0]}-{frames[-1]} ({len(frames)}) | "
            f"{qs[0].coats[i].feathers} | "
            f"{min(pairs)}-{max(pairs)} | {min(inside):.2f}-{max(inside):.2f} % | "
            f"{max(p.max for p in pops):.3f} (frame {at}) | {max(p.p99 for p in pops):.3f} | "
            f"{sum(p.count for p in pops)} | {sum(1 for p in pops if p.count)} |"
        )
    cross = [q.cross[0]["pairs"] for q in qs] if qs[0].cross else []
    if cross:
        rows.append(
            f"| wingfold / {qs[0].cross[0]['a']} x {qs[0].cross[0]['b']} | - | "
            f"{min(cross)}-{max(cross)} | - | - | - | - | - |"
        )
    bald = [100 * q.bald for q in qs]
    rows.append(
        f"| wingfold: bald {min(bald):.1f}-{max(bald):.1f} %; measured in "
        f"{sum(q.seconds for q in qs) / len(qs):.2f} s a frame | | | | | | | |"
    )
    return rows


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
    args = ap.parse_args()
    names = args.jobs.split(",") if args.jobs else sorted(p.stem for p in (ROOT / "jobs").glob("*.yaml"))
    t0 = time.perf_counter()
    t_demo, n_demo = demo_time(1 if args.quick else 3)
    print(f"{H1}")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in names:
        for row in job_rows(ROOT / "jobs" / f"{name}.yaml"):
            print(row, flush=True)
    frames = parse_frames(args.frames)
    if args.quick:
        frames = frames[::8]
    print()
    print(f"{H2}")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for row in fold_rows(frames):
        print(row, flush=True)
    print()
    print(
        f"measuring the demo coat ({n_demo} feathers, frame 1): {t_demo:.2f} s (best of {1 if args.quick else 3}, "
        f"after compile); whole benchmark {time.perf_counter() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
