"""The cost of the disk cache's digest on a large entry (farmcoat.diskcache).

One array of ``--mb`` MB (100 by default; a levels plan takes tens of MB) in a cache folder of its
own: the SHA-256 of its bytes alone; a store (a miss) against ``np.savez``; a hit (read, checked
and hashed as it is read) against ``np.load`` of the array ``np.savez`` wrote (a hit before entries
had a digest). Each is the best of ``--repeat`` runs, taken in turns so that a busy machine slows
each alike.

    .venv/bin/python benchmarks/bench_diskcache.py [--mb 100] [--repeat 5]

Measured on the 2-core machine, shared with four other builds (load average 5), 100 MB:

    sha256 of the bytes alone          0.17 s
    store, with the digest (after)     0.51 s
    np.savez (before)                  0.22 s
    hit, checked (after)               0.29 s
    np.load, unchecked (before)        0.17 s

so the digest adds about 0.1 s to a hit on 100 MB (a hash in turn with each 4 MiB read, while it is
in the processor's cache) and about 0.3 s to a store, which follows a computation that takes longer.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mb", type=int, default=100, help="the entry's size in MB (default 100)")
    parser.add_argument("--repeat", type=int, default=5, help="runs of each, the best kept (default 5)")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench-diskcache-"))
    os.environ["FARMCOAT_CACHE"] = str(folder)
    from farmcoat import diskcache

    a = np.random.default_rng(0).random(args.mb * 10**6 // 8)
    key, plain = "0" * 64, folder / "plain.npz"

    def store() -> None:
        (folder / f"{key}.npz").unlink(missing_ok=True)
        diskcache.cached_arrays(key, lambda: {"x": a})

    def hit() -> None:
        def compute() -> dict[str, np.ndarray]:
            raise AssertionError("a miss")

        diskcache.cached_arrays(key, compute, ("x",))

    def load() -> None:
        with np.load(plain) as stored:
            stored["x"]

    cases = {
        "sha256 of the bytes alone": lambda: hashlib.sha256(a.data).digest(),
        "store, with the digest (after)": store,
        "np.savez (before)": lambda: np.savez(plain, x=a),
        "hit, checked (after)": hit,
        "np.load, unchecked (before)": load,
    }
    best = dict.fromkeys(cases, float("inf"))
    for _ in range(args.repeat):
        for name, run in cases.items():
            start = time.perf_counter()
            run()
            best[name] = min(best[name], time.perf_counter() - start)
    for name, seconds in best.items():
        print(f"{name:34s} {seconds:.2f} s")


if __name__ == "__main__":
    main()
