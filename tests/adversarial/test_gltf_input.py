"""Issue 9 items 6 and 13 (glTF): accessor counts, offsets, strides and component types are
checked against the buffers in one line; buffer and image URIs stay inside the glTF's folder;
:func:`gltf_input_files` lists the external files a glTF reads (for the job's input hash)."""

from __future__ import annotations

import copy
import os
import time
import tracemalloc

import pytest

from farmcoat.animation import load_body

from .helpers import raises_one_line, tetra_gltf, write_gltf


def _load(path):
    return lambda: load_body(path)


def test_valid_tetra_loads(tmp_path):
    doc, _ = tetra_gltf()
    body = load_body(write_gltf(tmp_path / "t.gltf", doc))
    assert body.faces.shape == (4, 3)


ACCESSOR_CASES = {
    "count-negative": (lambda d: d["accessors"][0].update(count=-5), "accessors[0]", "count"),
    "count-huge": (lambda d: d["accessors"][0].update(count=10**12), "accessors[0]"),
    "count-no-view-huge": (
        lambda d: (d["accessors"][0].pop("bufferView"), d["accessors"][0].update(count=10**11)),
        "accessors[0]",
        "count",
    ),
    "offset-negative": (lambda d: d["accessors"][0].update(byteOffset=-12), "accessors[0]", "byteOffset"),
    "offset-past-end": (lambda d: d["accessors"][1].update(byteOffset=10**9), "accessors[1]"),
    "offset-unaligned": (lambda d: d["accessors"][0].update(byteOffset=1), "accessors[0]", "byteOffset"),
    "component-type": (lambda d: d["accessors"][0].update(componentType=9999), "accessors[0]", "componentType"),
    "type": (lambda d: d["accessors"][0].update(type="VEC7"), "accessors[0]", "type"),
    "indices-float": (lambda d: d["accessors"][1].update(componentType=5126, count=6), "indices", "componentType"),
    "view-index": (lambda d: d["accessors"][0].update(bufferView=7), "accessors[0]", "bufferView"),
    "view-negative": (lambda d: d["accessors"][0].update(bufferView=-1), "accessors[0]", "bufferView"),
    "view-buffer": (lambda d: d["bufferViews"][0].update(buffer=3), "bufferViews[0]", "buffer"),
    "view-length": (lambda d: d["bufferViews"][0].update(byteLength=10**9), "bufferViews[0]", "byteLength"),
    "view-offset-negative": (lambda d: d["bufferViews"][1].update(byteOffset=-48), "bufferViews[1]", "byteOffset"),
    "stride-small": (lambda d: d["bufferViews"][0].update(byteStride=4), "bufferViews[0]", "byteStride"),
    "stride-negative": (lambda d: d["bufferViews"][0].update(byteStride=-12), "bufferViews[0]", "byteStride"),
    "stride-huge": (lambda d: d["bufferViews"][0].update(byteStride=10**6), "bufferViews[0]", "byteStride"),
    "buffer-length": (lambda d: d["buffers"][0].update(byteLength=10**6), "buffers[0]", "byteLength"),
    "index-out-of-range": (lambda d: d["accessors"][1].update(componentType=5125, count=6), "indices"),
    "sparse-negative": (
        lambda d: d["accessors"][0].update(
            sparse={"count": -3, "indices": {"bufferView": 1, "componentType": 5123}, "values": {"bufferView": 0}}
        ),
        "accessors[0]",
        "sparse",
    ),
    "sparse-index-type": (
        lambda d: d["accessors"][0].update(
            sparse={"count": 1, "indices": {"bufferView": 1, "componentType": 5126}, "values": {"bufferView": 0}}
        ),
        "accessors[0]",
        "sparse",
    ),
    "mesh-negative": (lambda d: d["nodes"][0].update(mesh=-1), "nodes[0]", "mesh"),
    "scene-index": (lambda d: d.update(scene=5), "scene"),
    "translation-short": (lambda d: d["nodes"][0].update(translation=[1, 2]), "nodes[0]", "translation"),
    "matrix-short": (lambda d: d["nodes"][0].update(matrix=[1, 0, 0]), "nodes[0]", "matrix"),
    "huge-position": (lambda d: d["nodes"][0].update(scale=[1e300, 1e300, 1e300]), "nodes[0]"),
}


@pytest.mark.parametrize("case", sorted(ACCESSOR_CASES))
def test_bad_structure_is_one_line(tmp_path, case):
    mutate, *needles = ACCESSOR_CASES[case]
    doc, _ = tetra_gltf()
    doc = copy.deepcopy(doc)
    mutate(doc)
    path = write_gltf(tmp_path / "bad.gltf", doc)
    tracemalloc.start()
    start = time.monotonic()
    try:
        raises_one_line(_load(path), "bad.gltf", *[n for n in needles if n])
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert time.monotonic() - start < 5
    assert peak < 200 * 2**20, f"{peak / 2**20:.0f} MiB allocated"


def _external(tmp_path, uri, *, write_bin=True):
    doc, blob = tetra_gltf(uri)
    if write_bin:
        (tmp_path / "tetra.bin").write_bytes(blob)
    return write_gltf(tmp_path / "t.gltf", doc), blob


def test_external_buffer_loads_and_is_listed(tmp_path):
    from farmcoat.animation.gltf import gltf_input_files

    path, _ = _external(tmp_path, "tetra.bin")
    assert load_body(path).faces.shape == (4, 3)
    assert gltf_input_files(path) == [(tmp_path / "tetra.bin").resolve()]
    doc, _ = tetra_gltf()
    embedded = write_gltf(tmp_path / "e.gltf", doc)
    assert gltf_input_files(embedded) == []


def test_percent_encoded_uri_is_listed(tmp_path):
    from farmcoat.animation.gltf import gltf_input_files

    doc, blob = tetra_gltf("my%20tetra.bin")
    (tmp_path / "my tetra.bin").write_bytes(blob)
    path = write_gltf(tmp_path / "t.gltf", doc)
    assert load_body(path).faces.shape == (4, 3)
    assert gltf_input_files(path) == [(tmp_path / "my tetra.bin").resolve()]


@pytest.mark.parametrize("uri", ["../outside.bin", "sub/../../outside.bin", "%2E%2E/outside.bin", "..%2Foutside.bin"])
def test_buffer_uri_escaping_upwards_is_refused(tmp_path, uri):
    from farmcoat.animation.gltf import gltf_input_files

    inner = tmp_path / "scene"
    (inner / "sub").mkdir(parents=True)
    doc, blob = tetra_gltf(uri)
    (tmp_path / "outside.bin").write_bytes(blob)
    path = write_gltf(inner / "t.gltf", doc)
    raises_one_line(_load(path), "t.gltf", "buffers[0]", "uri")
    raises_one_line(lambda: gltf_input_files(path), "t.gltf", "buffers[0]")


@pytest.mark.parametrize(
    "uri", ["/etc/passwd", "file:///etc/passwd", "%2Fetc%2Fpasswd", "http://example.com/t.bin", "C:/x.bin", "a\0b.bin"]
)
def test_buffer_uri_absolute_or_remote_is_refused(tmp_path, uri):
    path, _ = _external(tmp_path, uri)
    raises_one_line(_load(path), "t.gltf", "buffers[0]", "uri")


def test_buffer_symlink_escaping_is_refused(tmp_path):
    inner = tmp_path / "scene"
    inner.mkdir()
    doc, blob = tetra_gltf("tetra.bin")
    (tmp_path / "secret.bin").write_bytes(blob)
    os.symlink(tmp_path / "secret.bin", inner / "tetra.bin")
    path = write_gltf(inner / "t.gltf", doc)
    raises_one_line(_load(path), "t.gltf", "buffers[0]", "uri")


def test_buffer_symlink_inside_is_fine(tmp_path):
    doc, blob = tetra_gltf("tetra.bin")
    (tmp_path / "real.bin").write_bytes(blob)
    os.symlink("real.bin", tmp_path / "tetra.bin")
    path = write_gltf(tmp_path / "t.gltf", doc)
    assert load_body(path).faces.shape == (4, 3)


def test_image_uri_escaping_is_refused(tmp_path):
    path, _ = _external(tmp_path, "tetra.bin")
    import json

    doc = json.loads(path.read_text())
    doc["images"] = [{"uri": "../../../../etc/shadow"}]
    write_gltf(path, doc)
    raises_one_line(_load(path), "t.gltf", "images[0]", "uri")


def test_missing_buffer_file_is_one_line(tmp_path):
    path, _ = _external(tmp_path, "tetra.bin", write_bin=False)
    raises_one_line(_load(path), "t.gltf", "buffers[0]")


def test_buffer_is_a_directory(tmp_path):
    path, _ = _external(tmp_path, "tetra.bin", write_bin=False)
    (tmp_path / "tetra.bin").mkdir()
    raises_one_line(_load(path), "t.gltf", "buffers[0]")
