"""How long the command line takes to start: `farmcoat --help`, `--version`, and `validate` of the demo.

Each command runs in a fresh process (best of N wall-clock runs); `python -X importtime` then names
what `import farmcoat.cli` costs. `validate` reads the mesh and builds the coat's placement, so its
time is mostly that work, not start-up; `--help` is start-up alone.

    .venv/bin/python benchmarks/bench_startup.py [--repeat 5]

Measured on the 2-core development machine, 2026-12-15 (helpers running beside it):

    before (every command imported scipy, trimesh and the pipeline through farmcoat/__init__):
        farmcoat --help 1.11-1.20 s; farmcoat validate jobs/demo.yaml 1.17-1.25 s;
        import farmcoat.cli 0.99 s
    after (lazy public API, the version in farmcoat/_version.py, lazy imports in the commands):
        farmcoat --help 0.07-0.085 s; --version 0.068-0.080 s; import farmcoat.cli 0.027-0.041 s;
        farmcoat validate jobs/demo.yaml 0.88-1.21 s, of which the start-up is the 0.08 s above and the
        rest is the work itself (pydantic, trimesh and scipy imports, the mesh, the shot's checks)
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FARMCOAT = Path(sys.executable).with_name("farmcoat")


def best_of(command: list[str], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(command, cwd=ROOT, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return min(times)


def import_cost() -> float:
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", "import farmcoat.cli"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stderr
    last = [line for line in out.splitlines() if line.rstrip().endswith("farmcoat.cli")][-1]
    return int(last.split("|")[1]) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    for name, command in [
        ("farmcoat --help", [str(FARMCOAT), "--help"]),
        ("farmcoat --version", [str(FARMCOAT), "--version"]),
        ("farmcoat validate jobs/demo.yaml", [str(FARMCOAT), "validate", "jobs/demo.yaml"]),
    ]:
        print(f"{name:36s} {best_of(command, args.repeat):6.3f} s")
    print(f"{'import farmcoat.cli (importtime)':36s} {import_cost():6.3f} s")


if __name__ == "__main__":
    main()
