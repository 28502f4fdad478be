"""Issue 9, the fuzz part for files: bad meshes (OBJ/PLY/OFF/STL), EXRs and glTFs generated from a
fixed seed. Each is answered by the library loader within a few seconds with one FarmcoatError
line naming the file, never another exception; a sample of the meshes also goes through
``farmcoat coat`` (exit 2, one line on stderr, no traceback, nothing written)."""

from __future__ import annotations

import random
import time
import tracemalloc

import pytest

from farmcoat.animation import load_body
from farmcoat.render.exr import read_exr

from . import fuzz_cases
from .helpers import KEYS, assert_cli_bad, assert_one_line, invoke, run_cli

LIMIT_S = 5.0
LIMIT_BYTES = 512 * 2**20


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """{kind: [(name, bytes)]} from the fixed seed."""
    rng = random.Random(fuzz_cases.SEED)
    tmp = tmp_path_factory.mktemp("fuzz-seed")
    return {
        "mesh": fuzz_cases.mesh_cases(rng),
        "exr": fuzz_cases.exr_cases(rng, tmp),
        "gltf": fuzz_cases.gltf_cases(rng),
    }


def test_enough_cases(cases):
    assert len(cases["mesh"]) + len(cases["exr"]) + len(cases["gltf"]) >= 50
    assert len(cases["mesh"]) >= 50 and len(cases["exr"]) >= 20 and len(cases["gltf"]) >= 30
    names = [n for kind in cases.values() for n, _ in kind]
    assert len(names) == len(set(names))


def _answer(loader, path):
    tracemalloc.start()
    start = time.monotonic()
    try:
        loader(path)
    except BaseException as exc:  # noqa: BLE001 - judged below
        error = exc
    else:
        error = None
    finally:
        elapsed = time.monotonic() - start
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert error is not None, f"{path.name}: loaded without complaint"
    assert_one_line(error, path.name)
    assert elapsed < LIMIT_S, f"{path.name}: {elapsed:.1f} s"
    assert peak < LIMIT_BYTES, f"{path.name}: {peak / 2**20:.0f} MiB"
    return str(error)


@pytest.mark.parametrize("kind, loader", [("mesh", load_body), ("exr", read_exr), ("gltf", load_body)])
def test_every_bad_file_is_one_line(tmp_path, cases, kind, loader):
    failures = []
    for name, data in cases[kind]:
        path = tmp_path / name
        path.write_bytes(data)
        try:
            _answer(loader, path)
        except AssertionError as exc:
            failures.append(f"{name}: {exc}")
        except BaseException as exc:  # noqa: BLE001
            failures.append(f"{name}: {type(exc).__name__}: {exc}")
    assert not failures, "\n".join(failures)


def test_cli_coat_in_process_for_every_mesh(tmp_path, cases):
    keys = tmp_path / "keys.yaml"
    keys.write_text(KEYS)
    failures = []
    for name, data in cases["mesh"]:
        mesh = tmp_path / name
        mesh.write_bytes(data)
        out = tmp_path / "coat.ply"
        code, stdout, stderr = invoke("coat", mesh, "--keys", keys, "--out", out)
        try:
            assert_cli_bad(code, stderr, name)
            assert not out.exists()
        except AssertionError as exc:
            failures.append(f"{name}: {exc}")
    assert not failures, "\n".join(failures)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_cli_coat_subprocess_sample(tmp_path, cases):
    """The installed command, in a process of its own, for a sample of the meshes (a process
    start costs seconds): exit 2, exactly one line on stderr, nothing written."""
    keys = tmp_path / "keys.yaml"
    keys.write_text(KEYS)
    sample = random.Random(fuzz_cases.SEED).sample(cases["mesh"], 5)
    sample += [c for c in cases["mesh"] if c[0] in ("huge-obj.obj", "flipped-0.ply", "lying-count.off")]
    for name, data in sample:
        mesh = tmp_path / name
        mesh.write_bytes(data)
        code, stdout, stderr = run_cli("coat", mesh, "--keys", keys, "--out", tmp_path / "coat.ply")
        assert_cli_bad(code, stderr, name)
        assert not (tmp_path / "coat.ply").exists()
