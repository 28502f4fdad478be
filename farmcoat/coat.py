"""Growing coats on a body: the prepared surface, root placement, the assembled coat mesh.

A :class:`Surface` is the body as the coat sees it: seams welded (one feather per welded position),
isolated vertices dropped, area-weighted normals. User-facing vertex indices (keys, explicit root
lists, masks) always refer to the body mesh as loaded; the surface maps them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import FarmcoatError
from .feather import Template, deform, rigid
from .field import VectorField
from .fileio import atomic_path
from .geometry import area_weighted_normals, check_mesh, referenced, weld
from .orient import orientation_field


class Surface:
    """A body mesh prepared for coats (vertices ``(W,3)``, faces, unit ``normals``).

    ``index`` maps each body vertex to its surface vertex (-1 for isolated vertices) and
    ``original`` each surface vertex to the lowest body vertex at its position. ``rest_vertices``
    stay those the surface was made from when it is :meth:`moved`: placement uses them, so a
    feather stays on its vertex however the body moves.
    """

    def __init__(self, vertices, faces, name: str = "mesh"):
        V, F = check_mesh(vertices, faces, name)
        w = weld(V, F)
        used = np.flatnonzero(referenced(w.faces, len(w.vertices)))
        renum = np.full(len(w.vertices), -1, dtype=np.int64)
        renum[used] = np.arange(len(used))
        self.name = name
        self.body_count = len(V)
        self.vertices = w.vertices[used]
        self.faces = renum[w.faces]
        self.index = renum[w.index]
        self.original = w.first[used]
        self.normals = area_weighted_normals(self.vertices, self.faces)
        self.rest_vertices = self.vertices

    def surface_indices(self, body_indices, what: str = "vertex") -> np.ndarray:
        """Body vertex indices -> surface indices, rejecting out-of-range and isolated vertices."""
        idx = np.asarray(body_indices, dtype=np.int64).reshape(-1)
        out = (idx < 0) | (idx >= self.body_count)
        if out.any():
            raise FarmcoatError(f"{self.name}: {what} {int(idx[out][0])} is out of range 0..{self.body_count - 1}")
        mapped = self.index[idx]
        if (mapped < 0).any():
            raise FarmcoatError(f"{self.name}: {what} {int(idx[mapped < 0][0])} belongs to no face")
        return mapped

    def vertex_uv(self, texcoords) -> np.ndarray:
        """``(W, 2)``: one uv per surface vertex from ``texcoords``, ``(F, 3, 2)`` per corner of the
        body's faces. A vertex on a UV seam has several; it takes that of its first corner in face
        order, so the choice is fixed by the mesh alone."""
        uv = np.asarray(texcoords, dtype=np.float64)
        if uv.shape != (len(self.faces), 3, 2):
            raise FarmcoatError(f"{self.name}: texcoords: shape {uv.shape} is not ({len(self.faces)}, 3, 2)")
        _, first = np.unique(self.faces.reshape(-1), return_index=True)  # every surface vertex has a face
        return uv.reshape(-1, 2)[first]

    def body_normals(self) -> np.ndarray:
        """The unit normals per body vertex (zero for isolated vertices)."""
        return np.where(self.index[:, None] >= 0, self.normals[self.index], 0.0)

    def moved(self, vertices) -> Surface:
        """The same surface with the body's vertices moved (same topology), normals recomputed."""
        out = object.__new__(Surface)
        out.__dict__.update(self.__dict__)
        V = np.asarray(vertices, dtype=np.float64)
        if V.shape != (self.body_count, 3):
            raise FarmcoatError(f"{self.name}: expected {self.body_count} vertices, got {V.shape[0]}")
        out.vertices = V[self.original]
        out.normals = area_weighted_normals(out.vertices, out.faces)
        return out


# -- placement ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Roots:
    """Which surface vertices grow a feather.

    ``mode``: ``all``, ``every`` (every k-th vertex), ``indices`` (body vertex indices), ``mask`` (a
    boolean per body vertex), ``spacing`` (greedy thinning: no two roots closer than ``value``) or
    ``count`` (farthest-point sampling of ``value`` roots). ``region`` (body vertex indices) or
    ``centre`` + ``radius`` restrict the result to a subset. Every mode is deterministic and works on
    the rest pose, so the same vertices grow feathers at every frame.
    """

    mode: str = "all"
    value: object = None
    region: tuple | None = None
    centre: tuple | None = None
    radius: float | None = None

    @classmethod
    def thinned(cls, every=None, spacing=None, count=None) -> Roots:
        """All vertices, or one of the thinning modes (at most one may be given)."""
        given = {k: v for k, v in (("every", every), ("spacing", spacing), ("count", count)) if v is not None}
        if len(given) > 1:
            raise FarmcoatError(f"roots: choose one of every, spacing or count, not {' and '.join(given)}")
        return cls(*next(iter(given.items()))) if given else cls()

    def select(self, surface: Surface) -> np.ndarray:
        n = len(surface.vertices)
        if self.mode == "all":
            roots = np.arange(n)
        elif self.mode == "every":
            roots = np.arange(0, n, _positive_int(self.value, "roots.every"))
        elif self.mode == "indices":
            roots = np.unique(surface.surface_indices(self.value, "root vertex"))
        elif self.mode == "mask":
            mask = np.asarray(self.value).reshape(-1)
            if mask.shape != (surface.body_count,):
                raise FarmcoatError(
                    f"roots.mask: needs one value per body vertex ({surface.body_count}), got {mask.size}"
                )
            hit = np.flatnonzero(mask.astype(bool))
            roots = np.unique(surface.index[hit][surface.index[hit] >= 0])
        elif self.mode == "spacing":
            roots = thin_by_spacing(surface.rest_vertices, _positive_float(self.value, "roots.spacing"))
        elif self.mode == "count":
            roots = farthest_points(surface.rest_vertices, _positive_int(self.value, "roots.count"))
        else:
            raise FarmcoatError(
                f"roots: unknown mode {self.mode!r} (choose all, every, indices, mask, spacing or count)"
            )
        return roots[self.in_region(surface, roots)]

    def in_region(self, surface: Surface, roots: np.ndarray) -> np.ndarray:
        """(len(roots),) bool: which of the surface vertices ``roots`` lie in the region (all without one)."""
        keep = np.ones(len(roots), dtype=bool)
        if self.region is not None:
            allowed = np.zeros(len(surface.vertices), dtype=bool)
            allowed[surface.surface_indices(self.region, "region vertex")] = True
            keep &= allowed[roots]
        if self.centre is not None:
            radius = _positive_float(self.radius, "roots.region.radius")
            keep &= np.linalg.norm(surface.rest_vertices[roots] - np.asarray(self.centre, float), axis=1) <= radius
        return keep


def _positive_int(value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise FarmcoatError(f"{what}: must be an integer >= 1, got {value!r}")
    return int(value)


def _positive_float(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise FarmcoatError(f"{what}: must be a number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise FarmcoatError(f"{what}: must be > 0, got {value!r}")
    return v


def thin_by_spacing(points: np.ndarray, spacing: float) -> np.ndarray:
    """Greedy thinning in index order: keep a point unless an earlier kept point is within ``spacing``."""
    from scipy.spatial import cKDTree  # here, not at the top: a frame without spacing never loads it

    pairs = cKDTree(points).query_pairs(spacing, output_type="ndarray")
    # For each point, its lower-index neighbours; it is kept if none of them was kept.
    lo, hi = np.sort(pairs, axis=1).T if len(pairs) else (np.empty(0, int), np.empty(0, int))
    order = np.argsort(hi, kind="stable")
    lo, hi = lo[order], hi[order]
    starts = np.searchsorted(hi, np.arange(len(points) + 1))
    kept = np.zeros(len(points), dtype=bool)
    for i in range(len(points)):
        kept[i] = not kept[lo[starts[i] : starts[i + 1]]].any()
    return np.flatnonzero(kept)


def farthest_points(points: np.ndarray, count: int) -> np.ndarray:
    """Farthest-point sampling of ``count`` points starting from index 0 (ties: lowest index)."""
    count = min(count, len(points))
    chosen = np.empty(count, dtype=np.int64)
    dist = np.full(len(points), np.inf)
    current = 0
    for i in range(count):
        chosen[i] = current
        diff = points - points[current]
        np.minimum(dist, np.einsum("ij,ij->i", diff, diff), out=dist)
        current = int(np.argmax(dist))
    return np.sort(chosen)


# -- one coat -------------------------------------------------------------------------------------
@dataclass
class CoatInputs:
    """Everything that defines one coat on a body (FIELD.md's inputs plus placement)."""

    template: Template
    key_vertices: np.ndarray
    key_vectors: np.ndarray
    n1: float = 0.5
    n2: float = 1.0
    k1: float = 8.0
    k2: float = 8.0
    b: float = 0.01
    neighbours: int = 10
    cutoff: str = "hard"
    roots: Roots = field(default_factory=Roots)
    scale: float = 1.0
    orientation: str = "heat"
    deform: str = "field"
    name: str = "coat"


@dataclass
class GrownCoat:
    """A coat's intermediate state (for previews and culling) and its feathers (M,J,3).

    ``placed`` counts the feathers of the full placement; ``ids`` (M,) gives each generated feather
    its index in it, so a feather keeps its id (and its colour) whether or not others are culled.
    """

    spec: CoatInputs
    surface: Surface
    tangents: np.ndarray
    scales: np.ndarray
    field: VectorField
    roots: np.ndarray
    feathers: np.ndarray
    placed: int
    ids: np.ndarray

    def coat(self) -> Coat:
        return Coat.from_feathers(
            self.feathers, self.spec.template, names=[self.spec.name], ids=self.ids, placed=self.placed
        )

    def write_arrows(self, path) -> Path:
        """The orientation field as arrows of length s (times the coat's scale), one per vertex."""
        from .guides import write_arrows

        s = self.surface
        return write_arrows(path, s.vertices, self.tangents, s.normals, self.scales * float(self.spec.scale))

    def write_field_lines(self, path, step: float | None = None, count: int = 20) -> Path:
        """Field lines from the roots (Algorithm 1) as OBJ polylines; ``step`` defaults to a tenth
        of the mean feather size."""
        from .guides import write_polylines

        if step is None:
            step = float(self.scales[self.roots].mean() * float(self.spec.scale)) / 10 if len(self.roots) else 1.0
        return write_polylines(path, self.field.trace(self.surface.vertices[self.roots], step, count))


def surface_orientation(surface: Surface, spec: CoatInputs) -> tuple[np.ndarray, np.ndarray]:
    """The orientation field (T, s) of a coat on ``surface``, from its key vectors."""
    keys = surface.surface_indices(spec.key_vertices, "key vertex")
    return orientation_field(surface.vertices, surface.faces, keys, spec.key_vectors, method=spec.orientation)


def orient_surface(surface: Surface, spec: CoatInputs) -> tuple[np.ndarray, np.ndarray, VectorField]:
    """The orientation field (T, s) of a coat on ``surface`` and the vector field built from it."""
    T, s = surface_orientation(surface, spec)
    vf = VectorField(
        surface.vertices, surface.normals, T, spec.n1, spec.n2, spec.k1, spec.k2, spec.b, spec.neighbours, spec.cutoff
    )
    return T, s, vf


def grow(surface: Surface, spec: CoatInputs, roots=None, cull=None, plan=None, state=0) -> GrownCoat:
    """Grow one coat: orientation field, vector field, placement and deformation.

    ``roots`` (surface indices) are the spec's placement, computed once for an animation since it
    only depends on the rest pose (default: ``spec.roots.select(surface)``).
    ``cull(centres (M,3), radii (M,)) -> keep (M,) bool``, when given, drops feathers before they are
    deformed, from the bounding sphere of FIELD.md (e.g. those outside the camera's view).
    ``plan`` (``deform: levels``): the shot's :class:`farmcoat.levels.LevelPlan`, built once on the
    rest pose; when None it is built here, taking ``surface`` as the rest pose. ``state``: the
    frame's key state in it (:func:`farmcoat.levels.levels_deform`).
    """
    if spec.deform not in ("field", "rigid", "levels"):
        raise FarmcoatError(f"deform: unknown mode {spec.deform!r} (choose field, rigid or levels)")
    T, s, vf = orient_surface(surface, spec)
    roots = spec.roots.select(surface) if roots is None else np.asarray(roots, dtype=np.int64)
    placed = len(roots)
    scales = s * float(spec.scale)
    ids = np.arange(placed)
    if spec.deform == "levels" and plan is None:
        from .levels import LevelPlan

        plan = LevelPlan.build(surface.vertices, surface.faces, surface.normals, T, scales, roots, spec.template)
    if cull is not None:
        radii = plan.radii(surface.vertices, roots) if spec.deform == "levels" else scales[roots] * spec.template.radius
        ids = np.flatnonzero(cull(surface.vertices[roots], radii))
        roots = roots[ids]
    if spec.deform == "levels":
        from .levels import levels_deform

        feathers = levels_deform(vf, spec.template, roots, scales, plan, surface.vertices, surface.faces, state)
    else:
        feathers = (deform if spec.deform == "field" else rigid)(vf, spec.template, roots, scales)
    return GrownCoat(spec, surface, T, s, vf, roots, feathers, placed, ids)


# -- the assembled mesh ---------------------------------------------------------------------------
@dataclass
class Coat:
    """A coat as one triangle mesh: ``vertices`` (V,3), ``faces`` (F,3), ``feather_id`` (F,) and
    ``coat_id`` (F,) per face (an index into ``names``). Feather ids number the full placement
    (``id_count`` of them), so culled coats keep the ids the full coat has."""

    vertices: np.ndarray
    faces: np.ndarray
    feather_id: np.ndarray
    coat_id: np.ndarray
    names: list
    id_count: int = 0

    @classmethod
    def from_feathers(
        cls, feathers: np.ndarray, template: Template, names=("coat",), ids=None, placed: int | None = None
    ) -> Coat:
        """FIELD.md's output order: feathers in root order, template faces offset per feather.

        ``ids`` (M,) are the feathers' ids (default 0..M-1) out of ``placed`` (default M)."""
        M, J = feathers.shape[:2]
        ids = np.arange(M) if ids is None else np.asarray(ids, dtype=np.int64)
        tri = template.faces
        faces = (tri[None, :, :] + (J * np.arange(M))[:, None, None]).reshape(-1, 3)
        fid = np.repeat(ids, len(tri))
        return cls(
            feathers.reshape(-1, 3),
            faces,
            fid,
            np.zeros(len(faces), dtype=np.int64),
            list(names),
            M if placed is None else int(placed),
        )

    @classmethod
    def concatenate(cls, coats: list) -> Coat:
        """Several coats as one mesh; each coat's ids are offset by the id counts before it."""
        vo = fo = 0
        parts = ([], [], [], [])
        names = []
        for coat in coats:
            parts[0].append(coat.vertices)
            parts[1].append(coat.faces + vo)
            parts[2].append(coat.feather_id + fo)
            parts[3].append(coat.coat_id + len(names))
            names += coat.names
            vo += len(coat.vertices)
            fo += coat.id_count
        if not coats:
            return cls(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), [])
        return cls(*(np.concatenate(p) for p in parts), names, fo)

    def trimesh(self):
        import trimesh

        mesh = trimesh.Trimesh(self.vertices, self.faces, process=False)
        mesh.face_attributes["feather_id"] = self.feather_id
        mesh.face_attributes["coat_id"] = self.coat_id
        return mesh

    def save(self, path) -> Path:
        """Write the coat (PLY keeps feather_id and coat_id per face; OBJ, GLB and STL too) atomically."""
        path = Path(path)
        ext = path.suffix.lower().lstrip(".")
        if ext not in ("ply", "obj", "glb", "gltf", "stl", "off"):
            raise FarmcoatError(f"{path}: unsupported coat format .{ext} (use .ply, .obj, .glb, .stl or .off)")
        with atomic_path(path) as tmp:
            self.trimesh().export(str(tmp), file_type=ext)
        return path
