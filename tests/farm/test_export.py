"""SLURM array scripts: indices to frames, overrides, and a task that renders its frame."""

from __future__ import annotations

import os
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
from farmcoat.job import load_job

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
    script = export_slurm(job_path)
    assert script == load_job(job_path).output / "tiny.sbatch" and (script.parent / "logs").is_dir()
    assert "--output=" in slurm_script(job_path)
    farmcoat = Path(sys.executable).with_name("farmcoat")
    _run_array_task(script, 1, farmcoat)
    assert sorted(p.name for p in (script.parent / "frames").iterdir()) == ["tiny.0005.exr"]
