"""SLURM array scripts: indices to frames, overrides, and a task that renders its frame."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.farm import (
    export_slurm,
    open_farm,
    slurm_script,
    submit,
)
from farmcoat.farm.export import farmcoat_command, running_farmcoat, slurm_companions
from farmcoat.job import load_job
from farmcoat.rundir import RunDir

from .helpers import make_job


# -- SLURM export --------------------------------------------------------------------------------------
def _run_array_task(script: Path, index: int, stub: Path) -> str:
    env = {**os.environ, "SLURM_ARRAY_TASK_ID": str(index), "FARMCOAT": str(stub)}
    return subprocess.run(
        ["bash", str(script)], env=env, capture_output=True, text=True, check=True, timeout=120
    ).stdout


@pytest.mark.parametrize(
    "frames, array, tasks",
    [
        ("1-8", "1-8", {1: 1, 4: 4, 8: 8}),
        ("1-8x2", "1-7:2", {1: 1, 3: 3, 7: 7}),
        ("1,3,4,9", "0-3", {0: 1, 1: 3, 2: 4, 3: 9}),  # gaps: a mapping
        ("995-1004", "0-9", {0: 995, 9: 1004}),  # past SLURM's default array bound: a mapping
    ],
)
def test_slurm_script_maps_array_indices_to_frames(tmp_path, frames, array, tasks):
    job_path = make_job(tmp_path, frames="1-2000")
    script = export_slurm(job_path, tmp_path / "job.sbatch", frames=frames)
    text = script.read_text()
    assert f"#SBATCH --array={array}\n" in text and os.access(script, os.X_OK)
    stub = tmp_path / "stub"
    stub.write_text('#!/bin/sh\necho "$@"\n')
    stub.chmod(0o755)
    for index, frame in tasks.items():
        assert _run_array_task(script, index, stub).split() == ["frame", str(job_path), "--frame", str(frame)]


@pytest.mark.parametrize(
    "frames, chunk, array, tasks",
    [
        ("1-8", 3, "0-2", {0: "1-3", 1: "4-6", 2: "7,8"}),
        ("1,3,4,9,10", 2, "0-2", {0: "1,3", 1: "4,9", 2: "10"}),
        ("-3-2", 4, "0-1", {0: "-3-0", 1: "1,2"}),
    ],
)
def test_slurm_script_chunks_run_one_process_a_chunk(tmp_path, frames, chunk, array, tasks):
    """With ``chunk``, each array task passes its chunk to one ``farmcoat frame --frames``."""
    from farmcoat.frameranges import parse_frames

    job_path = make_job(tmp_path, frames="-10-2000")
    script = export_slurm(job_path, tmp_path / "job.sbatch", frames=frames, chunk=chunk)
    text = script.read_text()
    assert f"#SBATCH --array={array}\n" in text and f"{chunk} frames per array task" in text
    stub = tmp_path / "stub"
    stub.write_text('#!/bin/sh\necho "$@"\n')
    stub.chmod(0o755)
    seen = []
    for index, expected in tasks.items():
        words = _run_array_task(script, index, stub).split()
        assert words[:3] == ["frame", str(job_path), "--frames"]
        seen += parse_frames(words[3])
        assert words[3] == expected
    assert seen == parse_frames(frames)


def test_slurm_chunk_must_be_whole_and_positive(tmp_path):
    job_path = make_job(tmp_path, frames="1-8")
    for bad in (0, -2, 1.5, True):
        with pytest.raises(FarmcoatError, match="--chunk"):
            export_slurm(job_path, tmp_path / "job.sbatch", chunk=bad)


def test_slurm_script_passes_overrides(tmp_path):
    job_path = make_job(tmp_path, frames="1-2")
    script = export_slurm(job_path, tmp_path / "job.sbatch", overrides={"render.spp": 4, "coats.0.scale": 1.5})
    stub = tmp_path / "stub"
    stub.write_text('#!/bin/sh\nfor a in "$@"; do echo "$a"; done\n')
    stub.chmod(0o755)
    assert _run_array_task(script, 2, stub).splitlines() == [
        "frame",
        str(job_path),
        "--frame",
        "2",
        "--set",
        "render.spp=4",
        "--set",
        "coats.0.scale=1.5",
    ]


def test_overrides_make_a_different_job(tmp_path):
    farm = open_farm(None, tmp_path / "farm")
    job_path = make_job(tmp_path, frames="1")
    plain = submit(job_path, farm=farm)
    changed = submit(job_path, overrides={"render.spp": 1}, farm=farm)
    assert plain.job_id != changed.job_id and changed.enqueued == [1]
    assert farm.store.job(changed.job_id)["overrides"] == {"render.spp": 1}


def test_slurm_task_renders_its_frame(tmp_path, warm_kernels):
    job_path = make_job(tmp_path, frames="2,5,6")
    farmcoat = Path(sys.executable).with_name("farmcoat")
    script = export_slurm(job_path, farmcoat=str(farmcoat))
    assert script == load_job(job_path).output / "tiny.sbatch" and (script.parent / "logs").is_dir()
    assert "--output=" in slurm_script(job_path)
    plan, _ = slurm_companions(script)
    planned = subprocess.run(["bash", str(plan)], capture_output=True, text=True, timeout=300)  # the plan job, first
    assert planned.returncode == 0, planned.stderr
    assert "plan" in RunDir(script.parent).read_manifest() and list((script.parent / "plan").glob("shot-*.npz"))
    _run_array_task(script, 1, farmcoat)
    assert sorted(p.name for p in (script.parent / "frames").iterdir()) == ["tiny.0005.exr"]


# -- the plan job and the submit script -------------------------------------------------------------------
def _stub(tmp_path: Path, name: str = "stub") -> Path:
    """A farmcoat that prints its arguments, one a line."""
    stub = tmp_path / name
    stub.write_text('#!/bin/sh\nfor a in "$@"; do printf "%s\\n" "$a"; done\n')
    stub.chmod(0o755)
    return stub


def test_slurm_export_writes_the_plan_job_and_the_submit_script(tmp_path):
    out = tmp_path / "o ut's"
    job_path = make_job(tmp_path, frames="1-8")
    sbatch = {"partition": "render", "array": "1-8%2"}
    script = export_slurm(
        job_path, frames="1-4", out_dir=out, write_coats=True, overrides={"render.spp": 4}, sbatch=sbatch, chunk=2
    )
    plan, submit = slurm_companions(script)
    assert (script, plan, submit) == (out / "tiny.sbatch", out / "tiny.plan.sbatch", out / "tiny.submit.sh")
    for path in (script, plan, submit):
        assert os.access(path, os.X_OK)
        checked = subprocess.run(["bash", "-n", str(path)], capture_output=True, text=True, timeout=60)
        assert checked.returncode == 0, checked.stderr
    options = [line for line in plan.read_text().splitlines() if line.startswith("#SBATCH")]
    assert options == [  # the array's site options, but no array: one task
        "#SBATCH --job-name=farmcoat-tiny-plan",
        f"#SBATCH --output={shlex.quote(str(out / 'logs' / 'slurm-tiny-plan-%j.out'))}",
        "#SBATCH --partition=render",
    ]
    env = {**os.environ, "FARMCOAT": str(_stub(tmp_path))}
    ran = subprocess.run(["bash", str(plan)], env=env, capture_output=True, text=True, check=True, timeout=60)
    assert ran.stdout.splitlines() == ["plan", str(job_path), "--out", str(out), "--set", "render.spp=4"]  # no --coats


def test_slurm_scripts_run_the_farmcoat_given(tmp_path):
    job_path = make_job(tmp_path, frames="1-2")
    given = _stub(tmp_path, "farm coat's $(x)")
    script = export_slurm(job_path, tmp_path / "job.sbatch", farmcoat=str(given))
    plan, _ = slurm_companions(script)
    env = {k: v for k, v in os.environ.items() if k != "FARMCOAT"}
    for path, words in ((plan, ["plan", str(job_path)]), (script, ["frame", str(job_path), "--frame", "2"])):
        ran = subprocess.run(
            ["bash", str(path)], env={**env, "SLURM_ARRAY_TASK_ID": "2"}, capture_output=True, text=True, timeout=60
        )
        assert ran.returncode == 0 and ran.stdout.splitlines() == words, ran.stderr


def _fake_sbatch(folder: Path, fail: bool = False) -> Path:
    """An ``sbatch`` that records its arguments (a JSON list a line) and prints a job id as
    ``--parsable`` does (the first with a cluster name); with ``fail``, refuses every job."""
    folder.mkdir()
    sbatch = folder / "sbatch"
    sbatch.write_text(
        f"#!{sys.executable}\n"
        "import json, pathlib, sys\n"
        "log = pathlib.Path(__file__).with_name('calls')\n"
        "calls = log.read_text().splitlines() if log.exists() else []\n"
        "log.write_text(''.join(c + '\\n' for c in [*calls, json.dumps(sys.argv[1:])]))\n"
        + ("sys.exit('sbatch: error: Batch job submission failed: Invalid partition name specified')\n" if fail else "")
        + "print('4100;cluster' if not calls else 4100 + len(calls))\n"
    )
    sbatch.chmod(0o755)
    return folder / "calls"


def _calls(log: Path) -> list[list[str]]:
    return [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []


def test_the_submit_script_submits_the_frames_after_the_plan(tmp_path):
    job_path = make_job(tmp_path, frames="1-8")
    script = export_slurm(job_path, tmp_path / "my job's.sbatch")
    plan, submit = slurm_companions(script)
    assert (plan.name, submit.name) == ("my job's.plan.sbatch", "my job's.submit.sh")
    log = _fake_sbatch(tmp_path / "bin")
    env = {**os.environ, "PATH": f"{tmp_path / 'bin'}{os.pathsep}{os.environ['PATH']}"}
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    ran = subprocess.run(["bash", str(submit)], env=env, cwd=elsewhere, capture_output=True, text=True, timeout=60)
    assert ran.returncode == 0, ran.stderr
    assert _calls(log) == [
        ["--parsable", str(plan)],
        ["--parsable", "--dependency=afterok:4100", "--kill-on-invalid-dep=yes", str(script)],
    ]
    assert "the plan as job 4100 and the frames as job 4101" in ran.stdout


def test_a_plan_sbatch_refuses_submits_no_frames(tmp_path):
    job_path = make_job(tmp_path, frames="1-8")
    _, submit = slurm_companions(export_slurm(job_path))
    log = _fake_sbatch(tmp_path / "bin", fail=True)
    env = {**os.environ, "PATH": f"{tmp_path / 'bin'}{os.pathsep}{os.environ['PATH']}"}
    ran = subprocess.run(["bash", str(submit)], env=env, capture_output=True, text=True, timeout=60)
    assert ran.returncode != 0 and "Invalid partition" in ran.stderr
    assert len(_calls(log)) == 1  # the plan's submission only


def test_cli_export_slurm_says_to_run_the_submit_script(tmp_path):
    from click.testing import CliRunner

    from farmcoat.cli import main

    job_path = make_job(tmp_path, frames="1-8")
    result = CliRunner().invoke(main, ["export", str(job_path), "--slurm", "--out", str(tmp_path / "o ut")])
    assert result.exit_code == 0, result.output
    submit = tmp_path / "o ut" / "tiny.submit.sh"
    assert f"submit both with: bash {shlex.quote(str(submit))}" in result.output and submit.is_file()
    frame_line = (tmp_path / "o ut" / "tiny.sbatch").read_text().splitlines()[-2]
    assert frame_line.startswith(f"FARMCOAT=${{FARMCOAT:-{shlex.quote(running_farmcoat())}}}")


# -- the farmcoat command the tasks run -------------------------------------------------------------------
def test_running_farmcoat_is_this_one(tmp_path, monkeypatch):
    assert running_farmcoat() == str(Path(sys.executable).with_name("farmcoat"))  # under pytest: the venv's
    started = _stub(tmp_path, "farmcoat")
    monkeypatch.setattr(sys, "argv", [str(started), "export"])
    assert running_farmcoat() == str(started)
    monkeypatch.setattr(sys, "argv", ["pytest"])
    monkeypatch.setattr(sys, "executable", str(tmp_path / "empty" / "python"))
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert running_farmcoat() == "farmcoat"


def test_farmcoat_command_is_made_absolute_and_checked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert farmcoat_command("bin/farmcoat") == str(tmp_path / "bin" / "farmcoat")
    assert farmcoat_command("farmcoat-2") == "farmcoat-2"
    assert farmcoat_command("~/bin/farmcoat") == str(Path.home() / "bin" / "farmcoat")
    for bad, problem in (("", "empty"), ("  ", "empty"), ("a\nb", "control character")):
        with pytest.raises(FarmcoatError, match=f"--farmcoat: .*{problem}"):
            farmcoat_command(bad)
