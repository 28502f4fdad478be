"""Bad meshes, EXRs and glTFs generated from a fixed seed, for test_fuzz_files.py."""

from __future__ import annotations

import base64
import copy
import json
import random
import struct
from pathlib import Path

import numpy as np

from .helpers import exr_bytes, set_data_window, sphere, tetra_gltf

SEED = 9_2024


def _obj_text(V, F, fmt="{!r}") -> str:
    lines = ["v " + " ".join(fmt.format(float(c)) for c in v) for v in np.asarray(V, dtype=float).tolist()]
    lines += ["f " + " ".join(str(int(i) + 1) for i in f) for f in F]
    return "\n".join(lines) + "\n"


def _off_text(V, F) -> str:
    head = f"OFF\n{len(V)} {len(F)} 0\n"
    return (
        head
        + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in np.asarray(V, dtype=float).tolist())
        + "".join(f"{len(f)} " + " ".join(str(int(i)) for i in f) + "\n" for f in F)
    )


def _ply_ascii(V, F, nv=None, nf=None) -> str:
    nv = len(V) if nv is None else nv
    nf = len(F) if nf is None else nf
    head = (
        f"ply\nformat ascii 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {nf}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    return (
        head
        + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in np.asarray(V, dtype=float).tolist())
        + "".join(f"{len(f)} " + " ".join(str(int(i)) for i in f) + "\n" for f in F)
    )


def _ply_binary(V, F, nv=None, nf=None) -> bytes:
    nv = len(V) if nv is None else nv
    nf = len(F) if nf is None else nf
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\n"
        f"property float z\nelement face {nf}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    body = np.asarray(V, dtype="<f4").tobytes()
    for f in F:
        body += struct.pack("<B", len(f)) + np.asarray(f, dtype="<i4").tobytes()
    return head + body


def mesh_cases(rng: random.Random) -> list[tuple[str, bytes]]:
    """(file name, bytes) of bad meshes: each must be refused by load_body."""
    V, F = sphere(1)
    cases = []
    good = {
        "obj": _obj_text(V, F).encode(),
        "off": _off_text(V, F).encode(),
        "ply": _ply_ascii(V, F).encode(),
        "bply": _ply_binary(V, F),
    }
    for kind, data in good.items():
        ext = "ply" if kind == "bply" else kind
        for frac in (0.0, 0.02, 0.2):
            cut = int(len(data) * frac)
            cases.append((f"trunc-{kind}-{int(frac * 100)}.{ext}", data[:cut]))
    for kind, writer in (("obj", _obj_text), ("off", _off_text), ("ply", _ply_ascii)):
        ext = kind
        Vn = V.copy()
        Vn[rng.randrange(len(V))] = np.nan
        cases.append((f"nan-{kind}.{ext}", writer(Vn, F).encode()))
        Vi = V.copy()
        Vi[rng.randrange(len(V)), 1] = np.inf
        cases.append((f"inf-{kind}.{ext}", writer(Vi, F).encode()))
        cases.append((f"huge-{kind}.{ext}", writer(V * 1e300, F).encode()))
        cases.append((f"huge200-{kind}.{ext}", writer(V * 1e200, F).encode()))
    # negative and out-of-range face indices
    Fneg = F.copy()
    Fneg[rng.randrange(len(F)), 1] = -7
    cases.append(("negative-face.off", _off_text(V, Fneg).encode()))
    cases.append(("negative-face.ply", _ply_ascii(V, Fneg).encode()))
    cases.append(("negative-face-binary.ply", _ply_binary(V, Fneg)))
    Fbig = F.copy()
    Fbig[rng.randrange(len(F)), 2] = len(V) + 1000
    cases.append(("out-of-range-face.off", _off_text(V, Fbig).encode()))
    cases.append(("out-of-range-face.ply", _ply_ascii(V, Fbig).encode()))
    cases.append(("out-of-range-face.obj", _obj_text(V, Fbig).encode()))
    cases.append(("negative-face.obj", (_obj_text(V, F) + f"f -1 -2 -{len(V) + 50}\n").encode()))
    # no triangles at all: lines, points, no faces
    cases.append(("lines.obj", ("".join(f"v {x} {y} {z}\n" for x, y, z in V.tolist()) + "f 1 2\nf 2 3\n").encode()))
    cases.append(("no-faces.obj", "".join(f"v {x} {y} {z}\n" for x, y, z in V.tolist()).encode()))
    cases.append(("no-faces.off", _off_text(V, F[:0]).encode()))
    cases.append(("points.ply", _ply_ascii(V, F[:0]).encode()))
    cases.append(("two-gons.off", _off_text(V, F[:, :2]).encode()))
    # lying headers
    cases.append(("lying-count.ply", _ply_binary(V, F, nv=10**9)))
    cases.append(("lying-faces.ply", _ply_binary(V, F, nf=10**9)))
    cases.append(("lying-count.off", (f"OFF\n{10**9} {10**9} 0\n0 0 0\n").encode()))
    cases.append(("negative-count.off", b"OFF\n-5 -3 0\n0 0 0\n"))
    cases.append(("negative-count.ply", _ply_ascii(V, F, nv=-5).encode()))
    # binary garbage and text garbage
    for ext in ("obj", "ply", "off", "stl"):
        cases.append((f"garbage.{ext}", bytes(rng.getrandbits(8) for _ in range(rng.randrange(64, 4096)))))
    cases.append(("words.obj", b"v one two three\nv 1 2\nf a b c\n"))
    cases.append(("utf16.obj", _obj_text(V, F).encode("utf-16")))
    cases.append(("nul.obj", _obj_text(V, F).encode().replace(b"\n", b"\0", 5)))
    cases.append(("empty.obj", b""))
    cases.append(("empty.ply", b""))
    # flipped bytes in a binary PLY (may land in the header, vertices or face lists)
    data = bytearray(_ply_binary(V, F))
    for k in range(3):
        flipped = bytearray(data)
        for i in (rng.randrange(len(data)) for _ in range(40)):
            flipped[i] ^= 0xFF
        cases.append((f"flipped-{k}.ply", bytes(flipped)))
    return cases


def exr_cases(rng: random.Random, tmp_path: Path) -> list[tuple[str, bytes]]:
    """(file name, bytes) of bad EXRs: each must be refused by read_exr."""
    good = exr_bytes(tmp_path, 48, 64, seed=rng.randrange(1000))
    cases = [("empty.exr", b""), ("magic-only.exr", good[:4]), ("text.exr", b"not an exr at all\n" * 10)]
    for frac in (0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 0.999):
        cases.append((f"trunc-{frac}.exr", good[: int(len(good) * frac)]))
    for x1, y1 in ((39999, 39999), (63, 100000), (2**31 - 2, 0), (1000, 1000), (63, 48)):
        cases.append((f"lying-{x1}x{y1}.exr", set_data_window(good, x1, y1)))
    cases.append(("inverted.exr", set_data_window(good, 0, 0, 63, 47)))
    cases.append(("negative-origin.exr", set_data_window(good, 63, 47, -(2**31), -(2**31))))
    for k in range(8):
        data = bytearray(good)
        # flips in the pixel data, the offset table and the header (the version byte excluded so
        # that some of them reach the decoder)
        lo = 8 if k % 2 else len(good) // 3
        for i in (rng.randrange(lo, len(data)) for _ in range(rng.choice((1, 5, 50)))):
            data[i] ^= 1 << rng.randrange(8)
        cases.append((f"flipped-{k}.exr", bytes(data)))
    return cases


def gltf_cases(rng: random.Random) -> list[tuple[str, bytes]]:
    """(file name, bytes) of bad glTFs: each must be refused by load_body."""
    doc, blob = tetra_gltf()
    cases = [
        ("bad-json.gltf", b'{"asset": {"version": "2.0"}, "nodes": [ {'),
        ("empty.gltf", b""),
        ("list.gltf", b"[1, 2, 3]"),
        ("nul.gltf", json.dumps(doc).encode()[:40] + b"\0" + json.dumps(doc).encode()[40:]),
        ("deep.gltf", b"[" * 100000 + b"]" * 100000),
        ("garbage.glb", b"glTF" + bytes(rng.getrandbits(8) for _ in range(300))),
        ("short.glb", b"glTF\x02\x00\x00\x00"),
    ]

    def mutated(name, fn):
        d = copy.deepcopy(doc)
        fn(d)
        cases.append((name, json.dumps(d).encode()))

    mutated("count-negative.gltf", lambda d: d["accessors"][0].update(count=-5))
    mutated("count-huge.gltf", lambda d: d["accessors"][0].update(count=2**40))
    mutated(
        "count-zero-view.gltf", lambda d: (d["accessors"][0].pop("bufferView"), d["accessors"][0].update(count=10**10))
    )
    mutated("offset-negative.gltf", lambda d: d["accessors"][1].update(byteOffset=-2))
    mutated("stride-odd.gltf", lambda d: d["bufferViews"][0].update(byteStride=13))
    mutated("component.gltf", lambda d: d["accessors"][0].update(componentType=1))
    mutated("type.gltf", lambda d: d["accessors"][0].update(type="MAT9"))
    mutated("index-range.gltf", lambda d: d["accessors"][1].update(componentType=5125, count=6))
    mutated("view-missing.gltf", lambda d: d["accessors"][0].update(bufferView=99))
    mutated("buffer-missing.gltf", lambda d: d["bufferViews"][0].update(buffer=-3))
    mutated("buffer-short.gltf", lambda d: d["buffers"][0].update(byteLength=1 << 30))
    mutated("not-base64.gltf", lambda d: d["buffers"][0].update(uri="data:application/octet-stream;base64,@@@"))
    mutated("escape-uri.gltf", lambda d: d["buffers"][0].update(uri="../../../../etc/passwd"))
    mutated("absolute-uri.gltf", lambda d: d["buffers"][0].update(uri="/etc/passwd"))
    mutated("file-uri.gltf", lambda d: d["buffers"][0].update(uri="file:///etc/passwd"))
    mutated("encoded-escape.gltf", lambda d: d["buffers"][0].update(uri="%2e%2e/%2e%2e/etc/passwd"))
    mutated("image-escape.gltf", lambda d: d.update(images=[{"uri": "../../secret.png"}]))
    mutated("mesh-index.gltf", lambda d: d["nodes"][0].update(mesh=7))
    mutated("child-cycle.gltf", lambda d: d["nodes"].append({"children": [1]}))
    mutated("scene-index.gltf", lambda d: d.update(scene=3))
    mutated("matrix-nan.gltf", lambda d: d["nodes"][0].update(matrix=[1e400] * 16))
    mutated("translation-text.gltf", lambda d: d["nodes"][0].update(translation=["a", "b", "c"]))
    mutated("rotation-zero.gltf", lambda d: d["nodes"][0].update(rotation=[0, 0, 0, 0]))
    mutated("scale-huge.gltf", lambda d: d["nodes"][0].update(scale=[1e300, 1e300, 1e300]))
    mutated("primitives-none.gltf", lambda d: d["meshes"][0].update(primitives=[]))
    mutated("mode-lines.gltf", lambda d: d["meshes"][0]["primitives"][0].update(mode=1))
    mutated("no-position.gltf", lambda d: d["meshes"][0]["primitives"][0].update(attributes={}))
    mutated("position-vec2.gltf", lambda d: d["accessors"][0].update(type="VEC2", count=6))
    mutated(
        "nan-position.gltf",
        lambda d: d["buffers"][0].update(
            uri="data:application/octet-stream;base64,"
            + base64.b64encode(np.full(12, np.nan, "<f4").tobytes() + blob[48:]).decode()
        ),
    )
    mutated(
        "sparse-bad.gltf",
        lambda d: d["accessors"][0].update(
            sparse={"count": 99, "indices": {"bufferView": 1, "componentType": 5123}, "values": {"bufferView": 0}}
        ),
    )
    mutated(
        "anim-bad-sampler.gltf",
        lambda d: d.update(
            animations=[{"channels": [{"sampler": -1, "target": {"node": 0, "path": "translation"}}], "samplers": []}]
        ),
    )
    mutated(
        "anim-bad-input.gltf",
        lambda d: d.update(
            animations=[
                {
                    "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
                    "samplers": [{"input": 1, "output": 0}],
                }
            ]
        ),
    )
    mutated("skin-missing.gltf", lambda d: d["nodes"][0].update(skin=4))
    return cases
