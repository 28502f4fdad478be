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


# -- a job's input hash covers its glTF's buffers -------------------------------------------------------
# Before the fix Job.input_files listed the .gltf alone: scaling the vertices in its .bin left the job
# hash as it was, so a re-run said "0 frames done, 1 up to date" and a worker's shot cache kept the
# old body.
GLTF_JOB = """\
name: g
frames: 1
output: out
body:
  mesh: body.gltf
coats:
  - name: c
    template: builtin:contour
    roots: {count: 20}
    field: {n1: 0.5, n2: 0.04, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    keys:
      - near: [0.0, 0.55, 0.0]
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.12}]
"""


def _sphere_gltf_job(folder):
    """A coat-only job on an icosphere glTF whose vertices and triangles are in ``buf.bin``."""
    import numpy as np

    from .helpers import sphere

    V, F = sphere(2)
    positions, indices = V.astype("<f4"), F.astype("<u4").ravel()
    blob = positions.tobytes() + indices.tobytes()
    (folder / "buf.bin").write_bytes(blob)
    doc, _ = tetra_gltf("buf.bin")
    doc["buffers"][0]["byteLength"] = len(blob)
    doc["bufferViews"] = [
        {"buffer": 0, "byteOffset": 0, "byteLength": positions.nbytes},
        {"buffer": 0, "byteOffset": positions.nbytes, "byteLength": indices.nbytes},
    ]
    low, high = positions.min(axis=0).tolist(), positions.max(axis=0).tolist()
    doc["accessors"][0].update(count=len(positions), min=low, max=high)
    doc["accessors"][1].update(count=len(indices), componentType=5125)
    write_gltf(folder / "body.gltf", doc)
    (folder / "job.yaml").write_text(GLTF_JOB)
    return folder / "job.yaml", np.frombuffer(blob[: positions.nbytes], "<f4").reshape(-1, 3)


def _scale_buffer(folder, positions, factor: float = 2.0):
    """Scale the vertices in ``buf.bin`` in place (same size), its time stamp a second later."""
    path = folder / "buf.bin"
    data = path.read_bytes()
    path.write_bytes((positions * factor).astype("<f4").tobytes() + data[positions.nbytes :])
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))


def test_a_jobs_input_files_hold_its_gltf_buffers(tmp_path):
    from farmcoat.job import load_job

    job_path, _ = _sphere_gltf_job(tmp_path)
    assert load_job(job_path).input_files() == [tmp_path / "body.gltf", tmp_path / "buf.bin"]


def test_a_gltf_buffer_listed_through_a_folder_link_keeps_the_jobs_path(tmp_path):
    """The buffer is listed under the mesh's folder as the job names it (not its resolved target),
    so the job hash, which keys files by their path from the job file, is the same on every machine."""
    from farmcoat.job import load_job

    (tmp_path / "real").mkdir()
    job_path, _ = _sphere_gltf_job(tmp_path / "real")
    os.symlink(tmp_path / "real", tmp_path / "link")
    assert load_job(tmp_path / "link" / job_path.name).input_files()[-1] == tmp_path / "link" / "buf.bin"


def test_a_changed_gltf_buffer_changes_the_job_hash(tmp_path):
    from farmcoat.job import job_hash, load_job

    job_path, positions = _sphere_gltf_job(tmp_path)
    before = job_hash(load_job(job_path))
    _scale_buffer(tmp_path, positions)
    assert job_hash(load_job(job_path)) != before


def test_a_broken_gltf_buffer_uri_is_one_line_naming_the_job_field(tmp_path):
    import json

    from farmcoat.job import load_job

    job_path, _ = _sphere_gltf_job(tmp_path)
    doc = json.loads((tmp_path / "body.gltf").read_text())
    doc["buffers"][0]["uri"] = "../buf.bin"
    write_gltf(tmp_path / "body.gltf", doc)
    raises_one_line(load_job(job_path).input_files, "job.yaml:5: body.mesh", "buffers[0].uri")


def test_the_shot_cache_loads_a_changed_gltf_buffer(tmp_path):
    import numpy as np

    from farmcoat.runner import shot_for

    job_path, positions = _sphere_gltf_job(tmp_path)
    first = shot_for(job_path)
    np.testing.assert_allclose(first.body.rest_vertices, positions)
    _scale_buffer(tmp_path, positions)
    second = shot_for(job_path)
    assert second is not first and second.hash != first.hash
    np.testing.assert_allclose(second.body.rest_vertices, 2 * positions)


@pytest.mark.slow
def test_a_rerun_after_a_gltf_buffer_changed_computes_the_frame_again(tmp_path):
    from .helpers import invoke

    job_path, positions = _sphere_gltf_job(tmp_path)
    code, out, err = invoke("run", job_path)
    assert code == 0 and "1 frames done, 0 up to date" in out, (out, err)
    _scale_buffer(tmp_path, positions)
    code, out, err = invoke("run", job_path)
    assert code == 0 and "1 frames done, 0 up to date" in out, (out, err)
    code, out, err = invoke("run", job_path)
    assert code == 0 and "0 frames done, 1 up to date" in out, (out, err)
