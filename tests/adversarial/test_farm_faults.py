"""No frame waits without something that will deliver it (issue 9, items 1-3).

Faults are injected at the farm's named step boundaries (``FARMCOAT_FAULT``, see
:mod:`farmcoat.farm.faults`) in real processes (``farmcoat submit``, ``farmcoat status`` and
worker subprocesses), on the embedded SQLite farm and on a real redis-server. After each, a fresh
worker must bring every frame to done, each rendered into its final file once per attempt at most,
with no temporary file left anywhere in the output.
"""

# ruff: noqa: F811 (the farm fixtures are imported, then named as parameters)
from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from farmcoat.farm import state as st
from farmcoat.farm import submit
from farmcoat.job import load_job
from tests.farm.conftest import _roots, _time_limit, farm, warm_kernels  # noqa: F401 (fixtures)
from tests.farm.helpers import ROOT, check_frames, make_job

DISPATCH = 1.5  # seconds a message has to be claimed before it is sent again (the default is 60)
FARMCOAT = ROOT / ".venv" / "bin" / "farmcoat"


def count_renders(tmp_path) -> str:
    """Python run first in a worker: every computed frame appends its number to renders-PID."""
    return (
        f"import os, pathlib\nimport farmcoat.runner as r\n_compute = r.compute_frame\n"
        f"def compute_frame(shot, frame, *a, **k):\n"
        f"    with open(pathlib.Path({str(tmp_path)!r}) / f'renders-{{os.getpid()}}', 'a') as fh:\n"
        f"        fh.write(f'{{frame}}\\n')\n"
        f"    return _compute(shot, frame, *a, **k)\n"
        f"r.compute_frame = compute_frame\n"
    )


def renders(tmp_path) -> dict[int, int]:
    out: dict[int, int] = {}
    for path in tmp_path.glob("renders-*"):
        for line in path.read_text().split():
            out[int(line)] = out.get(int(line), 0) + 1
    return out


def farm_env(farm, fault: str | None = None) -> dict:
    env = {**os.environ, "FARMCOAT_FARM_DIR": str(farm.farm_dir), "FARMCOAT_THREADS": "1"}
    env.pop("FARMCOAT_BROKER", None)
    env.pop("FARMCOAT_FAULT", None)
    if farm.broker:
        env["FARMCOAT_BROKER"] = farm.broker
    if fault:
        env["FARMCOAT_FAULT"] = fault
    return env


def cli(farm, *args, fault=None):
    return subprocess.run(
        [str(FARMCOAT), *map(str, args)],
        env=farm_env(farm, fault),
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )


def assert_all_done_once(farm, tmp_path, job_path, job_id, frames):
    """Every frame done, its file whole and under its own name once, at most one render per attempt,
    no temporary file anywhere in the output. Waits on the bare records (no `status`, whose reaper
    would send lost frames itself): the workers' own reapers must recover them."""
    records = farm.wait(
        lambda: (rs := farm.frames(job_id)) and all(r["state"] not in st.ACTIVE for r in rs.values()) and rs,
        f"job {job_id} to finish",
        timeout=90,
    )
    assert all(r["state"] == "done" for r in records.values()), records
    check_frames(job_path, frames)
    counted = renders(tmp_path)
    for f in frames:
        assert 1 <= counted.get(f, 0) <= records[f]["attempts"], (f, counted, records[f])
    out = load_job(job_path).output
    assert not [p for p in out.rglob("*") if ".tmp" in p.name], list(out.rglob("*"))
    return records


def purge(farm, queue="farmcoat"):
    """Drop every waiting message (as if workers that died had taken them)."""
    with farm.farm.app.connection_for_write() as conn:
        conn.default_channel.queue_purge(queue)


# -- submit killed while recording or sending (item 2) ---------------------------------------------------
@pytest.mark.parametrize("fault", ["after-record:kill", "before-send:kill:2"])
def test_submit_killed_mid_way_strands_no_frame(farm, tmp_path, fault):
    job_path = make_job(tmp_path, frames="1-3")
    proc = cli(farm, "submit", job_path, "--dispatch-lease", DISPATCH, fault=fault)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    (job,) = farm.farm.store.jobs()
    assert {r["state"] for r in farm.frames(job["id"]).values()} == {"queued"}
    farm.start_worker("w", patch=count_renders(tmp_path))
    assert_all_done_once(farm, tmp_path, job_path, job["id"], [1, 2, 3])


# -- a worker killed between receiving a message and finishing (item 1) ------------------------------------
@pytest.mark.parametrize("point", ["after-receive", "before-claim", "after-render-before-finish"])
def test_worker_killed_at_a_step_boundary_strands_no_frame(farm, tmp_path, monkeypatch, point):
    job_path = make_job(tmp_path, frames="1-2")
    monkeypatch.setenv("FARMCOAT_FAULT", f"{point}:kill:1")
    victim = farm.start_worker("victim", patch=count_renders(tmp_path))
    monkeypatch.delenv("FARMCOAT_FAULT")
    result = submit(job_path, dispatch_lease=DISPATCH, farm=farm.farm)
    assert victim.process.wait(120) == -signal.SIGKILL, victim.text()[-3000:]
    farm.start_worker("other", patch=count_renders(tmp_path))
    records = assert_all_done_once(farm, tmp_path, job_path, result.job_id, [1, 2])
    if point == "after-render-before-finish":  # rendered by the victim; the second attempt finds it up to date
        lost = [r for r in records.values() if r["attempts"] == 2]
        assert len(lost) == 1 and lost[0]["requeued"] == 1 and lost[0]["skipped"]
    else:  # the message was taken and lost: sent again, claimed once
        assert sorted(r["attempts"] for r in records.values()) == [1, 1]
        assert max(r["sends"] for r in records.values()) >= 2


def test_a_raise_after_receive_is_recovered_by_the_same_worker(farm, tmp_path, monkeypatch):
    job_path = make_job(tmp_path, frames="1-2")
    monkeypatch.setenv("FARMCOAT_FAULT", "after-receive:raise:1")
    worker = farm.start_worker("w", patch=count_renders(tmp_path))
    monkeypatch.delenv("FARMCOAT_FAULT")
    result = submit(job_path, dispatch_lease=DISPATCH, farm=farm.farm)
    assert_all_done_once(farm, tmp_path, job_path, result.job_id, [1, 2])
    assert "fault injected at after-receive" in worker.text() and "sent again" in worker.text()
    assert max(r["sends"] for r in farm.frames(result.job_id).values()) == 2


# -- status killed between requeueing and sending (item 3) -------------------------------------------------
def test_status_killed_during_its_requeue_strands_no_frame(farm, tmp_path):
    job_path = make_job(tmp_path, frames="1-2")
    result = submit(job_path, dispatch_lease=DISPATCH, farm=farm.farm)
    purge(farm)  # a worker took both messages, claimed both frames and died
    farm.farm.store.update(
        result.job_id, [1, 2], lambda f, r: st.claim(r, farm.farm.store.now() - 10, "dead@host", "t", 1.0)
    )
    proc = cli(farm, "status", result.job_id, fault="after-record:kill")
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    assert {r["state"] for r in farm.frames(result.job_id).values()} == {"requeued"}  # recorded, never sent
    farm.start_worker("w", patch=count_renders(tmp_path))
    records = assert_all_done_once(farm, tmp_path, job_path, result.job_id, [1, 2])
    assert all(r["attempts"] == 2 and r["requeued"] == 1 for r in records.values())


# -- the issue's own reproduction: the claim stalls on the state's write lock, SIGKILL (item 1) ----------------
def test_worker_killed_while_its_claim_waits_for_the_lock(farm, tmp_path):
    if farm.kind != "sqlite":
        pytest.skip("the write lock of the SQLite state")
    job_path = make_job(tmp_path, frames="1")
    result = submit(job_path, dispatch_lease=DISPATCH, farm=farm.farm)
    purge(farm)  # its message is sent again below, once the lock is held
    victim = farm.start_worker("victim", patch=count_renders(tmp_path))
    farm.wait(lambda: "ready." in victim.text(), "the victim to start")
    blocker = sqlite3.connect(farm.farm_dir / "state.sqlite", isolation_level=None)
    blocker.execute("BEGIN IMMEDIATE")
    try:  # the victim takes the message and stalls in its claim, waiting for the lock
        farm.farm.send(farm.farm.store.job(result.job_id), [[1]])
        farm.wait(
            lambda: "Task farmcoat.render[" in victim.text() and " received" in victim.text(),
            "the victim to receive the message",
        )
        time.sleep(0.5)
        victim.process.kill()
        victim.process.wait(10)
    finally:
        blocker.execute("ROLLBACK")
        blocker.close()
    assert farm.frames(result.job_id)[1]["state"] == "queued"
    farm.start_worker("other", patch=count_renders(tmp_path))
    assert_all_done_once(farm, tmp_path, job_path, result.job_id, [1])


def test_fault_points_are_named_in_one_place():
    from farmcoat.farm import faults

    assert faults.POINTS == (
        "after-record",
        "before-send",
        "after-receive",
        "before-claim",
        "after-render-before-finish",
    )
    env = {**os.environ, "FARMCOAT_FAULT": "before-claim:raise"}
    code = "from farmcoat.farm.faults import fault\nfault('after-receive')\nfault('before-claim')\n"
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "InjectedFault: fault injected at before-claim" in proc.stderr
