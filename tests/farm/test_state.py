"""The farm's per-frame state: leases, claims, back-off, the reaper, status and logs."""

from __future__ import annotations

import json
import sqlite3
import threading
import time

import pytest

from farmcoat.errors import EnvironmentFailure, FarmcoatError
from farmcoat.farm import (
    cancel,
    logs,
    open_farm,
    retry,
    status,
    submit,
)
from farmcoat.farm import state as st
from farmcoat.farm.reaper import reap

from .helpers import make_job


# -- the state store ----------------------------------------------------------------------------------------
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
    assert store.due(now + 50) == []  # queued and requeued frames are due again when their dispatch lease ends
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


# -- records that are not what the store writes ---------------------------------------------------------------
JOB = {
    "id": "j-1",
    "name": "j",
    "job_file": "/jobs/j.yaml",
    "out_dir": "/out/j",
    "frames": [1, 2],
    "priority": 0,
    "chunk": 1,
    "queue": "farmcoat",
    "max_attempts": 3,
    "backoff": 10.0,
    "write_coats": False,
    "overrides": {},
}
DAMAGED_FRAMES = [
    ("{}", "no field 'state'"),
    ('"x"', '"x" is not a JSON object'),
    ("[1]", "[1] is not a JSON object"),
    ("5", "5 is not a JSON object"),
    ("{not json", "not JSON"),
    ("[" * 100_000, "not JSON"),
    (json.dumps({**st.queued(0.0), "state": "lost"}), "state: 'lost' is not one of queued"),
    (json.dumps({**st.queued(0.0), "attempts": "1"}), 'attempts: "1" is not a whole number'),
    (json.dumps({**st.queued(0.0), "attempts": True}), "attempts: true is not a whole number"),
    (json.dumps({**st.queued(0.0), "lease_until": [1]}), "lease_until: [1] is not a number or null"),
]
DAMAGED_JOBS = [
    ("5", "5 is not a JSON object"),
    ("{}", "no field 'id'"),
    ("null", "null is not a JSON object"),
    (json.dumps({**JOB, "frames": [1, "2"]}), 'frames: "2" is not a frame number'),
    (json.dumps({**JOB, "overrides": []}), "overrides: [] is not an object or null"),
    (json.dumps({**JOB, "id": "j-2"}), "its id is 'j-2'"),
]


def _overwrite(store, what: str, key, text: str) -> str:
    """Write ``text`` as the stored record of job j-1 (``what`` "job") or its frame ``key``
    (``what`` "frame"), as a hand edit would; returns how the store is named in its errors."""
    if isinstance(store, st.SqliteStore):
        with sqlite3.connect(store.path) as db:
            if what == "job":
                db.execute("UPDATE jobs SET data = ? WHERE id = 'j-1'", (text,))
            else:
                db.execute("INSERT OR REPLACE INTO frames (job, frame, data) VALUES ('j-1', ?, ?)", (key, text))
        db.close()
        return store.path
    field = ("jobs", "j-1") if what == "job" else ("frames:j-1", str(key))
    store.client.hset(store.PREFIX + field[0], field[1], text)
    return store.shown


def _one_line(call, *needles: str) -> None:
    with pytest.raises(FarmcoatError) as raised:
        call()
    text = str(raised.value)
    assert "\n" not in text and len(text) < 400, text
    for needle in needles:
        assert needle in text, (needle, text)


@pytest.mark.parametrize("raw, problem", DAMAGED_FRAMES)
def test_a_damaged_frame_record_is_one_line_naming_store_job_and_frame(store, raw, problem):
    store.put_job(JOB)
    store.update("j-1", [1, 2], lambda f, r: st.queued(0.0))
    where = _overwrite(store, "frame", 2, raw)
    for call in (lambda: store.frames("j-1"), lambda: store.update("j-1", [1, 2], lambda f, r: st.cancel(r))):
        _one_line(call, where, "job j-1 frame 2: damaged farm state record", problem)
    assert store.update("j-1", [1], lambda f, r: st.cancel(r))[1]["state"] == "cancelled"  # the others go on


def test_a_frame_number_that_is_none_is_one_line(store):
    store.put_job(JOB)
    where = _overwrite(store, "frame", "seven", json.dumps(st.queued(0.0)))
    _one_line(lambda: store.frames("j-1"), where, "job j-1", "frame 'seven' is not a frame number")


@pytest.mark.parametrize("raw, problem", DAMAGED_JOBS)
def test_a_damaged_job_record_is_one_line_naming_store_and_job(store, raw, problem):
    store.put_job(JOB)
    where = _overwrite(store, "job", None, raw)
    for call in (lambda: store.get_job("j-1"), store.jobs, lambda: store.job("j-1")):
        _one_line(call, where, "job j-1: damaged farm state record", problem)


def test_unknown_job_id_is_a_clear_error(tmp_path):
    farm = open_farm(None, tmp_path / "farm")
    for call in (
        lambda: status("nope-123", farm=farm),
        lambda: cancel("nope-123", farm=farm),
        lambda: retry("nope-123", farm=farm),
        lambda: logs("nope-123", 1, farm=farm),
    ):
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


def test_the_reaper_goes_on_past_a_job_with_a_damaged_record(tmp_path, caplog):
    farm = open_farm(None, tmp_path / "farm")
    damaged = submit(make_job(tmp_path, name="damaged", frames="1"), farm=farm)
    healthy = submit(make_job(tmp_path, name="healthy", frames="1"), farm=farm)
    for job_id in (damaged.job_id, healthy.job_id):
        _claim_and_die(farm, job_id, 1)
    with sqlite3.connect(farm.store.path) as db:
        db.execute("UPDATE frames SET data = '[1]' WHERE job = ?", (damaged.job_id,))
    db.close()
    assert reap(farm) == [(healthy.job_id, 1)]
    assert farm.store.frames(healthy.job_id)[1]["state"] == "requeued"
    assert f"reaper: {farm.store.path}: job {damaged.job_id} frame 1: damaged farm state record" in caplog.text


def test_submit_when_the_broker_refuses_marks_frames_for_retry(tmp_path, monkeypatch):
    farm = open_farm(None, tmp_path / "farm")

    def refuse(job, chunks):
        raise ConnectionError("Error 111 connecting")

    monkeypatch.setattr(farm, "send", refuse)
    with pytest.raises(EnvironmentFailure, match=r"could not enqueue job tiny-\w+ \(ConnectionError: Error 111"):
        submit(make_job(tmp_path, frames="1-2"), farm=farm)
    (s,) = status(farm=farm)
    assert [r["error"] for r in s.frames.values()] == ["not enqueued: broker unreachable"] * 2


def test_unreachable_redis_is_a_clear_error_without_the_password(tmp_path):
    from tests.conftest import free_port

    farm = open_farm(f"redis://:hunter2@127.0.0.1:{free_port()}/0", tmp_path / "farm", patience=0.3)
    with pytest.raises(EnvironmentFailure, match=r"redis://:\*\*\*@127.0.0.1:\d+/0: Redis unreachable") as info:
        status(farm=farm)
    assert "hunter2" not in str(info.value)


def test_logs_of_a_frame_without_a_log_or_outside_the_job(tmp_path):
    farm = open_farm(None, tmp_path / "farm")
    result = submit(make_job(tmp_path, frames="1-2"), farm=farm)
    with pytest.raises(FarmcoatError, match=r"tiny.0001.log: no log yet for frame 1 \(state queued\)"):
        logs(result.job_id, 1, farm=farm)
    with pytest.raises(FarmcoatError, match=r"no frame 9 \(frames 1..2\)"):
        logs(result.job_id, 9, farm=farm)
