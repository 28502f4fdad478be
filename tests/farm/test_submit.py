"""submit's options, chunks and cancel without workers."""

from __future__ import annotations

import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.farm import (
    cancel,
    open_farm,
    status,
    submit,
)

from .helpers import make_job


# -- submit's options ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "option, value, problem",
    [
        ("priority", 10, "--priority: must be an integer from 0 to 9"),
        ("priority", -1, "--priority: must be an integer from 0 to 9"),
        ("chunk", 0, "--chunk: must be >= 1"),
        ("max_attempts", 0, "--max-attempts: must be >= 1"),
        ("backoff", -1.0, "--backoff: must be >= 0"),
        ("queue", "a b", "--queues: 'a b' is not a queue name"),
    ],
)
def test_bad_submit_option_names_the_problem(tmp_path, option, value, problem):
    with pytest.raises(FarmcoatError, match=problem):
        submit(make_job(tmp_path, frames="1"), farm=open_farm(None, tmp_path / "farm"), **{option: value})


def test_submit_chunks_and_cancel_without_workers(tmp_path):
    farm = open_farm(None, tmp_path / "farm")
    result = submit(make_job(tmp_path, frames="1-7"), chunk=3, farm=farm)
    assert result.tasks == 3 and result.enqueued == list(range(1, 8))
    assert cancel(result.job_id, farm=farm) == list(range(1, 8))
    (s,) = status(result.job_id, farm=farm)
    assert s.counts()["cancelled"] == 7 and "cancelled" in s.summary() and s.finished
    again = submit(make_job(tmp_path, frames="1-7"), farm=farm)  # submitting again revives it
    assert again.enqueued == list(range(1, 8))
