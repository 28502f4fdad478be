"""The shot plan: what is decided once for a whole shot, computed once and shared by every frame.

Some of a coat's choices are global to the shot: where its feathers are placed, a ``deform:
levels`` plan (slots, heights, the feathers ``max_stem`` and ``untangle`` leave out) and the level
of detail of each feather (``render.lod``). They are discrete, so the last bits of the arithmetic
that made them can flip them; two farm nodes that each decided for themselves could render
different feathers in consecutive frames. So they are an artefact of the shot, like a baked groom:

* :meth:`ShotPlan.build` makes them from a :class:`~farmcoat.pipeline.Shot` (the job, loaded);
* :func:`shared_plan` keeps them in the run directory, ``OUT/plan/KEY.npz``, content-addressed by
  :func:`plan_key` (the job's hash, which covers every file it reads, and farmcoat's code), written
  atomically by the first process under a lock while the others wait, then loaded by every frame;
* the manifest records the plan's ``digest`` (a SHA-256 of its arrays): a frame whose loaded plan
  has another digest refuses to render.

A frame then reads job -> plan -> frame: :meth:`Shot.adopt <farmcoat.pipeline.Shot.adopt>` hands
the plan to the shot, and nothing of it is computed again.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .diskcache import cached_arrays
from .errors import FarmcoatError
from .levels import LevelPlan
from .pipeline import Shot, code_digest
from .rundir import PLAN_FOLDER

__all__ = ["PLAN_FOLDER", "ShotPlan", "check_recorded", "plan_key", "plan_path", "shared_plan"]


def plan_key(shot: Shot) -> str:
    """What a shot's plan is a function of, as a digest: the job's hash (its settings and every file
    it reads) and farmcoat's code. The same on every machine of the farm."""
    return hashlib.sha256(f"shot-plan:{shot.hash}:{code_digest()}".encode()).hexdigest()


def _names(shot: Shot) -> list[str]:
    """The names of a shot's plan arrays (:meth:`ShotPlan.to_arrays`), known before it is built."""
    names = []
    for i, coat in enumerate(shot.job.coats):
        names += [f"c{i}.placed", f"c{i}.roots"]
        if coat.deform == "levels":
            names += [f"c{i}.levels.{name}" for name in LevelPlan.array_names()]
        if shot.job.render is not None and coat.name in shot.job.render.lod:
            names.append(f"c{i}.lod")
    return names


def digest_arrays(arrays: dict[str, np.ndarray]) -> str:
    """A SHA-256 of named arrays, in name order: names, dtypes, shapes and bytes."""
    digest = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        digest.update(repr((name, a.dtype.str, a.shape)).encode())
        digest.update(a.reshape(-1).view(np.uint8).data)
    return digest.hexdigest()


@dataclass
class ShotPlan:
    """A shot's global choices, per coat (in the job's order): ``placed``, the surface vertices its
    placement chose; ``roots``, those that grow feathers (less what a levels plan leaves out);
    ``levels``, the :class:`~farmcoat.levels.LevelPlan` of a ``deform: levels`` coat (else None);
    ``lod``, the level of the feather at each surface vertex for a coat with ``render.lod`` (else
    None). ``key`` is :func:`plan_key`; ``digest`` the SHA-256 of its arrays; ``seconds`` the time
    it took to build (0 when loaded); ``path`` the file it is kept in (None: not kept)."""

    key: str
    placed: list[np.ndarray]
    roots: list[np.ndarray]
    levels: list[LevelPlan | None]
    lod: list[np.ndarray | None]
    digest: str = ""
    seconds: float = 0.0
    path: Path | None = None

    @classmethod
    def build(cls, shot: Shot) -> ShotPlan:
        """Decide the shot's global choices (each coat's levels plan built as
        :meth:`Shot.plan <farmcoat.pipeline.Shot.plan>` builds it)."""
        started = time.perf_counter()
        n = len(shot.job.coats)
        plan = cls(
            plan_key(shot),
            [np.asarray(shot.root_indices[i], np.int64) for i in range(n)],
            [np.asarray(shot.coat_roots(i), np.int64) for i in range(n)],
            [shot.plan(i) for i in range(n)],
            [shot.lod_levels(i) for i in range(n)],
        )
        plan.digest = digest_arrays(plan.to_arrays())
        plan.seconds = time.perf_counter() - started
        return plan

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The plan as named arrays (see :func:`_names`)."""
        out: dict[str, np.ndarray] = {}
        for i, (placed, roots, levels, lod) in enumerate(zip(self.placed, self.roots, self.levels, self.lod)):
            out[f"c{i}.placed"], out[f"c{i}.roots"] = placed, roots
            if levels is not None:
                out.update({f"c{i}.levels.{name}": a for name, a in levels.to_arrays().items()})
            if lod is not None:
                out[f"c{i}.lod"] = lod
        return out

    @classmethod
    def from_arrays(cls, key: str, arrays: dict[str, np.ndarray], coats: int) -> ShotPlan:
        """The plan of ``coats`` coats stored as :meth:`to_arrays` made it."""
        levels: list[LevelPlan | None] = []
        for i in range(coats):
            prefix = f"c{i}.levels."
            own = {name.removeprefix(prefix): a for name, a in arrays.items() if name.startswith(prefix)}
            levels.append(LevelPlan.from_arrays(own) if own else None)
        return cls(
            key,
            [arrays[f"c{i}.placed"] for i in range(coats)],
            [arrays[f"c{i}.roots"] for i in range(coats)],
            levels,
            [arrays.get(f"c{i}.lod") for i in range(coats)],
            digest=digest_arrays(arrays),
        )

    def record(self, shot: Shot) -> dict[str, Any]:
        """What the manifest records of the plan: key, digest and each coat's feathers placed and kept."""
        return {
            "key": self.key,
            "digest": self.digest,
            "feathers": {
                coat.name: {"placed": len(placed), "kept": len(roots)}
                for coat, placed, roots in zip(shot.job.coats, self.placed, self.roots)
            },
        }

    def describe(self, shot: Shot, path: Path | None = None) -> str:
        """Lines for ``farmcoat plan``: per coat, feathers placed and kept; the time and the digest."""
        lines = []
        for coat, placed, roots in zip(shot.job.coats, self.placed, self.roots):
            left = len(placed) - len(roots)
            lines.append(
                f"coat {coat.name}: {len(roots)} feathers kept of {len(placed)} placed"
                + (f" ({left} left out by deform: levels)" if left else "")
            )
        how = f"built in {self.seconds:.2f} s" if self.seconds else "loaded"
        lines.append(f"plan {self.digest[:16]} {how}" + (f": {path}" if path is not None else ""))
        return "\n".join(lines)


def plan_path(folder: Path, shot: Shot) -> Path:
    """Where :func:`shared_plan` keeps the shot's plan in ``folder``."""
    return folder / f"shot-{plan_key(shot)}.npz"


def shared_plan(shot: Shot, folder: Path) -> ShotPlan:
    """The shot's plan kept in ``folder`` (a run's ``plan/``): loaded when there, else built and
    written atomically by this process while any other that needs it waits on its lock; handed to
    the shot (:meth:`Shot.adopt <farmcoat.pipeline.Shot.adopt>`)."""
    key = plan_key(shot)
    built: list[ShotPlan] = []

    def build() -> dict[str, np.ndarray]:
        built.append(ShotPlan.build(shot))
        return built[0].to_arrays()

    arrays = cached_arrays(f"shot-{key}", build, _names(shot), folder=folder)
    plan = built[0] if built else ShotPlan.from_arrays(key, arrays, len(shot.job.coats))
    plan.path = plan_path(folder, shot)
    shot.adopt(plan)
    return plan


def check_recorded(plan: ShotPlan, recorded: Any) -> None:
    """Refuse (FarmcoatError) a plan whose digest is not the one the manifest records for its key
    (``recorded``: the manifest's ``plan``): the run's frames were grown from another plan."""
    if isinstance(recorded, dict) and recorded.get("key") == plan.key and recorded.get("digest") != plan.digest:
        raise FarmcoatError(
            f"{plan.path}: digest: the shot plan is {plan.digest[:16]}, the manifest's is "
            f"{str(recorded.get('digest'))[:16]}: the run's frames were grown from another plan "
            "(remove the run's plan/ folder and render again with --force)"
        )
