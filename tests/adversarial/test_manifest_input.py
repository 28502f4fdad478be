"""A ``manifest.json`` that is not one (item 5): wrong types, frame keys that are no frame numbers,
outputs outside the run directory, a file far too large. ``check``, ``preview`` and ``bless`` refuse
it in one line naming ``manifest.json`` and the field (exit 2); ``run`` treats a frame record that is
not one as absent (it computes the frame again and replaces the record), and an output outside the
run directory as missing, never as "up to date"."""

from __future__ import annotations

import json
import shutil

import pytest

from farmcoat.rundir import RunDir

from .helpers import assert_cli_bad, invoke, raises_one_line, write_job

BOUND = 64 * 2**20  # the largest manifest read (farmcoat.rundir.MAX_MANIFEST_BYTES)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """A tiny job and its run of frames 1-2 (computed in this process: no worker to start)."""
    folder = tmp_path_factory.mktemp("manifest")
    job = write_job(folder / "job.yaml", frames="1-2")
    code, out, err = invoke("frame", job, "--frames", "1-2", "--out", folder / "run")
    assert code == 0, err
    return job, folder / "run"


@pytest.fixture
def damaged(pristine, tmp_path):
    """``damage(change)``: a copy of the run whose manifest ``change(manifest, out)`` has edited,
    and its frames as goldens (``tmp_path/goldens``); returns ``(job, out)``."""
    job, run = pristine

    def damage(change):
        out = tmp_path / "run"
        shutil.copytree(run, out)
        shutil.copytree(run / "frames", tmp_path / "goldens")
        path = RunDir(out).manifest_path
        manifest = json.loads(path.read_text())
        change(manifest, out)
        path.write_text(json.dumps(manifest))
        return job, out

    return damage


def _set(*keys, value):
    """A change setting ``manifest[k0][k1]...`` to ``value``."""

    def change(manifest, out):
        target = manifest
        for key in keys[:-1]:
            target = target[key]
        target[keys[-1]] = value

    return change


def _key_abc(manifest, out):
    manifest["frames"]["abc"] = manifest["frames"]["1"]


#: case -> (change, the field the one line names)
BAD = {
    "frame-a-number": (_set("frames", "1", value=5), "frames.1: must be a mapping"),
    "outputs-text": (_set("frames", "1", "outputs", value="x"), "frames.1.outputs: must be a mapping"),
    "exr-a-number": (_set("frames", "1", "outputs", value={"exr": 5}), "frames.1.outputs.exr: must be a path"),
    "outputs-null": (_set("frames", "1", "outputs", value=None), "frames.1.outputs: must be a mapping, not null"),
    "frame-key-abc": (_key_abc, "frames: 'abc' is not a frame number"),
}


def _reader(command, out, tmp_path):
    """The arguments of a command that reads the run (and writes only outside it)."""
    return {
        "check": ["check", out, "--golden", tmp_path / "goldens", "--report", tmp_path / "report"],
        "preview": ["preview", out, "--sheet", tmp_path / "sheet.png"],
        "bless": ["bless", out, "--golden", tmp_path / "golden"],
    }[command]


@pytest.mark.parametrize("command", ["check", "preview", "bless"])
@pytest.mark.parametrize("case", sorted(BAD))
def test_a_record_that_is_not_one_is_one_line_for_readers(damaged, tmp_path, command, case):
    change, field = BAD[case]
    _, out = damaged(change)
    code, _, err = invoke(*_reader(command, out, tmp_path))
    assert_cli_bad(code, err, f"{out / 'manifest.json'}: {field}")
    assert not (tmp_path / "sheet.png").exists() and not (tmp_path / "golden").exists()


def _assert_frame_1_rendered_afresh(out):
    record = RunDir(out).read_manifest()["frames"]["1"]  # (strict: the manifest is whole again)
    assert record["status"] == "done" and record["outputs"]["exr"] == "frames/tiny.0001.exr"
    assert (out / "frames" / "tiny.0001.exr").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(BAD))
def test_run_treats_a_record_that_is_not_one_as_absent(damaged, case):
    job, out = damaged(BAD[case][0])
    code, stdout, err = invoke("run", job, "--out", out)
    assert code == 0 and "Traceback" not in err, err
    if case == "frame-key-abc":  # no frame of the job: dropped, the frames are up to date
        assert "0 frames done, 2 up to date" in stdout
        assert sorted(RunDir(out).read_manifest()["frames"]) == ["1", "2"]
    else:
        assert "1 frames done, 1 up to date" in stdout
    _assert_frame_1_rendered_afresh(out)


def _outside(where):
    """A change recording frame 1's EXR at a path outside the run (``where``: absolute, or a
    valid EXR reached by ``..``), with the run's own EXR deleted."""

    def change(manifest, out):
        if where == "escape":
            shutil.copyfile(out / "frames" / "tiny.0001.exr", out.parent / "outside.exr")
        manifest["frames"]["1"]["outputs"]["exr"] = "/etc/passwd" if where == "absolute" else "../outside.exr"
        (out / "frames" / "tiny.0001.exr").unlink()

    return change


@pytest.mark.parametrize("where", ["absolute", "escape"])
@pytest.mark.parametrize("command", [pytest.param("run", marks=pytest.mark.slow), "check", "preview", "bless"])
def test_an_output_outside_the_run_is_missing(damaged, tmp_path, command, where):
    job, out = damaged(_outside(where))
    if command == "run":
        code, stdout, err = invoke("run", job, "--out", out)
        assert code == 0 and "1 frames done, 1 up to date" in stdout, (stdout, err)  # not "up to date"
        _assert_frame_1_rendered_afresh(out)
        return
    args = _reader(command, out, tmp_path)
    code, stdout, err = invoke(*args, *(["--png"] if command == "preview" else []))
    if command == "check":  # the frames folder is compared: frame 1 is missing there
        assert code == 1 and "tiny.0001.exr is missing" in stdout, (stdout, err)
    elif command == "preview":  # frame 2 alone, and no PNG beside a file outside the run
        assert code == 0 and "1 frames previewed" in stdout, (stdout, err)
        assert not (tmp_path / "outside.png").exists()
    else:
        assert_cli_bad(code, err, "frame 1: no EXR output recorded in the run directory")
        assert not (tmp_path / "golden").exists()


@pytest.mark.parametrize("command", ["run", "check", "preview", "bless"])
def test_a_manifest_too_large_is_refused_before_it_is_read(damaged, tmp_path, command):
    """Valid JSON just over the bound (a 1.16 GB one was read whole: MemoryError)."""

    def pad(manifest, out):
        manifest["pad"] = "x" * BOUND

    job, out = damaged(pad)
    args = ["run", job, "--out", out] if command == "run" else _reader(command, out, tmp_path)
    code, _, err = invoke(*args)
    assert_cli_bad(code, err, f"error: {out / 'manifest.json'}: file: larger than 64 MiB, not a manifest")


def test_the_bound_reads_no_more_than_it_allows(tmp_path):
    """A file of any size costs at most the bound in memory: a sparse 1.16 GB one is refused."""
    import tracemalloc

    out = tmp_path / "run"
    out.mkdir()
    with (out / "manifest.json").open("wb") as fh:
        fh.write(b'{"frames": {')
        fh.truncate(1_160_000_000)
    tracemalloc.start()
    try:
        text = raises_one_line(RunDir(out).read_manifest)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert text == f"{out / 'manifest.json'}: file: larger than 64 MiB, not a manifest"
    assert peak < 2 * BOUND


@pytest.mark.parametrize("text", ["[" * 200_000, '{"frames": {"1": {"seconds": ' + "9" * 5000 + "}}}"])
@pytest.mark.parametrize("command", ["run", "check", "preview", "bless"])
def test_json_python_cannot_parse_is_one_line(damaged, tmp_path, command, text):
    """Nesting deeper than the parser's recursion, an integer of more digits than Python converts."""
    job, out = damaged(lambda manifest, out: None)
    RunDir(out).manifest_path.write_text(text)
    args = ["run", job, "--out", out] if command == "run" else _reader(command, out, tmp_path)
    code, _, err = invoke(*args)
    assert_cli_bad(code, err, f"error: {out / 'manifest.json'}: file: not readable JSON")


def _linked_out(manifest, out):
    """Frame 1's EXR a symbolic link to a (valid) EXR outside the run."""
    exr = out / "frames" / "tiny.0001.exr"
    shutil.move(exr, out.parent / "outside.exr")
    exr.symlink_to(out.parent / "outside.exr")


@pytest.mark.parametrize("command", [pytest.param("run", marks=pytest.mark.slow), "preview", "bless"])
def test_an_output_linked_outside_the_run_is_missing(damaged, tmp_path, command):
    job, out = damaged(_linked_out)
    if command == "run":
        code, stdout, err = invoke("run", job, "--out", out)
        assert code == 0 and "1 frames done, 1 up to date" in stdout, (stdout, err)
        assert not (out / "frames" / "tiny.0001.exr").is_symlink()
        _assert_frame_1_rendered_afresh(out)
    elif command == "preview":
        code, stdout, err = invoke(*_reader(command, out, tmp_path), "--png")
        assert code == 0 and "1 frames previewed" in stdout, (stdout, err)
        assert not (tmp_path / "outside.png").exists() and not (out / "frames" / "tiny.0001.png").exists()
    else:
        code, _, err = invoke(*_reader(command, out, tmp_path))
        assert_cli_bad(code, err, "frame 1: no EXR output recorded in the run directory")
