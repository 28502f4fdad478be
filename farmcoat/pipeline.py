"""One frame as a pure function of (job, frame), and a job's frames run in local worker processes.

A frame flows one way: body at the frame -> key vectors at the frame -> orientation field -> vector
field -> roots (optionally only the camera-visible ones) -> deformed feathers -> scene -> EXR. A
:class:`Shot` holds what is the same at every frame (the loaded body, templates, resolved key vertices);
it is built from the job alone, so any process can compute any frame with the same result.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import multiprocessing
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._version import __version__
from .animation import load_body
from .coat import Coat, CoatSpec, Roots, Surface, grow
from .errors import FarmcoatError
from .feather import Template
from .fileio import atomic_write_text, file_lock
from .geometry import winding_number
from .job import Job, job_hash, load_job, read_mask
from .keys import key_vectors_at, resolve_key_vertices

log = logging.getLogger(__name__)


class Shot:
    """A job made ready for its frames: everything that does not depend on the frame, checked.

    Building a shot performs every check that needs the files: the mesh loads and is usable, the
    frames lie inside the animation, templates are valid, key and root vertices are in range.
    """

    def __init__(self, job: Job, frames=None):
        self.job = job
        self.hash = job_hash(job)
        b = job.body
        sequence = None if b.sequence is None else str(b.sequence)
        try:
            self.body = load_body(b.mesh, animation=b.animation, sequence=sequence, rest_frame=b.rest_frame,
                                  fps=job.fps)
            self.surface = Surface(self.body.rest_vertices, self.body.faces, name=str(b.mesh))
        except FarmcoatError as exc:
            raise job.error(str(exc), "body", "mesh") from None
        self.frames = list(job.frame_list() if frames is None else frames)
        self.check_frames(self.frames)
        self._check_camera()
        self.rest_normals = self.surface.body_normals()
        self.templates, self.curves, self.roots = [], [], []
        for i, coat in enumerate(job.coats):
            try:
                self.templates.append(Template.from_spec(coat.template))
            except FarmcoatError as exc:
                raise job.error(str(exc), "coats", i, "template") from None
            curves = job.key_curves(i)
            keys = resolve_key_vertices(curves, self.body.rest_vertices)
            self._check_vertices(keys, i, "keys")
            self.curves.append(curves)
            self.roots.append(self._roots(i))
        # Placement depends on the rest pose alone: once per shot, not per frame.
        self.root_indices = [roots.select(self.surface) for roots in self.roots]

    def check_frames(self, frames):
        """Refuse frames outside the animation; for a mesh sequence, read each frame's file now."""
        span = self.body.frame_range
        if span is None:
            return
        outside = [f for f in frames if not span[0] <= f <= span[1]]
        if outside:
            raise self.job.error(f"frame {outside[0]} is outside the animation of {self.body.source.name} "
                                 f"(frames {span[0]}..{span[1]})", "frames")
        if self.job.body.sequence is not None:
            # Read every frame now: a missing file or a topology change stops the job before it starts.
            for frame in frames:
                try:
                    self.body.vertices_at(frame)
                except FarmcoatError as exc:
                    raise self.job.error(str(exc), "body", "sequence") from None

    def _check_camera(self):
        """A camera inside the body sees nothing but the inside of the coat: refuse it. (And a
        POV-Ray job needs povray before any frame starts.)"""
        if self.job.render is None:
            return
        if self.job.render.renderer == "povray":
            from .render.povray import find_povray

            try:
                find_povray()
            except FarmcoatError as exc:
                raise self.job.error(str(exc), "render", "renderer") from None
        for frame in self.frames:
            origin = self.job.render.camera.at(frame)["origin"]
            if winding_number(self.body.vertices_at(frame), self.body.faces, [origin])[0] > 0.5:
                raise self.job.error(f"the camera at {np.round(origin, 4).tolist()} is inside the body "
                                     f"at frame {frame}", "render", "camera", "origin")

    def _check_vertices(self, vertices, coat_index: int, what: str):
        try:
            self.surface.surface_indices(vertices, "vertex")
        except FarmcoatError as exc:
            raise self.job.error(str(exc).split(": ", 1)[-1], "coats", coat_index, what) from None

    def _roots(self, i: int) -> Roots:
        r = self.job.coats[i].roots
        mode = r.mode
        value = {"every": r.every, "indices": r.indices, "spacing": r.spacing, "count": r.count}.get(mode)
        if mode == "mask_file":
            mode, value = "mask", read_mask(r.mask_file, self.surface.body_count,
                                            self.job.where("coats", i, "roots", "mask_file"))
        if mode == "indices":
            self._check_vertices(value, i, "roots")
        region = r.region
        if region is not None and region.indices:
            self._check_vertices(region.indices, i, "roots")
        return Roots(mode, value, region=tuple(region.indices) if region and region.indices else None,
                     centre=region.near if region else None, radius=region.radius if region else None)

    def frame_hash(self, frame: int) -> str:
        """The input hash of one frame: the job (and its files), the frame and farmcoat's version."""
        return hashlib.sha256(f"{self.hash}:{frame}:{__version__}".encode()).hexdigest()


@dataclass
class FrameCoats:
    """A frame's body and coats."""

    frame: int
    vertices: np.ndarray
    faces: np.ndarray
    grown: list = field(default_factory=list)

    def coat(self) -> Coat:
        return Coat.concatenate([g.coat() for g in self.grown])

    @property
    def counts(self) -> dict:
        """Feathers generated and placed (before camera culling) per coat."""
        return {g.spec.name: {"generated": len(g.roots), "placed": g.placed} for g in self.grown}


def _cull_for(job: Job, frame: int):
    """The camera-visibility cull of a frame, or None when the job wants the full coat."""
    render = job.render
    if render is None or not render.visible_only:
        return None
    from .render.scene import Camera
    from .render.visible import spheres_in_frustum

    camera = Camera(**render.camera.at(frame))
    return lambda centres, radii: spheres_in_frustum(camera, render.width, render.height, centres, radii,
                                                     margin=render.visible_margin)


def frame_coat(shot: Shot | Job, frame: int) -> FrameCoats:
    """Every coat of the job at ``frame``, computed from the job alone (no other frame's state)."""
    if isinstance(shot, Job):
        shot = Shot(shot, frames=[frame])
    job = shot.job
    V = shot.body.vertices_at(frame)
    F = shot.body.faces
    surface = shot.surface.moved(V)
    normals = surface.body_normals()
    cull = _cull_for(job, frame)
    out = FrameCoats(frame, V, F)
    for i, coat in enumerate(job.coats):
        keys, vectors = key_vectors_at(shot.curves[i], frame, shot.body.rest_vertices, V, F, shot.rest_normals, normals)
        spec = CoatSpec(shot.templates[i], keys, vectors, **coat.field.at(frame), roots=shot.roots[i],
                        scale=coat.scale_at(frame), orientation=coat.orientation, deform=coat.deform, name=coat.name)
        try:
            out.grown.append(grow(surface, spec, roots=shot.root_indices[i], cull=cull))
        except FarmcoatError as exc:
            raise job.error(f"frame {frame}: {exc}", "coats", i) from None
    return out


# -- output names ----------------------------------------------------------------------------------
def output_paths(job: Job, frame: int, out_dir: Path | None = None) -> dict:
    """Where a frame's files go, inside the job's output directory."""
    out = Path(out_dir or job.output)
    stem = f"{job.name}.{frame:04d}"
    return {"exr": out / "frames" / f"{stem}.exr", "png": out / "frames" / f"{stem}.png",
            "coat": out / "coats" / f"{stem}.ply", "log": out / "logs" / f"{stem}.log"}


# -- one frame, end to end -----------------------------------------------------------------------------
_SHOTS: dict = {}


def _stamp(files) -> tuple:
    return tuple((p.stat().st_mtime_ns, p.stat().st_size) if p.exists() else None for p in files)


def shot_for(job_path, overrides: dict | None = None) -> Shot:
    """A per-process cache: a worker builds the shot once and reuses it for all its frames, and
    builds it again when the job file or one of its input files has changed since (a farm worker
    outlives one version of a job)."""
    key = (str(Path(job_path).resolve()), json.dumps(overrides or {}, sort_keys=True))
    cached = _SHOTS.get(key)
    if cached is None or cached[1] != _stamp(cached[2]):
        _SHOTS.clear()
        shot = Shot(load_job(key[0], overrides))
        files = (Path(key[0]), *shot.job.input_files())
        _SHOTS[key] = cached = (shot, _stamp(files), files)
    return cached[0]


def run_frame(job_path, frame: int, out_dir=None, write_coat: bool = False, threads: int | None = None,
              overrides: dict | None = None) -> dict:
    """Compute (and render, when the job has a ``render:`` section) one frame; return its record.

    Files are written atomically. The record holds the status, outputs (relative to the output
    directory), feather counts, timings and the frame's input hash. ``overrides`` are ``--set``
    values applied on top of the job file (see :func:`farmcoat.job.load_job`).
    """
    started = time.perf_counter()
    shot = shot_for(job_path, overrides)
    job = shot.job
    out = Path(out_dir or job.output)
    paths = output_paths(job, frame, out)
    lines = [f"farmcoat {__version__}: job {job.name} frame {frame} (pid {os.getpid()})"]
    record = {"status": "done", "input_hash": shot.frame_hash(frame), "outputs": {}, "error": None}
    try:
        t0 = time.perf_counter()
        coats = frame_coat(shot, frame)
        record["coat_seconds"] = round(time.perf_counter() - t0, 4)
        record["feathers"] = coats.counts
        lines.append(f"coat: {coats.counts} in {record['coat_seconds']} s")
        if write_coat or job.render is None:
            coats.coat().save(paths["coat"])
            record["outputs"]["coat"] = paths["coat"].relative_to(out).as_posix()
        if job.render is not None:
            from .render.frame import render_frame_coats

            t0 = time.perf_counter()
            info = render_frame_coats(job, coats, paths, threads=threads, metadata={"job_hash": shot.hash})
            record["render_seconds"] = round(time.perf_counter() - t0, 4)
            record.update(info)
            record["outputs"]["exr"] = paths["exr"].relative_to(out).as_posix()
            if job.render.png:
                record["outputs"]["png"] = paths["png"].relative_to(out).as_posix()
            lines.append(f"render: {info} in {record['render_seconds']} s")
    except FarmcoatError as exc:
        record.update(status="failed", error=str(exc))
        lines.append(f"failed: {exc}")
    record["seconds"] = round(time.perf_counter() - started, 4)
    record["outputs"]["log"] = paths["log"].relative_to(out).as_posix()
    atomic_write_text(paths["log"], "\n".join(lines) + "\n")
    return record


# -- the manifest -------------------------------------------------------------------------------------
def read_manifest(out_dir) -> dict:
    path = Path(out_dir) / "manifest.json"
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise FarmcoatError(f"{path}: unreadable manifest ({exc})") from None


def write_manifest(out_dir, manifest: dict) -> None:
    atomic_write_text(Path(out_dir) / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")


def new_manifest(shot: Shot, previous: dict) -> dict:
    job = shot.job
    manifest = {"job": job.name, "job_file": str(job.path), "overrides": job.overrides, "job_hash": shot.hash,
                "farmcoat": __version__,
                "versions": _versions(), "check": job.check.model_dump(),
                # Records of another version of the job describe files this run replaces: drop them.
                "frames": {f: r for f, r in previous.get("frames", {}).items()
                           if r.get("input_hash") == shot.frame_hash(int(f))}}
    if job.render is not None:
        manifest.update(renderer=job.render.renderer, spp=job.render.spp, seed=job.seed,
                        width=job.render.width, height=job.render.height)
    return manifest


@functools.lru_cache(maxsize=1)
def _versions() -> dict:
    from importlib import metadata

    out = {}
    for dist in ("numpy", "scipy", "trimesh", "potpourri3d", "mitsuba", "drjit"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def is_done(shot: Shot, frame: int, record: dict | None, out_dir: Path) -> bool:
    """A frame is done when its record has the same input hash and its outputs exist."""
    if not record or record.get("status") != "done" or record.get("input_hash") != shot.frame_hash(frame):
        return False
    return all((out_dir / rel).is_file() for rel in record.get("outputs", {}).values())


# -- local workers -----------------------------------------------------------------------------------
def _worker_init(threads: int):
    os.environ["FARMCOAT_THREADS"] = str(threads)
    # Ctrl-C reaches the whole process group: the parent alone handles it and stops the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_frame(args):
    job_path, frame, out_dir, write_coat, threads, overrides = args
    try:
        return frame, run_frame(job_path, frame, out_dir, write_coat=write_coat, threads=threads, overrides=overrides)
    except Exception as exc:  # a bug must not take the pool down: record it against the frame
        log.exception("frame %s", frame)
        return frame, {"status": "failed", "error": f"{type(exc).__name__}: {exc}", "outputs": {}}


@dataclass
class RunSummary:
    """What a run did: frames done, skipped (up to date) and failed, and where the manifest is."""

    done: list
    skipped: list
    failed: list
    seconds: float
    manifest: Path
    errors: dict = field(default_factory=dict)

    def describe(self) -> str:
        from .frameranges import format_frames

        lines = [f"{len(self.done)} frames done, {len(self.skipped)} up to date, {len(self.failed)} failed "
                 f"in {self.seconds:.1f} s; manifest: {self.manifest}"]
        lines += [f"  frame {f}: {self.errors[f]}" for f in self.failed]
        if self.done:
            lines.append(f"  done: {format_frames(self.done)}")
        return "\n".join(lines)


def run_single(job_path, frame: int, out_dir=None, write_coat: bool = False, overrides: dict | None = None) -> dict:
    """One frame in this process, recorded in the manifest (what `farmcoat frame` does)."""
    shot = shot_for(job_path, overrides)
    shot.check_frames([frame])
    out = Path(out_dir or shot.job.output)
    record = run_frame(job_path, frame, out, write_coat=write_coat, overrides=overrides)
    update_manifest(shot, out, {frame: record})
    return record


def update_manifest(shot: Shot, out: Path, records: dict) -> dict:
    """Merge per-frame records into OUT/manifest.json: read, update and write atomically under a
    lock, so frames finishing in several processes (farm workers, SLURM array tasks) all land."""
    with file_lock(Path(out) / ".manifest.lock"):
        manifest = new_manifest(shot, read_manifest(out))
        manifest["frames"].update({str(f): r for f, r in records.items()})
        write_manifest(out, manifest)
    return manifest


def describe(shot: Shot) -> str:
    """A job's frames, body and per coat: template, placement and the feather count at rest."""
    from .frameranges import format_frames

    job, body = shot.job, shot.body
    span = "static" if body.frame_range is None else f"animation frames {body.frame_range[0]}..{body.frame_range[1]}"
    lines = [f"job {job.name}: frames {format_frames(shot.frames)} ({len(shot.frames)}) at {job.fps:g} fps",
             f"body: {job.body.mesh.name}, {len(body.rest_vertices)} vertices, {len(shot.surface.vertices)} welded, "
             f"{len(body.faces)} faces, {span}"]
    for i, coat in enumerate(job.coats):
        roots = shot.root_indices[i]
        tpl = shot.templates[i]
        where = " within a region" if shot.roots[i].region is not None or shot.roots[i].centre is not None else ""
        lines.append(f"coat {coat.name}: {tpl.name} ({len(tpl.vertices)} vertices), roots {shot.roots[i].mode}{where}: "
                     f"{len(roots)} feathers, {len(roots) * len(tpl.vertices)} vertices, {len(coat.keys)} keys")
    if job.render is not None:
        r = job.render
        lines.append(f"render: {r.renderer} {r.width}x{r.height} {r.spp} spp, variant {r.variant}"
                     f"{', visible only' if r.visible_only else ''}")
    lines.append(f"output: {job.output}")
    return "\n".join(lines)


def run_job(job_path, frames=None, workers: int = 1, out_dir=None, write_coats: bool = False,
            progress=None, force: bool = False, overrides: dict | None = None) -> RunSummary:
    """Run a job's frames in ``workers`` spawned processes (drjit and Mitsuba are not fork-safe).

    Frames already done with the same input hash are skipped unless ``force``. ``progress(done,
    total, frame, eta_seconds)`` is called after each frame. On Ctrl-C the pool is stopped, finished
    frames stay recorded in the manifest and no partial file is left. ``overrides``: as for
    :func:`farmcoat.job.load_job`.
    """
    started = time.perf_counter()
    job = load_job(job_path, overrides)
    shot = Shot(job, frames=frames)
    out = Path(out_dir or job.output)
    out.mkdir(parents=True, exist_ok=True)
    previous = read_manifest(out).get("frames", {})
    todo = [f for f in shot.frames if force or not is_done(shot, f, previous.get(str(f)), out)]
    skipped = [f for f in shot.frames if f not in todo]
    workers = max(1, min(int(workers), len(todo) or 1))
    threads = max(1, (os.cpu_count() or 1) // workers)
    done, failed, errors = [], [], {}
    update_manifest(shot, out, {})
    args = [(str(Path(job_path).resolve()), f, str(out), write_coats, threads, overrides) for f in todo]
    ctx = multiprocessing.get_context("spawn")
    pool = ctx.Pool(workers, initializer=_worker_init, initargs=(threads,)) if todo else None
    try:
        for frame, record in (pool.imap_unordered(_worker_frame, args) if pool else []):
            update_manifest(shot, out, {frame: record})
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
        pool.terminate()
        _remove_partial(out)
        raise
    finally:
        if pool:
            pool.join()
    return RunSummary(sorted(done), skipped, sorted(failed), time.perf_counter() - started, out / "manifest.json",
                      errors)


def _remove_partial(out: Path) -> None:
    """Temporary files of frames killed mid-write (see farmcoat.fileio.atomic_path)."""
    for tmp in out.rglob(".*.tmp*"):
        tmp.unlink(missing_ok=True)
