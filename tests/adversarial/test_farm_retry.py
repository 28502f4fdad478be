"""The retry policy (issue 9, item 16): bad input is never retried (exit 2 locally); a failed
environment (a POV-Ray timeout or crash, an unreachable broker, a full disk) is retried with
back-off on the farm and exits 1 locally."""

from __future__ import annotations

import os
import stat

import pytest

import farmcoat.runner as runner
from farmcoat.errors import EnvironmentFailure, FarmcoatError
from farmcoat.farm import open_farm, submit, tasks
from farmcoat.farm import state as st
from farmcoat.render import povray
from tests.conftest import free_port
from tests.farm.conftest import _roots, _time_limit  # noqa: F401 (fixtures)
from tests.farm.helpers import make_job

from .helpers import run_cli, write_job


def fake_povray(folder, body: str):
    exe = folder / "povray"
    exe.write_text(f"#!/bin/sh\n{body}\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return exe


def tiny_scene():
    from tests.test_povray import blob_scene

    return blob_scene()


# -- POV-Ray ---------------------------------------------------------------------------------------------
def test_povray_timeout_is_an_environment_failure(tmp_path):
    exe = fake_povray(tmp_path, "exec sleep 20")
    with pytest.raises(EnvironmentFailure, match=r"^povray: timeout: render took longer than 0.5 s$"):
        povray.render(tiny_scene(), povray=str(exe), timeout=0.5)


def test_povray_crash_is_an_environment_failure(tmp_path):
    exe = fake_povray(tmp_path, "echo 'Fatal error in renderer: Out of memory.' >&2; exit 137")
    with pytest.raises(EnvironmentFailure, match=r"povray: render failed \(exit 137\): .*Out of memory"):
        povray.render(tiny_scene(), povray=str(exe))


def test_povray_that_writes_no_image_is_an_environment_failure(tmp_path):
    exe = fake_povray(tmp_path, "exit 0")
    with pytest.raises(EnvironmentFailure, match=r"render failed \(exit 0\)"):
        povray.render(tiny_scene(), povray=str(exe))


# -- brokers -----------------------------------------------------------------------------------------------
def test_unreachable_redis_is_an_environment_failure(tmp_path):
    farm = open_farm(f"redis://:pw@127.0.0.1:{free_port()}/0", tmp_path / "farm", patience=0.3, roots=[str(tmp_path)])
    with pytest.raises(EnvironmentFailure, match="Redis unreachable"):
        farm.store.jobs()


def test_unreachable_redis_exits_1_in_one_line(tmp_path):
    code, out, err = run_cli(
        "status", "--broker", f"redis://:hunter2@127.0.0.1:{free_port()}/0", "--farm-dir", tmp_path / "farm"
    )
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "Redis unreachable" in lines[0], err
    assert "hunter2" not in err + out and "Traceback" not in err


# -- the farm's task: which failure is retried --------------------------------------------------------------
def _runtime(tmp_path, frames="1", **options):
    farm = open_farm(None, tmp_path / "farm")
    result = submit(make_job(tmp_path, frames=frames), farm=farm, **options)
    runtime = tasks.Runtime(farm, "w@test", lease=30.0)
    token = "t-1"
    farm.store.update(result.job_id, [1], lambda f, r: st.claim(r, farm.store.now(), runtime.name, token, 30.0))
    return farm, runtime, farm.store.job(result.job_id), token


@pytest.mark.parametrize(
    "raised, retried",
    [
        (EnvironmentFailure("povray: timeout: render took longer than 600 s"), True),
        (OSError(28, "No space left on device"), True),
        (FarmcoatError("job.yaml: coats.0.keys.0.vertex: 99999 is out of range"), False),
    ],
)
def test_environment_failures_are_retried_with_backoff_input_errors_never(tmp_path, monkeypatch, raised, retried):
    farm, runtime, job, token = _runtime(tmp_path, max_attempts=3, backoff=7.0)

    def execute_frame(*args, **kwargs):
        raise raised

    monkeypatch.setattr(runner, "execute_frame", execute_frame)
    before = farm.store.now()
    assert tasks._run_frame(runtime, job, 1, token) == ("retrying" if retried else "failed")
    rec = farm.store.frames(job["id"])[1]
    assert rec["attempts"] == 1 and str(raised.strerror if isinstance(raised, OSError) else raised) in rec["error"]
    if retried:
        assert 6.5 <= rec["lease_until"] - before <= 8.0  # back-off: 7 s before the second attempt
    else:
        assert rec["lease_until"] is None and "\n" not in rec["error"]


@pytest.mark.parametrize("failure, retried", [("environment", True), ("input", False)])
def test_a_frame_recorded_as_failed_is_retried_only_for_the_environment(tmp_path, monkeypatch, failure, retried):
    farm, runtime, job, token = _runtime(tmp_path, max_attempts=2, backoff=0.5)
    record = {"status": "failed", "failure": failure, "error": "povray: render failed (exit 1): boom", "outputs": {}}
    monkeypatch.setattr(runner, "execute_frame", lambda *a, **k: runner.FrameOutcome(1, record))
    assert tasks._run_frame(runtime, job, 1, token) == ("retrying" if retried else "failed")


def test_compute_frame_records_the_kind_of_failure(tmp_path, monkeypatch):
    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot
    from farmcoat.rundir import RunDir

    job_path = make_job(tmp_path, frames="1")
    shot = Shot(load_job(job_path))
    rundir = RunDir(tmp_path / "out")
    paths = rundir.frame_paths(shot.job.name, 1)
    for raised, kind in (
        (EnvironmentFailure("povray: timeout"), "environment"),
        (FarmcoatError("bad key"), "input"),
        (OSError(28, "No space left on device", "x.exr"), "environment"),
    ):

        def boom(*a, raised=raised, **k):
            raise raised

        monkeypatch.setattr(runner, "frame_coat", boom)
        record = runner.compute_frame(shot, 1, rundir, paths)
        assert record["status"] == "failed" and record["failure"] == kind, record


# -- locally: exit 2 for input, 1 for the environment --------------------------------------------------------
def _povray_job(tmp_path, name="pov"):
    job = write_job(tmp_path / f"{name}.yaml", name=name, frames="1")
    job.write_text(job.read_text().replace("renderer: mitsuba", "renderer: povray"))
    return job


def test_frame_exits_1_when_povray_fails_and_2_on_input(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake_povray(bin_dir, "echo 'Fatal error: cannot allocate' >&2; exit 1")
    env_path = f"{bin_dir}{os.pathsep}{os.environ['PATH']}"
    job = _povray_job(tmp_path)
    code, out, err = _run_with_path(env_path, "frame", job, "--frame", 1)
    assert code == 1 and "povray: render failed (exit 1)" in err and "Traceback" not in err, (code, out, err)
    # The same frame whose envmap POV-Ray cannot read: bad input, exit 2.
    png = tmp_path / "sky.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n")
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        job.read_text().replace(
            "    - {type: constant, radiance: [0.35, 0.38, 0.45]}", f"    - {{type: envmap, filename: {png}}}"
        )
    )
    code, out, err = _run_with_path(env_path, "frame", bad, "--frame", 1)
    assert code == 2 and "frame 1: failed" in out and "povray reads only .exr envmaps" in err, (code, out, err)
    assert "Traceback" not in err


def _run_with_path(path, *args):
    import subprocess

    from .helpers import FARMCOAT

    env = {**os.environ, "PATH": path}
    proc = subprocess.run([str(FARMCOAT), *map(str, args)], capture_output=True, text=True, timeout=180, env=env)
    return proc.returncode, proc.stdout, proc.stderr
