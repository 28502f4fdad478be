"""The farm end to end: real `celery worker` subprocesses (so kill -9 is real) on the embedded SQLite
broker and on a real redis-server, tiny frames."""

from __future__ import annotations

import json
import pickle
import signal
import time
import uuid

from farmcoat.farm import (
    cancel,
    format_status,
    logs,
    open_farm,
    retry,
    submit,
)
from farmcoat.job import load_job

from .helpers import FarmUnderTest, check_frames, make_job


# -- end to end, on both brokers --------------------------------------------------------------------------
def test_eight_frames_two_workers_complete(farm, tmp_path):
    job_path = make_job(tmp_path)
    result = submit(job_path, farm=farm.farm)
    assert result.enqueued == list(range(1, 9)) and result.tasks == 8
    pair = farm.start_worker("pair", concurrency=2)  # `farmcoat worker --concurrency 2`: two solo processes
    final = farm.wait_finished(result.job_id)
    assert final.counts()["done"] == 8
    check_frames(job_path, range(1, 9))
    records = farm.frames(result.job_id)
    assert all(r["attempts"] == 1 and r["worker"] in {"pair-1@test", "pair-2@test"} for r in records.values())
    assert pair.text().count("ready.") == 2
    text = format_status([final], farm.farm, detail=True)
    assert "8 done" in text and "100%" in text
    if farm.redis:
        assert farm.redis.password not in text + pair.text()
        assert ":***@" in text
    pair.process.terminate()  # forwarded to both processes: a warm shutdown
    assert pair.process.wait(30) == 0
    assert pair.text().count("Warm shutdown") == 2


def test_kill9_mid_frame_is_rendered_by_the_other_worker(farm, tmp_path):
    job_path = make_job(tmp_path)
    marker = tmp_path / "victim-is-rendering"
    # The victim computes the frame's coat, then stalls inside the render: killed there, mid-frame.
    stall = (
        f"import pathlib, time\nimport farmcoat.render.frame as rf\n"
        f"def stalled(*args, **kwargs):\n    pathlib.Path({str(marker)!r}).write_text('x')\n    time.sleep(600)\n"
        f"rf.render_frame_coats = stalled\n"
    )
    victim = farm.start_worker("victim", patch=stall)
    result = submit(job_path, farm=farm.farm)
    farm.wait(marker.exists, "the victim to start a frame")
    held = farm.wait(
        lambda: [
            f for f, r in farm.frames(result.job_id).items() if r["state"] == "running" and r["worker"] == victim.name
        ],
        "the victim's frame",
    )
    victim.process.send_signal(signal.SIGKILL)
    victim.process.wait(10)
    other = farm.start_worker("other")
    final = farm.wait_finished(result.job_id)
    check_frames(job_path, range(1, 9))
    killed = farm.frames(result.job_id)[held[0]]
    assert killed["state"] == "done" and killed["worker"] == other.name
    assert killed["attempts"] == 2 and killed["requeued"] == 1 and victim.name in killed["note"]
    assert "requeued 1x" in format_status([final], farm.farm, detail=True)


def test_sigterm_mid_frame_finishes_it_and_leaves_the_next_for_another_worker(farm, tmp_path):
    job_path = make_job(tmp_path, frames="1-2")
    marker = tmp_path / "first-is-rendering"
    # The first worker's render waits (60 s at most) for the warm shutdown to begin, then goes on.
    slow = (
        "import pathlib, time\nimport farmcoat.render.frame as rf\n"
        "_render = rf.render_frame_coats\n"
        "def slow(*args, **kwargs):\n"
        "    from celery.worker import state\n"
        f"    pathlib.Path({str(marker)!r}).write_text('x')\n"
        "    deadline = time.monotonic() + 60\n"
        "    while state.should_stop is None and time.monotonic() < deadline:\n"
        "        time.sleep(0.05)\n"
        "    return _render(*args, **kwargs)\n"
        "rf.render_frame_coats = slow\n"
    )
    first = farm.start_worker("first", patch=slow)
    result = submit(job_path, farm=farm.farm)
    farm.wait(marker.exists, "the first worker to start a frame")
    first.process.send_signal(signal.SIGTERM)
    assert first.process.wait(120) == 0, first.text()[-4000:]
    records = farm.frames(result.job_id)
    states = {f: (r["state"], r["worker"], r["attempts"]) for f, r in records.items()}
    done = [f for f, (s, _, _) in states.items() if s == "done"]
    assert len(done) == 1 and states[done[0]][1] == first.name, (states, first.text()[-4000:])
    (other,) = {1, 2} - set(done)
    assert states[other] == ("queued", None, 0), (states, first.text()[-4000:])  # not started, still queued
    second = farm.start_worker("second")
    farm.wait_finished(result.job_id)
    rec = farm.frames(result.job_id)[other]
    assert rec["state"] == "done" and rec["worker"] == second.name and rec["attempts"] == 1
    check_frames(job_path, [1, 2])


def test_submitting_twice_renders_each_frame_once(farm, tmp_path):
    job_path = make_job(tmp_path, frames="1-4")
    first = submit(job_path, chunk=2, farm=farm.farm)
    second = submit(job_path, chunk=2, farm=farm.farm)
    assert first.job_id == second.job_id and first.tasks == 2
    assert second.enqueued == [] and second.active == [1, 2, 3, 4]
    worker = farm.start_worker("w")
    farm.wait_finished(first.job_id)
    out = load_job(job_path).output
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "frames").iterdir()}
    # Again after it is done, and duplicate messages as a broker redelivering would send them.
    third = submit(job_path, farm=farm.farm)
    assert third.enqueued == [] and third.active == []
    farm.farm.send(farm.farm.store.job(first.job_id), [[1, 2], [3], [4]])
    farm.wait(lambda: worker.text().count("already taken, done or cancelled") >= 3, "the duplicates to be skipped")
    # A fresh farm that knows nothing of the job: the outputs are up to date, nothing is rendered.
    fresh = open_farm(farm.broker.replace("/0", "/1") if farm.broker else None, tmp_path / "farm2")
    assert submit(job_path, farm=fresh).up_to_date == [1, 2, 3, 4]
    fresh.close()
    assert {p.name: p.stat().st_mtime_ns for p in (out / "frames").iterdir()} == stamps
    assert worker.text().count(": done in ") == 4
    assert all(r["attempts"] == 1 for r in farm.frames(first.job_id).values())
    # A changed job is a new input: every frame is rendered again, by the same (long-lived) worker.
    job_path.write_text(job_path.read_text().replace("seed: 7", "seed: 8"))
    assert submit(job_path, farm=farm.farm).enqueued == [1, 2, 3, 4]
    farm.wait_finished(first.job_id)
    check_frames(job_path, [1, 2, 3, 4])
    assert worker.text().count(": done in ") == 8


def _publish_raw(farm, body, content_type="application/json", headers=None):
    with farm.farm.app.connection_for_write() as conn:
        conn.Producer().publish(
            body,
            exchange="",
            routing_key="farmcoat",
            content_type=content_type,
            content_encoding="utf-8" if content_type == "application/json" else "binary",
            headers=headers or {},
            serializer=None,
        )


def test_malformed_messages_and_unknown_job_do_not_crash_the_worker(farm, tmp_path):
    job_path = make_job(tmp_path, frames="1-2")
    worker = farm.start_worker("w")
    app, task = farm.farm.app, "farmcoat.render"
    task_headers = lambda name=task: {"lang": "py", "task": name, "id": str(uuid.uuid4())}
    _publish_raw(
        farm, pickle.dumps(([], {"job": "x", "frames": [1]}, {})), "application/x-python-serialize", task_headers()
    )
    _publish_raw(farm, b"{not json", headers=task_headers())
    _publish_raw(farm, json.dumps({"hello": "world"}), headers=task_headers())
    _publish_raw(farm, json.dumps([["ls"], {}, {}]), headers=task_headers("os.system"))
    app.send_task(task, kwargs={"job": 5, "frames": "all"}, queue="farmcoat")
    app.send_task(task, args=["tiny", 1], queue="farmcoat")
    app.send_task(task, kwargs={"job": "no-such-job", "frames": [1]}, queue="farmcoat")
    result = submit(job_path, farm=farm.farm)
    app.send_task(task, kwargs={"job": result.job_id, "frames": [99]}, queue="farmcoat")
    farm.wait_finished(result.job_id)
    farm.wait(lambda: "has no frame 99" in worker.text(), "the frame-99 message to be rejected")
    text = worker.text()
    assert worker.process.poll() is None, text[-3000:]
    for expected in (
        "untrusted content",
        "Can't decode message body",
        "malformed message (the body must be",
        "message: job: not a job id",
        "positional arguments are not accepted",
        "'no-such-job': unknown job",
        "unregistered task",
        f"job {result.job_id} has no frame 99",
    ):
        assert expected in text, expected
    check_frames(job_path, [1, 2])


def test_failed_frame_retries_with_backoff_then_retry_failed(farm, tmp_path):
    job_path = make_job(tmp_path, frames="1-3")
    flag = tmp_path / "disk-is-full"
    flag.write_text("x")
    faulty = (
        f"import pathlib\nimport farmcoat.runner as p\n_run = p.compute_frame\n"
        f"def compute_frame(shot, frame, *a, **k):\n"
        f"    if frame == 2 and pathlib.Path({str(flag)!r}).exists():\n"
        f"        raise OSError('No space left on device')\n"
        f"    return _run(shot, frame, *a, **k)\np.compute_frame = compute_frame\n"
    )
    cancelled_job = make_job(tmp_path, name="dropped", frames="1-2")
    dropped = submit(cancelled_job, farm=farm.farm)
    assert cancel(dropped.job_id, farm=farm.farm) == [1, 2]
    farm.start_worker("w", patch=faulty)
    result = submit(job_path, max_attempts=2, backoff=0.2, overrides={"render.width": 40}, farm=farm.farm)
    final = farm.wait_finished(result.job_id)
    rec = final.frames[2]
    assert rec["state"] == "failed" and rec["attempts"] == 2
    assert rec["error"] == "OSError: No space left on device (after 2 attempts)"
    assert "No space left on device" in logs(result.job_id, 2, farm=farm.farm)
    assert "1 failed" in final.summary() and "No space left" in "\n".join(final.table())
    assert [final.frames[f]["state"] for f in (1, 3)] == ["done", "done"]
    flag.unlink()
    assert retry(result.job_id, farm=farm.farm) == [2]
    final = farm.wait_finished(result.job_id)
    assert final.frames[2]["state"] == "done" and final.frames[2]["attempts"] == 1
    check_frames(job_path, [1, 2, 3], overrides={"render.width": 40}, size=(40, 36))  # --set reached the worker
    assert [r["state"] for r in farm.frames(dropped.job_id).values()] == ["cancelled", "cancelled"]
    assert not (load_job(cancelled_job).output / "frames").exists()


# -- Redis only -------------------------------------------------------------------------------------------
def test_redis_restart_mid_job_loses_no_frame(redis_farm, tmp_path):
    farm = redis_farm
    job_path = make_job(tmp_path)
    result = submit(job_path, farm=farm.farm)
    farm.start_worker("a")
    farm.start_worker("b")
    farm.wait(lambda: sum(r["state"] == "done" for r in farm.frames(result.job_id).values()) >= 2, "two frames")
    farm.redis.stop()
    time.sleep(1.0)
    farm.redis.start()
    final = farm.wait_finished(result.job_id)
    assert final.counts()["done"] == 8
    check_frames(job_path, range(1, 9))
    assert farm.redis.password not in farm.worker_logs()


def test_redis_priority_runs_first(redis_farm, tmp_path):
    farm = redis_farm
    low = submit(make_job(tmp_path, name="low", frames="1-3"), priority=0, farm=farm.farm)
    high = submit(make_job(tmp_path, name="high", frames="1-3"), priority=9, farm=farm.farm)
    farm.start_worker("w")
    farm.wait_finished(low.job_id)
    farm.wait_finished(high.job_id)
    started = sorted((r["started_at"], jid) for jid in (low.job_id, high.job_id) for r in farm.frames(jid).values())
    assert [jid for _, jid in started] == [high.job_id] * 3 + [low.job_id] * 3


def test_rediss_tls_broker(redis_tls_server, tmp_path, warm_kernels):
    farm = FarmUnderTest(tmp_path, "redis", redis_tls_server)
    try:
        assert farm.farm.config.tls["ssl_cert_reqs"] is not None
        job_path = make_job(tmp_path, frames="1")
        result = submit(job_path, farm=farm.farm)
        farm.start_worker("w")
        assert farm.wait_finished(result.job_id).counts()["done"] == 1
        assert redis_tls_server.password not in farm.worker_logs()
    finally:
        farm.close()
