"""Frames as pure functions of (job, frame): independence, smoothness, culling, local runs."""

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from farmcoat.job import load_job
from farmcoat.local import run_job
from farmcoat.pipeline import Shot, frame_coat

ROOT = Path(__file__).resolve().parents[1]
WING = ROOT / "scenes" / "wing" / "wing.glb"
SPOT = ROOT / "scenes" / "assets" / "spot.obj"

WING_JOB = f"""
name: wingtest
frames: 1-48
output: out
body: {{mesh: {WING}, animation: fold}}
coats:
  - name: contour
    template: builtin:contour
    roots: {{count: 120}}
    field: {{n1: 0.5, n2: 0.05, k1: 8, k2: 8, b: 0.01}}
    keys:
      - near: [0.2, 0.1, 0.0]
        curve:
          - {{frame: 1, direction: [0.3, 0, -1], length: 0.25}}
          - {{frame: 48, direction: [0.6, 0, -1], length: 0.18}}
      - near: [2.8, 0.05, -0.2]
        curve:
          - {{frame: 1, direction: [1, 0, -0.6], length: 0.3}}
          - {{frame: 48, direction: [0.2, 0, -1], length: 0.2}}
  - name: flight
    template: builtin:flight
    roots: {{count: 30, region: {{near: [1.5, 0, -0.7], radius: 1.4}}}}
    scale: [{{frame: 1, value: 1.0}}, {{frame: 48, value: 0.8}}]
    field: {{n1: 0.3, n2: 0.08, k1: 8, k2: 8, b: 0.01}}
    keys:
      - near: [1.5, 0.0, -0.7]
        curve: [{{frame: 1, direction: [0.3, 0, -1], length: 0.6}}]
"""


@pytest.fixture(scope="module")
def wing_job(tmp_path_factory):
    path = tmp_path_factory.mktemp("wing") / "job.yaml"
    path.write_text(WING_JOB)
    return path


def _coats(job_path, frames):
    shot = Shot(load_job(job_path))
    return [frame_coat(shot, f).coat().vertices for f in frames]


FRAMES = [1, 9, 17, 30, 48]


def test_frames_are_the_same_in_any_order_and_process(wing_job):
    sequential = _coats(wing_job, FRAMES)
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(2) as pool:
        reversed_ = pool.apply(_coats, (wing_job, FRAMES[::-1]))
        shuffled_order = [30, 1, 48, 9, 17]
        shuffled = pool.apply(_coats, (wing_job, shuffled_order))
        alone = pool.starmap(_coats, [(wing_job, [f]) for f in FRAMES])
    for i, f in enumerate(FRAMES):
        assert sequential[i].tobytes() == reversed_[::-1][i].tobytes()
        assert sequential[i].tobytes() == shuffled[shuffled_order.index(f)].tobytes()
        assert sequential[i].tobytes() == alone[i][0].tobytes()
    assert not np.array_equal(sequential[0], sequential[-1])  # the wing did move


def _angle(a, b):
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1, 1)))


def _turns(job_path):
    """Per adjacent frame pair: the largest turn of a root tangent, of a root normal, of a key."""
    shot = Shot(load_job(job_path))
    rows, previous = [], None
    for f in range(1, 49):
        grown = frame_coat(shot, f).grown[0]
        T, N = grown.tangents[grown.roots], grown.surface.normals[grown.roots]
        K = grown.spec.key_vectors / np.linalg.norm(grown.spec.key_vectors, axis=1, keepdims=True)
        if previous is not None:
            rows.append((_angle(previous[0], T).max(), _angle(previous[1], N).max(), _angle(previous[2], K).max()))
        previous = (T, N, K)
    return np.array(rows)


def test_wing_fold_does_not_pop(wing_job, tmp_path):
    """Between adjacent frames every root's frame turns no more than the surface and the keys do."""
    turns = _turns(wing_job)
    tangent, surface, key = turns.T
    bound = 1.5 * (surface + key) + 0.5
    assert (tangent <= bound).all(), turns[tangent > bound]
    assert tangent.max() > 2.0  # the wing folds: the coat does turn, the bound is not vacuous
    # The paper's iterative diffusion is what made its animation jerky: it fails the same bound.
    diffusion = tmp_path / "diffusion.yaml"
    diffusion.write_text(
        Path(wing_job)
        .read_text()
        .replace("template: builtin:contour", "template: builtin:contour\n    orientation: diffusion", 1)
    )
    d_tangent, d_surface, d_key = _turns(diffusion).T
    assert (d_tangent > 1.5 * (d_surface + d_key) + 0.5).any()


SPOT_JOB = f"""
name: spottest
frames: 1-3
output: out
seed: 3
body: {{mesh: {SPOT}}}
coats:
  - name: contour
    template: builtin:contour
    roots: {{every: 3}}
    field: {{n1: 0.5, n2: 0.04}}
    keys:
      - near: [0.0, 0.55, 0.0]
        curve: [{{frame: 1, direction: [0, 0, -1], length: 0.12}}, {{frame: 3, direction: [0.3, 0, -1], length: 0.1}}]
render:
  width: 48
  height: 36
  spp: 2
  visible_only: VISIBLE
  camera: {{origin: [0.9, 0.9, 1.3], target: [0.0, 0.5, 0.5], fov: 30}}
"""


def _spot_job(tmp_path, visible=False, name="job.yaml"):
    path = tmp_path / name
    path.write_text(SPOT_JOB.replace("VISIBLE", "true" if visible else "false"))
    return path


def test_visible_only_generates_the_visible_subset_exactly(tmp_path):
    full = frame_coat(Shot(load_job(_spot_job(tmp_path))), 2).grown[0]
    seen = frame_coat(Shot(load_job(_spot_job(tmp_path, True, "v.yaml"))), 2).grown[0]
    assert seen.placed == full.placed == len(full.roots)
    assert 0 < len(seen.roots) < 0.8 * full.placed
    # Feathers are independent: the culled coat is the full coat's feathers at the kept roots.
    keep = np.searchsorted(full.roots, seen.roots)
    np.testing.assert_array_equal(full.roots[keep], seen.roots)
    assert seen.feathers.tobytes() == full.feathers[keep].tobytes()
    # ... and keeps their ids (hence their colours) out of the full placement.
    np.testing.assert_array_equal(seen.ids, keep)
    coat = seen.coat()
    assert coat.id_count == full.placed and set(np.unique(coat.feather_id)) == set(keep)


def test_run_writes_manifest_and_skips_done_frames(tmp_path):
    job = _spot_job(tmp_path)
    first = run_job(job, workers=2)
    assert first.done == [1, 2, 3] and not first.failed
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["job"] == "spottest" and len(manifest["job_hash"]) == 64
    for f in ("1", "2", "3"):
        record = manifest["frames"][f]
        assert record["status"] == "done"
        assert (tmp_path / "out" / record["outputs"]["exr"]).is_file()
        assert record["feathers"]["contour"]["generated"] > 0
    again = run_job(job, workers=2)
    assert again.done == [] and again.skipped == [1, 2, 3]
    forced = run_job(job, frames=[2], workers=1, force=True)
    assert forced.done == [2]
    # Changing the job changes the input hash: the frame runs again.
    job.write_text(job.read_text().replace("spp: 2", "spp: 3"))
    assert run_job(job, frames=[1]).done == [1]


def test_ctrl_c_keeps_finished_frames_and_leaves_no_partial_files(tmp_path):
    job = _spot_job(tmp_path)
    job.write_text(job.read_text().replace("frames: 1-3", "frames: 1-40"))
    cli = [sys.executable, "-m", "farmcoat.cli", "run", str(job), "-j", "1"]
    proc = subprocess.Popen(cli, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    manifest = tmp_path / "out" / "manifest.json"
    deadline = time.time() + 300
    while time.time() < deadline:
        if manifest.is_file() and any(
            r.get("status") == "done" for r in json.loads(manifest.read_text())["frames"].values()
        ):
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    assert b"Traceback" not in err
    frames = json.loads(manifest.read_text())["frames"]
    done = [f for f, r in frames.items() if r["status"] == "done"]
    assert 1 <= len(done) < 40
    for f in done:
        assert (tmp_path / "out" / frames[f]["outputs"]["exr"]).is_file()
    assert not [p for p in (tmp_path / "out").rglob("*") if ".tmp" in p.name]


def test_feather_ids_are_unique_across_coats(wing_job, tmp_path):
    from farmcoat.render.frame import build_scene

    job_path = tmp_path / "render.yaml"
    job_path.write_text(
        Path(wing_job).read_text() + "render:\n  camera: {origin: [1.5, 4, 3], target: [1.5, 0, -0.2]}\n"
    )
    job = load_job(job_path)
    shot = Shot(job)
    coats = frame_coat(shot, 5)
    scene = build_scene(job, coats, shot.camera(5))
    n0, n1 = (g.placed for g in coats.grown)
    contour, flight = (np.unique(m.feather_id) for m in scene.meshes[1:])
    assert n0 == 120 and n1 > 0
    assert contour.tolist() == list(range(n0)) and flight.tolist() == list(range(n0, n0 + n1))
    assert np.array_equal(np.unique(coats.coat().feather_id), np.arange(n0 + n1))


def test_a_frame_before_zero_has_a_valid_seed(tmp_path):
    """Frames may be negative (a static body has every frame): the render seed wraps into
    Mitsuba's unsigned range instead of going negative, and later frames keep seed + frame."""
    from farmcoat.render.frame import build_scene, render_seed

    job = load_job(
        ROOT / "jobs" / "scales.yaml",
        {"seed": 0, "coats.0.roots": {"count": 20}, "render.width": 8, "render.height": 6, "frames": "-9"},
    )
    shot = Shot(job)
    scene = build_scene(job, frame_coat(shot, -9), shot.camera(-9))
    assert scene.seed == 2**31 - 9
    assert render_seed(7, 3) == 10 and render_seed(2**31 - 1, 2) == 1
