"""The job file's JSON Schema (``farmcoat schema``): every example job validates against it, a broken
one does not, the committed copy that the examples name is the one farmcoat writes."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from farmcoat.cli import main
from farmcoat.errors import FarmcoatError
from farmcoat.job import load_job
from farmcoat.job.json_schema import job_json_schema, job_json_schema_text

jsonschema = pytest.importorskip("jsonschema")

ROOT = Path(__file__).resolve().parents[1]
JOBS = sorted((ROOT / "jobs").glob("*.yaml"))
COMMITTED = ROOT / "docs" / "job.schema.json"
HEADER = "# yaml-language-server: $schema=../docs/job.schema.json"


@pytest.fixture(scope="module")
def validator():
    schema = job_json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.mark.parametrize("path", JOBS, ids=[p.stem for p in JOBS])
def test_every_example_job_validates_and_names_the_schema(path, validator):
    assert path.read_text().splitlines()[0] == HEADER
    errors = [f"{list(e.absolute_path)}: {e.message}" for e in validator.iter_errors(yaml.safe_load(path.read_text()))]
    assert errors == []


def _demo() -> dict:
    return yaml.safe_load((ROOT / "jobs" / "demo.yaml").read_text())


def _broken(change) -> dict:
    data = copy.deepcopy(_demo())
    change(data)
    return data


BROKEN = {
    "unknown top-level key": lambda d: d.update(frmaes="1-4"),
    "unknown coat key": lambda d: d["coats"][0].update(templat="builtin:contour"),
    "deform not a mode": lambda d: d["coats"][0].update(deform="level"),
    "spp a string": lambda d: d["render"].update(spp="many"),
    "camera origin of two numbers": lambda d: d["render"]["camera"].update(origin=[1, 2]),
    "no coats' template": lambda d: d["coats"][0].pop("template"),
    "roots neither all nor a placement": lambda d: d["coats"][0].update(roots=5),
    "frames a list": lambda d: d.update(frames=[1, 2]),
}


@pytest.mark.parametrize("name", list(BROKEN))
def test_a_broken_job_does_not_validate(name, validator, tmp_path):
    data = _broken(BROKEN[name])
    assert list(validator.iter_errors(data)), name
    # and the loader refuses it too (the schema is never stricter than farmcoat, nor looser here)
    job = tmp_path / "jobs" / "broken.yaml"
    job.parent.mkdir()
    job.write_text((ROOT / "jobs" / "demo.yaml").read_text().split("\nname:", 1)[0] + "\n" + yaml.safe_dump(data))
    (tmp_path / "scenes").symlink_to(ROOT / "scenes")  # the job's paths are relative to jobs/
    with pytest.raises(FarmcoatError, match=r"broken\.yaml"):
        load_job(job)


def test_the_shorthands_the_loader_reads_validate(validator):
    data = _demo()
    data["frames"] = 4
    data["coats"][0]["roots"] = "all"
    data["coats"][0]["scale"] = [{"frame": 1, "value": 1.0}, {"frame": 4, "value": 0.8}]
    data["render"]["camera"]["fov"] = {"interpolation": "smooth", "curve": [{"frame": 1, "value": 40}]}
    assert list(validator.iter_errors(data)) == []


def test_the_committed_schema_is_the_one_farmcoat_writes(tmp_path):
    assert COMMITTED.read_text() == job_json_schema_text()
    result = CliRunner().invoke(main, ["schema", "--out", str(tmp_path / "s.json")], catch_exceptions=False)
    assert result.exit_code == 0 and (tmp_path / "s.json").read_text() == job_json_schema_text()
    printed = CliRunner().invoke(main, ["schema"], catch_exceptions=False)
    assert printed.output == job_json_schema_text()
