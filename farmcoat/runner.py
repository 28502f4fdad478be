"""The frame runner: the one way a frame is computed into a run directory, whoever launches it.

:func:`execute_frame` loads the shot (once per process), skips the frame when its outputs are up to
date, computes and renders it with atomic writes, and merges its record into the manifest. The local
pool (:mod:`farmcoat.local`), ``farmcoat frame`` (SLURM, Deadline, OpenCue tasks) and the Celery task
(:mod:`farmcoat.farm.tasks`) all call it; they differ only in which process they are.
"""

from __future__ import annotations

import functools
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ._version import __version__
from .budget import check_budget
from .errors import EnvironmentFailure, FarmcoatError
from .fileio import atomic_write_text
from .job import load_job
from .pipeline import Shot, frame_coat
from .rundir import RunDir
from .shotplan import PLAN_FOLDER, ShotPlan, check_recorded, plan_path, shared_plan

_SHOTS: dict[tuple[str, str], tuple[Shot, tuple[Any, ...], tuple[Path, ...]]] = {}


def _stamp(files: tuple[Path, ...]) -> tuple[Any, ...]:
    return tuple((p.stat().st_mtime_ns, p.stat().st_size) if p.exists() else None for p in files)


def check_renderer(shot: Shot) -> None:
    """Refuse, before any frame starts, a job whose renderer cannot run here (no povray, say) or
    whose colour maps are not readable images."""
    if shot.job.render is None:
        return
    from .render.frame import check_colour_maps
    from .render.renderers import renderer_of

    try:
        renderer_of(shot.job.render).check_available()
    except FarmcoatError as exc:
        raise shot.job.error(str(exc), "render", "renderer") from None
    check_colour_maps(shot.job)


def prepare_shot(
    job_path: str | Path, overrides: dict[str, Any] | None = None, frames: list[int] | None = None
) -> Shot:
    """Load and check a job for a run of ``frames`` (default: the job's): the shot, every check
    done, its renderer present."""
    shot = Shot(load_job(job_path, overrides), frames=frames)
    check_renderer(shot)
    check_budget(shot)  # a frame that would not fit the machine's memory is refused before it starts
    return shot


def shot_for(job_path: str | Path, overrides: dict[str, Any] | None = None) -> Shot:
    """A per-process cache: a worker builds the shot once and reuses it for all its frames, and
    builds it again when the job file or one of its input files has changed since (a farm worker
    outlives one version of a job)."""
    key = (str(Path(job_path).resolve()), json.dumps(overrides or {}, sort_keys=True))
    cached = _SHOTS.get(key)
    if cached is None or cached[1] != _stamp(cached[2]):
        _SHOTS.clear()
        shot = prepare_shot(key[0], overrides)
        files = (Path(key[0]), *shot.job.input_files())
        _SHOTS[key] = cached = (shot, _stamp(files), files)
    return cached[0]


def plan_shot(shot: Shot, rundir: RunDir) -> ShotPlan:
    """The shot's plan for a run: the one in the run directory (``OUT/plan/``), built there by the
    first process that needs it (the others wait on its lock), and handed to the shot; once per
    process for a shot. Refused in one line when the manifest records another digest for it."""
    plan = shot.shot_plan
    folder = rundir.root / PLAN_FOLDER
    if plan is None or plan.path != plan_path(folder, shot):
        plan = shared_plan(shot, folder)
    check_recorded(plan, rundir.read_manifest(strict=False).get("plan"))  # a run reads it leniently
    return plan


# -- the manifest's job-level fields -------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _versions() -> dict[str, str | None]:
    from importlib import metadata

    out: dict[str, str | None] = {}
    for dist in ("numpy", "scipy", "trimesh", "potpourri3d", "mitsuba", "drjit"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def manifest_header(shot: Shot) -> dict[str, Any]:
    """What the manifest records of the job as a whole: hash, versions, check thresholds, render settings."""
    job = shot.job
    header: dict[str, Any] = {
        "job": job.name,
        "job_file": str(job.path),
        "overrides": job.overrides,
        "job_hash": shot.hash,
        "farmcoat": __version__,
        "versions": _versions(),
        "check": job.check.model_dump(),
    }
    if shot.shot_plan is not None:
        header["plan"] = shot.shot_plan.record(shot)
    if job.quality is not None:
        header["quality"] = job.quality.model_dump()
    if job.render is not None:
        header.update(
            renderer=job.render.renderer,
            spp=job.render.spp,
            seed=job.seed,
            width=job.render.width,
            height=job.render.height,
        )
    return header


def record_shot(shot: Shot, rundir: RunDir, records: dict[int, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Merge ``records`` into the manifest with the shot's header; records of another version of the
    job (another input hash) describe files this run replaces, and are dropped."""
    return rundir.merge(
        manifest_header(shot), records or {}, keep=lambda f, r: r.get("input_hash") == shot.frame_hash(f)
    )


def is_up_to_date(shot: Shot, frame: int, rundir: RunDir, record: dict[str, Any] | None) -> bool:
    """Whether ``record`` says frame ``frame`` of this shot is done, with its outputs present."""
    return rundir.is_done(record, shot.frame_hash(frame))


def plan_job(
    job_path: str | Path, out_dir: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> tuple[Shot, ShotPlan]:
    """The plan step of a run, on its own (``farmcoat plan``, a farm manager's first task): the
    shot's plan built into (or found in) the run directory and recorded in its manifest."""
    from .fileio import check_writable

    shot = shot_for(job_path, overrides)
    rundir = RunDir(out_dir or shot.job.output)
    check_writable(rundir.root, "--out" if out_dir else "output")
    plan = plan_shot(shot, rundir)
    record_shot(shot, rundir)
    return shot, plan


# -- one frame -----------------------------------------------------------------------------------------
def motion_neighbour(shot: Shot, frame: int, coats) -> tuple[Any, Any, int] | None:
    """The neighbour frame the ``motion`` AOV of ``frame`` is measured against, computed from the
    job alone: ``(coats, camera, step)`` of frame ``frame + 1`` (step 1), grown for exactly the
    feathers ``coats`` keeps (so the vertices correspond, culled or not). At the last frame of an
    animated body (no frame after it) it is the frame before (step -1: the motion is mirrored, the
    motion of ``t - 1 -> t`` carried on); a one-frame animation has none (None: zero motion)."""
    span = shot.body.frame_range
    step = 1
    if span is not None and frame + 1 > span[1]:
        step = -1
        if frame - 1 < span[0]:
            return None
    other = frame + step
    roots = [g.roots for g in coats.grown]
    return frame_coat(shot, other, roots=roots), shot.camera(other), step


def compute_frame(
    shot: Shot, frame: int, rundir: RunDir, paths: dict[str, Path], write_coat: bool = False, threads: int | None = None
) -> dict[str, Any]:
    """Compute (and render, when the job has a ``render:`` section) one frame into ``paths``; return
    its record: status, outputs (relative to the run directory), feather counts, timings and the
    frame's input hash. Bad input (``failure: input``) and a failed environment (``failure:
    environment``: the renderer timed out or crashed, an output could not be written) are recorded
    as a failed frame, not raised; only a log that cannot be written either raises
    :class:`EnvironmentFailure`."""
    started = time.perf_counter()
    job = shot.job
    lines = [f"farmcoat {__version__}: job {job.name} frame {frame} (pid {os.getpid()})"]
    record: dict[str, Any] = {"status": "done", "input_hash": shot.frame_hash(frame), "outputs": {}, "error": None}
    try:
        t0 = time.perf_counter()
        coats = frame_coat(shot, frame)
        record["coat_seconds"] = round(time.perf_counter() - t0, 4)
        record["feathers"] = coats.counts
        lines.append(f"coat: {coats.counts} in {record['coat_seconds']} s")
        if job.quality is not None:
            from .quality import measure_frame_coats

            t0 = time.perf_counter()
            record["quality"] = measure_frame_coats(shot, frame, coats)
            record["quality_seconds"] = round(time.perf_counter() - t0, 4)
            lines.append(f"quality: {record['quality']['summary']} in {record['quality_seconds']} s")
        if job.export is not None and job.export.usd:
            from .usd import write_frame_usd

            barbs = None
            if "barbs" in job.export.usd:  # made as the render makes them (render.lod, materials)
                from .render.curves import coat_curves, job_curve_settings

                barbs = coat_curves(coats, job_curve_settings(job))
            write_frame_usd(
                paths["usd"],
                coats,
                fps=job.fps,
                frame=frame,
                exports=job.export.usd,
                root=rundir.root,
                meters_per_unit=job.export.meters_per_unit,
                barbs=barbs,
            )
            record["outputs"]["usd"] = rundir.relative(paths["usd"])
        if write_coat or job.render is None:
            coats.coat().save(paths["coat"])
            record["outputs"]["coat"] = rundir.relative(paths["coat"])
        if job.render is not None:
            from .render.frame import render_frame_coats

            t0 = time.perf_counter()
            neighbour = motion_neighbour(shot, frame, coats) if "motion" in job.render.aovs else None
            info = render_frame_coats(
                job,
                coats,
                shot.camera(frame),
                paths,
                threads=threads,
                metadata={"job_hash": shot.hash},
                neighbour=neighbour,
            )
            record["render_seconds"] = round(time.perf_counter() - t0, 4)
            record.update(info)
            record["outputs"]["exr"] = rundir.relative(paths["exr"])
            if job.render.png:
                record["outputs"]["png"] = rundir.relative(paths["png"])
            lines.append(f"render: {info} in {record['render_seconds']} s")
    except FarmcoatError as exc:
        record.update(status="failed", failure="input", error=str(exc))
        lines.append(f"failed: {exc}")
    except EnvironmentFailure as exc:
        record.update(status="failed", failure="environment", error=str(exc))
        lines.append(f"failed: {exc}")
    except OSError as exc:  # a write refused below farmcoat's own files (a renderer's, say)
        reason = f"{exc.filename}: {exc.strerror}" if exc.filename and exc.strerror else f"{type(exc).__name__}: {exc}"
        record.update(status="failed", failure="environment", error=" ".join(reason.split()))
        lines.append(f"failed: {reason}")
    record["seconds"] = round(time.perf_counter() - started, 4)
    record["outputs"]["log"] = rundir.relative(paths["log"])
    atomic_write_text(paths["log"], "\n".join(lines) + "\n")
    return record


@dataclass
class FrameOutcome:
    """What :func:`execute_frame` did with a frame: its record, and whether it was up to date already."""

    frame: int
    record: dict[str, Any]
    skipped: bool = False


def execute_frame(
    job_path: str | Path,
    frame: int,
    out_dir: str | Path | None = None,
    write_coat: bool = False,
    threads: int | None = None,
    overrides: dict[str, Any] | None = None,
    force: bool = False,
    checked: bool = False,
) -> FrameOutcome:
    """Compute frame ``frame`` of the job at ``job_path`` into its run directory and record it.

    Skips the work when the frame's outputs are up to date (unless ``force``). ``checked``: every
    output path must resolve inside the run directory (the farm's rule). Temporaries of an earlier,
    killed attempt are removed first. ``overrides``: ``--set`` values (see :func:`farmcoat.job.load_job`).
    """
    shot = shot_for(job_path, overrides)
    shot.check_frames([frame])
    rundir = RunDir(out_dir or shot.job.output)
    if checked:
        paths = rundir.checked_frame_paths(shot.job.name, frame, shot.job.path)
    else:
        paths = rundir.frame_paths(shot.job.name, frame)
    if not force:
        previous = rundir.record(frame)
        if is_up_to_date(shot, frame, rundir, previous):
            return FrameOutcome(frame, dict(previous or {}), skipped=True)
    plan_shot(shot, rundir)
    for tmp in rundir.stale_temps(paths):
        tmp.unlink(missing_ok=True)
    record = compute_frame(shot, frame, rundir, paths, write_coat=write_coat, threads=threads)
    record_shot(shot, rundir, {frame: record})
    return FrameOutcome(frame, record)
