"""The wing fold (jobs/wingfold.yaml, `deform: field`) with the field's cutoff hard (FIELD.md's exact
K nearest sums) and smooth (the K nearest tapered to 0 at the (K+1)-th distance, so the field is
continuous where the K nearest set changes): pairs per frame (range) and pops (tip motion in the
root's skin frame, in feather lengths, frame to frame), as bench_quality.py's wing fold rows.

    .venv/bin/python benchmarks/bench_cutoff.py [--frames 1-48]

Printed on 2026-12-15, 2-core machine, shared (frames 1-48, 91 s in all):

    | wing fold | feathers | pairs a frame | inside 3/4 | pop max (L) | pop p99 (L) | pops > 0.1 L | frames |
    | cutoff hard | | | | | | | |
    | F: contour, frames 1-48 (48) | 2880 | 8726-10551 | 0.00-0.71 % | 1.700 (frame 43) | 0.048 | 188 | 39 |
    | F: flight, frames 1-48 (48) | 39 | 2-58 | 0.00-0.00 % | 0.158 (frame 10) | 0.144 | 7 | 5 |
    | F: contour x flight | - | 283-384 | - | - | - | - | - |
    | F: bald 6.0-6.2 %; measured in 0.70 s a frame | | | | | | | |
    | cutoff smooth | | | | | | | |
    | F: contour, frames 1-48 (48) | 2880 | 8480-10194 | 0.00-0.71 % | 1.694 (frame 43) | 0.053 | 174 | 33 |
    | F: flight, frames 1-48 (48) | 39 | 2-51 | 0.00-0.00 % | 0.097 (frame 32) | 0.066 | 0 | 0 |
    | F: contour x flight | - | 295-395 | - | - | - | - | - |
    | F: bald 6.1-6.3 %; measured in 0.80 s a frame | | | | | | | |

So the K nearest set changing is one source of pops but not the large ones: smooth removes the
flight coat's 7 and 14 of the contour coat's 188; the contour coat's worst pop (1.7 L at frame 43)
is the same in both, so it has another cause (not a change of the K nearest set). The owl's deformation (bench_owl.py's
body and roots, best of 5, one process, by turns): hard 77.2 / 77.8 ms, smooth 87.1 / 83.2 ms.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_quality import H2, fold_rows  # noqa: E402

from farmcoat.frameranges import parse_frames  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", default="1-48", help="wing fold frames (default 1-48)")
    args = ap.parse_args()
    frames = parse_frames(args.frames)
    t0 = time.perf_counter()
    print(H2)
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for cutoff in ("hard", "smooth"):
        overrides = {f"coats.{i}.field.cutoff": cutoff for i in range(2)}
        print(f"| cutoff {cutoff} | | | | | | | |", flush=True)
        for row in fold_rows(frames, "field", overrides):
            print(row, flush=True)
    print(f"whole benchmark {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
