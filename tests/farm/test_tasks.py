"""Render messages and the rule that outputs stay inside the output directory."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from celery.exceptions import Reject

from farmcoat.errors import FarmcoatError
from farmcoat.farm import (
    open_farm,
    submit,
    tasks,
)
from farmcoat.farm import state as st
from farmcoat.farm.tasks import parse_message
from farmcoat.job import load_job
from farmcoat.rundir import RunDir

from .helpers import make_job


# -- messages ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, kwargs, problem",
    [
        (["j", [1]], {}, "positional arguments are not accepted"),
        ([], {"frames": [1]}, "message: job: missing"),
        ([], {"job": "j"}, "message: frames: missing"),
        ([], {"job": "j", "frames": [1], "out": "/etc"}, "unknown field 'out'"),
        ([], {"job": "../j", "frames": [1]}, "message: job: not a job id"),
        ([], {"job": 7, "frames": [1]}, "message: job: not a job id"),
        ([], {"job": "j", "frames": "1-8"}, "frames: must be a non-empty list"),
        ([], {"job": "j", "frames": []}, "frames: must be a non-empty list"),
        ([], {"job": "j", "frames": [1, "2"]}, "frames: '2' is not a frame number"),
        ([], {"job": "j", "frames": [True]}, "frames: True is not a frame number"),
        ([], {"job": "j", "frames": list(range(10_001))}, "more than 10000 frames"),
    ],
)
def test_bad_message_names_the_problem(args, kwargs, problem):
    with pytest.raises(FarmcoatError, match=problem.replace("(", r"\(")):
        parse_message(args, kwargs)


def test_good_message_parses():
    assert parse_message([], {"job": "demo-1a2b3c4d", "frames": [1, 5]}) == ("demo-1a2b3c4d", [1, 5])


# -- a worker shutting down -------------------------------------------------------------------------------
def test_a_stopping_worker_starts_no_other_frame_and_gives_the_rest_back(tmp_path, monkeypatch):
    farm = open_farm(None, tmp_path / "farm")
    result = submit(make_job(tmp_path, frames="1-3"), chunk=3, farm=farm)
    runtime = tasks.Runtime(farm, "w@test", lease=30.0)
    monkeypatch.setattr(tasks, "RUNTIME", runtime)
    rendered = []

    def run_frame(rt, job, frame, token):
        rendered.append(frame)
        runtime.stopping.set()  # SIGTERM while the chunk's first frame renders
        farm.store.update(job["id"], [frame], lambda f, r: st.finish(r, farm.store.now(), token, "done", 0.1, None))
        return "done"

    monkeypatch.setattr(tasks, "_run_frame", run_frame)
    message = {"job": result.job_id, "frames": [1, 2, 3]}
    with pytest.raises(Reject) as chunk:
        tasks.run_task(SimpleNamespace(id="r-1"), [], message)
    assert chunk.value.requeue and rendered == [1]
    records = farm.store.frames(result.job_id)
    assert records[1]["state"] == "done"
    back = [(records[f]["state"], records[f]["attempts"], records[f]["token"]) for f in (2, 3)]
    assert back == [("queued", 0, None)] * 2
    assert {f for f, r in records.items() if r["lease_until"]} == {2, 3}  # under a dispatch lease again
    # A message received once the shutdown began goes back untouched.
    with pytest.raises(Reject) as late:
        tasks.run_task(SimpleNamespace(id="r-2"), [], {"job": result.job_id, "frames": [2]})
    assert late.value.requeue and rendered == [1] and farm.store.frames(result.job_id)[2] == records[2]
    farm.close()


# -- outputs stay inside the output directory --------------------------------------------------------------
def test_output_escaping_through_a_link_is_rejected(tmp_path):
    job_path = make_job(tmp_path, frames="1")
    job = load_job(job_path)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    job.output.mkdir(parents=True)
    (job.output / "frames").symlink_to(outside)
    with pytest.raises(FarmcoatError, match=r"output: frame 1's exr file .* outside the output directory"):
        RunDir(job.output).checked_frame_paths(job.name, 1, job.path)
    with pytest.raises(FarmcoatError, match="outside the output directory"):
        submit(job_path, farm=open_farm(None, tmp_path / "farm"))
    assert list(outside.iterdir()) == []


def test_outputs_inside_are_accepted(tmp_path):
    job = load_job(make_job(tmp_path, frames="1"))
    paths = RunDir(job.output).checked_frame_paths(job.name, 1, job.path)
    assert paths["exr"] == job.output / "frames" / "tiny.0001.exr"
