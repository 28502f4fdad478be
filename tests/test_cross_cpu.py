"""A shot's plan and a frame's coats are the same on any CPU.

A ``deform: levels`` plan is made once per shot of discrete choices (slots, ``max_stem``,
``untangle``) that hang on the last bits of its inputs, and every farm node must make the same
ones. Each case (:data:`CASES`) is computed in a subprocess under a knob that makes this machine
compute as another CPU would (:data:`KNOBS`), and compared with the same case computed without one:

* ``OPENBLAS_CORETYPE=Prescott`` and ``=Haswell``: OpenBLAS's kernels for an old SSE3 CPU and for
  an AVX2 one (a BLAS product's bits depend on the kernel, e.g. on its fused multiply-adds; here
  the default is Haswell's, on an AVX-512 machine SkylakeX's);
* ``NPY_DISABLE_CPU_FEATURES``: numpy's own loops without their AVX2 (and AVX-512) versions;
* ``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA``: libm's ``sin``, ``exp``, ``atan2``... without
  their FMA versions, as on an x86-64 before 2013 (potpourri3d's orientation field calls them);
* ``NUMBA_CPU_NAME=generic``: farmcoat's numba kernels compiled for a plain x86-64 (no AVX, no
  FMA), in a numba cache of their own.

Each subprocess plans for itself (no disk cache) on one thread. The test asserts the same roots
kept and feather vertices within :data:`RELATIVE` of the coat's extent, and prints what differs.
Measured (2026-12-22, AMD EPYC, llvmlite's host CPU ``znver1``: AVX2, no AVX-512): under each knob
but glibc's every array of every plan and coat is the same bit for bit (the demo's 2326 feathers at
these frames). Under glibc's the orientation field differs in its last bits (up to 2.8e-15), so do
the plans' heights and lambda; in the demo 25 of 227948 foot points change face (ties: the same
point on an edge, found from the other face) and its feathers move by at most 1.2e-15, the same
roots kept. ``test_the_demo_golden_passes_on_an_old_cpu`` renders the demo's goldens with its plan
made on Prescott's BLAS, numpy's baseline and libm without FMA at once: 0 pixels differ.

The module takes 403 s on this machine's 2 cores shared with other sessions (load about 3), 6.8
minutes of CPU, about 3 of them numba compiling its kernels for a plain x86-64: some 3.5 minutes on
2 idle cores (with the usual kernels already in numba's cache, as after any earlier test).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
JOBS = ROOT / "jobs"

#: Feather vertices may differ by this much times the bounding diagonal of the coat's feathers.
RELATIVE = 1e-9

#: name: (job, overrides, frame). The demo as its goldens plan it (``max_stem``, ``untangle``, the
#: back's keys moving between frames 1 and 4: two key states), at frame 2, which follows the plan
#: from the state of frame 1; a small levels coat of the same kinds on the pine cone (its keys
#: moving: two states, frame 2 between); the scales in field mode; and the folding wing, a skinned
#: glTF body, posed at its last frame (its contour coat in field mode: a levels plan of it takes 90 s).
CASES = {
    "demo": ("demo.yaml", {"render": None, "frames": "1,4"}, 2),
    "cone-levels": (
        "scales.yaml",
        {
            "render": None,
            "frames": "1,3",
            "coats.0.deform": "levels",
            "coats.0.max_stem": 0.5,
            "coats.0.untangle": True,
            "coats.0.keys.1.curve": [
                {"frame": 1, "direction": [0, 1, 0], "length": 2.0},
                {"frame": 3, "direction": [0.5, 1, 0], "length": 1.6},
            ],
        },
        2,
    ),
    "scales": ("scales.yaml", {"render": None}, 1),
    "wing": (
        "wingfold.yaml",
        {
            "render": None,
            "frames": "48",
            "coats.0.deform": "field",
            "coats.0.max_stem": None,
            "coats.0.untangle": False,
        },
        48,
    ),
}


def _numpy_dispatch() -> tuple[list[str], dict]:
    """numpy's runtime-dispatched CPU features and the features this CPU has."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # numpy 1.x
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    return list(__cpu_dispatch__), dict(__cpu_features__)


def _numpy_disable() -> str:
    """The value of ``NPY_DISABLE_CPU_FEATURES`` that turns off every dispatched feature this CPU
    has (numpy 2.4: ``X86_V3``, AVX2 and FMA3; ``X86_V4``, AVX-512, where there is one); numpy
    refuses to disable a feature the CPU lacks."""
    dispatch, features = _numpy_dispatch()
    return " ".join(f for f in dispatch if features.get(f))


#: name: (extra environment, cases). The default computes every case, each knob the ones it is
#: compared on: the demo (40 s) where OpenBLAS's kernels are those of a CPU that is not this one's
#: kind, the small cases (10 s) elsewhere; numba compiling for a plain x86-64 the levels case only
#: (its kernels compile in 170 s; the field's would take 60 s more). Last, the demo's goldens are
#: rendered with its plan computed on an old CPU, all of the knobs that need no compiling at once
#: (:func:`test_the_demo_golden_passes_on_an_old_cpu`).
KNOBS = {
    "default": ({}, list(CASES)),
    "openblas-prescott": ({"OPENBLAS_CORETYPE": "Prescott"}, ["demo", "scales", "wing"]),
    "openblas-haswell": ({"OPENBLAS_CORETYPE": "Haswell"}, ["cone-levels", "scales", "wing"]),
    "numpy-baseline": ({"NPY_DISABLE_CPU_FEATURES": _numpy_disable()}, ["cone-levels", "scales", "wing"]),
    "libm-without-fma": ({"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA"}, ["cone-levels", "scales"]),
    "numba-generic": ({"NUMBA_CPU_NAME": "generic"}, ["cone-levels"]),
}


# -- the subprocess ----------------------------------------------------------------------------------
def _openblas_core() -> str | None:
    """The kernels OpenBLAS (numpy's) chose, e.g. ``Haswell``; None where it does not say."""
    import ctypes

    for lib in sorted((Path(np.__file__).resolve().parent.parent / "numpy.libs").glob("*openblas*")):
        dll = ctypes.CDLL(str(lib))
        for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
            get = getattr(dll, name, None)
            if get is not None:
                get.restype = ctypes.c_char_p
                return get().decode()
    return None


def compute(out: Path, names: list[str]) -> None:
    """Write to ``out`` (.npz) each case's plan arrays, and each coat's roots and feathers at the
    case's frame, under ``case/``; and ``info``, what this process ran on (JSON)."""
    import numba

    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot, frame_coat

    arrays = {}
    for name in names:
        job, overrides, frame = CASES[name]
        shot = Shot(load_job(JOBS / job, overrides))
        arrays[f"{name}/body"] = shot.body.vertices_at(frame)
        for i in range(len(shot.job.coats)):
            plan = shot.plan(i)
            for key, value in (vars(plan) if plan is not None else {}).items():
                if isinstance(value, np.ndarray):
                    arrays[f"{name}/plan{i}.{key}"] = value
        for i, grown in enumerate(frame_coat(shot, frame).grown):
            arrays[f"{name}/roots{i}"] = grown.roots
            arrays[f"{name}/feathers{i}"] = grown.feathers
    dispatch, features = _numpy_dispatch()
    info = {
        "numba_cpu": numba.config.CPU_NAME or "host",
        "numpy_dispatch": [f for f in dispatch if features.get(f)],
        "openblas": _openblas_core(),
    }
    np.savez(out, info=np.array(json.dumps(info)), **arrays)


# -- the test ---------------------------------------------------------------------------------------
def _environment(extra: dict, cache: Path | str = "off") -> dict:
    """This process's environment with ``extra`` on top, for a subprocess that imports this
    checkout's farmcoat and runs one thread, with the disk cache ``cache``: "off", or a folder of
    its own, so that it computes its plans itself rather than load those of a process without the
    knob."""
    return {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]),
        "FARMCOAT_CACHE": str(cache),
        "FARMCOAT_THREADS": "1",
        "NUMBA_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        **extra,
    }


def _run(command: list[str], env: dict) -> tuple[subprocess.CompletedProcess, float]:
    """Run this Python on ``command``: the finished process and the seconds it took."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, *command], env=env, capture_output=True, text=True, timeout=600)
    return done, time.perf_counter() - start


#: An old x86-64 CPU, the knobs that need no compiling at once: OpenBLAS's SSE3 kernels, numpy's
#: baseline loops, libm without FMA.
OLD_CPU = {
    key: value
    for knob in ("openblas-prescott", "numpy-baseline", "libm-without-fma")
    for key, value in KNOBS[knob][0].items()
    if value
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    """Every knob's cases, and the demo's goldens rendered and checked on :data:`OLD_CPU`, two
    subprocesses at a time, the slowest first: {knob or "golden": (finished process, seconds, its
    .npz)}."""
    tmp = tmp_path_factory.mktemp("cross-cpu")
    jobs = {}
    for knob, (extra, names) in KNOBS.items():
        env = _environment(extra)
        if "NUMBA_CPU_NAME" in extra:  # its kernels beside, not over, the usual ones
            env["NUMBA_CACHE_DIR"] = str(tmp / "numba-generic")
        jobs[knob] = ([__file__, str(tmp / f"{knob}.npz"), *names], env, tmp / f"{knob}.npz")
    # (a cache of its own: the plan computed once under the knobs, then loaded by its frames' workers)
    golden = [str(ROOT / "tests" / "goldens" / "regenerate.py"), "--check", "demo", "--out", str(tmp / "golden")]
    jobs["golden"] = (golden, _environment(OLD_CPU, tmp / "golden-cache"), None)
    order = ["numba-generic", "default", "golden"]
    with ThreadPoolExecutor(2) as pool:
        futures = {name: pool.submit(_run, *jobs[name][:2]) for name in order + [k for k in jobs if k not in order]}
        return {name: (*future.result(), jobs[name][2]) for name, future in futures.items()}


def _computed(runs, knob: str):
    """Knob ``knob``'s arrays (``numpy.load``), its subprocess having succeeded."""
    done, _, out = runs[knob]
    assert done.returncode == 0, f"{knob}: exit {done.returncode}\n{done.stderr[-3000:]}"
    return np.load(out)


def _differences(reference, other, names) -> list[str]:
    """Per case, how ``other``'s arrays differ from ``reference``'s (empty when bit for bit)."""
    lines = []
    for key in sorted(k for k in other.files if k.split("/")[0] in names):
        a, b = reference[key], other[key]
        if a.shape != b.shape:
            lines.append(f"{key}: shape {b.shape}, not {a.shape}")
        elif not np.array_equal(a, b):
            off = np.abs(a - b).max() if a.dtype.kind == "f" else "-"
            lines.append(f"{key}: {np.count_nonzero(a != b)} of {a.size} differ (largest {off})")
    return lines


@pytest.mark.parametrize("knob", [k for k in KNOBS if k != "default"])
def test_plans_and_coats_are_the_same_under_another_cpu(runs, knob):
    extra, names = KNOBS[knob]
    reference, other = _computed(runs, "default"), _computed(runs, knob)
    info, base = json.loads(str(other["info"])), json.loads(str(reference["info"]))
    if "NPY_DISABLE_CPU_FEATURES" in extra and not extra["NPY_DISABLE_CPU_FEATURES"]:
        pytest.skip("numpy dispatches no feature on this CPU: its baseline is all it runs")
    # The knob took: the subprocess ran as the other CPU would.
    if "NUMBA_CPU_NAME" in extra:
        assert info["numba_cpu"] == "generic", info
    if "NPY_DISABLE_CPU_FEATURES" in extra:
        assert info["numpy_dispatch"] == [] and base["numpy_dispatch"], (info, base)
    if extra.get("OPENBLAS_CORETYPE") == "Prescott" and base["openblas"] is not None:
        assert info["openblas"] != base["openblas"], (info, base)
    for name in names:
        if "OPENBLAS_CORETYPE" in extra:
            # Posing a body is products and sums in a fixed order (farmcoat.geometry.times_columns),
            # not BLAS's: the same bits whatever kernels OpenBLAS picks.
            assert np.array_equal(other[f"{name}/body"], reference[f"{name}/body"]), f"{knob}: {name}: body moved"
        coats = sorted({k.split("/")[1] for k in other.files if k.startswith(f"{name}/roots")})
        assert coats, f"{knob}: {name}: no coats"
        for roots in coats:
            i = roots.removeprefix("roots")
            assert np.array_equal(other[f"{name}/roots{i}"], reference[f"{name}/roots{i}"]), (
                f"{knob}: {name}: coat {i} kept other roots: {len(other[f'{name}/roots{i}'])} feathers, "
                f"{len(reference[f'{name}/roots{i}'])} without the knob"
            )
            a, b = reference[f"{name}/feathers{i}"], other[f"{name}/feathers{i}"]
            extent = float(np.linalg.norm(a.reshape(-1, 3).max(axis=0) - a.reshape(-1, 3).min(axis=0)))
            assert a.shape == b.shape and np.abs(a - b).max() <= RELATIVE * extent, (
                f"{knob}: {name}: coat {i}'s feathers differ by {np.abs(a - b).max():.3g} "
                f"(limit {RELATIVE:g} of {extent:.4g})"
            )
    differences = _differences(reference, other, names)
    seconds = runs[knob][1]
    print(
        f"{knob} ({extra}, ran on {info}, {seconds:.0f} s):",
        "bit for bit" if not differences else "",
        *differences,
        sep="\n  ",
    )


def test_the_demo_golden_passes_on_an_old_cpu(runs):
    # The render itself (Dr.Jit's LLVM kernels) is this CPU's: tests/goldens/README.md measures
    # another CPU's code generation.
    done, seconds, _ = runs["golden"]
    assert done.returncode == 0, f"{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    assert "PASS: 2 frames, 0 failed" in done.stdout, done.stdout
    print(f"on {OLD_CPU} ({seconds:.0f} s):", done.stdout, sep="\n")


if __name__ == "__main__":
    compute(Path(sys.argv[1]), sys.argv[2:])
