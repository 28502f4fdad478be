"""The render task: check the message, claim its frames, render each with the pipeline, record.

A message is ``{"job": JOB_ID, "frames": [N, ...]}`` (JSON keyword arguments) and nothing else: the
job file, output directory and settings come from the farm's state, never from the message, so a
message cannot point a worker at other files. A malformed message or an unknown job is rejected
with one clear log line and the worker goes on.

Per frame: claim it (skip when another worker holds it, or it is done or cancelled), check that its
job file, inputs and output lie under this worker's roots (:mod:`.roots`), then hand it to the
frame runner (:func:`farmcoat.runner.execute_frame`: skip when up to date, else compute with
atomic writes and merge the record into the manifest) and record the result in the farm state.
While frames are held, a heartbeat thread renews their leases and a reaper thread puts back other
workers' expired frames and sends again messages that were never claimed. Once the worker is
shutting down (SIGTERM), the frame being rendered finishes and nothing else starts: a message
received then, and the unstarted rest of a chunk, go back to the queue for another worker.

The retry policy: bad input (:class:`~farmcoat.errors.FarmcoatError`, or a frame the runner
recorded as failed on its input) fails the frame at once, since the same input fails again; an
environment failure (:class:`~farmcoat.errors.EnvironmentFailure`: the renderer timed out or
crashed, the store or a disk failed) or any other exception is retried after
``backoff * 2**(attempt-1)`` seconds, up to the job's ``max_attempts``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
import traceback
import uuid

from celery import signals
from celery.exceptions import InvalidTaskError, Reject
from celery.worker.request import Request as CeleryRequest

from ..errors import EnvironmentFailure, FarmcoatError
from ..fileio import atomic_write_text
from ..rundir import RunDir
from . import state
from .faults import fault
from .reaper import reap
from .roots import check_inside, job_paths

log = logging.getLogger(__name__)

#: Frames in one message at most (a chunk).
MAX_FRAMES_PER_MESSAGE = 10_000

RUNTIME = None  # the Runtime of this worker process, set by farmcoat.farm.worker


def parse_message(args, kwargs) -> tuple[str, list[int]]:
    """The job id and frames of a render message; :class:`FarmcoatError` saying what is wrong."""
    if args:
        raise FarmcoatError("message: positional arguments are not accepted (expected job=ID, frames=[N, ...])")
    if not isinstance(kwargs, dict):
        raise FarmcoatError(f"message: expected keyword arguments job and frames (got {type(kwargs).__name__})")
    unknown = sorted(set(kwargs) - {"job", "frames"})
    if unknown:
        raise FarmcoatError(f"message: unknown field {unknown[0]!r} (expected job and frames)")
    for name in ("job", "frames"):
        if name not in kwargs:
            raise FarmcoatError(f"message: {name}: missing")
    job, frames = kwargs["job"], kwargs["frames"]
    if not isinstance(job, str) or not state.JOB_ID.fullmatch(job):
        raise FarmcoatError(f"message: job: not a job id (got {str(job)[:60]!r})")
    if not isinstance(frames, list) or not frames:
        raise FarmcoatError(f"message: frames: must be a non-empty list of frame numbers (got {str(frames)[:60]!r})")
    if len(frames) > MAX_FRAMES_PER_MESSAGE:
        raise FarmcoatError(f"message: frames: more than {MAX_FRAMES_PER_MESSAGE} frames in one message")
    bad = next((f for f in frames if isinstance(f, bool) or not isinstance(f, int)), None)
    if bad is not None:
        raise FarmcoatError(f"message: frames: {repr(bad)[:60]} is not a frame number")
    return job, frames


class Request(CeleryRequest):
    """Celery's task request, made to refuse a message whose body is not ``[args, kwargs, embed]``.

    Celery unpacks the body while building the request, outside any task, where a ValueError
    (``{"hello": 1}`` as a body, say) stops the whole worker. As an InvalidTaskError it is logged
    and the message rejected, and the worker goes on.
    """

    def __init__(self, message, *args, **kwargs):
        try:
            super().__init__(message, *args, **kwargs)
        except (ValueError, TypeError, AttributeError) as exc:
            raise InvalidTaskError(f"malformed message (the body must be [args, kwargs, options]): {exc}") from None
        if not isinstance(self._args, (list, tuple)) or not isinstance(self._kwargs, dict):
            raise InvalidTaskError("malformed message (args must be a list and kwargs a mapping)")


# -- the worker's runtime ------------------------------------------------------------------------------
class Runtime:
    """What a worker process keeps beside Celery: its name, lease length, the frames it holds, the
    heartbeat and reaper threads, and whether the worker is shutting down (:attr:`stopping`)."""

    def __init__(self, farm, name: str, lease: float = 60.0, reap_every: float | None = None):
        self.farm, self.name, self.lease = farm, name, float(lease)
        self.roots = farm.roots
        self.reap_every = reap_every or max(0.5, min(self.lease / 3, 10.0))
        self._held: dict[tuple[str, int], str] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        #: Set by SIGTERM/SIGINT (Celery's warm or cold shutdown): the frame being rendered finishes,
        #: no other is started (see :func:`run_task`).
        self.stopping = threading.Event()

    def start(self) -> None:
        signals.worker_shutting_down.connect(self._shutting_down, weak=False)
        for target in (self._heartbeat, self._reaper):
            threading.Thread(target=target, name=f"farmcoat-{target.__name__[1:]}", daemon=True).start()

    def stop(self) -> None:
        signals.worker_shutting_down.disconnect(self._shutting_down)
        self._stop.set()

    def _shutting_down(self, **_) -> None:
        self.stopping.set()

    def hold(self, job_id: str, frames, token: str) -> None:
        with self._lock:
            self._held.update({(job_id, f): token for f in frames})

    def release(self, job_id: str, frames) -> None:
        with self._lock:
            for f in frames:
                self._held.pop((job_id, f), None)

    def _heartbeat(self) -> None:
        while not self._stop.wait(self.lease / 3):
            with self._lock:
                held = dict(self._held)
            for (job_id, frame), token in held.items():
                try:
                    now = self.farm.store.now()
                    renewed = self.farm.store.update(
                        job_id, [frame], lambda f, r, token=token, now=now: state.renew(r, now, token, self.lease)
                    )
                    with self._lock:
                        lost = not renewed and self._held.get((job_id, frame)) == token  # not just finished
                    if lost:
                        log.warning("job %s frame %d: no longer held here (requeued or cancelled)", job_id, frame)
                        self.release(job_id, [frame])
                except Exception as exc:  # noqa: BLE001 (the store is unreachable: keep trying, the frame goes on)
                    log.warning("job %s frame %d: lease not renewed (%s)", job_id, frame, exc)

    def _reaper(self) -> None:
        while not self._stop.wait(self.reap_every):
            try:
                reap(self.farm)
            except Exception as exc:  # noqa: BLE001 (a thread that must outlive any one failure)
                log.warning("reaper: %s", exc)


# -- the task --------------------------------------------------------------------------------------------
def run_task(request, args, kwargs) -> dict:
    """The body of the ``farmcoat.render`` task (see the module docstring)."""
    runtime = RUNTIME
    if runtime is None:
        raise Reject("farmcoat.render runs only in a worker started by `farmcoat worker`", requeue=False)
    store = runtime.farm.store
    fault("after-receive")
    if runtime.stopping.is_set():
        # Celery's blocking loop (the SQLite broker's) takes one more message after a warm shutdown
        # began: it goes back to the queue untouched, for another worker.
        log.info("farmcoat.render[%s]: this worker is shutting down: message given back", request.id)
        raise Reject("worker shutting down", requeue=True)
    try:
        job_id, frames = parse_message(args, kwargs)
        job = store.job(job_id)
        unknown = sorted(set(frames) - set(job["frames"]))
        if unknown:
            raise FarmcoatError(f"message: frames: job {job_id} has no frame {unknown[0]}")
    except FarmcoatError as exc:
        log.error("farmcoat.render[%s] rejected: %s", request.id, exc)
        raise Reject(str(exc), requeue=False) from None
    token = uuid.uuid4().hex
    fault("before-claim")
    now = store.now()
    claimed = store.update(job_id, frames, lambda f, r: state.claim(r, now, runtime.name, token, runtime.lease))
    if len(claimed) < len(frames):
        log.info(
            "job %s: frames %s already taken, done or cancelled: skipped", job_id, sorted(set(frames) - set(claimed))
        )
    runtime.hold(job_id, claimed, token)
    results = {}
    todo = sorted(claimed)
    try:
        for i, frame in enumerate(todo):
            if i and runtime.stopping.is_set():  # shutting down: the rest of the chunk is another worker's
                _give_back(runtime, job, todo[i:], token)
                raise Reject("worker shutting down", requeue=True)
            if i and store.job(job_id).get("cancelled"):  # cancelled while this chunk ran
                store.update(job_id, [frame], lambda f, r: state.finish(r, store.now(), token, "cancelled", 0.0, None))
                continue
            results[frame] = _run_frame(runtime, job, frame, token)
    finally:
        runtime.release(job_id, claimed)
    return {"job": job_id, "frames": {str(f): s for f, s in results.items()}}


def _give_back(runtime, job: dict, frames: list[int], token: str) -> None:
    """Put claimed, unstarted ``frames`` back in the queue (their message is requeued by the caller)."""
    store, dispatch = runtime.farm.store, float(job.get("dispatch_lease", state.DISPATCH_LEASE))
    now = store.now()
    back = store.update(job["id"], frames, lambda f, r: state.give_back(r, now, token, dispatch))
    log.info("job %s: this worker is shutting down: frames %s given back", job["id"], sorted(back))


def _run_frame(runtime, job: dict, frame: int, token: str) -> str:
    """Render (or skip) one claimed frame and record the outcome; returns the frame's new state."""
    from .. import runner

    store, job_id = runtime.farm.store, job["id"]
    started = time.monotonic()
    paths, skipped, retry = None, False, False
    try:
        where = f"job {job_id}"
        check_inside(runtime.roots, job_paths(job["job_file"], job["out_dir"]), where)
        paths = RunDir(job["out_dir"]).checked_frame_paths(job["name"], frame, job["job_file"])
        shot = runner.shot_for(job["job_file"], job["overrides"])  # cached: execute_frame reuses it
        check_inside(runtime.roots, [("input", p) for p in shot.job.input_files()], where)
        outcome = runner.execute_frame(
            job["job_file"],
            frame,
            job["out_dir"],
            write_coat=job["write_coats"],
            overrides=job["overrides"],
            checked=True,
        )
        skipped = outcome.skipped
        status, error = ("done", None) if skipped else (outcome.record["status"], outcome.record.get("error"))
        # A frame failed on its input fails again: no retry. One the environment failed is retried.
        retry = status == "failed" and outcome.record.get("failure") != "input"
    except FarmcoatError as exc:  # bad input: the same input fails the same way, never retried
        status, error = "failed", str(exc)
        _write_log(paths, job, frame, runtime.name, error)
    except EnvironmentFailure as exc:  # the renderer, the store or a disk failed: retry with back-off
        status, error, retry = "failed", str(exc), True
        log.error("job %s frame %d: %s", job_id, frame, error)
        _write_log(paths, job, frame, runtime.name, error)
    except Exception as exc:  # anything else may pass (a full disk, a lost mount): retry with back-off
        status, error, retry = "failed", f"{type(exc).__name__}: {exc}", True
        log.exception("job %s frame %d: %s", job_id, frame, error)
        _write_log(paths, job, frame, runtime.name, error + "\n" + traceback.format_exc())
    seconds = time.monotonic() - started
    fault("after-render-before-finish")

    def change(f, r):
        if retry:
            return state.fail(r, now, token, error, job["max_attempts"], job["backoff"])
        return state.finish(r, now, token, status, seconds, error, skipped=skipped)

    now = store.now()
    new = store.update(job_id, [frame], change)
    if frame not in new:
        log.warning("job %s frame %d: finished after the farm took it back; result not recorded", job_id, frame)
        return "lost"
    rec = new[frame]
    what = "up to date, skipped" if skipped else f"{rec['state']} in {seconds:.2f} s"
    log.info("job %s frame %d: %s%s", job_id, frame, what, f" ({rec['error']})" if rec["state"] != "done" else "")
    return rec["state"]


def _write_log(paths: dict | None, job: dict, frame: int, worker: str, text: str) -> None:
    """OUT/logs/NAME.####.log for a frame that failed outside the pipeline (which writes its own);
    not when the paths were not checked (they may lead outside: the reason is in the farm state)."""
    if paths is None:
        return
    with contextlib.suppress(OSError, EnvironmentFailure):
        atomic_write_text(
            paths["log"],
            f"farmcoat worker {worker} (pid {os.getpid()}): job {job['id']} frame {frame}\nfailed: {text}\n",
        )
