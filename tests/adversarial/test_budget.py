"""Issue 9 item 7: absurd jobs validated and then ate the machine. Whole numbers are now 32-bit as
Mitsuba's are (``spp`` a uint32), an image must fit Mitsuba's 32-bit index, and ``validate`` (every
launcher, through prepare_shot) estimates a frame's peak memory from the job and refuses, in one
line with the estimate, a frame that would not fit this machine (``FARMCOAT_MAX_MEMORY_GIB``
overrides the limit for a bigger render node).

Before the fix: every schema case validated (``spp: 4294967296``, ``max_depth: 4294967297``,
``width: 1e30``, 100000x100000), the over-budget template and image validated "ok", and
farmcoat.budget did not exist.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh

from farmcoat.job import load_job

from .helpers import ROOT, assert_cli_bad, invoke, raises_one_line, write_job
from .limited import GIB, run_limited

DEMO = ROOT / "jobs" / "demo.yaml"


def _job(tmp_path, frames="1"):
    return write_job(tmp_path / "job.yaml", frames=frames)


# -- 32-bit limits in the schema ----------------------------------------------------------------------
@pytest.mark.parametrize(
    "key, value, needle",
    [
        ("render.spp", 2**32, "must be <= 4294967295"),
        ("render.max_depth", 2**32 + 1, "must be <= 2147483647"),
        ("render.width", "1.0e+30", "too large for a whole number"),
        ("render.height", "1.0e+30", "too large for a whole number"),
        ("seed", "1.0e+30", "too large for a whole number"),
        ("seed", 2**63, "must be <= 2147483647"),
        ("coats.0.roots.count", 2**40, "must be <= 2147483647"),
        ("coats.0.field.neighbours", 2**70, "must be <= 2147483647"),
        ("body.rest_frame", -(2**40), "must be >= -2147483648"),
        ("render.width", 100_000, "more than the 4,294,967,295 a Mitsuba image can hold"),
    ],
)
@pytest.mark.parametrize("command", ["validate", "run"])
def test_numbers_beyond_what_mitsuba_accepts(tmp_path, key, value, needle, command):
    job = _job(tmp_path)
    extra = ["--set", "render.height=100000"] if value == 100_000 else []
    code, out, err = invoke(command, job, "--set", f"{key}={value}", *extra)
    assert_cli_bad(code, err, f"(--set {key})", key.replace(".0.", "[0]."), needle)
    assert not (tmp_path / "out").exists()


def test_the_same_in_the_job_file(tmp_path):
    job = _job(tmp_path)
    job.write_text(job.read_text().replace("spp: 1", "spp: 4294967296"))
    raises_one_line(lambda: load_job(job), "job.yaml:20: render.spp", "must be <= 4294967295")
    job.write_text(job.read_text().replace("spp: 4294967296", "spp: 4294967295"))
    assert load_job(job).render.spp == 2**32 - 1  # the largest Mitsuba takes is fine


# -- the memory estimate ---------------------------------------------------------------------------------
def test_the_demo_estimate(tmp_path):
    from farmcoat.budget import BASE, estimate
    from farmcoat.runner import prepare_shot

    e = estimate(prepare_shot(DEMO))
    assert e["coat_vertices"] == 2930 * 49 and e["coat_faces"] == 2930 * 77 and e["pixels"] == 320 * 240
    # measured peak RSS of one demo frame: about 380 MiB (see farmcoat/budget.py)
    assert BASE < e["total"] < 600 * 2**20
    assert e["total"] == e["base"] + e["body"] + e["coats"] + e["image"]


def test_the_estimate_grows_with_the_image_and_aovs(tmp_path):
    from farmcoat.budget import estimate
    from farmcoat.runner import prepare_shot

    job = _job(tmp_path)
    small = estimate(prepare_shot(job))
    big = estimate(prepare_shot(job, {"render.width": 1600, "render.height": 1200}))
    aovs = estimate(
        prepare_shot(
            job, {"render.width": 1600, "render.height": 1200, "render.aovs": ["depth", "normal", "feather_id"]}
        )
    )
    assert small["image"] < big["image"] < aovs["image"] and big["coats"] == small["coats"]


@pytest.mark.parametrize("command", ["validate", "run", "info"])
def test_an_image_too_big_for_this_machine(tmp_path, command, monkeypatch):
    monkeypatch.delenv("FARMCOAT_MAX_MEMORY_GIB", raising=False)
    job = _job(tmp_path)
    code, out, err = invoke(command, job, "--set", "render.width=20000", "--set", "render.height=20000")
    assert_cli_bad(
        code,
        err,
        "render.width",
        "a frame would need about",
        "GiB of memory",
        "image 20000x20000",
        "FARMCOAT_MAX_MEMORY_GIB",
    )
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def big_template(tmp_path_factory):
    """A 40,962-vertex template: with a root at each of Spot's 2930 vertices, 120 million coat vertices."""
    path = tmp_path_factory.mktemp("tpl") / "big.obj"
    trimesh.creation.icosphere(subdivisions=6).export(path)
    return path


@pytest.mark.parametrize("command", ["validate", "info"])
def test_a_huge_template_is_refused_with_the_estimate(tmp_path, big_template, command, monkeypatch):
    monkeypatch.delenv("FARMCOAT_MAX_MEMORY_GIB", raising=False)
    job = _job(tmp_path)
    job.write_text(job.read_text().replace("roots: {count: 20}", "roots: all"))
    code, out, err = invoke(command, job, "--set", f"coats.0.template={big_template}")
    assert_cli_bad(code, err, "coats[0].template", "a frame would need about", "120,018,660 vertices", "GiB")


def test_run_with_a_huge_template_is_refused_in_bounded_memory(tmp_path, big_template):
    job = _job(tmp_path)
    job.write_text(job.read_text().replace("roots: {count: 20}", "roots: all"))
    start = time.monotonic()
    code, out, err = run_limited(
        "run",
        job,
        "--set",
        f"coats.0.template={big_template}",
        memory=3 * GIB,
        timeout=120,
        env={"FARMCOAT_MAX_MEMORY_GIB": ""},
    )
    assert_cli_bad(code, err, "coats[0].template", "a frame would need about")
    assert time.monotonic() - start < 90
    assert not (tmp_path / "out").exists()


def test_the_override_for_a_bigger_node(tmp_path, monkeypatch):
    job = _job(tmp_path)
    args = ("validate", job, "--set", "render.width=20000", "--set", "render.height=20000")
    monkeypatch.setenv("FARMCOAT_MAX_MEMORY_GIB", "1024")
    code, out, err = invoke(*args)
    assert code == 0 and "ok" in out and "GiB a frame" in out, err
    monkeypatch.setenv("FARMCOAT_MAX_MEMORY_GIB", "0.25")
    assert_cli_bad(*invoke("validate", job)[::2], "more than FARMCOAT_MAX_MEMORY_GIB=0.25")


@pytest.mark.parametrize("value", ["lots", "-4", "0", "nan", "inf"])
def test_a_bad_override(tmp_path, monkeypatch, value):
    monkeypatch.setenv("FARMCOAT_MAX_MEMORY_GIB", value)
    assert_cli_bad(*invoke("validate", _job(tmp_path))[::2], "FARMCOAT_MAX_MEMORY_GIB", "number of GiB > 0")


def test_info_reports_the_estimate(tmp_path, monkeypatch):
    monkeypatch.delenv("FARMCOAT_MAX_MEMORY_GIB", raising=False)
    code, out, err = invoke("info", _job(tmp_path))
    assert code == 0, err
    assert "memory: about" in out and "limit this machine's" in out


def test_check_budget_is_one_line_from_the_library(tmp_path, monkeypatch):
    from farmcoat.budget import check_budget
    from farmcoat.pipeline import Shot

    monkeypatch.setenv("FARMCOAT_MAX_MEMORY_GIB", "0.1")
    shot = Shot(load_job(_job(tmp_path)))
    raises_one_line(lambda: check_budget(shot), "job.yaml", "FARMCOAT_MAX_MEMORY_GIB=0.1")
    monkeypatch.setenv("FARMCOAT_MAX_MEMORY_GIB", "8")
    assert check_budget(shot)["total"] > 0
    assert np.isfinite(check_budget(shot)["total"])
