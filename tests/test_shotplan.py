"""The shot plan (farmcoat.shotplan): decided once per shot, kept in the run directory, loaded by
every frame on every machine, its digest in the manifest."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from farmcoat.job import load_job
from farmcoat.pipeline import Shot
from farmcoat.rundir import RunDir
from farmcoat.runner import plan_job
from farmcoat.shotplan import PLAN_FOLDER, ShotPlan, plan_key, shared_plan

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "jobs" / "demo.yaml"
#: The demo (levels, max_stem, untangle, keys that turn between frames 1 and 4), small.
SMALL = {
    "frames": "1,4",
    "coats.0.roots": {"count": 150},
    "render.width": 16,
    "render.height": 12,
    "render.spp": 1,
    "render.png": False,
}
SMALL_ARGS = [arg for key, value in SMALL.items() for arg in ("--set", f"{key}={json.dumps(value)}")]


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """The small demo planned into a run directory: (shot, plan, run directory)."""
    out = tmp_path_factory.mktemp("planned")
    shot, plan = plan_job(DEMO, out_dir=out, overrides=SMALL)
    return shot, plan, out


def test_the_plan_is_kept_in_the_run_and_recorded_in_the_manifest(planned):
    shot, plan, out = planned
    assert plan.path == out / PLAN_FOLDER / f"shot-{plan_key(shot)}.npz" and plan.path.is_file()
    recorded = RunDir(out).read_manifest()["plan"]
    assert recorded["key"] == plan.key and recorded["digest"] == plan.digest
    kept = recorded["feathers"]["contour"]
    assert kept == {"placed": 150, "kept": len(plan.roots[0])} and 0 < kept["kept"] <= 150
    assert plan.levels[0] is not None and np.array_equal(plan.levels[0].roots, plan.roots[0])


def test_a_fresh_process_loads_the_plan_bit_for_bit_and_builds_nothing(planned, monkeypatch):
    shot, plan, out = planned
    fresh = Shot(load_job(DEMO, SMALL))

    def refuse(_shot):
        raise AssertionError("the plan was built again")

    monkeypatch.setattr(ShotPlan, "build", classmethod(lambda cls, s: refuse(s)))
    loaded = shared_plan(fresh, out / PLAN_FOLDER)
    assert loaded.digest == plan.digest and loaded.seconds == 0
    assert fresh.shot_plan is loaded
    for a, b in zip(loaded.levels[0].to_arrays().values(), plan.levels[0].to_arrays().values()):
        assert np.array_equal(a, b)
    assert np.array_equal(fresh.coat_roots(0), plan.roots[0])


def test_a_plan_of_another_digest_than_the_manifests_refuses_to_render(planned, tmp_path):
    """A plan file swapped for another (a well-formed one, with fewer feathers) is refused in one
    line, exit 2: the frames already rendered were grown from the recorded one."""
    from farmcoat import diskcache

    shot, plan, out = planned
    run = tmp_path / "run"
    (run / PLAN_FOLDER).mkdir(parents=True)
    (run / "manifest.json").write_text((out / "manifest.json").read_text())
    arrays = plan.to_arrays()
    arrays["c0.roots"] = arrays["c0.roots"][:3]
    diskcache._write(run / PLAN_FOLDER / plan.path.name, f"shot-{plan.key}", arrays)
    result = subprocess.run(
        [sys.executable, "-m", "farmcoat.cli", "frame", str(DEMO), "--frame", "1", "--out", str(run), *SMALL_ARGS],
        capture_output=True,
        text=True,
        timeout=600,
    )
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and "digest" in lines[0] and plan.digest[:16] in lines[0], result.stderr
    assert "Traceback" not in result.stderr
    assert not list(run.glob("frames/*.exr"))


def test_a_damaged_plan_file_is_built_again_the_same(planned, tmp_path):
    shot, plan, out = planned
    folder = tmp_path / PLAN_FOLDER
    folder.mkdir()
    damaged = bytearray(plan.path.read_bytes())
    damaged[len(damaged) // 2] ^= 0xFF
    (folder / plan.path.name).write_bytes(bytes(damaged))
    again = shared_plan(Shot(load_job(DEMO, SMALL)), folder)
    assert again.seconds > 0 and again.digest == plan.digest


def test_plan_command_prints_the_feathers_kept_and_the_digest(planned, tmp_path):
    import shutil

    from click.testing import CliRunner

    from farmcoat.cli import main

    shot, plan, out = planned
    shutil.copytree(out, tmp_path / "run")
    args = ["plan", str(DEMO), "--out", str(tmp_path / "run"), *SMALL_ARGS]
    result = CliRunner().invoke(main, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert f"coat contour: {len(plan.roots[0])} feathers kept of 150 placed" in result.output
    assert f"plan {plan.digest[:16]} loaded" in result.output


def _frame_coat(out: Path, frame: int, env: dict) -> trimesh.Trimesh:
    args = ["frame", str(DEMO), "--frame", str(frame), "--out", str(out), "--coats", *SMALL_ARGS]
    result = subprocess.run(
        [sys.executable, "-m", "farmcoat.cli", *args], capture_output=True, text=True, timeout=600, env=env
    )
    assert result.returncode == 0, result.stderr
    return trimesh.load(out / "coats" / f"demo.{frame:04d}.ply", process=False)


@pytest.mark.slow
def test_workers_on_two_cpus_sharing_a_run_grow_the_same_feathers(tmp_path):
    """A worker under OpenBLAS's kernels for an older CPU (Prescott) and one under this machine's
    share a run directory: the first plans the shot, the second loads it, and the frame each grows is
    the same coat, vertex for vertex; so is a frame the other CPU grows in a run of its own."""
    default = {**os.environ, "FARMCOAT_CACHE": "off"}
    default.pop("OPENBLAS_CORETYPE", None)
    other = {**default, "OPENBLAS_CORETYPE": "Prescott"}
    shared = tmp_path / "shared"
    by_default = _frame_coat(shared, 4, default)
    plan_file = next((shared / PLAN_FOLDER).glob("*.npz"))
    stamp = plan_file.stat().st_ino, plan_file.read_bytes()
    by_other = _frame_coat(shared, 4, other)
    assert (plan_file.stat().st_ino, plan_file.read_bytes()) == stamp  # loaded, not planned again
    assert np.array_equal(by_default.vertices, by_other.vertices)
    assert np.array_equal(by_default.faces, by_other.faces)
    alone = _frame_coat(tmp_path / "alone", 4, other)  # planned on the other CPU
    assert np.array_equal(alone.vertices, by_default.vertices)


def test_keys_that_move_over_a_few_frames_of_a_long_shot_hold_every_state():
    """The demo's back key turns from frame 1 to 4: over frames 1-100 the plan holds the key state of
    each of frames 1 to 4 (the frames after 4 share the last), so frames 2 and 3, between the
    frames a spread sample would take (1 and 8), keep the guarantee: no pair, nothing inside."""
    from farmcoat.measure import measure_frame
    from farmcoat.pipeline import frame_coat

    shot = Shot(load_job(DEMO, {**SMALL, "frames": "1-100"}))
    assert [frame for _, frame in shot._key_states(0).values()] == [1, 2, 3, 4]
    assert shot.level_state(0, 2) == 1 and shot.level_state(0, 60) == 3
    for frame in (2, 3):
        figures = measure_frame(frame_coat(shot, frame))
        assert figures.pairs == 0 and figures.coats[0].inside == 0, figures.summary()
