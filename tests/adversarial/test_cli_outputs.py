"""One line, never a traceback, when outputs or the farm's state cannot be written or read
(issue 9, item 9), and progress that says what happened to each frame (item 10).

Real faults where the machine allows them: a full disk and a read-only file system are small
tmpfs mounts (root with mount rights); without them, a read-only directory is a chmod (non-root)
and the full-disk test is skipped."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from tests.farm.conftest import _roots  # noqa: F401 (fixture: the farm's roots for tmp_path)
from tests.farm.helpers import make_job

from .helpers import invoke, run_cli, write_job


def _mount(path: Path, options: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return False
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True)
    return proc.returncode == 0


@pytest.fixture
def mounts():
    made = []

    def mount(path: Path, options: str) -> bool:
        ok = _mount(path, options)
        if ok:
            made.append(path)
        return ok

    yield mount
    for path in reversed(made):
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def make_readonly(path: Path, mounts) -> None:
    """``path`` (a directory, kept with what is in it) made read-only: a read-only tmpfs copy of
    it when this machine lets us mount, else a chmod (which root ignores: then skip)."""
    if os.geteuid() == 0:
        stash = path.with_name(path.name + ".stash")
        path.rename(stash)
        if not mounts(path, "size=16m"):
            stash.rename(path)
            pytest.skip("root without mount rights: cannot make a read-only directory")
        subprocess.run(["cp", "-a", f"{stash}/.", str(path)], check=True)
        subprocess.run(["mount", "-o", "remount,ro", str(path)], check=True)
    else:
        for p in [path, *path.rglob("*")]:
            p.chmod(p.stat().st_mode & ~0o222)


def assert_one_line(code, err, exit_code, *needles):
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == exit_code and len(lines) == 1 and "Traceback" not in err, (code, err)
    for needle in needles:
        assert needle in lines[0], (needle, err)


# -- run --out / frame --out on a read-only directory --------------------------------------------------------
@pytest.mark.parametrize("command", [["run"], ["frame", "--frame", "1"]])
def test_output_on_a_read_only_directory_is_one_line(tmp_path, mounts, command):
    job = write_job(tmp_path / "job.yaml", frames="1")
    ro = tmp_path / "ro"
    ro.mkdir()
    make_readonly(ro, mounts)
    code, out, err = invoke(command[0], job, *command[1:], "--out", ro / "out")
    assert_one_line(code, err, 2, "--out", "not writable")
    code, out, err = invoke(command[0], job, *command[1:], "--out", ro)
    assert_one_line(code, err, 2, f"--out: {ro}: not writable")


# -- the manifest on a full disk --------------------------------------------------------------------------------
def test_run_on_a_full_disk_is_one_line(tmp_path, mounts):
    full = tmp_path / "full"
    if not mounts(full, "size=64k"):
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    job = write_job(tmp_path / "job.yaml", frames="1-2")
    (full / "out").mkdir()
    fd = os.open(full / "filler", os.O_WRONLY | os.O_CREAT)  # every block: none for a manifest
    try:
        while True:
            os.write(fd, b"\0" * 1024)
    except OSError:
        pass
    finally:
        os.close(fd)
    code, out, err = run_cli("run", job, "--out", full / "out")
    assert_one_line(code, err, 1, "manifest.json: cannot write (No space left on device)")
    assert not [p for p in (full / "out").rglob("*") if ".tmp" in p.name]


# -- progress and summary of a frame that failed -------------------------------------------------------------
def test_progress_says_failed_for_a_frame_that_failed(tmp_path):
    job = write_job(tmp_path / "job.yaml", frames="1-3")
    out = tmp_path / "out"
    (out / "frames" / "tiny.0002.exr").mkdir(parents=True)  # frame 2's EXR cannot be put in place
    code, stdout, stderr = invoke("run", job, "--out", out)
    assert "frame 2 failed" in stderr and "frame 2 done" not in stderr, stderr
    assert "frame 1 done" in stderr and "frame 3 done" in stderr, stderr
    assert "2 frames done, 0 up to date, 1 failed" in stdout and "frame 2 failed (environment)" in stdout, stdout
    assert "tiny.0002.exr: cannot write" in stdout and code == 1, stdout


# -- the farm's state: damaged, or in a read-only directory -----------------------------------------------------
FARM_COMMANDS = [
    ["status"],
    ["status", "JOB"],
    ["cancel", "JOB"],
    ["retry", "JOB"],
    ["logs", "JOB", "1"],
    ["worker"],
    ["submit", "JOBFILE"],
]


def _farm_with_a_job(tmp_path):
    from farmcoat.farm import open_farm, submit

    farm = open_farm(None, tmp_path / "farm")
    job = make_job(tmp_path, frames="1")
    result = submit(job, farm=farm)
    farm.close()
    return job, result.job_id


def _commands(job, job_id):
    return [[str(a).replace("JOBFILE", str(job)).replace("JOB", job_id) for a in c] for c in FARM_COMMANDS]


def test_every_command_on_a_damaged_state_database_is_one_line(tmp_path):
    job, job_id = _farm_with_a_job(tmp_path)
    state = tmp_path / "farm" / "state.sqlite"
    for suffix in ("-wal", "-shm"):
        Path(f"{state}{suffix}").unlink(missing_ok=True)
    data = bytearray(state.read_bytes())
    data[:16] = b"not a database!!"
    state.write_bytes(bytes(data))
    for command in _commands(job, job_id):
        code, out, err = invoke(*command, "--farm-dir", tmp_path / "farm")
        assert_one_line(code, err, 2, "state.sqlite: not a farm state database", "move it away")


@pytest.mark.parametrize(
    "sql",
    [
        "UPDATE frames SET data = '{}'",
        "UPDATE frames SET data = '\"x\"'",
        "UPDATE frames SET data = '[1]'",
        "UPDATE jobs SET data = '5'",
    ],
)
def test_status_and_retry_on_a_damaged_record_are_one_line(tmp_path, sql):
    import sqlite3

    job, job_id = _farm_with_a_job(tmp_path)
    state = tmp_path / "farm" / "state.sqlite"
    with sqlite3.connect(state) as db:
        db.execute(sql)
    db.close()
    needles = [f"state.sqlite: job {job_id}" + ("" if "jobs" in sql else " frame 1"), "damaged farm state record"]
    for command in (["status"], ["status", job_id], ["retry", job_id]):
        code, out, err = invoke(*command, "--farm-dir", tmp_path / "farm")
        assert_one_line(code, err, 2, *needles)


def test_every_command_on_a_read_only_farm_directory_is_one_line(tmp_path, mounts):
    job, job_id = _farm_with_a_job(tmp_path)
    make_readonly(tmp_path / "farm", mounts)
    for command in _commands(job, job_id):
        code, out, err = invoke(*command, "--farm-dir", tmp_path / "farm")
        lines = [line for line in err.splitlines() if line.strip()]
        assert code in (1, 2) and len(lines) == 1 and "Traceback" not in err, (command, code, err)
        assert "farm" in lines[0], (command, err)
    code, out, err = invoke("status", "--farm-dir", tmp_path / "missing" / "farm")
    assert code == 0  # a new farm directory is made
    make_readonly(tmp_path / "missing", mounts)
    code, out, err = invoke("status", "--farm-dir", tmp_path / "missing" / "other")
    assert_one_line(code, err, 2, "farm directory", "cannot create")
