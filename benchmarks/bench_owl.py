"""The owl case of the paper's Table 1: 4234 feathers of a 49-vertex template on a ~10k-vertex body.

Field n1 0.5, n2 1, k1 = k2 = 8, b 0.01, 10 neighbours (the paper's Figure 6). The paper's scripted
prototype took 625 s. Prints the time of the orientation field, of the deformation, and the scaling
of the deformation with the number of feathers, plus the peak memory of the deformation.

    .venv/bin/python benchmarks/bench_owl.py [--max-feathers 100000] [--repeat 5] [--cpu haswell]

It runs once with the kernels compiled for the host and once more in a process of its own for each
``--cpu`` (default haswell: AVX2 without AVX-512, what many farm nodes are), and writes the figures,
with the date, the CPU and the versions, to benchmarks/results/owl.json and owl.md.

Measured on the 2-core development machine (other jobs loading it at the same time: best of N runs;
CPU time is summed over threads, so about twice the wall time when both cores are free):

    before (numpy sums on a cKDTree query, commit e3556cf):
        owl 900 ms (CPU 960 ms); 1k 0.30 s, 10k 2.13 s, 100k 24.9 s (250 us a feather);
        peak memory 70.8 MiB for the owl (output 4.7 MiB), 0.37 GiB for 100k
    compiled kernels (farmcoat._kernels, commit f83e17c):
        owl 57-63 ms (CPU 113-116 ms), 115 ms while another job held a core;
        1k 0.03 s, 10k 0.28 s, 100k 2.9 s (about 28 us a feather of CPU, linear);
        peak memory 4.8 MiB for the owl, 0.11 GiB for 100k (the output itself);
        first call of a fresh install compiles for about 12 s, later processes load the cache in ~0.15 s
    2026-12-15, 2-core machine, shared; f83e17c's kernels run again beside the new ones:
        owl 55.8-57.2 ms (CPU 111-113 ms); 100k at random vertices 1.64 s
    after, 2026-12-15, 2-core machine, shared (each feather's nearby vertices gathered once and
    bucketed by distance from its root, so a point scans only the buckets that can hold its K
    nearest; the per-point and per-feather kernels compiled without reference counting; the same
    feathers bit for bit):
        owl 35.3-35.9 ms (CPU 68.6-72 ms), 54 ms while another job held a core;
        feathers at random vertices (they fall more often where the body is dense, so they cost more
        than the owl's spread ones): 1k 0.010 s, 10k 0.099 s, 100k 1.07-1.26 s (CPU 2.1-2.6 s),
        1M 21.8 s with another job on one core (CPU 21.7 s); on the idle machine, end of the session:
        1M 14.3 s (CPU 27.0 s, 14.3 us a feather), 100k 1.57 s, owl 37-53 ms (CPU 73-117 ms) over runs;
        peak memory 4.9 MiB for the owl, 0.11 GiB for 100k, 1.11 GiB for 1M (the output is 1.10 GiB);
        the first deform of a process (numba's start now falls in the field's grid) 12-22 ms
    Run by turns with f83e17c's kernels in one process (so both see the same load), the deformation
    takes 0.63-0.65 of their CPU time. Not reached: the owl at 30 ms and 1M under 10 s on this machine.
    2026-12-15, 2-core machine, shared (load average 0.8-1.5 from other jobs): a point's gathered
    vertices within its bound (about K + 2) are ranked against each other without branches instead
    of inserted one by one into a sorted list, where half of the deformation's time went on
    mispredicted branches; the same feathers bit for bit. Run by turns with the kernels before it in
    one process (best of N):
        owl 33.0 ms (CPU 65.0 ms) against 43.1 ms (CPU 86.9 ms): 0.75-0.85 of the CPU time over runs;
        100k at random vertices 0.95 s (CPU 1.88 s) against 1.25 s (CPU 2.44 s);
        1M 13.1 s (CPU 23.6 s) against 16.2 s (CPU 30.6 s), one run each;
        this script alone, under the same load: owl 35.5 ms (CPU 72.4 ms), 100k 1.10 s (CPU 2.34 s).
    Still not reached on this shared machine: the owl at 30 ms every run and 1M under 10 s.
    2026-12-15 evening, 2-core machine, another job on about one core (load average 0.6-1.8). What
    each part of a feather costs, measured by running it twice (the same feathers, one thread, CPU
    time, best of 6-15 by turns): on the owl the ranking of a point's gathered vertices 27 %, the
    sums of equations (1)-(3) 23 %, the gathering around the root 16 %, the scan of the gathered
    shells 8 %; on 50k random roots 24, 23, 16 and 14 %. The ranking's inner loop is already AVX2
    code; its cost was the branch that kept ranks below K: now every gathered vertex is written, those
    ranked K and beyond into a spare slot of the scratch. The same feathers bit for bit; by turns,
    one thread: owl 56.8 ms CPU against 60.7 ms (median 58.8 against 63.2), 50k random roots 0.72 s
    against 0.81 s. Tried and not kept (within 1 % or slower): padding the ranking loop to whole
    vectors, ranking with the loops swapped, shells of equal squared width (no square root per
    gathered vertex), gathering without a branch, scanning only the annulus of shells again.
    This script today: owl 52.9 ms (CPU 86 ms), 1M 16.8 s (CPU 32.1 s); 1M by turns with the kernels
    before, twice: 13.7 s against 17.5 s, then 15.5 s against 15.0 s: the other job decides. The
    single-thread CPU above puts the owl at about 28.5 ms and 1M at about 21 s of CPU (10.5 s) on
    two free cores; neither was seen on this machine today.
    2026-12-15, later, the machine quieter (load average 0.3-1.4). numpy asks for transparent huge
    pages for arrays of 4 MiB and up, and on this virtual machine (it hands freed memory back to its
    host) a huge page is faulted back in at about 11 s a GiB (12.6-13.1 s to write a fresh 1.1 GiB
    array), where small pages come first from memory the machine still holds (0.29-0.36 s): the big
    cases wrote their output into huge pages, 12.4-14.6 us a feather where an output already touched
    took 6.9-7.1 us. The output of farmcoat.feather.deform (and of the levels plan's feathers) now
    comes from farmcoat.buffers, which maps arrays of 64 MiB and up in small pages with MAP_POPULATE;
    the same feathers bit for bit (with NUMPY_MADVISE_HUGEPAGE=0, np.empty does as well: 7.19-7.20 s).
    By turns in one process, a pause of 3-4 s before each:
        1M 7.2-7.3 s (CPU 13.9 s) against 13.2-13.9 s (CPU 24.9-26.9 s), twice each;
        100k 0.73-0.78 s (CPU 1.41-1.48 s) against 1.45-1.51 s (CPU 2.26-2.79 s), three times each.
    This script, three runs: owl 26.0 / 28.6 / 30.4 ms (CPU 49.9-57.0 ms); 1M 12.8 s (CPU 22.2 s)
    before, then 7.76 s (CPU 14.1 s) and 7.28 s (CPU 13.8 s), 7.3 us a feather from 1k to 1M (linear);
    100k 0.73-0.75 s. Resident memory now rises by 0.11 / 1.13 GiB for 100k / 1M (the outputs are
    0.11 / 1.10 GiB; tracemalloc, used before, does not see mapped arrays).
    Then the weights' x ** 8 (the paper's k, every shipped job's) by three straight-line squares
    instead of the squaring loop with its branches (farmcoat._kernels._power, for k = 1, 2, 4, 8;
    the same products, the same feathers bit for bit). bench_kernels_ab.py against the kernels
    before: one thread, owl CPU 49.1-49.9 ms against 52.7-53.1 ms, 50k random roots 0.658-0.666 s
    against 0.683-0.704 s; two threads, 31 by turns, owl wall best 26.0 ms against 28.3 ms. This
    script, three runs: owl 25.3 / 25.6 / 25.9 ms (CPU 47.3-49.8 ms), 1M 6.92-7.84 s (CPU
    13.4-13.9 s).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import tracemalloc
from importlib import metadata
from pathlib import Path

import numba
import numpy as np
import trimesh

import farmcoat as fc
from farmcoat.coat import Surface, farthest_points

ROOT = Path(__file__).resolve().parents[1]


def owl_body() -> Surface:
    """Spot the cow subdivided once: 11.7k welded vertices, about the owl's body size."""
    mesh = trimesh.load(str(ROOT / "scenes" / "assets" / "spot.obj"), process=False, force="mesh")
    surface = Surface(mesh.vertices, mesh.faces)
    V, F = trimesh.remesh.subdivide(surface.vertices, surface.faces)
    return Surface(V, F, "spot (subdivided)")


def best_of(fn, repeat=3, cpu=False):
    """The least wall time (or, with ``cpu``, process CPU time over all threads) of ``repeat`` runs."""
    clock = time.process_time if cpu else time.perf_counter
    times = []
    for _ in range(repeat):
        t = clock()
        out = fn()
        times.append(clock() - t)
    return min(times), out


def _status_kib(field: str) -> int:
    return int(Path("/proc/self/status").read_text().split(field + ":")[1].split()[0])


def peak_rise(fn):
    """How far the process's resident memory rose above its level before ``fn`` ran (bytes; Linux:
    the peak is reset through /proc/self/clear_refs), and fn's result. Resident memory, not
    tracemalloc: large outputs are mapped by farmcoat.buffers, which tracemalloc does not see."""
    before = _status_kib("VmRSS")
    Path("/proc/self/clear_refs").write_text("5")
    out = fn()
    return (_status_kib("VmHWM") - before) * 1024, out


def measure(max_feathers: int, repeat: int) -> dict:
    """The benchmark's figures in this process (its kernels compiled for ``NUMBA_CPU_NAME``, else the
    host), printed as they come."""
    body = owl_body()
    V, F = body.vertices, body.faces
    t_orient, (T, s) = best_of(lambda: fc.orientation_field(V, F, [0, len(V) // 2], [[0, 0, -0.04], [0, -0.03, 0]]))
    t_field, field = best_of(lambda: fc.VectorField(V, body.normals, T, 0.5, 1.0, 8, 8, 0.01, neighbours=10))
    template = fc.Template.builtin("contour")
    roots = farthest_points(V, 4234)
    t_first, _ = best_of(lambda: fc.deform(field, template, roots[:1], s), repeat=1)
    t_owl, P = best_of(lambda: fc.deform(field, template, roots, s), repeat=repeat)
    t_cpu, _ = best_of(lambda: fc.deform(field, template, roots, s), repeat=repeat, cpu=True)
    print(
        f"body: {len(V)} vertices; template: {len(template.vertices)} vertices, {len(template.layers)} layers; "
        f"{numba.config.NUMBA_NUM_THREADS} threads; kernels for {target_cpu()}"
    )
    print(f"orientation field (vector heat): {t_orient * 1e3:8.1f} ms")
    print(f"vector field (grid):             {t_field * 1e3:8.1f} ms")
    print(f"first deform (compile or cache): {t_first * 1e3:8.1f} ms")
    print(
        f"owl coat, 4234 feathers:         {t_owl * 1e3:8.1f} ms   (CPU {t_cpu * 1e3:.1f} ms; paper's prototype: 625 s)"
    )
    figures = {"target": target_cpu(), "owl_ms": t_owl * 1e3, "owl_cpu_ms": t_cpu * 1e3, "scaling": {}}
    # Small enough to come from numpy's own allocations (which tracemalloc sees), often memory
    # the process already holds, which resident memory would not show.
    tracemalloc.start()
    fc.deform(field, template, roots, s)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f"peak memory of the deformation:  {peak / 2**20:8.1f} MiB  (output {P.nbytes / 2**20:.1f} MiB)")
    print("scaling (feathers at random vertices -> seconds, us per feather, CPU seconds):")
    rng = np.random.default_rng(0)
    for count in (1_000, 10_000, 100_000, 1_000_000):
        if count > max_feathers:
            break
        many = rng.integers(0, len(V), count)
        runs = repeat if count <= 10_000 else 2
        t, _ = best_of(lambda many=many: fc.deform(field, template, many, s), repeat=runs)
        cpu, _ = best_of(lambda many=many: fc.deform(field, template, many, s), repeat=1, cpu=True)
        print(f"  {count:7d}  {t:8.3f} s  {t / count * 1e6:7.1f} us  (CPU {cpu:.2f} s)")
        figures["scaling"][str(count)] = {"seconds": t, "cpu_seconds": cpu}
    for count in (100_000, 1_000_000):
        if count > max_feathers:
            break
        peak, out = peak_rise(lambda count=count: fc.deform(field, template, rng.integers(0, len(V), count), s))
        print(f"resident memory for {count // 1000}k:  +{peak / 2**30:7.2f} GiB  (output {out.nbytes / 2**30:.2f} GiB)")
        del out
    return figures


def target_cpu() -> str:
    """The CPU the kernels are compiled for: ``NUMBA_CPU_NAME``, else the host's (llvmlite's name)."""
    import llvmlite.binding

    return os.environ.get("NUMBA_CPU_NAME") or llvmlite.binding.get_host_cpu_name()


def machine() -> dict:
    """What the figures came from: the date, the host CPU (its model and llvmlite's name), the cores,
    the load average before the run and the versions."""
    import llvmlite.binding

    info = Path("/proc/cpuinfo").read_text().splitlines() if Path("/proc/cpuinfo").exists() else []
    model = next((line.split(":", 1)[1].strip() for line in info if "model name" in line), platform.processor())
    return {
        "date": datetime.date.today().isoformat(),
        "cpu": model,
        "host_cpu_name": llvmlite.binding.get_host_cpu_name(),
        "cores": os.cpu_count(),
        "load_average": os.getloadavg()[0],
        "versions": {name: metadata.version(name) for name in ("farmcoat", "numpy", "numba")},
    }


def write_results(path: Path, results: dict) -> None:
    """The figures as JSON at ``path`` and as a Markdown table beside it (``.md``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=2) + "\n")
    m = results["machine"]
    counts = sorted({c for t in results["targets"] for c in t["scaling"]}, key=int)
    lines = [
        f"Measured {m['date']} on {m['cpu']} ({m['host_cpu_name']}, {m['cores']} cores, load average "
        f"{m['load_average']:.1f} before the run); numba {m['versions']['numba']}.",
        "",
        "| kernels for | owl, 4234 feathers | owl, CPU | " + " | ".join(f"{int(c):,} feathers" for c in counts) + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in counts) + " |",
    ]
    for t in results["targets"]:
        cells = [f"{t['scaling'][c]['seconds']:.3f} s" if c in t["scaling"] else "" for c in counts]
        lines.append(f"| {t['target']} | {t['owl_ms']:.1f} ms | {t['owl_cpu_ms']:.1f} ms | " + " | ".join(cells) + " |")
    path.with_suffix(".md").write_text("\n".join(lines) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--max-feathers", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=5, help="best of this many runs (other load comes and goes)")
    ap.add_argument(
        "--cpu",
        action="append",
        default=None,
        help="also compile the kernels for this CPU (NUMBA_CPU_NAME, in a process of its own; repeatable; "
        "default: haswell, AVX2 without AVX-512); 'none' for the host alone",
    )
    ap.add_argument("--results", type=Path, default=ROOT / "benchmarks" / "results" / "owl.json")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # a child's figures, on its last line
    args = ap.parse_args()
    if args.json:
        print(json.dumps(measure(args.max_feathers, args.repeat)))
        return
    results = {"machine": machine(), "targets": [measure(args.max_feathers, args.repeat)]}
    for cpu in [c for c in (args.cpu or ["haswell"]) if c != "none"]:
        print(f"\n-- kernels compiled for {cpu} (NUMBA_CPU_NAME) --")
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "NUMBA_CPU_NAME": cpu, "NUMBA_CACHE_DIR": cache}
            argv = [sys.executable, __file__, "--json", "--max-feathers", str(args.max_feathers)]
            child = subprocess.run([*argv, "--repeat", str(args.repeat)], env=env, capture_output=True, text=True)
            print(child.stdout.rsplit("\n", 2)[0])
            if child.returncode:
                sys.exit(f"bench_owl: the run for {cpu} failed: {child.stderr.strip()}")
            results["targets"].append(json.loads(child.stdout.strip().splitlines()[-1]))
    write_results(args.results, results)
    print(f"\nfigures: {args.results} and {args.results.with_suffix('.md')}")


if __name__ == "__main__":
    main()
