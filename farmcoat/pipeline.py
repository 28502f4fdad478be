"""One frame as a pure function of (job, frame).

A frame flows one way: body at the frame -> key vectors at the frame -> orientation field -> vector
field -> roots (optionally only the camera-visible ones) -> deformed feathers -> scene -> EXR. A
:class:`Shot` holds what is the same at every frame (the loaded body, templates, resolved key vertices);
it is built from the job alone, so any process can compute any frame with the same result. Which
process computes which frame, and where the results go, is the launchers' business
(:mod:`farmcoat.runner`, :mod:`farmcoat.local`, :mod:`farmcoat.farm`).
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._version import __version__
from .animation import load_body, load_texcoords
from .camera import Camera, spheres_casting_into_frustum
from .coat import Coat, CoatInputs, GrownCoat, Roots, Surface, grow
from .errors import FarmcoatError
from .feather import Template
from .frameranges import FrameSet, format_frames
from .geometry import winding_number
from .job import Job, job_hash, read_mask
from .keys import interpolate, key_vectors_at, resolve_key_vertices

__all__ = ["FrameCoats", "Shot", "describe", "frame_coat"]


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """A digest of farmcoat's source and the orientation solver's version: what a plan's key
    states and poses are computed by (part of the keys that stand for them in its hash)."""
    from importlib import metadata

    digest = hashlib.sha256(metadata.version("potpourri3d").encode())
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        digest.update(path.read_bytes())
    return digest.hexdigest()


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
            self.body = load_body(
                b.mesh, animation=b.animation, sequence=sequence, rest_frame=b.rest_frame, fps=job.fps
            )
            self.surface = Surface(self.body.rest_vertices, self.body.faces, name=str(b.mesh))
        except FarmcoatError as exc:
            raise job.error(str(exc), "body", "mesh") from None
        # The job's frames stay runs (FrameSet: O(ranges), so frames: 1-1000000 costs nothing here);
        # a caller's own list is kept as given.
        self.frames = job.frame_set() if frames is None else list(frames)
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
        self.texcoords = self._texcoords()
        self._plans: dict[int, object] = {}
        self._rest: dict[tuple, tuple] = {}
        self._states: dict[int, dict] = {}
        self._lods: dict[int, np.ndarray] = {}
        #: the :class:`farmcoat.shotplan.ShotPlan` the shot's global choices come from, once adopted
        self.shot_plan = None

    def adopt(self, plan) -> None:
        """Take the shot's global choices (placement, levels plans, levels of detail) from ``plan``, a
        :class:`farmcoat.shotplan.ShotPlan` of this shot, instead of deciding them in this process."""
        self.root_indices = list(plan.placed)
        self._plans = {i: levels for i, levels in enumerate(plan.levels) if levels is not None}
        self._lods = {i: lod for i, lod in enumerate(plan.lod) if lod is not None}
        self.shot_plan = plan

    def _rest_field(self, coat_index: int, frame: int) -> tuple:
        """``(inputs, T, s)``: the coat's inputs and orientation field on the rest pose with the keys
        of ``frame``."""
        if (coat_index, frame) not in self._rest:
            from .coat import surface_orientation

            keys, vectors = self._rest_keys(coat_index, frame)
            spec = self.coat_inputs(coat_index, frame, keys, vectors)
            T, s = surface_orientation(self.surface, spec)
            self._rest[coat_index, frame] = (spec, T, s)
        return self._rest[coat_index, frame]

    def _rest_keys(self, coat_index: int, frame: int) -> tuple:
        rest, normals = self.body.rest_vertices, self.rest_normals
        return key_vectors_at(self.curves[coat_index], frame, rest, rest, self.body.faces, normals, normals)

    def _key_state(self, coat_index: int, frame: int) -> bytes:
        """What the orientation field and scales of a coat at ``frame`` depend on: its key vectors on
        the rest pose and its scale (equal bytes, equal fields)."""
        _, vectors = self._rest_keys(coat_index, frame)
        return vectors.tobytes() + np.float64(self.job.coats[coat_index].scale_at(frame)).tobytes()

    def _key_states(self, coat_index: int) -> dict:
        """A coat's key states over the shot, {state bytes: (index, frame)}: every distinct state of
        the job's frames when there are at most :attr:`KEY_STATES` (:meth:`_state_frames`: keys
        that move over a few frames of a long shot), else the states at that many frames spread
        over it (one state when the keys and scale do not move). A ``deform: levels`` plan holds
        them; the level of detail sizes feathers by them."""
        if coat_index not in self._states:
            states: dict = {}
            for frame in self._state_frames(coat_index) or self.job.frame_set().sample(self.KEY_STATES):
                states.setdefault(self._key_state(coat_index, frame), (len(states), frame))
            self._states[coat_index] = states
        return self._states[coat_index]

    def _state_frames(self, coat_index: int) -> list[int] | None:
        """The first frame of each distinct key state among up to :attr:`KEY_STATE_PROBES` of the
        job's frames (all of a shorter job), told apart by the key curves' interpolated lengths and
        directions and the coat's scale, all frames at once (a key state itself costs a solve on
        the surface per frame); None when there are more than :attr:`KEY_STATES`."""
        probes = self.job.frame_set().sample(self.KEY_STATE_PROBES)
        t = np.asarray(probes, dtype=np.float64)
        columns = [np.reshape(self.job.coats[coat_index].scale_at(t), (len(t), -1))]
        for curve in self.curves[coat_index]:
            for values in (curve.lengths, curve.directions):
                columns.append(np.reshape(interpolate(curve.frames, values, t, curve.interpolation), (len(t), -1)))
        _, first = np.unique(np.concatenate(columns, axis=1), axis=0, return_index=True)
        return None if len(first) > self.KEY_STATES else [probes[k] for k in sorted(first)]

    def level_state(self, coat_index: int, frame: int):
        """The key state of a ``deform: levels`` coat at ``frame`` for
        :func:`farmcoat.levels.levels_deform`: the plan's index of it, or, for a state the plan does
        not hold (a frame between those it sampled, with keys that move there), the rest-pose
        ``(tangents, scales, seed)`` of the frame, ``seed`` the state of the sampled frame before it."""
        states = self._key_states(coat_index)
        held = states.get(self._key_state(coat_index, frame))
        if held is not None:
            return held[0]
        spec, T, s = self._rest_field(coat_index, frame)
        # Followed from the state sampled before it, as the next sampled state was: so the frames
        # between two sampled ones run continuously into the later one.
        before = [state for state in states.values() if state[1] <= frame] or [min(states.values(), key=lambda x: x[1])]
        return T, s * float(spec.scale), max(before, key=lambda state: state[1])[0]

    def lod_levels(self, coat_index: int) -> np.ndarray | None:
        """(surface vertices,) int8: the level (:data:`farmcoat.lod.LEVELS`) of the feather rooted at
        each surface vertex (-1 where none is) for a coat with ``render.lod``; None without.

        One choice per shot, so no feather changes level between frames: the largest projected
        size of each feather's bounding sphere over the job's frames (the camera's probe frames,
        :meth:`farmcoat.job.Job.camera_probe_frames`, for a long job), its radius from its largest
        scale in the shot's key states (:meth:`_key_states`) times the coat's scale at each frame.
        A pure function of the job: any frame, in any process, culled or not, gets the same levels."""
        render = self.job.render
        coat = self.job.coats[coat_index]
        lod = None if render is None else render.lod.get(coat.name)
        if lod is None:
            return None
        if coat_index not in self._lods:
            from .lod import choose_levels, projected_size

            roots = self.root_indices[coat_index]
            # The largest each feather is in any key state (as the keys move, feathers grow and shrink).
            s = np.max(
                [self._rest_field(coat_index, frame)[2][roots] for _, frame in self._key_states(coat_index).values()],
                axis=0,
            )
            radius = s * self.templates[coat_index].radius
            body_roots = self.surface.original[roots]
            size = np.zeros(len(roots))
            for frame in self.job.camera_probe_frames(limit=self.CAMERA_PROBES):
                centres = self.body.vertices_at(frame)[body_roots]
                seen = projected_size(
                    self.camera(frame), render.width, render.height, centres, radius * coat.scale_at(frame)
                )
                np.maximum(size, seen, out=size)
            levels = np.full(len(self.surface.vertices), -1, dtype=np.int8)
            levels[roots] = choose_levels(size, lod.alpha_px, lod.barb_px)
            self._lods[coat_index] = levels
        return self._lods[coat_index]

    def plan(self, coat_index: int):
        """The :class:`farmcoat.levels.LevelPlan` of a ``deform: levels`` coat (None for the other
        modes): built once per shot, on the rest pose, in the key states of the job's frames
        (:meth:`level_state`), so every frame and every process gets the same plan whatever frames it
        computes (and kept in the disk cache, so that later processes load it)."""
        if self.job.coats[coat_index].deform != "levels":
            return None
        if coat_index not in self._plans:
            from .levels import LevelPlan

            coat = self.job.coats[coat_index]
            states = self._key_states(coat_index)
            frames = [frame for _, frame in states.values()]

            def fields() -> tuple[np.ndarray, np.ndarray]:
                made = [self._rest_field(coat_index, frame) for frame in frames]
                return np.stack([T for _, T, _ in made]), np.stack([s * float(spec.scale) for spec, _, s in made])

            poses_key, poses = self._untangle_poses(coat_index) if coat.untangle else (None, None)
            self._plans[coat_index] = LevelPlan.cached(
                self.surface.vertices,
                self.surface.faces,
                self.surface.normals,
                None,
                None,
                self.root_indices[coat_index],
                self.templates[coat_index],
                max_stem=coat.max_stem,
                untangle=coat.untangle,
                poses=poses,
                poses_key=poses_key,
                fields=fields,
                fields_key=self._fields_key(coat_index, states),
            )
        return self._plans[coat_index]

    def _fields_key(self, coat_index: int, states: dict) -> str:
        """A digest of what a coat's orientation fields on the rest pose in its key ``states``
        (:meth:`_key_states`) depend on, beside the surface, which the plan hashes: the key
        vertices, each state's bytes (its key vectors and scale), the orientation method,
        farmcoat's code and potpourri3d's version."""
        digest = hashlib.sha256(code_digest().encode())
        digest.update(self.job.coats[coat_index].orientation.encode())
        keys = resolve_key_vertices(self.curves[coat_index], self.body.rest_vertices)
        digest.update(np.ascontiguousarray(keys, np.int64).tobytes())
        for state in states:
            digest.update(state)
        return digest.hexdigest()

    def grow_coat(
        self, coat_index: int, frame: int, body_vertices, surface: Surface, roots=None, cull=None
    ) -> GrownCoat:
        """Coat ``coat_index`` at ``frame``, the body's vertices there ``body_vertices`` and its welded
        ``surface``: every feather of :meth:`coat_roots` (or those of ``roots``), less what ``cull``
        drops."""
        keys, vectors = key_vectors_at(
            self.curves[coat_index],
            frame,
            self.body.rest_vertices,
            body_vertices,
            self.body.faces,
            self.rest_normals,
            surface.body_normals(),
        )
        spec = self.coat_inputs(coat_index, frame, keys, vectors)
        chosen = self.coat_roots(coat_index) if roots is None else roots
        plan = self.plan(coat_index)
        state = 0 if plan is None else self.level_state(coat_index, frame)
        return grow(surface, spec, roots=chosen, cull=cull, plan=plan, state=state)

    def _yields_to(self, coat_index: int) -> list[int]:
        """The coats an untangling coat must not meet: every coat before it, and every coat after
        it that does not untangle itself (those that do yield to it)."""
        coats = self.job.coats
        return [j for j in range(len(coats)) if j < coat_index or (j > coat_index and not coats[j].untangle)]

    def _untangle_poses(self, coat_index: int):
        """Where a coat's ``untangle`` tests the plan: ``(key, poses)``, ``poses()`` yielding the pose
        and key state of each of the job's frames that the key states sample (:meth:`_key_states`),
        with the coats it yields to (:meth:`_yields_to`) grown in full there, one pose at a time
        (so the other coats of only one pose are held), and ``key`` a digest of
        what those depend on (the job's coats, the body at those frames, the other coats' templates
        and placements, farmcoat's code), so that a process that finds the plan in the disk cache
        grows none of them; ``(None, None)`` on a still body with no other coat (each key state on
        the rest pose)."""
        others = self._yields_to(coat_index)
        if self.body.frame_range is None and not others:
            return None, None
        states = self._key_states(coat_index)
        # The sampled frames' poses and each held state's own: every state is tested in a pose.
        frames = sorted({*self.job.frame_set().sample(self.KEY_STATES), *(frame for _, frame in states.values())})
        digest = hashlib.sha256(self.job.model_dump_json(include={"coats"}).encode())
        digest.update(code_digest().encode())
        for frame in frames:
            digest.update(np.float64(frame).tobytes())
            digest.update(np.int64(states[self._key_state(coat_index, frame)][0]).tobytes())
            digest.update(np.ascontiguousarray(self.body.vertices_at(frame)).tobytes())
        for j in others:
            for a in (self.templates[j].vertices, self.templates[j].faces, self.root_indices[j]):
                digest.update(np.ascontiguousarray(a).tobytes())

        def poses() -> Iterator[tuple]:
            # One pose at a time: its other coats are grown only while the plan is tested there.
            for frame in frames:
                V = self.body.vertices_at(frame)
                surface = self.surface.moved(V)
                coats = []
                for j in others:
                    g = self.grow_coat(j, frame, V, surface)
                    coats.append((g.feathers, g.spec.template.faces, g.spec.template.base))
                state = states[self._key_state(coat_index, frame)][0]
                yield state, surface.vertices, surface.normals, coats

        return digest.hexdigest(), poses

    def coat_roots(self, coat_index: int) -> np.ndarray:
        """The surface vertices that grow the coat's feathers: its placement, less those that a
        ``deform: levels`` coat's ``max_stem`` or ``untangle`` leaves out (the same for every frame
        of the shot)."""
        plan = self.plan(coat_index)
        return self.root_indices[coat_index] if plan is None else plan.roots

    def coat_inputs(self, coat_index: int, frame: int, keys, vectors) -> CoatInputs:
        """The coat's inputs at ``frame`` with its key vectors there."""
        coat = self.job.coats[coat_index]
        return CoatInputs(
            self.templates[coat_index],
            keys,
            vectors,
            **coat.field.at(frame),
            roots=self.roots[coat_index],
            scale=coat.scale_at(frame),
            orientation=coat.orientation,
            deform=coat.deform,
            name=coat.name,
        )

    def check_frames(self, frames):
        """Refuse frames outside the animation; for a mesh sequence, read each frame's file now."""
        span = self.body.frame_range
        if span is None or not len(frames):
            return
        if isinstance(frames, FrameSet):
            low, high = frames.first, frames.last
        else:
            low, high = min(frames), max(frames)
        if low < span[0] or high > span[1]:
            first = next(f for f in frames if not span[0] <= f <= span[1])
            raise self.job.error(
                f"frame {first} is outside the animation of {self.body.source.name} (frames {span[0]}..{span[1]})",
                "frames",
            )
        if self.job.body.sequence is not None:
            # Read every frame now: a missing file or a topology change stops the job before it starts.
            for frame in frames:
                try:
                    self.body.vertices_at(frame)
                except FarmcoatError as exc:
                    raise self.job.error(str(exc), "body", "sequence") from None

    def camera(self, frame: int) -> Camera:
        """The job's camera at ``frame`` (the job must have a ``render:`` section)."""
        return Camera(**self.job.render.camera.at(frame))

    #: The most frames at which the camera is checked against the body (every frame of a shorter job).
    CAMERA_PROBES = 256
    #: a ``deform: levels`` plan holds the key states of at most this many of the job's frames
    KEY_STATES = 16
    #: the most frames whose key curves are compared to find a shot's distinct key states
    KEY_STATE_PROBES = 4096

    def _check_camera(self):
        """A camera inside the body sees nothing but the inside of the coat: refuse it.

        Checked at every frame of a job of up to :attr:`CAMERA_PROBES` frames; a longer one is
        checked at that many frames spread over it, its first and last, and the frames beside each
        camera keyframe (so the cost is bounded, not O(frames))."""
        if self.job.render is None or not len(self.frames):
            return
        probes = self.job.camera_probe_frames(self.frames, limit=self.CAMERA_PROBES)
        if self.body.frame_range is None:  # a static body: one winding-number query for every probe
            origins = np.array([self.camera(f).origin for f in probes])
            inside = winding_number(self.body.vertices_at(probes[0]), self.body.faces, origins) > 0.5
            hits = [(f, o) for f, o, bad in zip(probes, origins, inside) if bad]
        else:
            hits = []
            for frame in probes:
                origin = self.camera(frame).origin
                if winding_number(self.body.vertices_at(frame), self.body.faces, [origin])[0] > 0.5:
                    hits.append((frame, origin))
                    break
        if hits:
            frame, origin = hits[0]
            raise self.job.error(
                f"the camera at {np.round(origin, 4).tolist()} is inside the body at frame {frame}",
                "render",
                "camera",
                "origin",
            )

    def _check_vertices(self, vertices, coat_index: int, what: str):
        try:
            self.surface.surface_indices(vertices, "vertex")
        except FarmcoatError as exc:
            raise self.job.error(str(exc).split(": ", 1)[-1], "coats", coat_index, what) from None

    def _texcoords(self):
        """The body's ``(F, 3, 2)`` texture coordinates when a material of the job has a colour map
        (None otherwise); the vertices of the materials' colour regions checked too."""
        render = self.job.render
        if render is None:
            return None
        materials = render.materials()
        for place, material in materials.items():
            for j, painted in enumerate(material.colour_regions):
                if painted.region.indices:
                    try:
                        self.surface.surface_indices(painted.region.indices, "region vertex")
                    except FarmcoatError as exc:
                        where = ("render", *place, "colour_regions", j, "region", "indices")
                        raise self.job.error(str(exc).split(": ", 1)[-1], *where) from None
        mapped = [place for place, material in materials.items() if material.colour_map is not None]
        if not mapped:
            return None
        mesh = self.job.body.mesh
        try:
            texcoords = load_texcoords(mesh)
        except FarmcoatError as exc:
            raise self.job.error(str(exc), "body", "mesh") from None
        if texcoords is None:
            raise self.job.error(
                f"the body {mesh} has no texture coordinates (OBJ vt, glTF TEXCOORD_0) to place the colour map on",
                "render",
                *mapped[0],
                "colour_map",
            )
        return texcoords

    def _roots(self, i: int) -> Roots:
        r = self.job.coats[i].roots
        mode = r.mode
        value = {"every": r.every, "indices": r.indices, "spacing": r.spacing, "count": r.count}.get(mode)
        if mode == "mask_file":
            mode, value = (
                "mask",
                read_mask(r.mask_file, self.surface.body_count, self.job.where("coats", i, "roots", "mask_file")),
            )
        if mode == "indices":
            self._check_vertices(value, i, "roots")
        region = r.region
        if region is not None and region.indices:
            self._check_vertices(region.indices, i, "roots")
        return Roots(
            mode,
            value,
            region=tuple(region.indices) if region and region.indices else None,
            centre=region.near if region else None,
            radius=region.radius if region else None,
        )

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
    #: ``(F, 3, 2)`` uv per corner of ``faces`` (the shot's, when a material has a colour map), or None
    texcoords: np.ndarray | None = None
    #: per coat, the level of each generated feather (:data:`farmcoat.lod.LEVELS`), or None for a
    #: coat without ``render.lod`` (empty: none has)
    levels: list = field(default_factory=list)

    def coat(self) -> Coat:
        return Coat.concatenate([g.coat() for g in self.grown])

    @property
    def counts(self) -> dict:
        """Feathers generated and placed (before camera culling) per coat."""
        return {g.spec.name: {"generated": len(g.roots), "placed": g.placed} for g in self.grown}


def _cull_for(shot: Shot, frame: int):
    """The camera-visibility cull of a frame, or None when the job wants the full coat."""
    render = shot.job.render
    if render is None or not render.visible_only:
        return None
    camera = shot.camera(frame)
    # Everything seen lies in the body's box grown by its feathers (a quarter of its diagonal, or the
    # coat's largest sphere), no deeper than the (opaque) body; feathers that can shadow it through any
    # light are kept too.
    V = shot.body.vertices_at(frame)
    lo, hi = V.min(axis=0), V.max(axis=0)
    diagonal = float(np.linalg.norm(hi - lo))

    def cull(centres, radii):
        grow = max(0.1 * diagonal, 2.0 * float(np.max(radii, initial=0.0)))
        bounds = np.stack([lo - grow, hi + grow])
        return spheres_casting_into_frustum(
            camera,
            render.width,
            render.height,
            centres,
            radii,
            render.lights,
            margin=render.visible_margin,
            bounds=bounds,
            occluder=(V, shot.body.faces),
        )

    return cull


def frame_coat(shot: Shot | Job, frame: int, roots: list | None = None) -> FrameCoats:
    """Every coat of the job at ``frame``, computed from the job alone (no other frame's state).

    ``roots`` (one array of surface root indices per coat, e.g. ``[g.roots for g in
    other.grown]``) grows exactly those feathers, bypassing the camera cull: a neighbour frame
    computed for another frame's kept feathers then has the same vertex order (motion vectors)."""
    if isinstance(shot, Job):
        shot = Shot(shot, frames=[frame])
    job = shot.job
    if roots is not None and len(roots) != len(job.coats):
        raise FarmcoatError(f"frame {frame}: roots: {len(roots)} root lists for {len(job.coats)} coats")
    V = shot.body.vertices_at(frame)
    F = shot.body.faces
    surface = shot.surface.moved(V)
    cull = _cull_for(shot, frame) if roots is None else None
    out = FrameCoats(frame, V, F, texcoords=shot.texcoords)
    for i in range(len(job.coats)):
        try:
            chosen = None if roots is None else np.asarray(roots[i], dtype=np.int64)
            out.grown.append(shot.grow_coat(i, frame, V, surface, roots=chosen, cull=cull))
            levels = shot.lod_levels(i)
            out.levels.append(None if levels is None else levels[out.grown[-1].roots])
        except FarmcoatError as exc:
            raise job.error(f"frame {frame}: {exc}", "coats", i) from None
    return out


def describe(shot: Shot) -> str:
    """A job's frames, body and per coat: template, placement and the feather count at rest."""
    job, body = shot.job, shot.body
    span = "static" if body.frame_range is None else f"animation frames {body.frame_range[0]}..{body.frame_range[1]}"
    lines = [
        f"job {job.name}: frames {format_frames(shot.frames)} ({len(shot.frames)}) at {job.fps:g} fps",
        f"body: {job.body.mesh.name}, {len(body.rest_vertices)} vertices, {len(shot.surface.vertices)} welded, "
        f"{len(body.faces)} faces, {span}",
    ]
    for i, coat in enumerate(job.coats):
        roots = shot.root_indices[i]
        tpl = shot.templates[i]
        where = " within a region" if shot.roots[i].region is not None or shot.roots[i].centre is not None else ""
        # A levels coat's max_stem and untangle leave feathers out when the shot is planned (not here).
        left_out = [f"max_stem {coat.max_stem:g}"] if coat.max_stem is not None else []
        left_out += ["untangle"] if coat.untangle else []
        verb = "leave" if len(left_out) > 1 else "leaves"
        fewer = f", less those {' and '.join(left_out)} {verb} out" if left_out else ""
        lines.append(
            f"coat {coat.name}: {tpl.name} ({len(tpl.vertices)} vertices), roots {shot.roots[i].mode}{where}: "
            f"{len(roots)} feathers, {len(roots) * len(tpl.vertices)} vertices, {len(coat.keys)} keys, "
            f"deform {coat.deform}{fewer}"
        )
    if job.render is not None:
        r = job.render
        lines.append(
            f"render: {r.renderer} {r.width}x{r.height} {r.spp} spp, variant {r.variant}"
            f"{', visible only' if r.visible_only else ''}"
        )
    lines.append(f"output: {job.output}")
    return "\n".join(lines)
