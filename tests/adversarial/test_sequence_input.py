"""Mesh sequence patterns: a frame number's format spec is bounded and checked at validation (one
line naming the job file, ``body.sequence`` and its YAML line), and the job's input hash covers
every file of the sequence."""

from __future__ import annotations

import shutil

from farmcoat.job import load_job

from .helpers import SPOT, write_job


def _sequence_job(tmp_path, pattern: str, frames: str = "1-2"):
    path = write_job(tmp_path / "job.yaml", frames=frames, mesh=tmp_path / "spot.obj")
    shutil.copy(SPOT, tmp_path / "spot.obj")
    text = path.read_text().replace('spot.obj"\n', f'spot.obj"\n  sequence: "{pattern}"\n', 1)
    path.write_text(text)
    return path


# -- the job's input hash --------------------------------------------------------------------------------
def test_input_files_hold_every_file_of_the_sequence(tmp_path):
    """Frame 3 lies outside the job's frames but sets the sequence's range (and frame 2's motion
    reads it): before the fix it was not hashed, so changing it left frame 2 up to date."""
    for f in (1, 2, 3):
        shutil.copy(SPOT, tmp_path / f"b{f:04d}.obj")
    job = load_job(_sequence_job(tmp_path, "b{frame:04d}.obj"))
    assert job.input_files() == sorted([tmp_path / "spot.obj", *(tmp_path / f"b{f:04d}.obj" for f in (1, 2, 3))])
