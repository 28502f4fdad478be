"""A job's frames in local worker processes: the launcher behind ``farmcoat run``.

Workers are spawned, not forked (drjit and Mitsuba are not fork-safe), divide the cores between
them, and each computes its frames with :func:`farmcoat.runner.execute_frame`, which records them in
the run directory's manifest.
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

from .frameranges import format_frames
from .runner import execute_frame, is_up_to_date, prepare_shot, record_shot
from .rundir import RunDir

log = logging.getLogger(__name__)


def _worker_init(threads: int) -> None:
    os.environ["FARMCOAT_THREADS"] = str(threads)
    # Ctrl-C reaches the whole process group: the parent alone handles it and stops the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_frame(args: tuple[Any, ...]) -> tuple[int, dict[str, Any], bool]:
    job_path, frame, out_dir, write_coat, threads, overrides = args
    try:
        outcome = execute_frame(job_path, frame, out_dir, write_coat=write_coat, threads=threads,
                                overrides=overrides, force=True)
        return frame, outcome.record, True
    except Exception as exc:  # a bug must not take the pool down: record it against the frame
        log.exception("frame %s", frame)
        return frame, {"status": "failed", "error": f"{type(exc).__name__}: {exc}", "outputs": {}}, False


@dataclass
class RunSummary:
    """What a run did: frames done, skipped (up to date) and failed, and where the manifest is."""

    done: list[int]
    skipped: list[int]
    failed: list[int]
    seconds: float
    manifest: Path
    errors: dict[int, str] = field(default_factory=dict)

    def describe(self) -> str:
        lines = [f"{len(self.done)} frames done, {len(self.skipped)} up to date, {len(self.failed)} failed "
                 f"in {self.seconds:.1f} s; manifest: {self.manifest}"]
        lines += [f"  frame {f}: {self.errors[f]}" for f in self.failed]
        if self.done:
            lines.append(f"  done: {format_frames(self.done)}")
        return "\n".join(lines)


def run_job(job_path: str | Path, frames: list[int] | None = None, workers: int = 1, out_dir: str | Path | None = None,
            write_coats: bool = False, progress: Callable[[int, int, int, float], None] | None = None,
            force: bool = False, overrides: dict[str, Any] | None = None) -> RunSummary:
    """Run a job's frames in ``workers`` spawned processes.

    Frames already done with the same input hash are skipped unless ``force``. ``progress(done,
    total, frame, eta_seconds)`` is called after each frame. On Ctrl-C the pool is stopped, finished
    frames stay recorded in the manifest and no partial file is left. ``overrides``: as for
    :func:`farmcoat.job.load_job`.
    """
    started = time.perf_counter()
    shot = prepare_shot(job_path, overrides, frames)
    rundir = RunDir(out_dir or shot.job.output)
    rundir.root.mkdir(parents=True, exist_ok=True)
    previous = rundir.records()
    todo = [f for f in shot.frames if force or not is_up_to_date(shot, f, rundir, previous.get(str(f)))]
    skipped = [f for f in shot.frames if f not in todo]
    workers = max(1, min(int(workers), len(todo) or 1))
    threads = max(1, (os.cpu_count() or 1) // workers)
    done: list[int] = []
    failed: list[int] = []
    errors: dict[int, str] = {}
    record_shot(shot, rundir)
    args = [(str(Path(job_path).resolve()), f, str(rundir.root), write_coats, threads, overrides) for f in todo]
    ctx = multiprocessing.get_context("spawn")
    pool = ctx.Pool(workers, initializer=_worker_init, initargs=(threads,)) if todo else None
    try:
        for frame, record, recorded in (pool.imap_unordered(_worker_frame, args) if pool else []):
            if not recorded:
                record_shot(shot, rundir, {frame: record})
            (done if record["status"] == "done" else failed).append(frame)
            if record["status"] != "done":
                errors[frame] = record["error"]
            if progress:
                elapsed = time.perf_counter() - started
                finished = len(done) + len(failed)
                progress(finished, len(todo), frame, elapsed / finished * (len(todo) - finished))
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
    return RunSummary(sorted(done), skipped, sorted(failed), time.perf_counter() - started, rundir.manifest_path,
                      errors)
