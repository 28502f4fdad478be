"""Clock skew (issue 9, item 4): lease times come from one clock, the farm's (Redis TIME), so a
worker whose clock is 120 s ahead neither takes a live worker's frame nor renders it twice; it
says in one line that its clock is off."""

# ruff: noqa: F811 (the farm fixtures are imported, then named as parameters)
from __future__ import annotations

import time

from farmcoat.farm import state as st
from farmcoat.farm import submit
from tests.farm.conftest import _roots, _time_limit, redis_farm, warm_kernels  # noqa: F401 (fixtures)
from tests.farm.helpers import check_frames, make_job

SKEW = "import time\n_wall = time.time\ntime.time = lambda: _wall() + 120.0\n"


def test_a_worker_120s_ahead_does_not_take_a_live_workers_frame(redis_farm, tmp_path):
    farm = redis_farm
    hold = tmp_path / "hold"
    hold.write_text("x")
    stall = (
        f"import pathlib, time\nimport farmcoat.render.frame as rf\n_render = rf.render_frame_coats\n"
        f"def render(*a, **k):\n    while pathlib.Path({str(hold)!r}).exists():\n        time.sleep(0.1)\n"
        f"    return _render(*a, **k)\nrf.render_frame_coats = render\n"
    )
    job_path = make_job(tmp_path, frames="1")
    result = submit(job_path, farm=farm.farm)
    live = farm.start_worker("live", patch=stall)
    farm.wait(lambda: farm.frames(result.job_id)[1]["state"] == "running", "the live worker to claim the frame")
    skewed = farm.start_worker("skewed", patch=SKEW)
    farm.wait(lambda: "ready." in skewed.text(), "the skewed worker to start")
    time.sleep(3 * 3.0)  # three of the live worker's leases, on the skewed worker's reaper: it must not expire it
    hold.unlink()
    farm.wait(lambda: farm.frames(result.job_id)[1]["state"] == "done", "the frame to be done")
    rec = farm.frames(result.job_id)[1]
    assert rec["worker"] == live.name and rec["attempts"] == 1 and rec["requeued"] == 0, rec
    assert "requeued" not in skewed.text() and ": done in " not in skewed.text()
    check_frames(job_path, [1])
    warning = [line for line in skewed.text().splitlines() if "clock:" in line]
    assert len(warning) == 1 and "s ahead of the farm's (Redis TIME)" in warning[0], warning
    seconds = float(warning[0].split("clock is ")[1].split(" s ")[0])
    assert 118.0 < seconds < 122.0, warning


def test_redis_store_time_is_redis_time_not_this_machines(redis_server, monkeypatch):
    store = st.RedisStore(redis_server.url)
    try:
        sec, usec = store.client.time()
        wall = time.time
        monkeypatch.setattr(time, "time", lambda: wall() + 120.0)
        assert abs(store.now() - (sec + usec / 1e6)) < 2.0
        assert 118.0 < -store.clock_offset() < 122.0  # this "machine" is 120 s ahead
    finally:
        store.close()
