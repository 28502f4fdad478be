"""OpenCue job specs and Deadline Cloud (Open Job Description) templates: checked by the managers'
own libraries (pyoutline's serialiser, openjd-model's parser and task iteration) where installed,
and by running a generated task's command with this venv's farmcoat."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import xml.etree.ElementTree as Et
from pathlib import Path

import pytest
import yaml

from farmcoat.errors import FarmcoatError
from farmcoat.farm import managers
from farmcoat.job import load_job
from farmcoat.rundir import RunDir

from .helpers import make_job

FARMCOAT = str(Path(sys.executable).with_name("farmcoat"))


@pytest.fixture
def job(tmp_path):
    return make_job(tmp_path)


@pytest.fixture
def coat_job(tmp_path):
    """A job with no render (coats only, seconds a frame) under a path that needs quoting."""
    folder = tmp_path / "my jobs" / "it's"
    folder.mkdir(parents=True)
    path = make_job(folder, name="quick")
    path.write_text(path.read_text().split("render:")[0])
    return path


def _records(job_path) -> dict:
    return RunDir(load_job(job_path).output).records()


# -- OpenCue ----------------------------------------------------------------------------------------------
def _spec(xml: str) -> Et.Element:
    return Et.fromstring(xml.split("?>", 1)[1].split('.dtd">', 1)[1])


def _layers(xml: str) -> list[Et.Element]:
    return _spec(xml).find("job/layers").findall("layer")


def _frame_layers(xml: str) -> list[Et.Element]:
    """The layers after the plan layer (which :func:`test_opencue_spec_plans_first` checks)."""
    plan, *frames = _layers(xml)
    assert plan.get("name") == managers.PLAN_LAYER
    return frames


#: The cjsl DTD's content models for what farmcoat writes, in order (spec, job, layer).
ORDER = {
    "spec": ["facility", "dept", "show", "shot", "user", "email", "uid", "job", "depends"],
    "job": ["paused", "priority", "maxretries", "maxcores", "maxgpus", "autoeat", "localbook", "os", "env", "layers"],
    "layer": [
        "cmd",
        "range",
        "chunk",
        "slots_required",
        "cores",
        "threadable",
        "memory",
        "gpus",
        "gpu",
        "gpu_memory",
        "timeout",
        "timeout_llu",
        "tags",
        "limits",
        "env",
        "services",
        "outputs",
    ],
    "depend": ["depjob", "deplayer", "depframe", "onjob", "onlayer", "onframe"],
}
REQUIRED = {"spec": ["show", "shot", "user"], "layer": ["cmd", "range", "chunk"], "depend": ["depjob", "onjob"]}


def _check_order(element: Et.Element) -> None:
    order = ORDER[element.tag]
    tags = [c.tag for c in element]
    assert all(t in order for t in tags), tags
    assert [order.index(t) for t in tags] == sorted(order.index(t) for t in tags), tags
    assert all(r in tags for r in REQUIRED.get(element.tag, [])), tags


def test_opencue_spec_follows_the_cjsl_dtd(job):
    xml = managers.opencue_outline(job, frames=[1, 2, 3, 5, 7], chunk=2, cores=2, memory="4g", user="artist")
    assert xml.startswith('<?xml version="1.0"?>')
    assert f'"http://localhost:8080/spcue/dtd/cjsl-{managers.CJSL_VERSION}.dtd"' in xml
    root = Et.fromstring(xml.split('.dtd">', 1)[1])
    _check_order(root)
    _check_order(root.find("job"))
    assert root.find("job").get("name") == "farmcoat-tiny" and root.findtext("user") == "artist"
    layers = root.findall("job/layers/layer")
    for layer in layers:
        _check_order(layer)
        assert layer.findtext("cores") == "2.0" and layer.findtext("memory") == "4g"
    assert [(la.get("name"), la.get("type"), la.findtext("range"), la.findtext("chunk")) for la in layers] == [
        ("plan", "Util", "1", "1"),  # the DTD's types: Render | Util | Post
        ("frames_1-3", "Render", "1-3", "2"),
        ("frames_5-7x2", "Render", "5-7x2", "2"),
    ]
    depends = root.findall("depends/depend")
    for depend in depends:
        _check_order(depend)
        assert depend.attrib == {"type": "LAYER_ON_LAYER", "anyframe": "False"}
    assert [[e.text for e in d] for d in depends] == [
        ["farmcoat-tiny", name, "farmcoat-tiny", "plan"] for name in ("frames_1-3", "frames_5-7x2")
    ]


def test_opencue_spec_plans_first(job, tmp_path):
    """The plan layer runs ``farmcoat plan`` with the arguments the frame layers pass (but
    ``--coats``), once; every frame layer waits for it."""
    out = tmp_path / "o ut"
    xml = managers.opencue_outline(
        job, frames="1-8x3", chunk=2, out_dir=out, write_coats=True, overrides={"seed": 5}, farmcoat="/opt/fc/farmcoat"
    )
    plan, frames = _layers(xml)
    planned = ["/opt/fc/farmcoat", "plan", str(job), "--out", str(out), "--set", "seed=5"]
    assert shlex.split(plan.findtext("cmd")) == planned
    assert shlex.split(frames.findtext("cmd")) == [
        "/opt/fc/farmcoat",
        "frame",
        str(job),
        "--frames",
        "#FRAME_START#-#FRAME_END#x3",
        "--out",
        str(out),
        "--coats",
        "--set",
        "seed=5",
    ]
    (depend,) = _spec(xml).findall("depends/depend")
    assert (depend.findtext("deplayer"), depend.findtext("onlayer")) == ("frames", "plan")


@pytest.mark.parametrize(("frames", "chunk"), [(None, 1), (None, 3), ([1, 2, 3, 5, 7], 1), ("2-8x3", 2)])
def test_opencue_spec_is_what_pyoutline_serialises(job, frames, chunk):
    """The same job built with pyoutline (OpenCue's own library) and serialised by its cue backend."""
    pytest.importorskip("outline", reason="opencue-pyoutline is not installed")
    import outline.cuerun
    import outline.modules.shell
    from outline.backend import cue

    ours = managers.opencue_outline(job, frames=frames, chunk=chunk, show="testing", shot="tiny", user="artist")
    ol = outline.Outline("farmcoat-tiny", shot="tiny", show="testing", user="artist")
    built = {}
    for layer in _layers(ours):
        built[layer.get("name")] = outline.modules.shell.Shell(
            layer.get("name"),
            command=layer.findtext("cmd"),
            range=layer.findtext("range"),
            chunk=int(layer.findtext("chunk")),
            type=layer.get("type"),
        )
        ol.add_layer(built[layer.get("name")])
    plan = built.pop("plan")
    assert plan.get_type() == "Util" and plan.get_arg("range") == "1" and plan.get_chunk_size() == 1
    for layer in built.values():  # every frame layer after every frame of the plan layer
        layer.depend_all(plan)
    launcher = outline.cuerun.OutlineLauncher(ol, user="artist", nomail=True, priority=100)
    theirs = cue.serialize_simple(launcher)
    doctype = re.compile(r"<!DOCTYPE[^>]*>")
    assert doctype.search(theirs).group() == doctype.search(ours).group()

    def shape(xml):
        root = Et.fromstring(xml.split('.dtd">', 1)[1])
        for optional in ("facility", "uid"):  # pyoutline adds the site's facility and the submitter's uid
            for e in root.findall(optional):
                root.remove(e)
        return [(e.tag, dict(e.attrib), (e.text or "").strip()) for e in root.iter()]

    assert shape(ours) == shape(theirs)


def _run(command: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(["/bin/sh", "-c", command], capture_output=True, text=True, timeout=300, **kwargs)


def _assert_planned(job_path, out: subprocess.CompletedProcess) -> None:
    """The plan task ran: the run's manifest records the plan it kept in OUT/plan/."""
    assert out.returncode == 0, out.stderr
    run = RunDir(load_job(job_path).output)
    recorded = run.read_manifest()["plan"]
    assert f"plan {recorded['digest'][:16]} built" in out.stdout
    assert (run.root / "plan" / f"shot-{recorded['key']}.npz").is_file()


def test_an_opencue_task_of_one_frame_runs(coat_job):
    xml = managers.opencue_outline(coat_job, farmcoat=FARMCOAT)
    plan, layer = _layers(xml)
    _assert_planned(coat_job, _run(plan.findtext("cmd")))  # the plan layer's one task, first
    cmd = layer.findtext("cmd")
    assert "#IFRAME#" in cmd and layer.findtext("range") == "1-8"
    out = _run(cmd.replace("#IFRAME#", "2"))  # what cuebot's dispatcher substitutes
    assert out.returncode == 0, out.stderr
    records = _records(coat_job)
    assert list(records) == ["2"] and records["2"]["status"] == "done"
    assert "coat" in records["2"]["outputs"]


def test_an_opencue_chunk_runs_its_frames(coat_job):
    xml = managers.opencue_outline(coat_job, frames="1-7x3", chunk=2, farmcoat=FARMCOAT, overrides={"seed": 11})
    (layer,) = _frame_layers(xml)
    assert layer.findtext("range") == "1-7x3" and layer.findtext("chunk") == "2"
    cmd = layer.findtext("cmd").replace("#FRAME_START#", "4").replace("#FRAME_END#", "7")  # the chunk 4, 7
    out = _run(cmd)
    assert out.returncode == 0, out.stderr
    assert sorted(_records(coat_job), key=int) == ["4", "7"]


# -- Deadline Cloud ------------------------------------------------------------------------------------------
def test_openjd_range_round_trips():
    frames = [-3, -2, -1, 1, 2, 3, 5, 7, 9, 12]
    text = managers.openjd_range(frames)
    assert text == "-3--1,1-3,5-9:2,12"
    openjd = pytest.importorskip("openjd.model", reason="openjd-model is not installed")
    assert list(openjd.IntRangeExpr.from_str(text)) == frames


def _decode(template):
    from openjd.model import create_job, decode_job_template

    parsed = decode_job_template(template=template, supported_extensions=["TASK_CHUNKING"])
    return create_job(job_template=parsed, job_parameter_values={})


def _step(steps, name: str):
    """The step called ``name`` of a template's (dicts) or a decoded job's steps."""
    (step,) = [s for s in steps if (s["name"] if isinstance(s, dict) else s.name) == name]
    return step


def _chunks(job) -> list[str]:
    from openjd.model import StepParameterSpaceIterator

    space = _step(job.steps, "Frames").parameterSpace
    return [str(task["Frame"].value) for task in StepParameterSpaceIterator(space=space)]


@pytest.mark.parametrize(
    ("frames", "chunk", "expected"),
    [
        (None, 3, [[1, 2, 3], [4, 5, 6], [7, 8]]),
        ([1, 2, 3, 5, 7, 8], 2, [[1, 2], [3, 5], [7, 8]]),
        ("1-8x3", 1, [[1], [4], [7]]),
    ],
)
def test_deadline_template_validates_and_chunks(job, frames, chunk, expected):
    pytest.importorskip("openjd.model", reason="openjd-model is not installed")
    template = managers.deadline_template(job, frames=frames, chunk=chunk)
    assert template["specificationVersion"] == "jobtemplate-2023-09"
    for fmt, load in (("yaml", yaml.safe_load), ("json", json.loads)):
        assert load(managers.template_text(template, fmt)) == template
    job_ = _decode(template)
    assert job_.name == "farmcoat tiny"
    from openjd.model import IntRangeExpr

    assert [list(IntRangeExpr.from_str(c)) for c in _chunks(job_)] == expected


def test_deadline_template_plans_first(job, tmp_path):
    """A Plan step of one task runs ``farmcoat plan`` with the Frames step's arguments (but
    ``--coats``); the Frames step depends on it."""
    openjd = pytest.importorskip("openjd.model", reason="openjd-model is not installed")
    template = managers.deadline_template(
        job, out_dir=tmp_path / "o", write_coats=True, overrides={"seed": 5}, farmcoat="/opt/fc/farmcoat"
    )
    job_ = _decode(template)
    assert [s.name for s in job_.steps] == ["Plan", "Frames"]
    plan, frames = job_.steps
    assert plan.parameterSpace is None and plan.dependencies is None  # one task, first
    assert [d.dependsOn for d in frames.dependencies] == ["Plan"]
    values = _defaults(template)
    planned = ["/opt/fc/farmcoat", "plan", str(job), "--out", str(tmp_path / "o"), "--set", "seed=5"]
    assert _plan_command(template, values) == planned
    frames_on_x = {**template["steps"][1], "dependencies": [{"dependsOn": "X"}]}
    with pytest.raises(openjd.DecodeValidationError, match="Unknown step 'X'"):  # what the check above rests on
        _decode({**template, "steps": [template["steps"][0], frames_on_x]})


def _openjd() -> str | None:
    """The Open Job Description CLI (openjd-cli): in this venv, else on PATH."""
    beside = Path(sys.executable).with_name("openjd")
    return str(beside) if beside.is_file() else shutil.which("openjd")


@pytest.mark.skipif(_openjd() is None, reason="openjd-cli is not installed")
def test_openjd_checks_the_template_and_runs_the_plan_before_the_frames(coat_job, tmp_path):
    """``openjd check`` accepts the template; ``openjd run --step Frames --run-dependencies`` (a
    local session, as a worker runs it) runs the Plan step, then the Frames step's chunks, on the
    template's defaults alone (openjd takes a PATH default as relative to the template's folder and
    refuses an absolute one)."""
    path = managers.export_deadline(coat_job, tmp_path / "t.yaml", frames=[1, 3], chunk=2, farmcoat=FARMCOAT)
    check = subprocess.run([_openjd(), "check", str(path)], capture_output=True, text=True, timeout=120)
    assert check.returncode == 0 and "passes validation" in check.stdout, check.stdout + check.stderr
    ran = subprocess.run(
        [_openjd(), "run", str(path), "--step", "Frames", "--run-dependencies"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert ran.returncode == 0, ran.stdout[-3000:] + ran.stderr[-3000:]
    assert ran.stdout.index("feathers kept") < ran.stdout.index("frame 1: done")  # the plan's output first
    assert sorted(_records(coat_job), key=int) == ["1", "3"]
    assert "plan" in RunDir(load_job(coat_job).output).read_manifest()


def test_deadline_template_paths_are_relative_to_its_folder(job, tmp_path):
    """Open Job Description's PATH defaults must be relative (joined to the template's folder): the
    written template's job file and run directory are, and they lead to the job and the run."""
    path = managers.export_deadline(job, tmp_path / "templates" / "t.yaml", out_dir=tmp_path / "o")
    template = yaml.safe_load(path.read_text())
    raw = {d["name"]: d["default"] for d in template["parameterDefinitions"] if d["type"] == "PATH"}
    assert set(raw) == {"JobFile", "OutDir"} and not any(os.path.isabs(v) for v in raw.values())
    resolved = _defaults(template, path.parent)
    assert resolved["JobFile"] == str(job) and resolved["OutDir"] == str(tmp_path / "o")


def test_deadline_template_is_refused_without_the_chunking_extension(job):
    openjd = pytest.importorskip("openjd.model", reason="openjd-model is not installed")
    with pytest.raises(openjd.DecodeValidationError):
        openjd.decode_job_template(template=managers.deadline_template(job), supported_extensions=[])


def _defaults(template: dict, template_dir=None) -> dict:
    """The job parameters' defaults: the values a submission without parameters runs with, a PATH's
    joined to the template's folder (default: the current one, as ``deadline_template``'s) as
    ``openjd run`` joins it."""
    here = os.path.abspath(template_dir or os.getcwd())
    return {
        d["name"]: os.path.normpath(os.path.join(here, d["default"])) if d["type"] == "PATH" else d["default"]
        for d in template["parameterDefinitions"]
    }


def _plan_command(template: dict, values: dict) -> list[str]:
    """The Plan step's onRun command, its format strings resolved as a worker would."""
    action = _step(template["steps"], "Plan")["script"]["actions"]["onRun"]
    names = {f"{{{{Param.{k}}}}}": str(v) for k, v in values.items()}
    return [names.get(a, a) for a in [action["command"], *action["args"]]]


def _task_command(template: dict, chunk: str, values: dict, script: Path) -> list[str]:
    """The onRun command of the task for ``chunk``, its format strings resolved as a worker would."""
    frames = _step(template["steps"], "Frames")
    action = frames["script"]["actions"]["onRun"]
    script.write_text(frames["script"]["embeddedFiles"][0]["data"])
    names = {
        "{{Task.File.Run}}": str(script),
        "{{Task.Param.Frame}}": chunk,
        **{f"{{{{Param.{k}}}}}": str(v) for k, v in values.items()},
    }
    return [action["command"], *(names.get(a, a) for a in action["args"])]


def test_a_deadline_task_runs_its_chunk(coat_job, tmp_path):
    pytest.importorskip("openjd.model", reason="openjd-model is not installed")
    template = managers.deadline_template(coat_job, frames=[1, 3, 5, 6], chunk=2, farmcoat=FARMCOAT)
    job_ = _decode(template)
    chunks = _chunks(job_)
    assert chunks == ["1,3", "5,6"]
    values = _defaults(template)
    plan = subprocess.run(_plan_command(template, values), capture_output=True, text=True, timeout=300)
    _assert_planned(coat_job, plan)
    out = subprocess.run(
        _task_command(template, chunks[0], values, tmp_path / "run.sh"), capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert "frame 1: done" in out.stdout and "frame 3: done" in out.stdout  # one process, frame by frame
    assert sorted(_records(coat_job), key=int) == ["1", "3"]


def test_the_task_script_passes_the_chunk_to_one_process(job, tmp_path):
    template = managers.deadline_template(job, farmcoat="echo")
    values = _defaults(template)
    command = _task_command(template, "-3--1,2-6:2,9", values, tmp_path / "run.sh")
    out = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    (line,) = out.stdout.splitlines()  # one farmcoat process for the whole chunk
    words = shlex.split(line)
    assert words[:2] == ["frame", str(job)] and words[-2:] == ["--frames", "-3--1,2-6x2,9"]
    from farmcoat.frameranges import parse_frames

    assert parse_frames(words[-1]) == [-3, -2, -1, 2, 4, 6, 9]
    bad = subprocess.run(
        _task_command(template, "1-x", values, tmp_path / "run.sh"), capture_output=True, text=True, timeout=60
    )
    assert bad.returncode == 2 and "bad frame range item" in bad.stderr


def test_deadline_template_with_out_coats_and_settings(job, tmp_path):
    template = managers.deadline_template(
        job, out_dir=tmp_path / "o", write_coats=True, overrides={"seed": 5}, target_runtime_seconds=600
    )
    frames = _step(template["steps"], "Frames")
    args = frames["script"]["actions"]["onRun"]["args"]
    assert args[4:] == ["--out", "{{Param.OutDir}}", "--coats", "--set", "seed=5"]
    defaults = _defaults(template)
    assert defaults["OutDir"] == str(tmp_path / "o") and defaults["JobFile"] == str(job)
    chunks = frames["parameterSpace"]["taskParameterDefinitions"][0]["chunks"]
    assert chunks["targetRuntimeSeconds"] == 600
    pytest.importorskip("openjd.model", reason="openjd-model is not installed")
    _decode(template)


# -- writing, and bad input -------------------------------------------------------------------------------------
def test_export_writes_both_files(job, tmp_path):
    out = load_job(job).output
    cue = managers.export_opencue(job, chunk=2)
    assert cue == out / "tiny.cue.xml" and cue.read_text() == managers.opencue_outline(job, chunk=2)
    ojd = managers.export_deadline(job)
    assert ojd == out / "tiny.template.yaml"
    assert yaml.safe_load(ojd.read_text()) == managers.deadline_template(job, template_dir=out)
    as_json = managers.export_deadline(job, tmp_path / "t.json", chunk=4)
    assert json.loads(as_json.read_text()) == managers.deadline_template(job, chunk=4, template_dir=tmp_path)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    with pytest.raises(FarmcoatError, match=r"\.yaml, \.yml or \.json"):
        managers.export_deadline(job, tmp_path / "t.txt")


@pytest.mark.parametrize("make", [managers.opencue_outline, managers.deadline_template])
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"chunk": 0}, "chunk size"),
        ({"chunk": True}, "chunk size"),
        ({"chunk": "2"}, "chunk size"),
        ({"overrides": {"output": "/tmp/x#IFRAME#"}}, "substitution syntax"),
        ({"overrides": {"output": "/tmp/{{Param.Frames}}"}}, "substitution syntax"),
        ({"farmcoat": "farm\x1bcoat"}, "control character"),
        ({"out_dir": "/tmp/a\rb"}, "control character"),
        ({"frames": "8-1"}, "end before start"),
    ],
)
def test_bad_input_is_one_line(job, make, kwargs, message):
    with pytest.raises(FarmcoatError, match=message) as e:
        make(job, **kwargs)
    assert "\n" not in str(e.value)


def test_bad_manager_options_are_one_line(job):
    with pytest.raises(FarmcoatError, match="control character"):
        managers.opencue_outline(job, show="a\nb")
    with pytest.raises(FarmcoatError, match="target-runtime"):
        managers.deadline_template(job, target_runtime_seconds=0)
    with pytest.raises(FarmcoatError, match="unknown format"):
        managers.template_text({}, "toml")


# -- through the command line -------------------------------------------------------------------------
def _cli(*args):
    from click.testing import CliRunner

    from farmcoat.cli import main

    return CliRunner().invoke(main, [str(a) for a in args])


def test_export_writes_each_managers_file_and_says_how_to_submit(job, tmp_path):
    from farmcoat.farm.export import running_farmcoat

    cue = _cli("export", job, "--opencue", "--chunk", "2", "--script", tmp_path / "shot.cue.xml")
    assert cue.exit_code == 0, cue.output
    assert "submit it with" in cue.output and "plan runs first" in cue.output
    plan, frames = _layers((tmp_path / "shot.cue.xml").read_text())
    assert [shlex.split(la.findtext("cmd"))[0] for la in (plan, frames)] == [running_farmcoat()] * 2
    ojd = _cli("export", job, "--deadline", "--frames", "1-4", "--script", tmp_path / "shot.template.json")
    assert ojd.exit_code == 0, ojd.output
    template = json.loads((tmp_path / "shot.template.json").read_text())
    assert template["specificationVersion"] == managers.OJD_VERSION
    assert _defaults(template)["Farmcoat"] == running_farmcoat()
    assert [s["name"] for s in template["steps"]] == ["Plan", "Frames"]


def test_export_takes_the_farmcoat_command_made_absolute(job, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    given = tmp_path / "bin" / "farm coat"
    cue = _cli("export", job, "--opencue", "--script", "t.cue.xml", "--farmcoat", "bin/farm coat")
    assert cue.exit_code == 0, cue.output
    layers = _layers((tmp_path / "t.cue.xml").read_text())
    assert [shlex.split(la.findtext("cmd"))[0] for la in layers] == [str(given)] * 2
    ojd = _cli("export", job, "--deadline", "--script", "t.json", "--farmcoat", "bin/farm coat")
    assert ojd.exit_code == 0, ojd.output
    assert _defaults(json.loads((tmp_path / "t.json").read_text()))["Farmcoat"] == str(given)
    on_path = _cli("export", job, "--deadline", "--script", "t.json", "--farmcoat", "farmcoat-2.1")
    assert on_path.exit_code == 0, on_path.output  # a bare name stays one, looked up on the workers' PATH
    assert _defaults(json.loads((tmp_path / "t.json").read_text()))["Farmcoat"] == "farmcoat-2.1"


@pytest.mark.parametrize(
    "args, problem",
    [
        ([], "export: choose a farm manager: --slurm, --opencue or --deadline"),
        (["--opencue", "--sbatch", "time=1"], "--sbatch: only for --slurm"),
        (
            ["--deadline", "--farmcoat", " "],
            "--farmcoat: empty: give the farmcoat command the workers run (a name on their PATH or a path)",
        ),
        (
            ["--opencue", "--farmcoat", "fc#IFRAME#"],
            "--farmcoat: 'fc#IFRAME#' contains a farm manager's substitution syntax (#NAME# or {{ }}); rename it",
        ),
    ],
)
def test_export_without_a_manager_or_with_the_wrong_options_is_one_line(job, args, problem):
    result = _cli("export", job, *args)
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [f"farmcoat: error: {problem}"]
