"""Golden-image checks for users' own pytest suites.

Either call :func:`assert_frames_match` directly, or load this module as a pytest plugin and use
the ``golden_check`` fixture::

    # conftest.py
    pytest_plugins = ["farmcoat.testing"]

    # test_render.py
    def test_coat_matches_golden(golden_check):
        golden_check("out/bird", "tests/goldens/bird")

On failure the AssertionError lists every frame that failed with its metrics and reasons, and
ends with ``report: <path to report.html>`` (golden | new | FLIP heatmap for every frame).
"""

from __future__ import annotations

import pytest

from farmcoat.check import CheckReport, Thresholds, check_dirs


def assert_frames_match(out_dir, golden_dir, thresholds: Thresholds | None = None, report_dir=None) -> CheckReport:
    """Check ``OUT/frames/`` against ``golden_dir`` (see :func:`farmcoat.check.check_dirs`).

    Returns the :class:`CheckReport` when no frame failed; raises AssertionError with the summary,
    the failed frames' verdict lines and the report's path otherwise. Bad input (a missing
    folder, bad thresholds) raises :class:`farmcoat.errors.FarmcoatError`.
    """
    report = check_dirs(out_dir, golden_dir, thresholds=thresholds, report_dir=report_dir)
    if not report.passed:
        failed = [f.line() for f in report.frames if f.verdict == "fail"]
        raise AssertionError("\n".join([report.summary(), *failed, f"report: {report.report_path}"]))
    return report


@pytest.fixture
def golden_check():
    """A callable ``(out_dir, golden_dir, thresholds=None, report_dir=None) -> CheckReport`` that
    asserts the rendered frames match their goldens (:func:`assert_frames_match`)."""
    return assert_frames_match
