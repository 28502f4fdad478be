"""How long the command line takes to start: `farmcoat --help`, `--version`, `validate` of the demo,
and the fixed cost of `farmcoat frame`.

Each command runs in a fresh process (best of N wall-clock runs); `python -X importtime` then names
what `import farmcoat.cli` and `import farmcoat.runner` cost. `validate` reads the mesh and builds
the coat's placement, so its time is mostly that work, not start-up; `--help` is start-up alone.
The frame is the demo's frame 1 shrunk to 8 x 6 pixels, 1 spp and 50 feathers, so that its time is
what every `farmcoat frame` process pays before and around its own work: imports, numba's start and
cache loads, the job and mesh, the orientation field, Mitsuba's variant and scene. It runs with the
mesh cache (farmcoat.diskcache) in a folder of its own: the first run parses the mesh ("cold"), the
later ones find it ("warm", what the frames of a shot after its first pay).

    .venv/bin/python benchmarks/bench_startup.py [--repeat 5]

Measured on the 2-core development machine, 2026-12-15 (helpers running beside it):

    before (every command imported scipy, trimesh and the pipeline through farmcoat/__init__):
        farmcoat --help 1.11-1.20 s; farmcoat validate jobs/demo.yaml 1.17-1.25 s;
        import farmcoat.cli 0.99 s
    after (lazy public API, the version in farmcoat/_version.py, lazy imports in the commands):
        farmcoat --help 0.07-0.085 s; --version 0.068-0.080 s; import farmcoat.cli 0.027-0.041 s;
        farmcoat validate jobs/demo.yaml 0.88-1.21 s, of which the start-up is the 0.08 s above and the
        rest is the work itself (pydantic, trimesh and scipy imports, the mesh, the shot's checks)

    the fixed cost of `farmcoat frame` (the tiny frame), 2026-12-15, 2-core machine, shared:
        before (commit f83e17c, run again from a copy): 1.56-1.69 s; import farmcoat.runner 0.68 s
        (scipy.spatial 0.28 s through farmcoat.keys; trimesh 0.16 s through farmcoat.animation),
        numba's start on the first deform 0.18-0.30 s (it loads scipy.spatial again for the grid)
        after (no scipy.spatial: the keys' nearest vertex in numpy, the grid's cell side from its own
        search; trimesh, pygltflib and scipy.spatial imported only where used; parsed meshes kept by
        farmcoat.diskcache): 1.25-1.35 s warm, 1.57-1.79 s cold; import farmcoat.runner 0.36-0.44 s;
        validate jobs/demo.yaml 0.53 s
        Not halved. What remains, warm: Python with numpy, pydantic and the job schema 0.4 s, numba's
        import and start 0.3-0.35 s (its typing context, built on the first compiled call even when
        the code comes from the cache), potpourri3d with scipy.sparse 0.12 s, Mitsuba's import and
        variant 0.18-0.22 s (farmcoat.render), the orientation field, scene, render and writes 0.1 s
    later the same day, the demo on deform: levels (a plan of four key states), best of 5 on the
    2-core machine with nothing else running, though slower than above (the tiny field frame of the
    morning's commit, run again beside it: 1.87-2.30 s a run): field warm 1.42 s (cold 2.33 s),
    levels warm 1.51 s (cold 1.75 s; the plan's key states take only their orientation fields, not
    a vector field each, which had cost 0.17 s a state)
    a chunk, `farmcoat frame --frames 1-8` (field, the same tiny frame): 2.79 s for the eight, 0.35 s a
    frame, where eight processes pay 1.50 s each: after the chunk's first frame each further one
    costs about 0.18 s (the managers' chunked tasks, `farmcoat export --opencue/--deadline --chunk
    N`, now run one process a chunk)
    later, 2026-12-15 afternoon (2-core machine, shared), the demo's coat now also untangled:
    field warm 1.58 s, levels warm 1.59 s (cold 2.21 s), the chunk of eight 1.83 s (0.23 s a
    frame). Where the warm field frame's 2.06 s under cProfile go: Mitsuba's set_variant 0.54 s,
    of which 0.33 s is Mitsuba registering its Python AD integrators (prb and the others, each
    rewritten by @dr.syntax through inspect.getsource and ast at import; the wheel's LLVM variants
    are all AD variants, so farmcoat cannot skip it without patching Mitsuba), numba loading its
    cached kernels and building its typing context 0.34 s, the job schema (pydantic) 0.39 s, the
    runner's other imports 0.26 s, the coat and the render themselves under 0.1 s. Still not halved.
    later, 2026-12-15 evening (2-core machine, another job on about one core): this machine's shell
    sets PYTHONDONTWRITEBYTECODE, and an editable install gets no bytecode from pip, so every frame
    process compiled farmcoat's 49 modules from source. scripts/setup.sh (and this script) now write
    it: by turns, ten each, 1.54 s against 1.64 s (best), CPU 1.80 s against 1.92 s. Then, two
    series of this script: field warm 1.34 s (2.10 s in a series under heavier load), levels warm
    1.46 s, the chunk of eight 1.88 s (0.24 s a frame). Sampled with pyinstrument (wall), the field
    frame's parts: numba 0.58 s (its import 0.18 s, and 0.40 s on the first compiled call even from
    the cache: numba builds its typing and target contexts, importing its numpy support and, to see
    whether BLAS is there, scipy.linalg), Mitsuba 0.35 s (import 0.15 s, variant 0.20 s), the job
    schema 0.22 s (of which numpy 0.09 s), potpourri3d with scipy.sparse 0.17 s, YAML and the shot
    0.08 s, the coat and render themselves under 0.1 s. numba, Mitsuba, scipy, numpy and pydantic
    starting take over 1.1 s of the 1.34 s, so halving it means not starting one of them in a frame
    process; chunks (``--frames``, the managers' ``--chunk N``) pay it once for many frames.
    Then a levels frame whose plan is in the disk cache stopped solving its key states' orientation
    fields (four vector heat solves on the demo; a digest of the keys stands for them in the plan's
    hash) and importing scipy.sparse.linalg (0.04 s alone): the tiny levels frame, warm, by turns
    with the code before, sixteen each: 1.21 s against 1.30 s (best), 1.37 s against 1.43 s
    (median), CPU 1.47 s against 1.56 s.
    Later, 2026-12-15, the machine quieter (load average 0.3-0.9): f83e17c's tree run again beside
    this one, by turns, ten each (its tiny frame as its options then allowed: field, no stem limit or
    untangling to turn off): 1.00 s against 1.27 s (best), 1.02 s against 1.30 s (median), CPU 1.26 s
    against 1.52 s. This script: field warm 1.07 s (cold 1.40 s), levels warm 1.12 s (cold 1.51 s),
    the chunk of eight 1.45 s (0.18 s a frame). Where the warm field frame's time goes, stamped in
    the process: Python's start 0.1 s; importing farmcoat.runner 0.26 s (the job schema with numpy
    and pydantic 0.175 s, potpourri3d with scipy.sparse 0.09 s); numba's import 0.1 s and its first
    call 0.19 s; the shot 0.05 s; Mitsuba's import and variant 0.17 s; the coat, the render and the
    writes 0.1 s. 0.79 of the f83e17c process, not half: what is left is those libraries starting.
    numpy's huge pages (NUMPY_MADVISE_HUGEPAGE, now off in farmcoat's commands) make no difference
    here: 1.049 s against 1.052 s by turns.
    The floor, now printed as "the libraries a frame starts, alone" (a process that starts only
    numpy, pydantic, potpourri3d with scipy.sparse, numba with one cached kernel call, and Mitsuba's
    variant): 0.87 s, best of 7, beside 1.10 s for the warm field frame in the same series. Half of
    f83e17c's 1.27 s would be 0.64 s, below that floor: a frame process that starts these libraries
    cannot be halved; only leaving one of them out of it (numba, most of all) could.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FARMCOAT = Path(sys.executable).with_name("farmcoat")


#: The demo's frame 1, small enough that its own work is negligible, on deform: field (what the
#: figures before the demo moved to deform: levels measured) and as the job has it (levels, whose
#: plan of four key states the warm runs load from the cache).
TINY_FRAME = ["--frame", "1", "--set", "render.width=8", "--set", "render.height=6", "--set", "render.spp=1"]
TINY_FRAME += ["--set", "coats.0.roots.count=50", "--set", "quality=null"]  # the demo measures its coat
FIELD = ["--set", "coats.0.deform=field", "--set", "coats.0.max_stem=null", "--set", "coats.0.untangle=false"]


#: What every field frame process starts, and nothing of farmcoat's own work: numpy, pydantic,
#: potpourri3d with scipy.sparse, numba with one of farmcoat's kernels loaded from its cache (the
#: first call builds numba's typing and target contexts), Mitsuba's variant. The floor under the
#: frame's fixed cost while those libraries are in the process.
LIBRARIES = (
    "import numpy, pydantic, potpourri3d, scipy.sparse; "
    "from farmcoat import _kernels; from farmcoat.render.variant import set_variant; "
    "V = numpy.random.default_rng(0).normal(size=(64, 3)); N = V / numpy.linalg.norm(V, axis=1)[:, None]; "
    "T = numpy.cross(N, [0.0, 0.0, 1.0]); _kernels.build_grid(V, N, T, T, 10, 1, 1, 1, 1, 0.5, 1e-6); "
    "set_variant('auto')"
)


def best_of(command: list[str], repeat: int, env: dict[str, str] | None = None) -> float:
    return min(timed(command, env) for _ in range(repeat))


def timed(command: list[str], env: dict[str, str] | None = None) -> float:
    t0 = time.perf_counter()
    subprocess.run(command, cwd=ROOT, check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


def import_cost(module: str) -> float:
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", f"import {module}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stderr
    last = [line for line in out.splitlines() if line.rstrip().endswith(module)][-1]
    return int(last.split("|")[1]) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    # As scripts/setup.sh leaves it: farmcoat's bytecode written, whether or not this process may write.
    subprocess.run([sys.executable, "-m", "compileall", "-q", "farmcoat"], cwd=ROOT, check=True, capture_output=True)
    for name, command in [
        ("farmcoat --help", [str(FARMCOAT), "--help"]),
        ("farmcoat --version", [str(FARMCOAT), "--version"]),
        ("farmcoat validate jobs/demo.yaml", [str(FARMCOAT), "validate", "jobs/demo.yaml"]),
    ]:
        print(f"{name:36s} {best_of(command, args.repeat):6.3f} s")
    for module in ("farmcoat.cli", "farmcoat.runner"):
        print(f"{'import ' + module + ' (importtime)':36s} {import_cost(module):6.3f} s")
    seconds = best_of([sys.executable, "-c", LIBRARIES], args.repeat)
    print(f"{'the libraries a frame starts, alone':36s} {seconds:6.3f} s")
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "FARMCOAT_CACHE": str(Path(tmp) / "cache")}
        for mode, extra in (("field", FIELD), ("levels", [])):
            out = str(Path(tmp) / mode)
            frame = [str(FARMCOAT), "frame", "jobs/demo.yaml", "--out", out, *TINY_FRAME, *extra]
            print(f"{'farmcoat frame, tiny, ' + mode + ' (cold)':36s} {timed(frame, env):6.3f} s")
            print(f"{'farmcoat frame, tiny, ' + mode + ' (warm)':36s} {best_of(frame, args.repeat, env):6.3f} s")
        # A farm task's chunk: eight frames in one process pay the start-up once.
        chunk = [str(FARMCOAT), "frame", "jobs/demo.yaml", "--out", str(Path(tmp) / "chunk"), *TINY_FRAME[2:], *FIELD]
        seconds = best_of([*chunk, "--frames", "1-8"], args.repeat, env)
        print(f"{'farmcoat frame --frames 1-8, field':36s} {seconds:6.3f} s  ({seconds / 8:.3f} s a frame)")


if __name__ == "__main__":
    main()
