"""A job's frames in local worker processes: the launcher behind ``farmcoat run``.

Workers are spawned, not forked (drjit and Mitsuba are not fork-safe), divide the cores between
them, and each computes its frames with :func:`farmcoat.runner.execute_frame`, which records them in
the run directory's manifest. A frame that fails is recorded as failed with the kind of failure:
``input`` (the job or its files: exit 2) or ``environment`` (the renderer, a full disk: exit 1).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import EnvironmentFailure, FarmcoatError
from .fileio import check_writable
from .frameranges import format_frames
from .rundir import RunDir
from .runner import execute_frame, is_up_to_date, plan_shot, prepare_shot, record_shot
from .threads import thread_share

log = logging.getLogger(__name__)


def _worker_init(threads: int) -> None:
    os.environ["FARMCOAT_THREADS"] = str(threads)
    # Ctrl-C reaches the whole process group: the parent alone handles it and stops the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_frame(args: tuple[Any, ...]) -> tuple[int, dict[str, Any], bool]:
    job_path, frame, out_dir, write_coat, threads, overrides = args
    try:
        outcome = execute_frame(
            job_path, frame, out_dir, write_coat=write_coat, threads=threads, overrides=overrides, force=True
        )
        return frame, outcome.record, True
    except FarmcoatError as exc:
        return frame, {"status": "failed", "failure": "input", "error": str(exc), "outputs": {}}, False
    except EnvironmentFailure as exc:  # e.g. the manifest could not be written: the parent tries again
        return frame, {"status": "failed", "failure": "environment", "error": str(exc), "outputs": {}}, False
    except Exception as exc:  # a bug must not take the pool down: record it against the frame
        log.exception("frame %s", frame)
        return (
            frame,
            {"status": "failed", "failure": "environment", "error": f"{type(exc).__name__}: {exc}", "outputs": {}},
            False,
        )


@dataclass
class RunSummary:
    """What a run did: frames done, skipped (up to date) and failed, and where the manifest is."""

    done: list[int]
    skipped: list[int]
    failed: list[int]
    seconds: float
    manifest: Path
    errors: dict[int, str] = field(default_factory=dict)
    #: frame -> "input" or "environment", for each failed frame
    failures: dict[int, str] = field(default_factory=dict)
    #: why the manifest could not be written (frames missing from it), or None
    manifest_error: str | None = None

    @property
    def exit_code(self) -> int:
        """0: every frame done; 2: a frame failed on its input (fix the job); 1: otherwise failed
        (the environment: running again may pass)."""
        if any(self.failures.get(f) == "input" for f in self.failed):
            return 2
        return 1 if self.failed or self.manifest_error else 0

    def describe(self) -> str:
        lines = [
            f"{len(self.done)} frames done, {len(self.skipped)} up to date, {len(self.failed)} failed "
            f"in {self.seconds:.1f} s; manifest: {self.manifest}"
        ]
        lines += [f"  frame {f} failed ({self.failures.get(f, 'environment')}): {self.errors[f]}" for f in self.failed]
        if self.manifest_error:
            lines.append(f"  manifest not fully written: {self.manifest_error}")
        if self.done:
            lines.append(f"  done: {format_frames(self.done)}")
        return "\n".join(lines)


def run_job(
    job_path: str | Path,
    frames: list[int] | None = None,
    workers: int = 1,
    out_dir: str | Path | None = None,
    write_coats: bool = False,
    progress: Callable[[int, int, int, float], None] | None = None,
    force: bool = False,
    overrides: dict[str, Any] | None = None,
) -> RunSummary:
    """Run a job's frames in ``workers`` spawned processes.

    Frames already done with the same input hash are skipped unless ``force``. ``progress(finished,
    total, frame, eta_seconds, status)`` is called after each frame (``status``: the frame's
    ``done`` or ``failed``). On Ctrl-C the pool is stopped, finished frames stay recorded in the
    manifest and no partial file is left. ``overrides``: as for :func:`farmcoat.job.load_job`.
    The output directory must be writable (else a one-line :class:`FarmcoatError` before any work);
    a manifest that cannot be written later (a full disk) is reported in the summary.
    """
    started = time.perf_counter()
    shot = prepare_shot(job_path, overrides, frames)
    rundir = RunDir(out_dir or shot.job.output)
    check_writable(rundir.root, "--out" if out_dir else "output")
    previous = rundir.records(strict=False)  # a record that is not one: the frame is run again
    todo = [f for f in shot.frames if force or not is_up_to_date(shot, f, rundir, previous.get(str(f)))]
    queued = set(todo)  # (a set: a list's membership test made this quadratic in the frames)
    skipped = [f for f in shot.frames if f not in queued]
    workers = max(1, min(int(workers), len(todo) or 1))
    threads = thread_share(workers)
    done: list[int] = []
    failed: list[int] = []
    errors: dict[int, str] = {}
    failures: dict[int, str] = {}
    manifest_error = None
    plan_shot(shot, rundir)  # here, once, before any frame is dispatched: the workers load it
    record_shot(shot, rundir)
    args = [(str(Path(job_path).resolve()), f, str(rundir.root), write_coats, threads, overrides) for f in todo]
    ctx = multiprocessing.get_context("spawn")
    pool = ctx.Pool(workers, initializer=_worker_init, initargs=(threads,)) if todo else None
    try:
        for frame, record, recorded in pool.imap_unordered(_worker_frame, args) if pool else []:
            if not recorded:
                try:
                    record_shot(shot, rundir, {frame: record})
                except EnvironmentFailure as exc:  # a full disk: the run goes on, the summary says so
                    manifest_error = str(exc)
                    if record["status"] == "done":
                        record = {**record, "status": "failed", "failure": "environment", "error": str(exc)}
            (done if record["status"] == "done" else failed).append(frame)
            if record["status"] != "done":
                errors[frame] = record["error"]
                failures[frame] = record.get("failure", "environment")
            if progress:
                elapsed = time.perf_counter() - started
                finished = len(done) + len(failed)
                progress(finished, len(todo), frame, elapsed / finished * (len(todo) - finished), record["status"])
        if pool:
            pool.close()
    except KeyboardInterrupt:
        if pool:
            pool.terminate()
        rundir.remove_partial()
        raise
    finally:
        if pool:
            pool.join()
    return RunSummary(
        sorted(done),
        skipped,
        sorted(failed),
        time.perf_counter() - started,
        rundir.manifest_path,
        errors,
        failures,
        manifest_error,
    )
