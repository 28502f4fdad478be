"""Mesh sequence patterns: a frame number's format spec is bounded and checked at validation (one
line naming the job file, ``body.sequence`` and its YAML line), and the job's input hash covers
every file of the sequence."""

from __future__ import annotations

import shutil

import pytest

from farmcoat.animation import load_body
from farmcoat.job import load_job

from .helpers import SPOT, assert_cli_bad, raises_one_line, write_job
from .limited import run_limited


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


# -- the frame number's format -----------------------------------------------------------------------------
# Before the fix validate formatted the pattern as it was: {frame:>999999999} took 19 s and ended in an
# OSError traceback (a name of a gigabyte), a wider one in a MemoryError; conversions, attributes,
# hexadecimal, two frame fields validated.
@pytest.mark.parametrize("spec", [">999999999", ">99999999999999999999"])
def test_a_huge_width_is_one_line(tmp_path, spec):
    code, _, err = run_limited("validate", _sequence_job(tmp_path, f"x{{frame:{spec}}}.obj"))
    assert_cli_bad(code, err, "job.yaml:8: body.sequence", "width", "more than 32")


BAD_PATTERNS = [
    "x{frame:>33}.obj",
    "x{frame!r}.obj",
    "x{frame!s:>4}.obj",
    "x{frame.real}.obj",
    "x{frame[0]}.obj",
    "x{frame:x}.obj",
    "x{frame:,}.obj",
    "x{frame:.3}.obj",
    "x{frame:{frame}}.obj",
    "x{frame:0<4}.obj",
    "x{frame}{frame}.obj",
    "x{other}.obj",
    "x{}.obj",
    "x{frame.obj",
    "x.obj",
]


@pytest.mark.parametrize("pattern", BAD_PATTERNS)
def test_a_bad_frame_format_is_one_line(tmp_path, pattern):
    raises_one_line(lambda: load_job(_sequence_job(tmp_path, pattern)), "job.yaml:8: body.sequence")


@pytest.mark.parametrize(
    "pattern",
    ["b{frame}.obj", "b{frame:04d}.obj", "b{frame:>6}.obj", "b{frame:0>4}.obj", "b{frame:_^5}.obj", "b{frame:32}.obj"],
)
def test_a_frame_format_validates_and_loads(tmp_path, pattern):
    """Padded with spaces or '_' too: before the fix such files were never found."""
    for f in (-1, 2):
        shutil.copy(SPOT, tmp_path / pattern.format(frame=f))
    job = load_job(_sequence_job(tmp_path, pattern))
    assert load_body(job.body.mesh, sequence=str(job.body.sequence)).frame_range == (-1, 2)
