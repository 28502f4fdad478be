"""No command writes a user-named output over a run's own files (item 4): ``assemble --usd``,
``preview --sheet/--gif``, ``bless --golden``, ``check --report`` and ``export --script`` refuse, in
one line, the manifest, a file it records as an output and anything in the run's folders. And a
relative ``--out`` is the same folder for every output (item 11: the USD files went to OUT/OUT/usd)."""

from __future__ import annotations

import json
import shutil

import pytest

from farmcoat.rundir import RunDir

from .helpers import assert_cli_bad, invoke, write_job


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """A tiny job and its run of frames 1-2 with USD files (computed in this process)."""
    folder = tmp_path_factory.mktemp("own")
    job = write_job(folder / "job.yaml", frames="1-2")
    code, _, err = invoke("frame", job, "--frames", "1-2", "--out", folder / "run", "--usd", "coats")
    assert code == 0, err
    return job, folder / "run"


@pytest.fixture
def run(pristine, tmp_path):
    """A copy of the run: ``(job, out)``."""
    job, run = pristine
    shutil.copytree(run, tmp_path / "run")
    return job, tmp_path / "run"


def _contents(out):
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def _assert_refused(out, before, code, err, where):
    assert_cli_bad(code, err, f"{where}: ", "would overwrite the files of the run")
    assert _contents(out) == before  # nothing of the run written over, nothing added


@pytest.mark.parametrize(
    "target",
    ["{out}/usd/tiny.0001.usd", "usd/tiny.0002.usd", "usd/shot.usd", "frames/shot.usda", "logs/shot.usdc"],
)
def test_assemble_never_writes_over_the_run(run, target):
    job, out = run
    before = _contents(out)
    code, _, err = invoke("assemble", out, "--usd", target.format(out=out))
    _assert_refused(out, before, code, err, "assemble --usd")
    code, stdout, _ = invoke("run", job, "--out", out, "--usd", "coats")
    assert code == 0 and "0 frames done, 2 up to date" in stdout


def test_assemble_never_writes_over_an_output_the_manifest_records(run):
    """An output recorded outside the run's folders (a hand-edited manifest) is the run's too."""
    _, out = run
    manifest = json.loads(RunDir(out).manifest_path.read_text())
    manifest["frames"]["1"]["outputs"]["usd"] = "tiny.0001.usd"
    RunDir(out).manifest_path.write_text(json.dumps(manifest))
    shutil.move(out / "usd" / "tiny.0001.usd", out / "tiny.0001.usd")
    before = _contents(out)
    code, _, err = invoke("assemble", out, "--usd", "tiny.0001.usd")
    _assert_refused(out, before, code, err, "assemble --usd")
    code, stdout, err = invoke("assemble", out, "--usd", "shot.usd")
    assert code == 0 and (out / "shot.usd").is_file(), err


@pytest.mark.parametrize(
    ("option", "target"),
    [("--sheet", "frames/tiny.0001.png"), ("--sheet", "manifest.json"), ("--gif", "logs/tiny.gif")],
)
def test_preview_never_writes_over_the_run(run, option, target):
    _, out = run
    before = _contents(out)
    code, _, err = invoke("preview", out, option, out / target)
    _assert_refused(out, before, code, err, f"preview {option}")
    code, _, err = invoke("preview", out, option, out / f"preview{target[-4:]}")
    assert code == 0 and (out / f"preview{target[-4:]}").is_file(), err


def test_bless_never_writes_goldens_into_the_run(run):
    _, out = run
    before = _contents(out)
    code, _, err = invoke("bless", out, "--golden", out / "frames")
    _assert_refused(out, before, code, err, "bless --golden")


def test_check_never_writes_its_report_into_the_run(run, tmp_path):
    _, out = run
    shutil.copytree(out / "frames", tmp_path / "goldens")
    before = _contents(out)
    code, _, err = invoke("check", out, "--golden", tmp_path / "goldens", "--report", out / "logs")
    _assert_refused(out, before, code, err, "check --report")


@pytest.mark.parametrize(("manager", "target"), [("--slurm", "manifest.json"), ("--opencue", "frames/tiny.xml")])
def test_export_never_writes_its_script_over_the_run(run, manager, target):
    job, out = run
    before = _contents(out)
    code, _, err = invoke("export", job, manager, "--out", out, "--script", out / target)
    _assert_refused(out, before, code, err, "export --script")


@pytest.mark.parametrize("command", ["frame", pytest.param("run", marks=pytest.mark.slow)])
def test_a_relative_out_holds_the_usd_files_too(tmp_path, monkeypatch, command):
    job = write_job(tmp_path / "job.yaml", frames="1")
    monkeypatch.chdir(tmp_path)
    frames = ["--frame", "1"] if command == "frame" else []
    code, _, err = invoke(command, job, *frames, "--out", "ou", "--usd", "coats")
    assert code == 0, err
    assert (tmp_path / "ou" / "usd" / "tiny.0001.usd").is_file()
    assert not (tmp_path / "ou" / "ou").exists()
    record = RunDir(tmp_path / "ou").read_manifest()["frames"]["1"]
    assert all((tmp_path / "ou" / rel).is_file() for rel in record["outputs"].values())
    code, stdout, err = invoke("run", job, "--out", "ou", "--usd", "coats")
    assert code == 0 and "0 frames done, 1 up to date" in stdout, (stdout, err)
