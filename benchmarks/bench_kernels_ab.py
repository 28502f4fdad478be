"""The field kernels by turns against another revision's: the owl (and feathers at random roots)
deformed alternately by this tree's ``farmcoat._kernels`` and by REV's, in one process, so that both
see the same load. On a shared machine a change of a few percent shows only this way: wall times of
one command vary by 30-50 % between runs there.

    .venv/bin/python benchmarks/bench_kernels_ab.py REV [--repeat 15] [--random 50000] [--threads 1]

REV's ``farmcoat/_kernels.py`` (from git) is compiled once into a folder of its own under the
temporary directory (numba caches it there for the next run). Times are the process's CPU time
(``--threads 1``: one thread, so CPU is that thread's time) and wall time, best and median of
``--repeat`` runs by turns; the script also says whether the two give the same feathers bit for bit.

Measured on the 2-core development machine, 2026-12-15 evening, another job on about one core
(load average 0.8-1.2), against 973eb47 (the kernels before the ranking's branch went); the same
feathers bit for bit in every case:

    one thread:  owl CPU best 52.7 ms (median 54.8) against 57.0 ms (60.5);
                 50k at random roots CPU best 0.72 s against 0.82 s
    two threads, 31 by turns, three series: owl CPU best 53.9-67.2 ms against 57.4-63.6 ms (lower
                 in two of three), wall best 30.4-38.8 ms against 33.4-35.8 ms: the other job
                 decides the wall time

Later the same day, the machine quieter, against the kernels before x ** 8 became three squares
(the same feathers bit for bit): one thread, owl CPU best 49.1 / 49.9 ms against 52.7 / 53.1 ms,
50k at random roots 0.658 / 0.666 s against 0.683 / 0.704 s (two series); two threads, 31 by
turns: owl wall best 26.0 ms against 28.3 ms, 50k 0.352 s against 0.364 s.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_owl import owl_body  # this script's folder is on the path when it runs

import farmcoat as fc
import farmcoat.field as field_module
from farmcoat.coat import farthest_points

ROOT = Path(__file__).resolve().parents[1]


def kernels_at(rev: str):
    """REV's farmcoat/_kernels.py as a module of its own (its relative imports made absolute)."""
    sha = subprocess.run(["git", "rev-parse", rev], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    text = subprocess.run(
        ["git", "show", f"{sha}:farmcoat/_kernels.py"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    folder = Path(tempfile.gettempdir()) / f"farmcoat-kernels-{sha[:12]}"
    folder.mkdir(exist_ok=True)
    path = folder / f"kernels_{sha[:12]}.py"
    text = text.replace("from .", "from farmcoat.")
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the git revision whose kernels to compare with")
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--random", type=int, default=50_000, help="feathers at random roots (0: none)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    os.environ["FARMCOAT_THREADS"] = str(args.threads)
    body = owl_body()
    V, F = body.vertices, body.faces
    T, s = fc.orientation_field(V, F, [0, len(V) // 2], [[0, 0, -0.04], [0, -0.03, 0]])
    template = fc.Template.builtin("contour")
    cases = {"owl": farthest_points(V, 4234)}
    if args.random:
        cases[f"{args.random // 1000}k random"] = np.random.default_rng(0).integers(0, len(V), args.random)
    sides = {"this tree": field_module._compiled(), args.rev: kernels_at(args.rev)}
    fields = {}
    for name, module in sides.items():
        field_module._compiled = lambda module=module: module
        fields[name] = fc.VectorField(V, body.normals, T, 0.5, 1.0, 8, 8, 0.01, neighbours=10)
        fc.deform(fields[name], template, cases["owl"][:10], s)  # compile or load, outside the timing
    for case, roots in cases.items():
        times = {name: ([], []) for name in sides}
        out = {}
        for _ in range(args.repeat if case == "owl" else max(3, args.repeat // 3)):
            for name, module in sides.items():
                field_module._compiled = lambda module=module: module
                c, w = time.process_time(), time.perf_counter()
                out[name] = fc.deform(fields[name], template, roots, s)
                times[name][0].append(time.process_time() - c)
                times[name][1].append(time.perf_counter() - w)
        same = np.array_equal(*out.values())
        for name, (cpu, wall) in times.items():
            best, median, fastest = min(cpu) * 1e3, statistics.median(cpu) * 1e3, min(wall) * 1e3
            print(f"{case:12s} {name:12s} CPU best {best:8.1f} ms (median {median:8.1f}), wall best {fastest:8.1f} ms")
        print(f"{case:12s} the same feathers bit for bit: {same}")


if __name__ == "__main__":
    main()
