"""Shared helpers of the adversarial suite: one-line errors, the CLI, tiny valid inputs to break."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from farmcoat.errors import FarmcoatError

ROOT = Path(__file__).resolve().parents[2]
FARMCOAT = ROOT / ".venv" / "bin" / "farmcoat"
KEYS = "keys:\n  - vertex: 0\n    curve: [{frame: 1, direction: [0, 0, -1], length: 0.1}]\n"


def assert_one_line(exc: BaseException, *needles: str) -> str:
    """``exc`` is a FarmcoatError whose message is one line containing every needle."""
    assert isinstance(exc, FarmcoatError), f"{type(exc).__name__}: {exc}"
    text = str(exc)
    assert "\n" not in text and "\r" not in text and text.strip(), repr(text)
    assert "Traceback" not in text
    for needle in needles:
        assert str(needle) in text, f"{needle!r} not in {text!r}"
    return text


def raises_one_line(fn, *needles: str) -> str:
    """Call ``fn()``; it must raise a one-line FarmcoatError containing every needle."""
    try:
        fn()
    except FarmcoatError as exc:
        return assert_one_line(exc, *needles)
    except BaseException as exc:  # noqa: BLE001 - any other exception is the failure being tested
        pytest.fail(f"expected FarmcoatError, got {type(exc).__name__}: {exc}")
    pytest.fail("expected FarmcoatError, nothing was raised")


def invoke(*args):
    """The CLI in-process (as tests/test_cli.py does): ``(exit code, stdout, stderr)``."""
    from farmcoat.cli import main

    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def run_cli(*args, timeout: float = 120, cwd=None):
    """The installed ``farmcoat`` command in a subprocess: ``(exit code, stdout, stderr)``."""
    exe = [str(FARMCOAT)] if FARMCOAT.exists() else [sys.executable, "-m", "farmcoat.cli"]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    proc = subprocess.run([*exe, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env)
    return proc.returncode, proc.stdout, proc.stderr


def assert_cli_bad(code: int, stderr: str, *needles: str) -> None:
    """Exit 2, exactly one line on stderr naming every needle, no traceback."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert code == 2, (code, stderr)
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr, stderr
    for needle in needles:
        assert str(needle) in lines[0], (needle, stderr)


def sphere(subdivisions: int = 1):
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def write_obj(path, V, F) -> Path:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(V, dtype=float).tolist()]
    lines += ["f " + " ".join(str(int(i) + 1) for i in f) for f in F]
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def exr_bytes(tmp_path, h: int = 32, w: int = 40, seed: int = 0) -> bytes:
    """A small valid RGBA EXR (ZIP, half) as bytes."""
    from farmcoat.render.exr import write_exr

    rng = np.random.default_rng(seed)
    path = Path(tmp_path) / f".valid-{seed}-{h}x{w}.exr"
    write_exr(path, {"rgba": rng.random((h, w, 4), dtype=np.float32)})
    data = path.read_bytes()
    path.unlink()
    return data


def set_data_window(data: bytes, x1: int, y1: int, x0: int = 0, y0: int = 0) -> bytes:
    """``data`` (an EXR) with its dataWindow attribute claiming ``(x0, y0)-(x1, y1)``."""
    key = b"dataWindow\0box2i\0"
    at = data.index(key) + len(key)
    (size,) = struct.unpack_from("<i", data, at)
    assert size == 16
    return data[: at + 4] + struct.pack("<4i", x0, y0, x1, y1) + data[at + 20 :]


def tetra_gltf(buffer_uri: str | None = "data", *, bin_name: str = "tetra.bin"):
    """A minimal valid glTF document (dict) of a tetrahedron and its buffer bytes.

    ``buffer_uri``: "data" embeds the buffer as a base64 data URI; any other string is used as
    the URI as it is (the caller writes the bytes, e.g. to ``bin_name``)."""
    import base64
    import json

    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype="<f4")
    indices = np.array([0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3], dtype="<u2")
    blob = positions.tobytes() + indices.tobytes()
    uri = (
        ("data:application/octet-stream;base64," + base64.b64encode(blob).decode())
        if buffer_uri == "data"
        else buffer_uri
    )
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": len(blob), **({"uri": uri} if uri is not None else {})}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 24},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 1]},
            {"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"},
        ],
    }
    json.dumps(doc)
    return doc, blob


def write_gltf(path, doc) -> Path:
    import json

    Path(path).write_text(json.dumps(doc))
    return Path(path)


SPOT = ROOT / "scenes" / "assets" / "spot.obj"

JOB = """\
name: {name}
frames: {frames}
fps: 24
output: {output}
seed: 1
body:
  mesh: {mesh}
coats:
  - name: c
    template: builtin:contour
    roots: {{count: 20}}
    field: {{n1: 0.5, n2: 0.04, k1: 8, k2: 8, b: 0.01, neighbours: 10}}
    keys:
      - near: [0.0, 0.55, 0.0]
        curve: [{{frame: 1, direction: [0, 0, -1], length: 0.12}}]
render:
  renderer: mitsuba
  width: 16
  height: 12
  spp: 1
  camera: {{origin: [2.6, 0.9, 2.2], target: [0, 0.1, 0.1], fov: 38}}
  lights:
    - {{type: constant, radiance: [0.35, 0.38, 0.45]}}
"""


def write_job(path, *, name: str = "tiny", frames: str = "1-4", output=None, mesh=SPOT) -> Path:
    """A tiny job file; ``output`` and ``mesh`` are written as YAML double-quoted strings, so
    control characters in them reach the loader as they are."""
    import json

    path = Path(path)
    output = output if output is not None else str(path.parent / "out" / name)
    path.write_text(JOB.format(name=name, frames=frames, output=json.dumps(str(output)), mesh=json.dumps(str(mesh))))
    return path
