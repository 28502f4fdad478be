"""Golden-image checks for users' own pytest suites.

Render a job's frames and check them in one call with :func:`assert_job_matches`, check frames
rendered elsewhere with :func:`assert_frames_match`, or load this module as a pytest plugin and use
the ``golden_check`` / ``golden_job`` fixtures::

    # conftest.py
    pytest_plugins = ["farmcoat.testing"]

    # test_render.py
    def test_bird_matches_golden(golden_job, tmp_path):
        golden_job("jobs/bird.yaml", "tests/goldens/bird", out_dir=tmp_path, frames=[1, 12])

On failure the AssertionError lists every frame that failed with its metrics and reasons, and
ends with ``report: <path to report.html>`` (golden | new | FLIP heatmap for every frame).
"""

from __future__ import annotations

import pytest

from farmcoat.check import CheckReport, Thresholds, check_dirs


def assert_frames_match(out_dir, golden_dir, thresholds: Thresholds | None = None, report_dir=None) -> CheckReport:
    """Check the frames of the run in ``out_dir`` against ``golden_dir`` (see :func:`farmcoat.check.check_dirs`).

    Returns the :class:`CheckReport` when no frame failed; raises AssertionError with the summary,
    the failed frames' verdict lines and the report's path otherwise. Bad input (a missing
    folder, bad thresholds) raises :class:`farmcoat.errors.FarmcoatError`.
    """
    report = check_dirs(out_dir, golden_dir, thresholds=thresholds, report_dir=report_dir)
    if not report.passed:
        failed = [f.line() for f in report.frames if f.verdict == "fail"]
        raise AssertionError("\n".join([report.summary(), *failed, f"report: {report.report_path}"]))
    return report


def assert_job_matches(
    job_path,
    golden_dir,
    out_dir=None,
    frames=None,
    workers: int = 1,
    thresholds: Thresholds | None = None,
    report_dir=None,
    overrides=None,
) -> CheckReport:
    """Render ``job_path``'s frames (or ``frames``) into ``out_dir`` (default: the job's output) and
    check them against ``golden_dir`` as :func:`assert_frames_match` does. ``overrides`` are set on
    top of the job file (see :func:`farmcoat.job.load_job`). A frame that fails to render is an
    AssertionError naming it and its error."""
    from farmcoat.job import load_job
    from farmcoat.local import run_job

    out = out_dir or load_job(job_path, overrides).output
    summary = run_job(job_path, frames=frames, workers=workers, out_dir=out, overrides=overrides)
    if summary.failed:
        raise AssertionError(summary.describe())
    return assert_frames_match(out, golden_dir, thresholds=thresholds, report_dir=report_dir)


@pytest.fixture
def golden_job():
    """A callable ``(job_path, golden_dir, out_dir=None, frames=None, ...) -> CheckReport`` that
    renders a job and asserts its frames match their goldens (:func:`assert_job_matches`)."""
    return assert_job_matches


@pytest.fixture
def golden_check():
    """A callable ``(out_dir, golden_dir, thresholds=None, report_dir=None) -> CheckReport`` that
    asserts the rendered frames match their goldens (:func:`assert_frames_match`)."""
    return assert_frames_match
