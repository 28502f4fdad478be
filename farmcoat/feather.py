"""Feather templates and their deformation along the field (FIELD.md, Algorithm 2).

A :class:`Template` precomputes its base vertex, its layers and the assigned neighbours of every
vertex; :func:`deform` then places any number of feathers at once, one layer after another, with
every feather and every vertex of a layer in one vectorised step.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import buffers
from .errors import FarmcoatError
from .field import VectorField


@dataclass(frozen=True)
class Layer:
    """One layer after the base: its vertices and, for each, the assigned neighbours it averages.

    ``pairs_child[p]`` is predicted from ``pairs_parent[p]``; pairs are sorted by child so that
    ``starts`` (one per vertex of ``vertices``) delimits each child's group for ``np.add.reduceat``.
    ``parents`` are the distinct parent vertices, whose frames the layer needs, and
    ``pairs_slot[p]`` is the position of ``pairs_parent[p]`` in ``parents``.
    """

    vertices: NDArray[np.int64]
    parents: NDArray[np.int64]
    pairs_child: NDArray[np.int64]
    pairs_parent: NDArray[np.int64]
    pairs_slot: NDArray[np.int64]
    starts: NDArray[np.int64]
    counts: NDArray[np.int64]


def _polygons(faces: NDArray[Any] | Iterable[ArrayLike]) -> list[NDArray[np.int64]]:
    if isinstance(faces, np.ndarray) and faces.ndim == 2:
        return list(faces.astype(np.int64))
    return [np.asarray(f, dtype=np.int64).reshape(-1) for f in faces]


class Template:
    """A feather template: length along +y, width along x, thickness along z.

    ``faces`` may be triangles, quads or any polygons (an (F,k) array or a list of index lists);
    the template's edges are the sides of its polygons. The base vertex is the vertex of smallest y
    (lowest index on ties); every vertex must be reachable from it over edges.

    ``uv`` (J,2), optional: coordinates across the vane for the renderers' patterns (``u`` from
    the outer edge, 0, through the rachis, 0.5, to the inner edge, 1; ``v`` from base 0 to tip 1;
    see :mod:`farmcoat.templates`). They never change :func:`deform` or :func:`rigid`.
    """

    def __init__(
        self,
        vertices: ArrayLike,
        faces: NDArray[Any] | Iterable[ArrayLike],
        name: str = "template",
        uv: ArrayLike | None = None,
    ) -> None:
        self.name = name
        try:
            V = np.array(vertices, dtype=np.float64)
            polys = _polygons(faces)
        except (TypeError, ValueError) as exc:
            raise FarmcoatError(f"{name}: vertices and faces must be numeric ({exc})") from None
        if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
            raise FarmcoatError(f"{name}: vertices must be a non-empty (J, 3) array, got shape {V.shape}")
        if not np.isfinite(V).all():
            bad = int((~np.isfinite(V).all(axis=1)).sum())
            raise FarmcoatError(f"{name}: {bad} template vertices are NaN or infinite")
        if not polys:
            raise FarmcoatError(f"{name}: the template has no faces")
        for i, p in enumerate(polys):
            if len(p) < 3:
                raise FarmcoatError(f"{name}: face {i} has {len(p)} vertices; a face needs at least 3")
            if p.min() < 0 or p.max() >= len(V):
                bad = int(p.max() if p.max() >= len(V) else p.min())
                raise FarmcoatError(f"{name}: face {i} indexes vertex {bad}, outside 0..{len(V) - 1}")
        self.uv: NDArray[np.float64] | None = None
        if uv is not None:
            try:
                uv = np.array(uv, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise FarmcoatError(f"{name}: uv must be numeric ({exc})") from None
            if uv.shape != (len(V), 2) or not np.isfinite(uv).all():
                raise FarmcoatError(
                    f"{name}: uv must be ({len(V)}, 2) finite values, one pair per vertex, got shape {uv.shape}"
                )
            self.uv = uv
        self.vertices = V
        self.polygons = polys
        self.faces = self._triangulate(polys)
        self.edges = self._edges(polys)
        self.base = int(np.lexsort((np.arange(len(V)), V[:, 1]))[0])
        self.layer_of = self._layer_numbers()
        self.layers = self._layers()
        self.reach = self._reach()

    # -- construction ---------------------------------------------------------------------------
    @staticmethod
    def _triangulate(polys: list[NDArray[np.int64]]) -> NDArray[np.int64]:
        tris = [np.stack([np.full(len(p) - 2, p[0]), p[1:-1], p[2:]], axis=1) for p in polys]
        return np.concatenate(tris).astype(np.int64)

    @staticmethod
    def _edges(polys: list[NDArray[np.int64]]) -> NDArray[np.int64]:
        e = np.concatenate([np.stack([p, np.roll(p, -1)], axis=1) for p in polys])
        e = np.sort(e, axis=1)
        e = e[e[:, 0] != e[:, 1]]
        return np.unique(e, axis=0)

    def _layer_numbers(self) -> NDArray[np.int64]:
        n = len(self.vertices)
        layer = np.full(n, -1, dtype=np.int64)
        layer[self.base] = 0
        a, b = self.edges[:, 0], self.edges[:, 1]
        frontier, depth = np.array([self.base]), 0
        while len(frontier):
            on = np.zeros(n, dtype=bool)
            on[frontier] = True
            nxt = np.concatenate([b[on[a]], a[on[b]]])
            nxt = np.unique(nxt[layer[nxt] < 0])
            depth += 1
            layer[nxt] = depth
            frontier = nxt
        unreachable = int((layer < 0).sum())
        if unreachable:
            raise FarmcoatError(
                f"{self.name}: {unreachable} of {n} template vertices are not connected to the base "
                f"vertex {self.base} over mesh edges"
            )
        return layer

    def _layers(self) -> list[Layer]:
        a, b = self.edges[:, 0], self.edges[:, 1]
        # Directed pairs (child, parent) where the parent lies in an earlier layer.
        child = np.concatenate([a, b])
        parent = np.concatenate([b, a])
        keep = self.layer_of[parent] < self.layer_of[child]
        child, parent = child[keep], parent[keep]
        layers = []
        for depth in range(1, int(self.layer_of.max()) + 1):
            sel = self.layer_of[child] == depth
            c, p = child[sel], parent[sel]
            order = np.lexsort((p, c))
            c, p = c[order], p[order]
            verts, starts, counts = np.unique(c, return_index=True, return_counts=True)
            parents, slot = np.unique(p, return_inverse=True)
            layers.append(Layer(verts, parents, c, p, slot.reshape(-1), starts, counts))
        return layers

    def _reach(self) -> NDArray[np.float64]:
        """FIELD.md's bound h_j per vertex: |P_j - v_w| <= s h_j for every field."""
        t = self.vertices
        h = np.zeros(len(t))
        h[self.base] = np.linalg.norm(t[self.base])
        for layer in self.layers:
            cand = h[layer.pairs_parent] + np.linalg.norm(t[layer.pairs_child] - t[layer.pairs_parent], axis=1)
            h[layer.vertices] = np.maximum.reduceat(cand, layer.starts)
        return h

    @property
    def radius(self) -> float:
        """Radius (per unit scale) of a sphere around the root holding every deformed vertex."""
        return float(self.reach.max())

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the template (triangulated) to any mesh format trimesh writes, atomically; an
        ``.obj`` of a template with ``uv`` keeps its polygons and writes the uv as ``vt`` lines
        (one per vertex, in vertex order, so :meth:`load` reads them back)."""
        import trimesh

        from .fileio import atomic_path, atomic_write_text

        path = Path(path)
        if self.uv is not None and path.suffix.lower() == ".obj":
            lines = [f"# farmcoat template {self.name}: {len(self.vertices)} vertices, uv per vertex"]
            lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in self.vertices]
            lines += [f"vt {u:.9g} {v:.9g}" for u, v in self.uv]
            lines += ["f " + " ".join(f"{i + 1}/{i + 1}" for i in p) for p in self.polygons]
            atomic_write_text(path, "\n".join(lines) + "\n")
            return path
        with atomic_path(path) as tmp:
            trimesh.Trimesh(self.vertices, self.faces, process=False).export(
                str(tmp), file_type=path.suffix.lstrip(".").lower()
            )
        return path

    # -- sources ----------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Template:
        """Load a template from any mesh file trimesh reads (vertex order kept as in the file)."""
        import trimesh

        path = Path(path)
        if not path.is_file():
            raise FarmcoatError(f"{path}: template file not found")
        try:
            mesh: Any = trimesh.load(str(path), process=False, force="mesh")
        except Exception as exc:  # noqa: BLE001 (trimesh raises many types for unreadable files)
            raise FarmcoatError(f"{path}: cannot read the template mesh ({type(exc).__name__}: {exc})") from None
        if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
            raise FarmcoatError(f"{path}: the template has no faces")
        uv = getattr(getattr(mesh, "visual", None), "uv", None)
        if uv is not None and len(uv) != len(mesh.vertices):
            uv = None
        return cls(mesh.vertices, mesh.faces, name=str(path), uv=uv)

    @classmethod
    def builtin(cls, name: str) -> Template:
        """A built-in template by name (see :data:`BUILTINS`)."""
        from .templates import BUILTINS

        if name not in BUILTINS:
            raise FarmcoatError(f"template: unknown built-in {name!r} (choose from {', '.join(sorted(BUILTINS))})")
        built = BUILTINS[name]()
        return cls(built[0], built[1], name=f"builtin:{name}", uv=built[2] if len(built) > 2 else None)

    @classmethod
    def from_spec(cls, spec: str, base_dir: str | os.PathLike[str] | None = None) -> Template:
        """``builtin:NAME``, a bare built-in name, or a path (relative to ``base_dir``)."""
        from .templates import BUILTINS

        spec = str(spec)
        if spec.startswith("builtin:"):
            return cls.builtin(spec.split(":", 1)[1])
        if spec in BUILTINS:
            return cls.builtin(spec)
        path = Path(spec)
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        return cls.load(path)


# -- placing feathers -------------------------------------------------------------------------------
def _roots_and_scales(
    field: VectorField, roots: ArrayLike, scale: ArrayLike
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    try:
        roots = np.asarray(roots, dtype=np.int64).reshape(-1)
    except (TypeError, ValueError):
        raise FarmcoatError("roots: must be integer vertex indices") from None
    n = len(field.V)
    if roots.size and (roots.min() < 0 or roots.max() >= n):
        bad = int(roots[(roots < 0) | (roots >= n)][0])
        raise FarmcoatError(f"roots: vertex {bad} is out of range 0..{n - 1}")
    s = np.asarray(scale, dtype=np.float64)
    if s.ndim == 0:
        s = np.full(len(roots), float(s))
    elif s.shape == (n,):
        s = s[roots]
    else:
        raise FarmcoatError(f"scale: must be one number or one per body vertex ({n}), got shape {s.shape}")
    if not np.isfinite(s).all():
        raise FarmcoatError("scale: must be finite")
    return roots, s


def root_frames(field: VectorField, roots: NDArray[np.integer[Any]]) -> NDArray[np.float64]:
    """Root frames R_w (M,3,3) with rows U_w, T_w, N_w."""
    return np.stack([field.U[roots], field.T[roots], field.N[roots]], axis=1)


def rigid(field: VectorField, template: Template, roots: ArrayLike, scale: ArrayLike) -> NDArray[np.float64]:
    """Feathers (M,J,3) laid rigidly on each root's tangent frame (the paper's Figure 4a)."""
    roots, s = _roots_and_scales(field, roots, scale)
    R = root_frames(field, roots)
    return cast(
        "NDArray[np.float64]",
        field.V[roots][:, None, :] + s[:, None, None] * np.einsum("jc,mcd->mjd", template.vertices, R),
    )


def _layer_tables(
    template: Template,
) -> tuple[
    NDArray[np.float64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.float64],
    NDArray[np.int64],
]:
    """The template's base vertex and layers as the flat tables of ``_kernels.deform_kernel``."""
    t, layers = template.vertices, template.layers

    def joined(name: str) -> NDArray[np.int64]:
        return np.concatenate([np.zeros(0, dtype=np.int64)] + [getattr(x, name) for x in layers]).astype(np.int64)

    def offsets(sizes: ArrayLike) -> NDArray[np.int64]:
        return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

    child, parent = joined("pairs_child"), joined("pairs_parent")
    # Each vertex's first assigned neighbour: its search starts from that one's neighbours.
    source = np.full(len(t), -1, dtype=np.int64)
    source[child[::-1]] = parent[::-1]
    return (
        t[template.base].copy(),
        joined("parents"),
        offsets([len(x.parents) for x in layers]),
        joined("vertices"),
        offsets([len(x.vertices) for x in layers]),
        offsets(joined("counts")),
        parent,
        joined("pairs_slot"),
        t[child] - t[parent],
        source,
    )


def deform(field: VectorField, template: Template, roots: ArrayLike, scale: ArrayLike) -> NDArray[np.float64]:
    """Feathers (M,J,3) deformed layer by layer along the field's frames (Algorithm 2); each
    feather runs start to finish in compiled code (``VectorField.deform_into``)."""
    roots, s = _roots_and_scales(field, roots, scale)
    P = buffers.empty((len(roots), len(template.vertices), 3))
    field.deform_into(P, roots, s, template.base, _layer_tables(template))
    return P
