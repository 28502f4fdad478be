"""Coat quality of a job's frames: :mod:`farmcoat.measure` applied to the frames of a shot, and the
job's ``quality:`` thresholds.

Frames stay independent: a frame's pops compare it with the frame before, which is computed here
from the job alone (never taken from another process's state).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .measure import FrameQuality, frame_tips, measure_frame, quality_problems
from .pipeline import Shot, frame_coat


def previous_frame(shot: Shot, frame: int) -> int | None:
    """The frame before ``frame`` when it lies in the animation (a static body has every frame)."""
    span = shot.body.frame_range
    before = frame - 1
    return before if span is None or span[0] <= before <= span[1] else None


def measure_shot(shot: Shot, frames: list[int], **options: Any) -> list[FrameQuality]:
    """The quality of each of ``frames`` (in that order); pops against the frame before each,
    computed too when it is not among ``frames``. ``options`` go to :func:`farmcoat.measure.measure_frame`."""
    before = {f: previous_frame(shot, f) for f in frames}
    extra = sorted({b for b in before.values() if b is not None and b not in frames})
    if extra:
        shot.check_frames(extra)
    tips: dict[int, dict[int, Any]] = {}
    results: dict[int, FrameQuality] = {}
    for f in sorted(set(frames) | set(extra)):
        coats = frame_coat(shot, f)
        if f in frames:
            b = before[f]
            q = measure_frame(coats, tips.get(b) if b is not None else None, **options)
            tips[f], results[f] = q.tips, q
        else:
            tips[f] = frame_tips(coats)
    return [results[f] for f in frames]


def measure_frame_coats(shot: Shot, frame: int, coats: Any) -> dict[str, Any]:
    """The quality figures of a frame's computed ``coats`` (a :class:`~farmcoat.pipeline.FrameCoats`)
    for its record: pops against the frame before, computed here from the job alone."""
    spec = shot.job.quality
    threshold = spec.pop_threshold if spec is not None else 0.1
    before = previous_frame(shot, frame)
    previous = None
    if before is not None:
        shot.check_frames([before])
        previous = frame_tips(frame_coat(shot, before))
    return assessed(measure_frame(coats, previous, pop_threshold=threshold), spec)


def deform_overrides(job, mode: str) -> dict[str, Any]:
    """``--set`` values putting every coat of ``job`` on deform ``mode``; for field or rigid they
    also drop ``max_stem`` and ``untangle``, levels settings (every placed feather is then grown)."""
    out: dict[str, Any] = {f"coats.{i}.deform": mode for i in range(len(job.coats))}
    if mode != "levels":
        out.update({f"coats.{i}.max_stem": None for i, coat in enumerate(job.coats) if coat.max_stem is not None})
        out.update({f"coats.{i}.untangle": False for i, coat in enumerate(job.coats) if coat.untangle})
    return out


def measure_job(
    job_path: str | Path,
    frames: list[int] | None = None,
    overrides: dict[str, Any] | None = None,
    deform: str | None = None,
    full_coat: bool = True,
    **options: Any,
) -> list[FrameQuality]:
    """Measure frames of a job (default: the job's frames).

    ``overrides`` are ``--set`` values; ``deform`` (``field``, ``rigid``, ``levels``) sets every coat's
    mode (:func:`deform_overrides`); ``full_coat`` drops the job's render section (no camera
    culling: every placed feather is measured, and no renderer need be installed). ``options`` go
    to :func:`farmcoat.measure.measure_frame`.
    """
    from .job import load_job

    ov = dict(overrides or {})
    if full_coat:
        ov.setdefault("render", None)
    job = load_job(job_path, ov)
    if deform is not None:
        job = load_job(job_path, {**ov, **deform_overrides(job, deform)})
    wanted = [int(f) for f in (job.frame_list() if frames is None else frames)]
    return measure_shot(Shot(job, frames=wanted), wanted, **options)


def frame_figures(q: FrameQuality) -> dict[str, Any]:
    """What a frame's record keeps of its quality: the figures the thresholds bound, and per coat."""
    coats = [c.as_dict() for c in q.coats]
    inside = max((c["inside_percent"] for c in coats), default=0.0)
    pop = max((c["pops"]["max"] for c in coats if "pops" in c), default=None)
    return {
        "pairs": q.pairs,
        "body_crossings": q.body_crossings,
        "inside_percent": inside,
        "pop": pop,
        "bald_percent": round(100.0 * q.bald, 3),
        **q.as_dict(),
        "summary": q.summary(),
    }


def assessed(q: FrameQuality, spec: Any) -> dict[str, Any]:
    """:func:`frame_figures` of ``q`` with ``problems``: the thresholds of ``spec`` (a job's
    :class:`~farmcoat.job.QualitySpec`, or None) that the frame exceeds."""
    figures = frame_figures(q)
    figures["problems"] = quality_problems(figures, spec.model_dump() if spec is not None else {})
    return figures


def assess_job(
    job_path: str | Path,
    frames: list[int] | None = None,
    overrides: dict[str, Any] | None = None,
    deform: str | None = None,
) -> list[dict[str, Any]]:
    """Measure frames of a job (:func:`measure_job`) and hold each to the job's ``quality:``
    thresholds: per frame its figures, a one-line ``summary`` and its ``problems``."""
    from .job import load_job

    spec = load_job(job_path, overrides).quality
    options = {"pop_threshold": spec.pop_threshold} if spec is not None else {}
    return [assessed(q, spec) for q in measure_job(job_path, frames, overrides, deform=deform, **options)]
