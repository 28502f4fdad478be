"""Output roots on the farm (issue 9, item 15): workers accept only jobs whose job file, inputs and
output resolve under the farm's roots; others are refused in one line at submit and again at the
worker, and nothing is written outside."""

from __future__ import annotations

import shutil

import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.farm import open_farm, submit, tasks
from farmcoat.farm import state as st
from farmcoat.farm.roots import default_roots, farm_roots
from tests.farm.conftest import _time_limit  # noqa: F401 (fixture)
from tests.farm.helpers import SPOT, make_job

from .helpers import assert_one_line, invoke


@pytest.fixture
def area(tmp_path, monkeypatch):
    """tmp_path/allowed (the one root) and tmp_path/outside; the job and its mesh in allowed."""
    monkeypatch.delenv("FARMCOAT_ALLOW_ROOTS", raising=False)
    allowed, outside = tmp_path / "allowed", tmp_path / "outside"
    allowed.mkdir()
    outside.mkdir()
    shutil.copy(SPOT, allowed / "spot.obj")
    job = make_job(allowed, frames="1")
    job.write_text(job.read_text().replace(str(SPOT), str(allowed / "spot.obj")))
    return allowed, outside, job


def _refused(fn, *needles):
    with pytest.raises(FarmcoatError) as info:
        fn()
    return assert_one_line(info.value, *needles)


def test_submit_refuses_an_output_outside_the_roots(area, tmp_path):
    allowed, outside, job = area
    farm = open_farm(None, tmp_path / "farm", roots=[allowed])
    _refused(lambda: submit(job, out_dir="/etc", farm=farm), "output /etc", "outside the farm's roots", "--allow-root")
    _refused(lambda: submit(job, out_dir=outside, farm=farm), f"output {outside}", "outside the farm's roots")
    (allowed / "link").symlink_to(outside)  # inside by name, outside once resolved
    _refused(lambda: submit(job, out_dir=allowed / "link", farm=farm), f"resolves to {outside}")
    assert farm.store.jobs() == [] and list(outside.iterdir()) == []
    assert submit(job, farm=farm).enqueued == [1]


def test_submit_refuses_inputs_outside_the_roots(area, tmp_path):
    allowed, outside, job = area
    shutil.copy(SPOT, outside / "spot.obj")
    job.write_text(job.read_text().replace(str(allowed / "spot.obj"), str(outside / "spot.obj")))
    farm = open_farm(None, tmp_path / "farm", roots=[allowed])
    _refused(lambda: submit(job, farm=farm), f"input {outside / 'spot.obj'}", "outside the farm's roots")
    (outside / "job.yaml").write_text(job.read_text())
    _refused(lambda: submit(outside / "job.yaml", out_dir=allowed / "o", farm=farm), "job file")


def test_the_worker_refuses_again_a_job_outside_its_roots(area, tmp_path):
    """A job record that did not come through this farm's submit (another submitter's roots, or
    written into the store directly): the worker fails it in one line, never retried, writes nothing."""
    allowed, outside, job = area
    permissive = open_farm(None, tmp_path / "farm", roots=[tmp_path])
    result = submit(job, out_dir=outside / "out", farm=permissive)
    submitted = sorted((outside / "out").rglob("*"))  # the permissive submit's plan and manifest
    strict = open_farm(None, tmp_path / "farm", roots=[allowed])
    runtime = tasks.Runtime(strict, "w@test", lease=30.0)
    strict.store.update(result.job_id, [1], lambda f, r: st.claim(r, strict.store.now(), runtime.name, "t", 30.0))
    assert tasks._run_frame(runtime, strict.store.job(result.job_id), 1, "t") == "failed"
    rec = strict.store.frames(result.job_id)[1]
    assert rec["attempts"] == 1 and "outside the farm's roots" in rec["error"] and "\n" not in rec["error"]
    assert sorted((outside / "out").rglob("*")) == submitted
    assert not (outside / "out" / "frames").exists() and not (outside / "out" / "logs").exists()


def test_roots_from_the_environment_and_their_errors(tmp_path, monkeypatch):
    config = open_farm(None, tmp_path / "farm", roots=[tmp_path]).config
    monkeypatch.setenv("FARMCOAT_ALLOW_ROOTS", f"{tmp_path}:{tmp_path / 'nope'}")
    _refused(lambda: farm_roots(config), "$FARMCOAT_ALLOW_ROOTS", "not a directory")
    _refused(lambda: farm_roots(config, ["relative/dir"]), "--allow-root", "must be an absolute path")
    monkeypatch.delenv("FARMCOAT_ALLOW_ROOTS")
    assert all(r.is_absolute() and r != r.parent for r in default_roots(config))  # never "/"


def test_a_redis_farm_without_roots_refuses_to_start_a_worker_and_submit(redis_server, tmp_path, monkeypatch, area):
    allowed, outside, job = area
    monkeypatch.setenv("FARMCOAT_BROKER", redis_server.url)
    code, out, err = invoke("worker", "--farm-dir", tmp_path / "farm")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "--allow-root" in lines[0] and "Redis" in lines[0], err
    code, out, err = invoke("submit", job, "--farm-dir", tmp_path / "farm")
    assert code == 2 and "no roots" in err and redis_server.password not in err, err
    code, out, err = invoke("submit", job, "--farm-dir", tmp_path / "farm", "--allow-root", allowed, "--out", "/etc")
    assert code == 2 and "output /etc" in err and "outside the farm's roots" in err, err
    code, out, err = invoke("submit", job, "--farm-dir", tmp_path / "farm", "--allow-root", allowed)
    assert code == 0 and "1 frames enqueued" in out, err
