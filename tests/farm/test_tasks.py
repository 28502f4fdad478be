"""Render messages and the rule that outputs stay inside the output directory."""

from __future__ import annotations

import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.farm import (
    open_farm,
    submit,
)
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
