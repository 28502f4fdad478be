"""Submitting jobs to a farm and looking after them: submit, status, cancel, retry, logs.

A job's id is its name and a hash of its job file and output directory (``demo-1a2b3c4d``), so
submitting the same job again names the same farm job: frames queued, running or done with the
same inputs are not enqueued again, only what is missing is.

Frames are recorded first, with a dispatch lease, and then sent (see :mod:`.state`): a submit
killed or interrupted part-way leaves frames that the reaper (in every worker, ``status`` and the
next ``submit``) sends again, never frames that wait for a message that does not exist.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import EnvironmentFailure, FarmcoatError
from . import state
from .app import PRIORITIES, Farm, queue_names
from .brokers import farm_config
from .faults import fault
from .reaper import reap
from .roots import check_inside, job_paths

#: How long a command waits for an unreachable Redis before giving up (workers wait longer).
COMMAND_PATIENCE = 10.0


def open_farm(broker=None, farm_dir=None, patience: float = COMMAND_PATIENCE, roots=None) -> Farm:
    """The farm named by ``--broker`` / ``--farm-dir`` (or their environment variables), with
    ``roots`` (``--allow-root``; default ``$FARMCOAT_ALLOW_ROOTS`` or the farm's default)."""
    return Farm(farm_config(broker, farm_dir), patience=patience, roots=roots)


def job_id_for(name: str, job_file: Path, out_dir: Path, overrides: dict) -> str:
    """NAME-HASH8 of the job file, output directory and --set overrides: the same submission, the same id."""
    key = json.dumps([str(job_file), str(out_dir), overrides], sort_keys=True)
    return f"{name}-{hashlib.sha256(key.encode()).hexdigest()[:8]}"


@dataclass
class Submitted:
    """What ``submit`` did: the job id, and which frames it enqueued or found up to date or active."""

    job_id: str
    enqueued: list
    up_to_date: list
    active: list
    tasks: int

    def describe(self) -> str:
        from ..frameranges import format_frames

        def show(frames):
            return f" ({format_frames(frames)})" if frames else ""

        return (
            f"{self.job_id}: {len(self.enqueued)} frames enqueued{show(self.enqueued)} in {self.tasks} tasks, "
            f"{len(self.up_to_date)} up to date{show(self.up_to_date)}, "
            f"{len(self.active)} already queued or running{show(self.active)}"
        )


def submit(
    job_path,
    frames=None,
    priority: int = 0,
    chunk: int = 1,
    out_dir=None,
    queue: str | None = None,
    max_attempts: int = 3,
    backoff: float = 10.0,
    write_coats: bool = False,
    overrides: dict | None = None,
    farm: Farm | None = None,
    broker=None,
    farm_dir=None,
    allow_roots=None,
    dispatch_lease: float = state.DISPATCH_LEASE,
) -> Submitted:
    """Enqueue the frames of a job (all of them, or ``frames``: a list or range text) as tasks of
    ``chunk`` frames.

    ``priority`` 0-9, 9 first (honoured by the Redis broker; the embedded one serves in order).
    A frame is retried up to ``max_attempts`` attempts, waiting ``backoff * 2**(attempt-1)`` seconds.
    ``overrides``: ``--set`` values (see :func:`farmcoat.job.load_job`), applied by every worker.
    The job file, its inputs and the output directory must lie under the farm's roots
    (``allow_roots`` or the farm's: see :mod:`.roots`). ``dispatch_lease``: seconds a frame's
    message has to be claimed before the reaper sends it again.
    """
    from ..frameranges import parse_frames
    from ..rundir import RunDir
    from ..runner import is_up_to_date, plan_shot, prepare_shot, record_shot

    if isinstance(priority, bool) or not isinstance(priority, int) or priority not in PRIORITIES:
        raise FarmcoatError(f"--priority: must be an integer from 0 to 9, 9 first (got {priority!r})")
    if chunk < 1:
        raise FarmcoatError(f"--chunk: must be >= 1 frame (got {chunk})")
    if max_attempts < 1:
        raise FarmcoatError(f"--max-attempts: must be >= 1 (got {max_attempts})")
    if backoff < 0:
        raise FarmcoatError(f"--backoff: must be >= 0 seconds (got {backoff})")
    if not dispatch_lease > 0:
        raise FarmcoatError(f"dispatch lease: must be > 0 seconds (got {dispatch_lease})")
    queue = queue_names(queue)
    if len(queue) != 1:
        raise FarmcoatError(f"--queue: one queue per job (got {','.join(queue)})")
    queue = queue[0]
    overrides = dict(overrides or {})
    try:
        json.dumps(overrides, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise FarmcoatError(f"--set: values must be plain numbers, text, lists or mappings ({exc})") from None
    shot = prepare_shot(job_path, overrides, parse_frames(frames) if isinstance(frames, str) else frames)
    job = shot.job
    out = Path(os.path.abspath(out_dir or job.output))
    rundir = RunDir(out)
    for frame in shot.frames:
        rundir.checked_frame_paths(job.name, frame, job.path)
    manifest = rundir.records(strict=False)  # a record that is not one: the frame is not done
    up_to_date = {f for f in shot.frames if is_up_to_date(shot, f, rundir, manifest.get(str(f)))}

    farm = farm or open_farm(broker, farm_dir, roots=allow_roots)
    check_inside(farm.roots, job_paths(job.path, out, job.input_files()), str(job.path))
    if len(shot.frames) > len(up_to_date):
        # Planned here, once, before any frame is queued: every worker loads the plan from the run
        # directory (never plans on its own CPU), and the manifest records its digest.
        plan_shot(shot, rundir)
        record_shot(shot, rundir)
    reap(farm)  # frames of any job left unsent (a submit or status killed mid-way) go out now
    jid = job_id_for(job.name, job.path, out, overrides)
    previous = farm.store.get_job(jid)
    record = {
        "id": jid,
        "name": job.name,
        "job_file": str(job.path),
        "out_dir": str(out),
        "frames": sorted(set(shot.frames) | set(previous["frames"] if previous else [])),
        "priority": priority,
        "chunk": chunk,
        "queue": queue,
        "max_attempts": max_attempts,
        "backoff": float(backoff),
        "write_coats": bool(write_coats),
        "overrides": overrides,
        "cancelled": False,
        "dispatch_lease": float(dispatch_lease),
        "submitted": previous["submitted"] if previous else farm.store.now(),
    }
    farm.store.put_job(record)
    now = farm.store.now()

    def change(f, r):
        if r is not None and r["state"] in state.ACTIVE:
            return None
        if f in up_to_date:
            if r is not None and r["state"] == "done":
                return None
            return {
                **state.queued(now),
                "state": "done",
                "lease_until": None,
                "skipped": True,
                "finished_at": now,
                "seconds": 0.0,
            }
        return state.queued(now, dispatch_lease)

    changed = farm.store.update(jid, shot.frames, change)
    todo = sorted(f for f, r in changed.items() if r["state"] == "queued")
    tasks = _enqueue(farm, record, {f: changed[f] for f in todo})
    active = sorted(f for f in shot.frames if f not in changed and f not in up_to_date)
    return Submitted(jid, todo, sorted(up_to_date), active, tasks)


def _enqueue(farm: Farm, job: dict, queued: dict) -> int:
    """Send the tasks for frames just recorded as queued (``{frame: record}``), in the job's chunks;
    returns the number of tasks. Should the broker refuse, the frames are marked failed and the
    error says how to try again. Killed or interrupted part-way, the frames not sent stay queued
    under their dispatch lease, and the reaper sends them."""
    frames = sorted(queued)
    chunks = [frames[i : i + job["chunk"]] for i in range(0, len(frames), job["chunk"])]
    if not chunks:
        return 0
    fault("after-record")
    try:
        farm.send(job, chunks)
    except Exception as exc:  # noqa: BLE001 (whatever the broker raised)
        failed = {"state": "failed", "error": "not enqueued: broker unreachable", "lease_until": None}
        farm.store.update(job["id"], frames, lambda f, r: {**r, **failed} if r == queued[f] else None)
        raise EnvironmentFailure(
            f"{farm.config.shown}: could not enqueue job {job['id']} "
            f"({farm.config.scrub(f'{type(exc).__name__}: {exc}')}); "
            f"run `farmcoat retry {job['id']} --failed` once it is back"
        ) from None
    return len(chunks)


# -- status -----------------------------------------------------------------------------------------
@dataclass
class JobStatus:
    """A job's record and its frames' records."""

    job: dict
    frames: dict
    clock_offset: float = 0.0  # the farm's clock less this machine's

    def counts(self) -> dict:
        out = {s: 0 for s in state.STATES}
        for rec in self.frames.values():
            out[rec["state"]] += 1
        return out

    @property
    def finished(self) -> bool:
        return all(r["state"] not in state.ACTIVE for r in self.frames.values())

    def summary(self) -> str:
        c, total = self.counts(), len(self.frames)
        done = c["done"]
        bar = "#" * round(20 * done / total) if total else ""
        parts = [f"{c[s]} {s}" for s in state.STATES if c[s] or s in ("done", "queued", "running", "failed")]
        requeued = sum(r["requeued"] for r in self.frames.values())
        extra = f", {requeued} requeued after a lost worker" if requeued else ""
        extra += ", cancelled" if self.job.get("cancelled") else ""
        return (
            f"{self.job['id']}: {total} frames: {', '.join(parts)}{extra} [{bar:<20}] {100 * done / max(total, 1):.0f}%"
        )

    def table(self, now: float | None = None) -> list[str]:
        now = time.time() + self.clock_offset if now is None else now
        lines = [
            f"  job file {self.job['job_file']}",
            f"  output   {self.job['out_dir']}",
            (
                f"  queue {self.job['queue']}, priority {self.job['priority']}, chunk {self.job['chunk']}, "
                f"max attempts {self.job['max_attempts']}"
            ),
            f"  {'frame':>6}  {'state':<9}  {'attempts':>8}  {'worker':<28}  {'time':>9}  note",
        ]
        for frame, r in sorted(self.frames.items()):
            lines.append(
                f"  {frame:>6}  {r['state']:<9}  {r['attempts']:>8}  {r['worker'] or '-':<28}  "
                f"{_time(r, now):>9}  {_note(r, now)}".rstrip()
            )
        return lines


def _time(r: dict, now: float) -> str:
    if r["state"] == "running":
        return f"{now - r['started_at']:.1f} s"
    if r["seconds"] is not None and r["state"] in ("done", "failed", "retrying"):
        return f"{r['seconds']:.2f} s"
    return "-"


def _note(r: dict, now: float) -> str:
    notes = []
    if r["skipped"] and r["state"] == "done":
        notes.append("up to date")
    if r["requeued"]:
        notes.append(f"requeued {r['requeued']}x ({r['note']})")
    if r["state"] == "retrying":
        notes.append(f"retry in {max(r['lease_until'] - now, 0):.0f} s")
    if r["state"] in state.DISPATCHED and r.get("sends", 1) > 1:
        notes.append(f"sent {r['sends']}x")
    if r["error"] and r["state"] != "done":
        notes.append(r["error"])
    return "; ".join(notes)


def status(job_id: str | None = None, farm: Farm | None = None, broker=None, farm_dir=None) -> list[JobStatus]:
    """The status of one job or of every job; puts back expired frames first (see reaper)."""
    farm = farm or open_farm(broker, farm_dir)
    reap(farm)
    jobs = [farm.store.job(job_id)] if job_id is not None else farm.store.jobs()
    offset = farm.store.clock_offset() if jobs else 0.0
    return [JobStatus(job, farm.store.frames(job["id"]), offset) for job in jobs]


def format_status(statuses: list[JobStatus], farm: Farm, detail: bool) -> str:
    """``status`` output: per job a summary line, and with ``detail`` the per-frame table."""
    lines = [f"farm: {farm.config.shown} ({farm.config.farm_dir})"]
    if not statuses:
        lines.append("no jobs")
    for s in statuses:
        lines.append(s.summary())
        if detail:
            lines += s.table()
    return "\n".join(lines)


# -- cancel, retry, logs ---------------------------------------------------------------------------
def cancel(job_id: str, farm: Farm | None = None, broker=None, farm_dir=None) -> list[int]:
    """Stop a job: its queued frames are dropped when their messages arrive; frames being rendered
    finish. Returns the frames cancelled."""
    farm = farm or open_farm(broker, farm_dir)
    job = farm.store.job(job_id)
    farm.store.put_job({**job, "cancelled": True})
    return sorted(farm.store.update(job_id, job["frames"], lambda f, r: state.cancel(r)))


def retry(job_id: str, failed_only: bool = True, farm: Farm | None = None, broker=None, farm_dir=None) -> list[int]:
    """Enqueue again a job's failed frames (and cancelled ones unless ``failed_only``), with their
    attempts reset. Returns the frames enqueued."""
    farm = farm or open_farm(broker, farm_dir)
    job = farm.store.job(job_id)
    wanted = {"failed"} if failed_only else {"failed", "cancelled"}
    if not failed_only:
        job = {**job, "cancelled": False}
        farm.store.put_job(job)
    now = farm.store.now()
    dispatch = float(job.get("dispatch_lease", state.DISPATCH_LEASE))
    changed = farm.store.update(
        job_id,
        job["frames"],
        lambda f, r: (
            {**state.queued(now, dispatch), "error": r["error"]} if r is not None and r["state"] in wanted else None
        ),
    )
    _enqueue(farm, job, changed)
    return sorted(changed)


def logs(job_id: str, frame: int, farm: Farm | None = None, broker=None, farm_dir=None) -> str:
    """The text of OUT/logs/NAME.####.log of one frame of a job."""
    from ..rundir import RunDir

    farm = farm or open_farm(broker, farm_dir)
    job = farm.store.job(job_id)
    if frame not in job["frames"]:
        raise FarmcoatError(f"job {job_id}: no frame {frame} (frames {job['frames'][0]}..{job['frames'][-1]})")
    path = RunDir(job["out_dir"]).frame_paths(job["name"], frame)["log"]
    if not path.is_file():
        rec = farm.store.frames(job_id).get(frame, {})
        raise FarmcoatError(f"{path}: no log yet for frame {frame} (state {rec.get('state', 'unknown')})")
    return path.read_text(errors="replace")
