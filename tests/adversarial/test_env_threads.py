"""``FARMCOAT_THREADS`` is a whole number from 1 to 1024: any other value is one line and exit 2 before
any work. Before the fix 100000 passed the check (>= 1) and Dr.Jit raised "RuntimeError: Resource
temporarily unavailable" at the render, a traceback."""

from __future__ import annotations

import pytest

from farmcoat.threads import MAX_THREADS, env_threads, thread_share

from .helpers import assert_cli_bad, invoke, raises_one_line, write_job
from .limited import run_limited


@pytest.mark.parametrize("value", ["100000", str(MAX_THREADS + 1), "0", "-3", "lots", "9" * 5000])
def test_a_thread_count_out_of_bounds_is_one_line(monkeypatch, value):
    monkeypatch.setenv("FARMCOAT_THREADS", value)
    text = raises_one_line(env_threads, "FARMCOAT_THREADS", f"from 1 to {MAX_THREADS}")
    assert len(text) < 200


@pytest.mark.parametrize("value, count", [("1", 1), (f" {MAX_THREADS} ", MAX_THREADS), ("", None)])
def test_a_thread_count_in_bounds(monkeypatch, value, count):
    monkeypatch.setenv("FARMCOAT_THREADS", value)
    assert env_threads() == count


@pytest.mark.parametrize("cores, processes, share", [(4096, 1, MAX_THREADS), (4096, 8, 512), (2, 4, 1), (None, 1, 1)])
def test_the_local_pool_and_the_farm_give_their_workers_a_count_they_accept(monkeypatch, cores, processes, share):
    """On a machine of 4096 cores a single worker is given 1024 threads, which it accepts."""
    monkeypatch.setattr("os.cpu_count", lambda: cores)
    assert thread_share(processes) == share
    monkeypatch.setenv("FARMCOAT_THREADS", str(share))
    assert env_threads() == share


def test_every_command_refuses_a_bad_thread_count_before_any_work(tmp_path, monkeypatch):
    monkeypatch.setenv("FARMCOAT_THREADS", "100000")
    code, _, err = invoke("validate", write_job(tmp_path / "job.yaml", frames="1"))
    assert_cli_bad(code, err, "FARMCOAT_THREADS", "from 1 to 1024, got '100000'")


@pytest.mark.slow
def test_a_frame_with_a_bad_thread_count_is_one_line(tmp_path):
    job = write_job(tmp_path / "job.yaml", frames="1")
    code, _, err = run_limited("frame", job, "--frame", "1", env={"FARMCOAT_THREADS": "100000"}, timeout=300)
    assert_cli_bad(code, err, "FARMCOAT_THREADS", "from 1 to 1024")
    assert not (tmp_path / "out").exists()
