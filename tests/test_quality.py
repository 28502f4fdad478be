"""Coat quality in the product: `farmcoat measure`, figures in every frame's record, and `check`
failing a frame whose figures exceed the job's quality: thresholds."""

import json

import pytest
from click.testing import CliRunner

from farmcoat.check import bless, check_dirs
from farmcoat.cli import main
from farmcoat.local import run_job
from farmcoat.quality import assess_job
from farmcoat.rundir import RunDir

from .test_cli import GOOD_JOB


@pytest.fixture
def job(tmp_path):
    path = tmp_path / "job.yaml"
    path.write_text(GOOD_JOB + "quality: {max_pairs: 1000000, max_inside_percent: 100}\n")
    return path


def test_every_frame_records_its_quality_and_the_job_its_thresholds(job, tmp_path):
    summary = run_job(job, frames=[1, 2])
    assert not summary.failed, summary.describe()
    manifest = RunDir(tmp_path / "out").read_manifest(required=True)
    assert manifest["quality"]["max_pairs"] == 1000000
    for frame in ("1", "2"):
        q = manifest["frames"][frame]["quality"]
        assert q["coats"][0]["feathers"] == 40 and q["problems"] == []
        assert q["pairs"] == q["coats"][0]["pairs"] >= 0
    # The wing's animation starts at frame 1: frame 1 has no frame before it, frame 2 has frame 1.
    assert manifest["frames"]["1"]["quality"]["pop"] is None
    assert manifest["frames"]["2"]["quality"]["pop"] >= 0


def test_check_fails_a_frame_whose_coat_exceeds_the_thresholds_even_if_the_image_passes(job, tmp_path):
    assert not run_job(job, frames=[2]).failed
    bless(tmp_path / "out", tmp_path / "golden")
    assert check_dirs(tmp_path / "out", tmp_path / "golden").passed
    # The same frames, now held to a bound the coat cannot meet: the image is identical, the coat is not good enough.
    manifest_path = RunDir(tmp_path / "out").manifest_path
    manifest = json.loads(manifest_path.read_text())
    manifest["quality"]["max_inside_percent"] = -1.0
    manifest_path.write_text(json.dumps(manifest))
    report = check_dirs(tmp_path / "out", tmp_path / "golden")
    (frame,) = report.frames
    assert frame.verdict == "fail" and frame.flip == 0.0
    assert frame.messages == [
        f"coat quality: inside percent {frame.quality['inside_percent']:g} > max_inside_percent -1"
    ]
    assert "coat quality:" in (tmp_path / "out" / "check" / "report.html").read_text()
    # The same for the feathers crossing the body surface.
    manifest["quality"].update(max_inside_percent=None, max_body_crossings=-1)
    manifest_path.write_text(json.dumps(manifest))
    (frame,) = check_dirs(tmp_path / "out", tmp_path / "golden").frames
    assert frame.verdict == "fail" and frame.messages == [
        f"coat quality: body crossings {frame.quality['body_crossings']} > max_body_crossings -1"
    ]


def test_measure_command_prints_each_frame_writes_json_and_fails_on_thresholds(job, tmp_path):
    out = tmp_path / "q.json"
    result = CliRunner().invoke(main, ["measure", str(job), "--frames", "1-2", "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert [line.split(":")[0] for line in result.output.splitlines()] == ["frame 1", "frame 2"]
    frames = json.loads(out.read_text())["frames"]
    assert [f["frame"] for f in frames] == [1, 2] and all(f["problems"] == [] for f in frames)
    assert all(f["body_crossings"] == f["coats"][0]["body_crossings"] >= 0 for f in frames)
    assert all(" crossing the body" in line for line in result.output.splitlines())
    strict = CliRunner().invoke(main, ["measure", str(job), "--frames", "2", "--set", "quality.max_bald_percent=0"])
    assert strict.exit_code == 1 and "FAIL: bald percent" in strict.output


def test_rigid_placement_is_measured_worse_than_the_field(job):
    field, rigid = (assess_job(job, [2], deform=mode)[0] for mode in ("field", "rigid"))
    assert rigid["inside_percent"] > field["inside_percent"]


@pytest.mark.parametrize("limit", ["max_pairs", "max_body_crossings"])
def test_bad_quality_thresholds_are_one_line(job, limit):
    job.write_text(job.read_text().replace("max_pairs: 1000000", f"{limit}: -1"))
    result = CliRunner().invoke(main, ["validate", str(job)])
    assert result.exit_code == 2
    assert result.output.strip().endswith(f"quality.{limit}: must be >= 0 (got -1)")


def test_forcing_field_or_rigid_on_a_levels_job_grows_every_feather():
    """``measure --deform field`` on a job with ``max_stem`` (a levels setting) measures the coat in
    that mode with every placed feather, instead of refusing the job."""
    import tempfile
    from pathlib import Path

    from farmcoat.job import load_job
    from farmcoat.quality import deform_overrides

    scales = Path(__file__).resolve().parents[1] / "jobs" / "scales.yaml"
    job = load_job(scales, {"coats.0.deform": "levels", "coats.0.max_stem": 0.5})
    assert deform_overrides(job, "levels") == {"coats.0.deform": "levels"}
    assert deform_overrides(job, "rigid") == {"coats.0.deform": "rigid", "coats.0.max_stem": None}
    out = Path(tempfile.mkdtemp()) / "q.json"
    args = ["--set", "coats.0.deform=levels", "--set", "coats.0.max_stem=0.5"]
    levels = CliRunner().invoke(main, ["measure", str(scales), *args, "--json", str(out)])
    assert levels.exit_code == 0, levels.output
    kept = json.loads(out.read_text())["frames"][0]["coats"][0]["feathers"]
    result = CliRunner().invoke(main, ["measure", str(scales), *args, "--deform", "field", "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert kept < json.loads(out.read_text())["frames"][0]["coats"][0]["feathers"] == 320  # every placed scale
