"""The farm's own record of every frame: its state, lease, attempts, worker, times and failure.

The broker alone cannot be trusted to deliver a frame again when a whole worker dies (kombu's
SQLite transport never does; Redis only after its visibility timeout), nor to have been given a
message at all when the sender dies, so the farm keeps each frame's state itself::

    queued --claim--> running --finish--> done | failed
      ^  |              |  \\--fail----> retrying --(backoff over)--> queued
      |  |              \\--lease expired--> requeued --claim--> running ...
      +--+ dispatch lease expired, unclaimed: sent again
    queued | requeued | retrying | running --cancel--> cancelled

Every active frame has something that will move it on, and a time by which it must:

* a *running* frame holds a worker *lease* that its worker renews; a frame whose lease has expired
  (its worker died or hangs) is put back by the reaper;
* a *retrying* frame's lease is the end of its back-off;
* a *queued* or *requeued* frame holds a *dispatch lease*: its message is recorded as sent (the
  record is written first, then the message sent) and must be claimed before the lease ends. A
  frame still unclaimed then (the sender died before sending, the worker that received it died
  before claiming) is sent again by the reaper, once its queue has no message waiting (or after
  :data:`DISPATCH_CAP` seconds in any case). Duplicate messages are harmless: a claim is a
  compare-and-set, the second delivery finds the frame taken and is skipped.

Every change is a compare-and-set over one frame record, so two workers can never both own a
frame: the loser of a race sees the winner's record and skips. Lease times come from one clock,
the store's (:meth:`Store.now`: this machine's for the SQLite farm, Redis ``TIME`` for Redis), so
a worker whose clock is off does not take a live worker's frame.

The transitions are the pure functions below; a :class:`Store` applies them atomically. There are
two stores with the same interface: :class:`SqliteStore` (the embedded farm, one file in the farm
directory) and :class:`RedisStore` (hashes in the broker's Redis database, shared by all machines).

Both check every record they read (:func:`read_job`, :func:`read_frame`: JSON, an object, each
field of :data:`JOB_FIELDS` or :data:`FRAME_FIELDS` there with a value of its type): a damaged one
is one :class:`FarmcoatError` line naming the store, the job and the frame, so every command that
reads it exits 2. ``status`` too, rather than skipping the record with a warning: it runs the
reaper, which changes records, and a total that silently leaves a frame out reads as a job that
has fewer frames. A worker's task fails on it (the message is dropped) and the worker goes on.
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
import sqlite3
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable

from ..errors import EnvironmentFailure, FarmcoatError
from .brokers import FarmConfig, redact

log = logging.getLogger(__name__)

STATES = ("queued", "running", "retrying", "requeued", "done", "failed", "cancelled")
#: States a frame is in until it is finished (a frame in one of them is not enqueued again).
ACTIVE = frozenset({"queued", "running", "retrying", "requeued"})
#: States whose lease runs out: a running frame's worker lease, a retrying frame's back-off.
LEASED = frozenset({"running", "retrying"})
#: States waiting for a message to be claimed, under a dispatch lease.
DISPATCHED = frozenset({"queued", "requeued"})
#: States kept in the store's index of leases (everything active but a cancelled frame).
TIMED = LEASED | DISPATCHED
#: Seconds a queued frame's message has to be claimed before it is sent again (a job's default).
DISPATCH_LEASE = 60.0
#: Seconds after which an unclaimed frame is sent again even while its queue has messages waiting
#: (the same as Redis's visibility timeout, after which Redis itself redelivers).
DISPATCH_CAP = 3600.0

JOB_ID = re.compile(r"[A-Za-z0-9_.-]{1,120}")

_NUMBER = (int, float)
#: The fields of a frame record and the JSON values each holds (None: null).
FRAME_FIELDS: dict[str, tuple] = {
    "state": (str,),
    "attempts": (int,),
    "worker": (str, None),
    "token": (str, None),
    "lease_until": (*_NUMBER, None),
    "queued_at": _NUMBER,
    "sent_at": _NUMBER,
    "sends": (int,),
    "started_at": (*_NUMBER, None),
    "finished_at": (*_NUMBER, None),
    "seconds": (*_NUMBER, None),
    "error": (str, None),
    "note": (str, None),
    "requeued": (int,),
    "skipped": (bool,),
}
#: The fields of a job record (as :func:`farmcoat.farm.submit.submit` writes it) and their values.
JOB_FIELDS: dict[str, tuple] = {
    "id": (str,),
    "name": (str,),
    "job_file": (str,),
    "out_dir": (str,),
    "frames": (list,),
    "priority": (int,),
    "chunk": (int,),
    "queue": (str,),
    "max_attempts": (int,),
    "backoff": _NUMBER,
    "write_coats": (bool,),
    "overrides": (dict, None),
    "cancelled": (bool,),
    "dispatch_lease": _NUMBER,
    "submitted": _NUMBER,
}
#: Fields that records written by earlier versions may lack (readers use a default).
_OPTIONAL = frozenset({"sent_at", "sends", "cancelled", "dispatch_lease", "submitted"})

Change = Callable[[int, "dict | None"], "dict | None"]


# -- transitions (pure: a record in, a new record or None for "no change" out) -------------------------
def queued(now: float, dispatch: float = DISPATCH_LEASE) -> dict:
    """A fresh frame record, waiting for a worker; its message is sent right after this is recorded."""
    return {
        "state": "queued",
        "attempts": 0,
        "worker": None,
        "token": None,
        "lease_until": now + dispatch,
        "queued_at": now,
        "sent_at": now,
        "sends": 1,
        "started_at": None,
        "finished_at": None,
        "seconds": None,
        "error": None,
        "note": None,
        "requeued": 0,
        "skipped": False,
    }


def _dispatched(rec: dict, now: float, dispatch: float) -> dict:
    """``rec`` recorded as sent (again) at ``now``, with a new dispatch lease."""
    return {**rec, "lease_until": now + dispatch, "sent_at": now, "sends": rec.get("sends", 0) + 1}


def claimable(rec: dict | None, now: float) -> bool:
    """A frame a worker may take now: waiting, or held under a lease that has run out."""
    if rec is None:
        return False
    return rec["state"] in DISPATCHED or (rec["state"] in LEASED and rec["lease_until"] < now)


def claim(rec: dict | None, now: float, worker: str, token: str, lease: float) -> dict | None:
    if not claimable(rec, now):
        return None
    return {
        **rec,
        "state": "running",
        "attempts": rec["attempts"] + 1,
        "worker": worker,
        "token": token,
        "lease_until": now + lease,
        "started_at": now,
        "finished_at": None,
        "seconds": None,
    }


def give_back(rec: dict | None, now: float, token: str, dispatch: float = DISPATCH_LEASE) -> dict | None:
    """A claimed frame its worker gives back unstarted (it is shutting down): waiting again under a
    new dispatch lease, as its message goes back to the queue, the attempt not counted."""
    if rec is None or rec["state"] != "running" or rec["token"] != token:
        return None
    waiting = {**rec, "state": "queued", "attempts": rec["attempts"] - 1, "worker": None, "token": None}
    return _dispatched({**waiting, "started_at": None, "queued_at": now}, now, dispatch)


def renew(rec: dict | None, now: float, token: str, lease: float) -> dict | None:
    if rec is None or rec["state"] != "running" or rec["token"] != token:
        return None
    return {**rec, "lease_until": now + lease}


def finish(
    rec: dict | None, now: float, token: str, status: str, seconds: float, error: str | None, skipped: bool = False
) -> dict | None:
    """done or failed, by the worker that holds the frame (a stale worker's result is dropped)."""
    if rec is None or rec["token"] != token or rec["state"] not in ("running", "cancelled"):
        return None
    return {
        **rec,
        "state": status,
        "token": None,
        "lease_until": None,
        "finished_at": now,
        "seconds": seconds,
        "error": error,
        "skipped": skipped,
    }


def fail(rec: dict | None, now: float, token: str, error: str, max_attempts: int, backoff: float) -> dict | None:
    """A failed attempt: retry after ``backoff * 2**(attempts-1)`` seconds, or fail for good."""
    if rec is None or rec["token"] != token or rec["state"] != "running":
        return None
    if rec["attempts"] >= max_attempts:
        return finish(rec, now, token, "failed", now - rec["started_at"], f"{error} (after {rec['attempts']} attempts)")
    delay = min(backoff * 2 ** (rec["attempts"] - 1), 3600.0)
    return {
        **rec,
        "state": "retrying",
        "token": None,
        "lease_until": now + delay,
        "error": error,
        "finished_at": now,
        "seconds": now - rec["started_at"],
    }


def expire(rec: dict | None, now: float, max_attempts: int, dispatch: float = DISPATCH_LEASE) -> dict | None:
    """The reaper's move for a frame whose lease ran out: back into the queue, its message to be
    sent at once (or failed when a worker was lost on every attempt, as with a frame that runs its
    machine out of memory)."""
    if rec is None or rec["state"] not in LEASED or rec["lease_until"] >= now:
        return None
    if rec["state"] == "retrying":
        return _dispatched({**rec, "state": "queued", "queued_at": now}, now, dispatch)
    note = f"lease of {rec['worker']} expired"
    if rec["attempts"] >= max_attempts:
        return {
            **rec,
            "state": "failed",
            "token": None,
            "lease_until": None,
            "finished_at": now,
            "error": f"worker lost: {note} (after {rec['attempts']} attempts)",
            "note": note,
        }
    return _dispatched(
        {**rec, "state": "requeued", "token": None, "queued_at": now, "note": note, "requeued": rec["requeued"] + 1},
        now,
        dispatch,
    )


def redispatch(rec: dict | None, now: float, dispatch: float = DISPATCH_LEASE, busy: bool = False) -> dict | None:
    """The reaper's move for a queued or requeued frame whose dispatch lease ran out unclaimed: sent
    again (the new record has ``sent_at == now``). ``busy``: its queue has messages waiting, so its
    own may just not have been reached yet: look again after another dispatch lease, unless it was
    sent more than :data:`DISPATCH_CAP` seconds ago."""
    if rec is None or rec["state"] not in DISPATCHED or rec["lease_until"] is None or rec["lease_until"] >= now:
        return None
    sent = rec.get("sent_at") or rec["queued_at"]
    if busy and now - sent < DISPATCH_CAP:
        return {**rec, "lease_until": now + dispatch}
    return _dispatched(rec, now, dispatch)


def cancel(rec: dict | None) -> dict | None:
    if rec is None or rec["state"] not in ACTIVE:
        return None
    # A running frame keeps its token: its worker's result is still recorded when it finishes.
    return {**rec, "state": "cancelled", "lease_until": None}


# -- records as read from a store ------------------------------------------------------------------
_KIND_NAMES = {str: "text", int: "a whole number", float: "a number", bool: "true or false", list: "a list"}
_KIND_NAMES.update({dict: "an object", None: "null"})
_FRAME_NUMBER = re.compile(r"-?[0-9]{1,12}")


def _fits(value, kinds: tuple) -> bool:
    if value is None:
        return None in kinds
    if isinstance(value, bool):  # JSON true is no number
        return bool in kinds
    return any(k not in (None, bool) and isinstance(value, k) for k in kinds)


def _problem(rec, fields: dict[str, tuple]) -> str | None:
    """What is wrong with a decoded record (None: nothing): not an object, or a field missing or of
    the wrong type."""
    if not isinstance(rec, dict):
        return f"{json.dumps(rec)[:60]} is not a JSON object"
    for name, kinds in fields.items():
        if name not in rec:
            if name not in _OPTIONAL:
                return f"no field {name!r}"
        elif not _fits(rec[name], kinds):
            names = [_KIND_NAMES[k] for k in kinds if not (k is int and float in kinds)]
            return f"{name}: {json.dumps(rec[name])[:60]} is not {' or '.join(names)}"
    return None


def _damaged(what: str, problem: str) -> FarmcoatError:
    return FarmcoatError(
        f"{what}: damaged farm state record ({problem}); delete it (and submit the job again) "
        "or move the farm state away"
    )


def _decoded(raw, fields: dict[str, tuple], what: str) -> dict:
    """The record in ``raw`` (JSON text or bytes) checked against ``fields``; else the one-line
    :class:`FarmcoatError` of :func:`_damaged`, starting with ``what`` (store, job and frame)."""
    try:
        rec = json.loads(raw)
    except (ValueError, RecursionError) as exc:  # not JSON, not UTF-8, nested past Python's stack
        raise _damaged(what, f"not JSON: {str(exc)[:80]}") from None
    problem = _problem(rec, fields)
    if problem is not None:
        raise _damaged(what, problem)
    return rec


def read_frame(where: str, job_id: str, frame, raw) -> tuple[int, dict]:
    """The frame number and record of a frame of job ``job_id`` read from store ``where`` (its
    path or URL), checked (:data:`FRAME_FIELDS`): a bad one is a :class:`FarmcoatError` naming them."""
    text = frame.decode(errors="replace") if isinstance(frame, bytes) else str(frame)
    if not _FRAME_NUMBER.fullmatch(text):
        raise _damaged(f"{where}: job {job_id}", f"frame {text[:40]!r} is not a frame number")
    what = f"{where}: job {job_id} frame {text}"
    rec = _decoded(raw, FRAME_FIELDS, what)
    if rec["state"] not in STATES:
        raise _damaged(what, f"state: {rec['state'][:40]!r} is not one of {', '.join(STATES)}")
    return int(text), rec


def read_job(where: str, job_id: str, raw) -> dict:
    """The record of job ``job_id`` read from store ``where``, checked (:data:`JOB_FIELDS`)."""
    what = f"{where}: job {job_id}"
    job = _decoded(raw, JOB_FIELDS, what)
    bad = next((f for f in job["frames"] if isinstance(f, bool) or not isinstance(f, int)), None)
    if bad is not None:
        raise _damaged(what, f"frames: {json.dumps(bad)[:40]} is not a frame number")
    if job["id"] != job_id:
        raise _damaged(what, f"its id is {job['id'][:60]!r}")
    return job


# -- stores ----------------------------------------------------------------------------------------
class Store(ABC):
    """Jobs and their frame records, changed atomically."""

    @abstractmethod
    def put_job(self, job: dict) -> None:
        """Create or replace a job record (a JSON-able dict with an ``id``)."""

    @abstractmethod
    def get_job(self, job_id: str) -> dict | None:
        """The job record, or None."""

    @abstractmethod
    def jobs(self) -> list[dict]:
        """Every job record, oldest first."""

    @abstractmethod
    def frames(self, job_id: str) -> dict[int, dict]:
        """The frame records of a job, by frame."""

    @abstractmethod
    def update(self, job_id: str, frames, change: Change) -> dict[int, dict]:
        """Apply ``change(frame, record or None) -> new record or None`` to each frame as one atomic
        step; return the new records of the frames that changed."""

    @abstractmethod
    def due(self, now: float) -> list[tuple[str, int]]:
        """(job id, frame) of every frame whose lease (worker, back-off or dispatch) has run out by ``now``."""

    def now(self) -> float:
        """The farm's clock (seconds since the epoch), the one every lease time is read from."""
        return time.time()

    def clock_offset(self) -> float:
        """How far the farm's clock is ahead of this machine's (seconds; 0 for a one-machine farm)."""
        return 0.0

    def job(self, job_id) -> dict:
        """The job record; :class:`FarmcoatError` for an id the farm does not know."""
        if not isinstance(job_id, str) or not JOB_ID.fullmatch(job_id):
            raise FarmcoatError(f"job id {str(job_id)[:60]!r}: not a job id (letters, digits, '_', '.', '-')")
        job = self.get_job(job_id)
        if job is None:
            known = [j["id"] for j in self.jobs()][-5:]
            hint = f" (known: {', '.join(known)})" if known else " (no jobs submitted to this farm)"
            raise FarmcoatError(f"job id {job_id!r}: unknown job{hint}")
        return job

    def close(self) -> None:  # noqa: B027 (a store with nothing to release need not override it)
        """Release connections."""


def _sqlite_problem(path: str, exc: sqlite3.Error) -> Exception:
    """The one-line error for an SQLite failure of the state file: damaged or unwritable is the
    farm directory's fault (exit 2, retrying will not help); anything else (locked past the
    timeout, an I/O error, a full disk) is the environment's."""
    text = str(exc) or type(exc).__name__
    low = text.lower()
    if any(k in low for k in ("not a database", "malformed", "encrypted", "file is not")):
        return FarmcoatError(f"{path}: not a farm state database ({text}); move it away to start an empty farm")
    if any(k in low for k in ("readonly", "read-only", "unable to open", "permission")):
        return FarmcoatError(
            f"{path}: farm state not writable ({text}): the farm directory must be writable "
            f"by every command and worker (--farm-dir or $FARMCOAT_FARM_DIR)"
        )
    return EnvironmentFailure(f"{path}: farm state: {text}")


class SqliteStore(Store):
    """The embedded farm's state: one SQLite file (WAL mode), a connection per thread.

    The embedded farm is one machine, so its clock is this machine's. Any SQLite error is one line:
    :class:`FarmcoatError` for a damaged or unwritable file, :class:`EnvironmentFailure` otherwise.
    """

    def __init__(self, path):
        self.path = str(path)
        self._local = threading.local()
        with self._guard():
            self._db().executescript("""
                CREATE TABLE IF NOT EXISTS jobs (id TEXT PRIMARY KEY, seq INTEGER, data TEXT NOT NULL);
                CREATE TABLE IF NOT EXISTS frames (job TEXT NOT NULL, frame INTEGER NOT NULL, data TEXT NOT NULL,
                                                   lease_until REAL, PRIMARY KEY (job, frame));
                CREATE INDEX IF NOT EXISTS frames_lease ON frames (lease_until) WHERE lease_until IS NOT NULL;
            """)

    @contextlib.contextmanager
    def _guard(self):
        try:
            yield
        except sqlite3.Error as exc:
            raise _sqlite_problem(self.path, exc) from None

    def _db(self) -> sqlite3.Connection:
        db = getattr(self._local, "db", None)
        if db is None:
            db = sqlite3.connect(self.path, timeout=60, isolation_level=None)
            try:
                db.execute("PRAGMA journal_mode=WAL")
                db.execute("PRAGMA synchronous=NORMAL")
            except BaseException:
                db.close()
                raise
            self._local.db = db
        return db

    def put_job(self, job):
        with self._guard():
            self._db().execute(
                "INSERT INTO jobs (id, seq, data) VALUES "
                "(?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM jobs), ?) "
                "ON CONFLICT (id) DO UPDATE SET data = excluded.data",
                (job["id"], json.dumps(job)),
            )

    def get_job(self, job_id):
        with self._guard():
            row = self._db().execute("SELECT data FROM jobs WHERE id = ?", (job_id,)).fetchone()
            return read_job(self.path, job_id, row[0]) if row else None

    def jobs(self):
        with self._guard():
            rows = self._db().execute("SELECT id, data FROM jobs ORDER BY seq")
            return [read_job(self.path, str(i), d) for i, d in rows]

    def frames(self, job_id):
        with self._guard():
            rows = self._db().execute("SELECT frame, data FROM frames WHERE job = ? ORDER BY frame", (job_id,))
            return dict(read_frame(self.path, job_id, f, d) for f, d in rows)

    def update(self, job_id, frames, change):
        frames = [int(f) for f in frames]
        with self._guard():
            db = self._db()
            db.execute("BEGIN IMMEDIATE")
            try:
                old = {}
                for i in range(0, len(frames), 500):
                    chunk = frames[i : i + 500]
                    marks = ",".join("?" * len(chunk))
                    old.update(
                        db.execute(
                            f"SELECT frame, data FROM frames WHERE job = ? AND frame IN ({marks})", (job_id, *chunk)
                        ).fetchall()
                    )
                new = {}
                for f in frames:
                    rec = change(f, read_frame(self.path, job_id, f, old[f])[1] if f in old else None)
                    if rec is not None:
                        new[f] = rec
                db.executemany(
                    "INSERT OR REPLACE INTO frames (job, frame, data, lease_until) VALUES (?, ?, ?, ?)",
                    [
                        (job_id, f, json.dumps(r), r["lease_until"] if r["state"] in TIMED else None)
                        for f, r in new.items()
                    ],
                )
                db.execute("COMMIT")
            except BaseException:
                if db.in_transaction:
                    db.execute("ROLLBACK")
                raise
            return new

    def due(self, now):
        with self._guard():
            return self._db().execute("SELECT job, frame FROM frames WHERE lease_until < ?", (now,)).fetchall()

    def close(self):
        db = getattr(self._local, "db", None)
        if db is not None:
            db.close()
            self._local.db = None


class RedisStore(Store):
    """The state in Redis: a hash of jobs, a hash of frame records per job, a sorted set of leases.

    Each change is optimistic (WATCH the job's frame hash, compute, MULTI/EXEC, again on conflict).
    While Redis is unreachable (restarting, say) every call waits and tries again for up to
    ``patience`` seconds, so a worker finishing a frame records it once Redis is back; then it
    raises :class:`EnvironmentFailure`.

    The clock is Redis's (``TIME``), carried between readings by this process's monotonic clock and
    read again every :attr:`CLOCK_EVERY` seconds, so every machine's lease times are on one clock
    whatever its own says.
    """

    PREFIX = "farmcoat:"
    CLOCK_EVERY = 30.0

    def __init__(self, url: str, patience: float = 300.0):
        import redis

        self._redis = redis
        self.shown = redact(url)
        self.client = redis.Redis.from_url(url, socket_timeout=30, socket_connect_timeout=5, health_check_interval=10)
        self.patience = patience
        self._clock: tuple[float, float, float] | None = None  # (Redis time, monotonic, wall clock) at a reading

    def _retry(self, fn):
        errors = (self._redis.ConnectionError, self._redis.TimeoutError, self._redis.exceptions.BusyLoadingError)
        deadline, delay, warned = time.monotonic() + self.patience, 0.2, False
        while True:
            try:
                return fn()
            except self._redis.AuthenticationError as exc:
                raise FarmcoatError(f"{self.shown}: Redis refused the password ({type(exc).__name__})") from None
            except errors as exc:
                if time.monotonic() + delay > deadline:
                    raise EnvironmentFailure(f"{self.shown}: Redis unreachable ({type(exc).__name__})") from None
                if not warned and self.patience > 60:  # a worker says so; a command's one line is at the end
                    log.warning("farm state at %s unreachable (%s); trying again", self.shown, type(exc).__name__)
                    warned = True
                time.sleep(delay)
                delay = min(delay * 2, 2.0)
            except self._redis.ResponseError as exc:
                text = str(exc).split("\n")[0][:200]
                if "NOAUTH" in text or "WRONGPASS" in text:
                    raise FarmcoatError(f"{self.shown}: Redis refused the password ({text.split()[0]})") from None
                raise EnvironmentFailure(f"{self.shown}: Redis error: {text}") from None

    def _read_clock(self) -> tuple[float, float, float]:
        def read():
            t0 = time.monotonic()
            sec, usec = self.client.time()
            return sec + usec / 1e6, (t0 + time.monotonic()) / 2, time.time()

        self._clock = self._retry(read)
        return self._clock

    def now(self):
        clock = self._clock
        if clock is None or time.monotonic() - clock[1] > self.CLOCK_EVERY:
            clock = self._read_clock()
        return clock[0] + (time.monotonic() - clock[1])

    def clock_offset(self):
        server, _, wall = self._read_clock()
        return server - wall

    def _frames_key(self, job_id):
        return f"{self.PREFIX}frames:{job_id}"

    def put_job(self, job):
        def put():
            with self.client.pipeline() as p:
                p.hsetnx(f"{self.PREFIX}job-seq", job["id"], self.now())
                p.hset(f"{self.PREFIX}jobs", job["id"], json.dumps(job))
                p.execute()

        self._retry(put)

    def get_job(self, job_id):
        raw = self._retry(lambda: self.client.hget(f"{self.PREFIX}jobs", job_id))
        return read_job(self.shown, job_id, raw) if raw else None

    def jobs(self):
        def read():
            with self.client.pipeline() as p:
                p.hgetall(f"{self.PREFIX}jobs")
                p.hgetall(f"{self.PREFIX}job-seq")
                return p.execute()

        jobs, seq = self._retry(read)
        order = sorted(jobs, key=lambda k: float(seq.get(k, 0)))
        return [read_job(self.shown, k.decode(errors="replace"), jobs[k]) for k in order]

    def frames(self, job_id):
        raw = self._retry(lambda: self.client.hgetall(self._frames_key(job_id)))
        return dict(sorted(read_frame(self.shown, job_id, f, d) for f, d in raw.items()))

    def update(self, job_id, frames, change):
        key, leases = self._frames_key(job_id), f"{self.PREFIX}leases"
        frames = [int(f) for f in frames]

        def attempt():
            with self.client.pipeline() as p:
                while True:
                    try:
                        p.watch(key)
                        raw = p.hmget(key, [str(f) for f in frames]) if frames else []
                        new = {}
                        for f, r in zip(frames, raw):
                            rec = change(f, read_frame(self.shown, job_id, f, r)[1] if r else None)
                            if rec is not None:
                                new[f] = rec
                        if not new:
                            p.unwatch()
                            return new
                        p.multi()
                        p.hset(key, mapping={str(f): json.dumps(r) for f, r in new.items()})
                        held = {f"{job_id}\t{f}": r["lease_until"] for f, r in new.items() if r["state"] in TIMED}
                        gone = [f"{job_id}\t{f}" for f, r in new.items() if r["state"] not in TIMED]
                        if held:
                            p.zadd(leases, held)
                        if gone:
                            p.zrem(leases, *gone)
                        p.execute()
                        return new
                    except self._redis.WatchError:
                        continue

        return self._retry(attempt)

    def due(self, now):
        members = self._retry(lambda: self.client.zrangebyscore(f"{self.PREFIX}leases", "-inf", f"({now}"))
        out = []
        for m in members:
            job_id, _, frame = m.decode().rpartition("\t")
            out.append((job_id, int(frame)))
        return out

    def close(self):
        self.client.close()


def open_store(config: FarmConfig, patience: float = 300.0) -> Store:
    """The state store of a farm: SQLite in the farm directory, or the broker's Redis database."""
    if config.kind == "sqlite":
        return SqliteStore(config.state_url)
    return RedisStore(config.state_url, patience=patience)
