"""The farm against real components: `celery worker` processes started as subprocesses (so kill -9
is real), the embedded SQLite broker and a real redis-server (tests/conftest.py), tiny frames.

The end-to-end tests run on both brokers (parametrised "sqlite" and "redis"); each waits with a
timeout and an alarm stops any test that runs past TEST_LIMIT seconds, so CI never hangs.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.farm import (
    cancel,
    export_slurm,
    farm_config,
    format_status,
    logs,
    open_farm,
    redact,
    retry,
    slurm_script,
    status,
    submit,
)
from farmcoat.farm import state as st
from farmcoat.farm.reaper import reap
from farmcoat.farm.tasks import parse_message
from farmcoat.job import load_job
from farmcoat.pipeline import Shot
from farmcoat.rundir import RunDir
from farmcoat.runner import is_up_to_date
from farmcoat.render.exr import read_exr, read_exr_header

ROOT = Path(__file__).resolve().parents[1]
SPOT = ROOT / "scenes" / "assets" / "spot.obj"
LEASE = 3.0
TEST_LIMIT = 300  # an upper bound for a loaded CI machine; the tests take seconds each

JOB = """\
name: {name}
frames: {frames}
fps: 24
output: {output}
seed: 7
body:
  mesh: {mesh}
coats:
  - name: contour
    template: builtin:contour
    roots: {{count: 150}}
    field: {{n1: 0.5, n2: 0.04, k1: 8, k2: 8, b: 0.01, neighbours: 10}}
    keys:
      - near: [0.0, 0.55, 0.0]
        curve:
          - {{frame: 1, direction: [0, 0, -1], length: 0.12}}
          - {{frame: 8, direction: [0.4, 0, -1], length: 0.09}}
      - near: [0.0, -0.45, 0.0]
        curve: [{{frame: 1, direction: [0, 0, -1], length: 0.08}}]
render:
  renderer: mitsuba
  width: 48
  height: 36
  spp: 2
  camera:
    origin: [2.6, 0.9, 2.2]
    target: [0, 0.1, 0.1]
    fov: 38
  lights:
    - {{type: constant, radiance: [0.35, 0.38, 0.45]}}
    - {{type: directional, direction: [-0.5, -1, -0.4], irradiance: [2.6, 2.5, 2.3]}}
"""


def make_job(tmp_path: Path, name: str = "tiny", frames: str = "1-8") -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(JOB.format(name=name, frames=frames, output=tmp_path / "out" / name, mesh=SPOT))
    return path


@pytest.fixture(autouse=True)
def _time_limit():
    def expired(signum, frame):
        raise TimeoutError(f"farm test ran past {TEST_LIMIT} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(TEST_LIMIT)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


# -- a farm with worker subprocesses -------------------------------------------------------------------
class Worker:
    def __init__(self, name: str, process: subprocess.Popen, log: Path):
        self.name, self.process, self.log = f"{name}@test", process, log

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def stop(self) -> None:
        """Gone at once: the farm is thrown away after the test (a warm shutdown waits for a poll)."""
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait(15)


class FarmUnderTest:
    """A farm in tmp_path on one broker, and the worker processes a test starts on it."""

    def __init__(self, tmp_path: Path, kind: str, redis=None):
        self.tmp, self.kind, self.redis = tmp_path, kind, redis
        self.broker = redis.url if redis else None
        self.farm_dir = tmp_path / "farm"
        self.farm = open_farm(self.broker, self.farm_dir)
        self.workers: list[Worker] = []

    def start_worker(self, name: str, patch: str = "", lease: float = LEASE, concurrency: int = 1) -> Worker:
        """A worker process (Celery solo pool; with concurrency N, a parent of N such processes named
        NAME-1@test ..); ``patch``: Python run first in it (a fault to inject)."""
        args = ["--lease", str(lease), "--name", f"{name}@test", "--loglevel", "INFO", "--concurrency", str(concurrency)]
        code = f"{patch}\nimport sys\nfrom farmcoat.farm.worker import main\nsys.exit(main({args!r}))\n"
        env = {**os.environ, "FARMCOAT_FARM_DIR": str(self.farm_dir), "FARMCOAT_THREADS": "1"}
        env.pop("FARMCOAT_BROKER", None)
        if self.broker:
            env["FARMCOAT_BROKER"] = self.broker  # the environment, not argv, carries the password
        log = self.tmp / f"worker-{name}.log"
        with open(log, "w") as handle:
            process = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=handle, stderr=subprocess.STDOUT,
                                       cwd=ROOT)
        worker = Worker(name, process, log)
        self.workers.append(worker)
        return worker

    def worker_logs(self) -> str:
        return "\n".join(f"--- {w.name}\n{w.text()}" for w in self.workers)

    def wait(self, predicate, what: str, timeout: float = 120.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            if self.workers and all(w.process.poll() is not None for w in self.workers):
                pytest.fail(f"every worker exited while waiting for {what}\n{self.worker_logs()[-6000:]}")
            time.sleep(0.1)
        pytest.fail(f"timed out after {timeout} s waiting for {what}\n{self.worker_logs()[-6000:]}")

    def frames(self, job_id: str) -> dict:
        return self.farm.store.frames(job_id)

    def wait_finished(self, job_id: str, timeout: float = 120.0):
        return self.wait(lambda: (s := status(job_id, farm=self.farm)[0]).finished and s, f"job {job_id} to finish",
                         timeout)

    def close(self) -> None:
        for w in self.workers:
            w.stop()
        self.farm.close()


@pytest.fixture(scope="session")
def warm_kernels(tmp_path_factory):
    """Compile the coat's kernels once here (numba caches them on disk), not in every new worker
    process at once, which on a busy two-core machine takes tens of seconds."""
    from farmcoat.pipeline import frame_coat

    frame_coat(Shot(load_job(make_job(tmp_path_factory.mktemp("warm"), frames="1"))), 1)


@pytest.fixture(params=["sqlite", "redis"])
def farm(request, tmp_path, warm_kernels):
    redis = request.getfixturevalue("redis_server") if request.param == "redis" else None
    f = FarmUnderTest(tmp_path, request.param, redis)
    yield f
    f.close()


@pytest.fixture
def redis_farm(tmp_path, redis_server, warm_kernels):
    f = FarmUnderTest(tmp_path, "redis", redis_server)
    yield f
    f.close()


def check_frames(job_path: Path, frames, overrides=None, size=(48, 36)) -> dict:
    """Every frame present once under its own name, a whole EXR of that frame, recorded as done with
    this job's input hash; nothing else in the frames folder (no temporary leftovers)."""
    job = load_job(job_path, overrides)
    out = job.output
    names = sorted(p.name for p in (out / "frames").iterdir())
    assert names == [f"{job.name}.{f:04d}.exr" for f in frames]
    manifest = RunDir(out).records()
    shot = Shot(job)
    for f in frames:
        assert is_up_to_date(shot, f, RunDir(out), manifest[str(f)]), f"frame {f} not recorded as done"
        path = out / "frames" / f"{job.name}.{f:04d}.exr"
        header = read_exr_header(path)
        assert header["attributes"]["frame"] == str(f)  # rendered into its own name
        assert (header["width"], header["height"]) == size
        rgba = read_exr(path)
        assert rgba["R"].shape == size[::-1] and (rgba["A"] > 0).any()
    return manifest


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
    stall = (f"import pathlib, time\nimport farmcoat.render.frame as rf\n"
             f"def stalled(*args, **kwargs):\n    pathlib.Path({str(marker)!r}).write_text('x')\n    time.sleep(600)\n"
             f"rf.render_frame_coats = stalled\n")
    victim = farm.start_worker("victim", patch=stall)
    result = submit(job_path, farm=farm.farm)
    farm.wait(marker.exists, "the victim to start a frame")
    held = farm.wait(lambda: [f for f, r in farm.frames(result.job_id).items()
                              if r["state"] == "running" and r["worker"] == victim.name], "the victim's frame")
    victim.process.send_signal(signal.SIGKILL)
    victim.process.wait(10)
    other = farm.start_worker("other")
    final = farm.wait_finished(result.job_id)
    check_frames(job_path, range(1, 9))
    killed = farm.frames(result.job_id)[held[0]]
    assert killed["state"] == "done" and killed["worker"] == other.name
    assert killed["attempts"] == 2 and killed["requeued"] == 1 and victim.name in killed["note"]
    assert "requeued 1x" in format_status([final], farm.farm, detail=True)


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
        conn.Producer().publish(body, exchange="", routing_key="farmcoat", content_type=content_type,
                                content_encoding="utf-8" if content_type == "application/json" else "binary",
                                headers=headers or {}, serializer=None)


def test_malformed_messages_and_unknown_job_do_not_crash_the_worker(farm, tmp_path):
    job_path = make_job(tmp_path, frames="1-2")
    worker = farm.start_worker("w")
    app, task = farm.farm.app, "farmcoat.render"
    task_headers = lambda name=task: {"lang": "py", "task": name, "id": str(uuid.uuid4())}
    _publish_raw(farm, pickle.dumps(([], {"job": "x", "frames": [1]}, {})), "application/x-python-serialize",
                 task_headers())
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
    for expected in ("untrusted content", "Can't decode message body", "malformed message (the body must be",
                     "message: job: not a job id", "positional arguments are not accepted",
                     "'no-such-job': unknown job", "unregistered task", f"job {result.job_id} has no frame 99"):
        assert expected in text, expected
    check_frames(job_path, [1, 2])


def test_failed_frame_retries_with_backoff_then_retry_failed(farm, tmp_path):
    job_path = make_job(tmp_path, frames="1-3")
    flag = tmp_path / "disk-is-full"
    flag.write_text("x")
    faulty = (f"import pathlib\nimport farmcoat.runner as p\n_run = p.compute_frame\n"
              f"def compute_frame(shot, frame, *a, **k):\n"
              f"    if frame == 2 and pathlib.Path({str(flag)!r}).exists():\n"
              f"        raise OSError('No space left on device')\n"
              f"    return _run(shot, frame, *a, **k)\np.compute_frame = compute_frame\n")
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
    started = sorted((r["started_at"], jid) for jid in (low.job_id, high.job_id)
                     for r in farm.frames(jid).values())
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


# -- the state store ----------------------------------------------------------------------------------------
@pytest.fixture(params=["sqlite", "redis"])
def store(request, tmp_path):
    if request.param == "sqlite":
        s = st.SqliteStore(tmp_path / "state.sqlite")
    else:
        s = st.RedisStore(request.getfixturevalue("redis_server").url)
    yield s
    s.close()


def test_store_lease_lifecycle(store):
    store.put_job({"id": "j-1", "frames": [1, 2]})
    now = 1000.0
    store.update("j-1", [1, 2], lambda f, r: st.queued(now))
    a = store.update("j-1", [1], lambda f, r: st.claim(r, now, "wa", "ta", 3.0))
    assert a[1]["state"] == "running" and a[1]["attempts"] == 1
    assert store.update("j-1", [1], lambda f, r: st.claim(r, now + 1, "wb", "tb", 3.0)) == {}  # held
    assert store.update("j-1", [1], lambda f, r: st.renew(r, now + 2, "ta", 3.0))[1]["lease_until"] == now + 5
    assert store.due(now + 4) == []
    assert store.due(now + 6) == [("j-1", 1)]
    back = store.update("j-1", [1], lambda f, r: st.expire(r, now + 6, max_attempts=3))
    assert back[1]["state"] == "requeued" and back[1]["requeued"] == 1 and "wa" in back[1]["note"]
    assert store.due(now + 100) == []
    b = store.update("j-1", [1], lambda f, r: st.claim(r, now + 7, "wb", "tb", 3.0))
    assert b[1]["attempts"] == 2
    assert store.update("j-1", [1], lambda f, r: st.finish(r, now + 8, "ta", "done", 1.0, None)) == {}  # stale
    assert store.update("j-1", [1], lambda f, r: st.finish(r, now + 8, "tb", "done", 1.0, None))[1]["state"] == "done"
    assert {f: r["state"] for f, r in store.frames("j-1").items()} == {1: "done", 2: "queued"}


def test_store_claim_race_has_one_winner(store):
    store.put_job({"id": "race", "frames": list(range(20))})
    store.update("race", range(20), lambda f, r: st.queued(0.0))
    won = {}

    def grab(name):
        won[name] = store.update("race", range(20), lambda f, r: st.claim(r, 1.0, name, name, 60.0))

    threads = [threading.Thread(target=grab, args=(f"w{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    claimed = [f for frames in won.values() for f in frames]
    assert sorted(claimed) == list(range(20))  # every frame claimed exactly once


def test_store_fail_backs_off_then_fails_for_good(store):
    store.put_job({"id": "f", "frames": [1]})
    store.update("f", [1], lambda f, r: st.queued(0.0))
    store.update("f", [1], lambda f, r: st.claim(r, 10.0, "w", "t1", 60.0))
    r = store.update("f", [1], lambda f, r: st.fail(r, 11.0, "t1", "boom", max_attempts=2, backoff=4.0))[1]
    assert r["state"] == "retrying" and r["lease_until"] == 15.0 and r["error"] == "boom"
    assert store.due(14.0) == [] and store.due(16.0) == [("f", 1)]
    r = store.update("f", [1], lambda f, r: st.expire(r, 16.0, max_attempts=2))[1]
    assert r["state"] == "queued"
    store.update("f", [1], lambda f, r: st.claim(r, 17.0, "w", "t2", 60.0))
    r = store.update("f", [1], lambda f, r: st.fail(r, 18.0, "t2", "boom", max_attempts=2, backoff=4.0))[1]
    assert r["state"] == "failed" and r["error"] == "boom (after 2 attempts)"


def test_unknown_job_id_is_a_clear_error(tmp_path):
    farm = open_farm(None, tmp_path / "farm")
    for call in (lambda: status("nope-123", farm=farm), lambda: cancel("nope-123", farm=farm),
                 lambda: retry("nope-123", farm=farm), lambda: logs("nope-123", 1, farm=farm)):
        with pytest.raises(FarmcoatError, match=r"job id 'nope-123': unknown job \(no jobs submitted"):
            call()


def test_job_id_that_is_not_an_id_is_a_clear_error(tmp_path):
    with pytest.raises(FarmcoatError, match=r"job id '\.\./etc': not a job id"):
        status("../etc", farm=open_farm(None, tmp_path / "farm"))


def _claim_and_die(farm, job_id: str, frame: int) -> None:
    """What a worker killed at once leaves: the frame running under a lease that has run out."""
    farm.store.update(job_id, [frame], lambda f, r: st.claim(r, time.time() - 10, "dead@host", "t", 1.0))


def test_status_puts_back_a_frame_whose_lease_expired(tmp_path):
    farm = open_farm(None, tmp_path / "farm")
    result = submit(make_job(tmp_path, frames="1-2"), farm=farm)
    _claim_and_die(farm, result.job_id, 1)
    (s,) = status(result.job_id, farm=farm)
    assert s.frames[1]["state"] == "requeued" and s.frames[1]["note"] == "lease of dead@host expired"
    assert "1 requeued, " in s.summary() and "1 requeued after a lost worker" in s.summary()
    assert "requeued 1x (lease of dead@host expired)" in "\n".join(s.table())


def test_frame_lost_on_every_attempt_fails(tmp_path):
    farm = open_farm(None, tmp_path / "farm")
    result = submit(make_job(tmp_path, frames="1"), max_attempts=1, farm=farm)
    _claim_and_die(farm, result.job_id, 1)
    (s,) = status(result.job_id, farm=farm)
    assert s.frames[1]["state"] == "failed"
    assert s.frames[1]["error"] == "worker lost: lease of dead@host expired (after 1 attempts)"


def test_reaper_keeps_a_frame_due_when_the_broker_refuses(tmp_path, monkeypatch):
    farm = open_farm(None, tmp_path / "farm")
    result = submit(make_job(tmp_path, frames="1"), farm=farm)
    _claim_and_die(farm, result.job_id, 1)

    def refuse(job, chunks):
        raise ConnectionError("broker down")

    monkeypatch.setattr(farm, "send", refuse)
    assert reap(farm) == []
    assert farm.store.due(time.time() + 1) == [(result.job_id, 1)]  # tried again at the next reap
    monkeypatch.undo()
    assert reap(farm) == [(result.job_id, 1)]
    assert farm.store.frames(result.job_id)[1]["state"] == "queued"


def test_submit_when_the_broker_refuses_marks_frames_for_retry(tmp_path, monkeypatch):
    farm = open_farm(None, tmp_path / "farm")

    def refuse(job, chunks):
        raise ConnectionError("Error 111 connecting")

    monkeypatch.setattr(farm, "send", refuse)
    with pytest.raises(FarmcoatError, match=r"could not enqueue job tiny-\w+ \(ConnectionError: Error 111"):
        submit(make_job(tmp_path, frames="1-2"), farm=farm)
    (s,) = status(farm=farm)
    assert [r["error"] for r in s.frames.values()] == ["not enqueued: broker unreachable"] * 2


def test_unreachable_redis_is_a_clear_error_without_the_password(tmp_path):
    from tests.conftest import free_port

    farm = open_farm(f"redis://:hunter2@127.0.0.1:{free_port()}/0", tmp_path / "farm", patience=0.3)
    with pytest.raises(FarmcoatError, match=r"redis://:\*\*\*@127.0.0.1:\d+/0: Redis unreachable") as info:
        status(farm=farm)
    assert "hunter2" not in str(info.value)


def test_logs_of_a_frame_without_a_log_or_outside_the_job(tmp_path):
    farm = open_farm(None, tmp_path / "farm")
    result = submit(make_job(tmp_path, frames="1-2"), farm=farm)
    with pytest.raises(FarmcoatError, match=r"tiny.0001.log: no log yet for frame 1 \(state queued\)"):
        logs(result.job_id, 1, farm=farm)
    with pytest.raises(FarmcoatError, match=r"no frame 9 \(frames 1..2\)"):
        logs(result.job_id, 9, farm=farm)


# -- messages ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, kwargs, problem", [
    (["j", [1]], {}, "positional arguments are not accepted"),
    ([], {"frames": [1]}, "message: job: missing"),
    ([], {"job": "j"}, "message: frames: missing"),
    ([], {"job": "j", "frames": [1], "out": "/etc"}, "unknown field 'out'"),
    ([], {"job": "../j", "frames": [1]}, "message: job: not a job id"),
    ([], {"job": 7, "frames": [1]}, "message: job: not a job id"),
    ([], {"job": "j", "frames": "1-8"}, "frames: must be a non-empty list"),
    ([], {"job": "j", "frames": []}, "frames: must be a non-empty list"),
    ([], {"job": "j", "frames": [1, "2"]}, "frames: '2' is not a frame number"),
    ([], {"job": "j", "frames": [True]}, "frames: True is not a frame number"),
    ([], {"job": "j", "frames": list(range(10_001))}, "more than 10000 frames"),
])
def test_bad_message_names_the_problem(args, kwargs, problem):
    with pytest.raises(FarmcoatError, match=problem.replace("(", r"\(")):
        parse_message(args, kwargs)


def test_good_message_parses():
    assert parse_message([], {"job": "demo-1a2b3c4d", "frames": [1, 5]}) == ("demo-1a2b3c4d", [1, 5])


# -- outputs stay inside the output directory --------------------------------------------------------------
def test_output_escaping_through_a_link_is_rejected(tmp_path):
    job_path = make_job(tmp_path, frames="1")
    job = load_job(job_path)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    job.output.mkdir(parents=True)
    (job.output / "frames").symlink_to(outside)
    with pytest.raises(FarmcoatError, match=r"output: frame 1's exr file .* outside the output directory"):
        RunDir(job.output).checked_frame_paths(job.name, 1, job.path)
    with pytest.raises(FarmcoatError, match="outside the output directory"):
        submit(job_path, farm=open_farm(None, tmp_path / "farm"))
    assert list(outside.iterdir()) == []


def test_outputs_inside_are_accepted(tmp_path):
    job = load_job(make_job(tmp_path, frames="1"))
    paths = RunDir(job.output).checked_frame_paths(job.name, 1, job.path)
    assert paths["exr"] == job.output / "frames" / "tiny.0001.exr"


# -- submit's options ------------------------------------------------------------------------------------
@pytest.mark.parametrize("option, value, problem", [
    ("priority", 10, "--priority: must be an integer from 0 to 9"),
    ("priority", -1, "--priority: must be an integer from 0 to 9"),
    ("chunk", 0, "--chunk: must be >= 1"),
    ("max_attempts", 0, "--max-attempts: must be >= 1"),
    ("backoff", -1.0, "--backoff: must be >= 0"),
    ("queue", "a b", "--queues: 'a b' is not a queue name"),
])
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


# -- brokers ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("url, shown", [
    ("redis://:hunter2@host:6379/0", "redis://:***@host:6379/0"),
    ("rediss://farm:hunter2@host:6380/1", "rediss://farm:***@host:6380/1"),
    ("redis://host:6379/0?password=hunter2", "redis://host:6379/0?password=***"),
    ("redis://:p@ss@host/0", "redis://:***@host/0"),
    ("redis://host:6379/0", "redis://host:6379/0"),
    ("sqla+sqlite:////tmp/farm/broker.sqlite", "sqla+sqlite:////tmp/farm/broker.sqlite"),
])
def test_redact(url, shown):
    assert redact(url) == shown


def test_farm_dir_and_broker_precedence(tmp_path, monkeypatch):
    monkeypatch.setenv("FARMCOAT_FARM_DIR", str(tmp_path / "env-farm"))
    monkeypatch.delenv("FARMCOAT_BROKER", raising=False)
    config = farm_config()
    assert config.kind == "sqlite" and config.farm_dir == tmp_path / "env-farm"
    assert config.broker == f"sqla+sqlite:///{tmp_path / 'env-farm' / 'broker.sqlite'}"
    assert config.backend == f"db+sqlite:///{tmp_path / 'env-farm' / 'results.sqlite'}"
    assert farm_config(farm_dir_path=tmp_path / "flag").farm_dir == tmp_path / "flag"
    monkeypatch.setenv("FARMCOAT_BROKER", "redis://:pw@h:6379/2")
    assert farm_config().broker == "redis://:pw@h:6379/2" and farm_config().shown == "redis://:***@h:6379/2"
    assert farm_config("redis://other:6379/0").broker == "redis://other:6379/0"
    monkeypatch.delenv("FARMCOAT_FARM_DIR")
    assert farm_config(None).farm_dir == Path("~/.local/share/farmcoat/farm").expanduser().resolve()


def test_rediss_url_takes_tls_options():
    config = farm_config("rediss://:pw@h:6380/0?ssl_cert_reqs=none&ssl_ca_certs=/ca.pem")
    assert config.broker == "rediss://:pw@h:6380/0"
    assert config.tls == {"ssl_cert_reqs": 0, "ssl_ca_certs": "/ca.pem"}
    assert "ssl_cert_reqs=none" in config.state_url and "ssl_ca_certs=%2Fca.pem" in config.state_url
    assert farm_config("rediss://h/0").tls["ssl_cert_reqs"] == 2  # CERT_REQUIRED unless told otherwise


@pytest.mark.parametrize("url, problem", [
    ("amqp://guest:secret@host//", "unsupported broker"),
    ("redis://:secret@host:notaport/0", "not a valid URL"),
    ("redis://:secret@host:6379/zero", "the database must be a number"),
    ("redis:///0", "no host"),
    ("rediss://:secret@host/0?ssl_cert_reqs=maybe", "ssl_cert_reqs must be required, optional or none"),
])
def test_bad_broker_url_names_the_problem_without_the_password(url, problem):
    with pytest.raises(FarmcoatError, match=problem) as info:
        farm_config(url)
    assert "secret" not in str(info.value) and str(info.value).startswith("--broker: ")


def test_scrub_removes_the_password_from_error_text():
    config = farm_config("redis://:hunter2@h:6379/0")
    assert config.scrub("AUTH hunter2 failed") == "AUTH *** failed"


# -- SLURM export --------------------------------------------------------------------------------------
def _run_array_task(script: Path, index: int, stub: Path) -> str:
    env = {**os.environ, "SLURM_ARRAY_TASK_ID": str(index), "FARMCOAT": str(stub)}
    return subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True, check=True,
                          timeout=120).stdout


@pytest.mark.parametrize("frames, array, tasks", [
    ("1-8", "1-8", {1: 1, 4: 4, 8: 8}),
    ("1-8x2", "1-7:2", {1: 1, 3: 3, 7: 7}),
    ("1,3,4,9", "0-3", {0: 1, 1: 3, 2: 4, 3: 9}),  # gaps: a mapping
    ("995-1004", "0-9", {0: 995, 9: 1004}),  # past SLURM's default array bound: a mapping
])
def test_slurm_script_maps_array_indices_to_frames(tmp_path, frames, array, tasks):
    job_path = make_job(tmp_path, frames="1-2000")
    script = export_slurm(job_path, tmp_path / "job.sbatch", frames=frames)
    text = script.read_text()
    assert f"#SBATCH --array={array}\n" in text and os.access(script, os.X_OK)
    stub = tmp_path / "stub"
    stub.write_text('#!/bin/sh\necho "$@"\n')
    stub.chmod(0o755)
    for index, frame in tasks.items():
        assert _run_array_task(script, index, stub).split() == ["frame", str(job_path), "--frame", str(frame)]


def test_slurm_script_passes_overrides(tmp_path):
    job_path = make_job(tmp_path, frames="1-2")
    script = export_slurm(job_path, tmp_path / "job.sbatch", overrides={"render.spp": 4, "coats.0.scale": 1.5})
    stub = tmp_path / "stub"
    stub.write_text('#!/bin/sh\nfor a in "$@"; do echo "$a"; done\n')
    stub.chmod(0o755)
    assert _run_array_task(script, 2, stub).splitlines() == [
        "frame", str(job_path), "--frame", "2", "--set", "render.spp=4", "--set", "coats.0.scale=1.5"]


def test_overrides_make_a_different_job(tmp_path):
    farm = open_farm(None, tmp_path / "farm")
    job_path = make_job(tmp_path, frames="1")
    plain = submit(job_path, farm=farm)
    changed = submit(job_path, overrides={"render.spp": 1}, farm=farm)
    assert plain.job_id != changed.job_id and changed.enqueued == [1]
    assert farm.store.job(changed.job_id)["overrides"] == {"render.spp": 1}


def test_slurm_task_renders_its_frame(tmp_path, warm_kernels):
    job_path = make_job(tmp_path, frames="2,5,6")
    script = export_slurm(job_path)
    assert script == load_job(job_path).output / "tiny.sbatch" and (script.parent / "logs").is_dir()
    assert "--output=" in slurm_script(job_path)
    farmcoat = Path(sys.executable).with_name("farmcoat")
    _run_array_task(script, 1, farmcoat)
    assert sorted(p.name for p in (script.parent / "frames").iterdir()) == ["tiny.0005.exr"]
