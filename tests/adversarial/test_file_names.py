"""A job name or path too long for the files a frame writes is bad input, refused at validation in one
line naming the field, not an "(environment): File name too long" at the first write (which the farm
would retry). Before the fix a 250-character name validated and every frame failed as if the disk had."""

from __future__ import annotations

import pytest

from farmcoat.fileio import NAME_MAX, PATH_MAX
from farmcoat.job import load_job
from farmcoat.rundir import longest_files

from .helpers import assert_cli_bad, invoke, raises_one_line, write_job

#: The longest job name whose files all fit a file name (every name farmcoat adds to it included).
LONGEST = NAME_MAX - max(len(file.name) for file in longest_files(""))


def test_the_longest_name_leaves_room_for_every_file():
    assert LONGEST == 216  # .NAME.-2147483648.diff.png.xxxxxxxx.tmp.png adds 39


@pytest.mark.parametrize("length", [LONGEST + 1, 250])
def test_a_name_too_long_for_its_files_is_one_line(tmp_path, length):
    code, out, err = invoke("validate", write_job(tmp_path / "job.yaml", name="a" * length, frames="1"))
    assert_cli_bad(code, err, "job.yaml:1: name", f"is {length} characters", f"more than the {LONGEST}")


def test_a_set_name_too_long_is_one_line(tmp_path):
    job = write_job(tmp_path / "job.yaml", frames="1")
    code, _, err = invoke("validate", job, "--set", f"name={'a' * 250}")
    assert_cli_bad(code, err, "name", "is 250 characters")


@pytest.mark.slow
def test_the_longest_name_writes_every_output_at_the_widest_frame(tmp_path):
    """Frame -2147483648 of a job named with LONGEST letters: the EXR, PNG, coat, USD and log (and
    their temporaries) are all written."""
    job = write_job(tmp_path / "job.yaml", name="a" * LONGEST, frames='"-2147483648"', output=tmp_path / "out")
    job.write_text(job.read_text().replace("  spp: 1\n", "  spp: 1\n  png: true\n"))
    code, out, err = invoke("run", job, "--coats", "--usd", "coats")
    assert code == 0 and "1 frames done" in out, (out, err)
    kinds = {path.parent.name for path in (tmp_path / "out").rglob(f"{'a' * LONGEST}.-2147483648.*")}
    assert kinds == {"frames", "coats", "usd", "logs"}


def _deep(folder, total: int):
    """A path under ``folder`` of folders of 200 letters, ``total`` bytes long."""
    path = str(folder)
    while len(path) + 201 < total:
        path += "/" + "d" * 200
    return path + "/" + "e" * (total - len(path) - 1)


@pytest.mark.parametrize(
    "field, line, value, needle",
    [
        ("output", 4, lambda tmp: f"{tmp}/{'o' * 300}/out", "300 bytes"),
        ("output", 4, lambda tmp: _deep(tmp, PATH_MAX + 1), f"more than the {PATH_MAX}"),
        ("output", 4, lambda tmp: _deep(tmp, PATH_MAX - 20), "too long for the files written under it"),
        ("body.mesh", 7, lambda tmp: f"{tmp}/{'m' * 300}.obj", "304 bytes"),
        ("body.mesh", 7, lambda tmp: _deep(tmp, PATH_MAX + 1), f"more than the {PATH_MAX}"),
    ],
)
def test_a_path_no_file_system_holds_is_one_line(tmp_path, field, line, value, needle):
    where = {"output": {"output": value(tmp_path)}, "body.mesh": {"mesh": value(tmp_path)}}[field]
    job = write_job(tmp_path / "job.yaml", frames="1", **where)
    raises_one_line(lambda: load_job(job), f"job.yaml:{line}: {field}", needle)
