"""The vector field around the body (FIELD.md, equations 1 to 3), its frames and its field lines.

``VectorField`` buckets the body's vertices in a grid once, then answers many queries: ``evaluate``
(F and G), ``frames`` (rows g, f, n), ``directions`` and ``trace`` (field lines). Each query runs in
compiled kernels (:mod:`farmcoat._kernels`, numba): an exact K-nearest search fused with the sums and
the frame, one point at a time in parallel, so memory is just the output and results do not depend on
the thread count. ``FARMCOAT_THREADS`` limits the threads (for worker processes sharing a machine).

``cutoff="smooth"`` is a mode beside FIELD.md's exact sums (``"hard"``, the default): the K+1 nearest
are found and each of the K nearest terms is weighted by ``(1 - (d_i / R)^2)^2``, R the distance of
the (K+1)-th, so a vertex entering or leaving the K nearest weighs 0 as it does and F and G are
continuous in p (with ``K >= N`` nothing is cut and the two modes agree).
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import FarmcoatError
from .geometry import bounding_diagonal

#: The field's modes where the K nearest set changes: FIELD.md's exact sums, or the smooth cut-off.
CUTOFFS = ("hard", "smooth")


def _compiled() -> ModuleType:
    """The compiled kernels; numba takes ~0.4 s to import, so it loads with the first field rather
    than with ``import farmcoat``."""
    from . import _kernels

    return _kernels


def _check_parameters(
    n1: float, n2: float, k1: float, k2: float, b: float, neighbours: int
) -> tuple[float, float, float, float, float, int]:
    values = {"n1": n1, "n2": n2, "k1": k1, "k2": k2, "b": b}
    for name, value in values.items():
        try:
            values[name] = float(value)
        except (TypeError, ValueError):
            raise FarmcoatError(f"field parameter {name}: must be a number, got {value!r}") from None
        if not np.isfinite(values[name]):
            raise FarmcoatError(f"field parameter {name}: must be finite, got {value!r}")
    if values["n2"] <= 0:
        raise FarmcoatError(f"field parameter n2: the cut-over distance must be > 0, got {n2!r}")
    for name in ("k1", "k2"):
        if values[name] < 0:
            raise FarmcoatError(f"field parameter {name}: the decay exponent must be >= 0, got {values[name]!r}")
    if isinstance(neighbours, bool) or not float(neighbours).is_integer() or neighbours < 1:
        raise FarmcoatError(f"field parameter neighbours: must be an integer >= 1, got {neighbours!r}")
    return values["n1"], values["n2"], values["k1"], values["k2"], values["b"], int(neighbours)


class VectorField:
    """The field of FIELD.md built from body vertices ``V``, unit normals ``N`` and unit tangents ``T``.

    Parameters follow the paper: ``n1`` repulsion at the surface, ``n2`` cut-over distance, ``k1`` and
    ``k2`` decay of the normal and tangent terms, ``b`` the weight of the normal term in G, and
    ``neighbours`` (K) the number of nearest vertices summed (``K >= len(V)`` sums all of them).
    ``cutoff``: ``"hard"`` (FIELD.md) or ``"smooth"`` (the K nearest tapered to 0 at the (K+1)-th
    nearest distance; see the module's docstring).
    """

    def __init__(
        self,
        V: ArrayLike,
        N: ArrayLike,
        T: ArrayLike,
        n1: float,
        n2: float,
        k1: float,
        k2: float,
        b: float,
        neighbours: int = 10,
        cutoff: str = "hard",
    ) -> None:
        self.V = np.ascontiguousarray(V, dtype=np.float64)
        self.N = np.ascontiguousarray(N, dtype=np.float64)
        self.T = np.ascontiguousarray(T, dtype=np.float64)
        if not (self.V.ndim == 2 and self.V.shape[1] == 3 and len(self.V) > 0):
            raise FarmcoatError(f"field: vertices must be a non-empty (N, 3) array, got shape {self.V.shape}")
        if self.N.shape != self.V.shape or self.T.shape != self.V.shape:
            raise FarmcoatError(
                f"field: normals {self.N.shape} and tangents {self.T.shape} must match vertices {self.V.shape}"
            )
        for name, array in (("vertices", self.V), ("normals", self.N), ("tangents", self.T)):
            if not np.isfinite(array).all():
                raise FarmcoatError(f"field: {(~np.isfinite(array).all(axis=1)).sum()} {name} are NaN or infinite")
        self.n1, self.n2, self.k1, self.k2, self.b, self.neighbours = _check_parameters(n1, n2, k1, k2, b, neighbours)
        self.U = np.cross(self.T, self.N)
        self.eps = 1e-7 * bounding_diagonal(self.V)
        if not self.eps > 0:
            raise FarmcoatError("field: the vertices are all at one point (bounding box diagonal 0)")
        if cutoff not in CUTOFFS:
            raise FarmcoatError(f"field parameter cutoff: unknown {cutoff!r} (choose {' or '.join(CUTOFFS)})")
        self.cutoff = cutoff
        self.K = min(self.neighbours, len(self.V))
        # Smooth: the kernels search one more than they sum (its weight is 0); K == N has no cut.
        smooth = cutoff == "smooth" and self.K < len(self.V)
        searched = self.K + 1 if smooth else self.K
        self._grid = _compiled().build_grid(
            self.V, self.N, self.T, self.U, searched, self.n1, self.n2, self.k1, self.k2, self.b, self.eps, smooth
        )

    def _points(self, P: ArrayLike) -> NDArray[np.float64]:
        Q = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
        if not np.isfinite(Q).all():
            raise FarmcoatError(f"field: {(~np.isfinite(Q).all(axis=1)).sum()} query points are NaN or infinite")
        return Q

    def _run(self, P: ArrayLike, mode: int) -> NDArray[np.float64]:
        """The kernel's rows (M, width) for ``mode`` at points ``P``."""
        Q = self._points(P)
        kernels = _compiled()
        out = np.empty((len(Q), kernels.WIDTH[mode]))
        with kernels.threads():
            kernels.field_kernel(Q, mode, out, self._grid)
        return out

    # -- neighbours ---------------------------------------------------------------------------
    def nearest(self, P: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The K nearest vertices of each point, ``(index (M,K), distance (M,K))``, nearest first.

        Ties are broken by the lower vertex index, so the choice is exact and reproducible.
        """
        Q = self._points(P)
        if self.K == len(self.V):
            return self._all_sorted(Q)
        # The grid's K: one more in the smooth mode, whose first K are the K nearest.
        index = np.empty((len(Q), self._grid.K), dtype=np.int64)
        dist = np.empty((len(Q), self._grid.K))
        with _compiled().threads():
            _compiled().nearest_kernel(Q, index, dist, self._grid)
        return index[:, : self.K], dist[:, : self.K]

    def _all_sorted(self, P: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """K == N: every vertex, sorted by (distance, index), a bounded number of rows at a time."""
        index = np.empty((len(P), self.K), dtype=np.int64)
        dist = np.empty((len(P), self.K))
        rows = max(1, (1 << 20) // len(self.V))
        for s in range(0, len(P), rows):
            diff = P[s : s + rows, None, :] - self.V[None, :, :]
            d = np.sqrt((diff * diff).sum(axis=-1))
            # Columns are in index order, so a stable sort breaks ties by the lower index.
            index[s : s + rows] = np.argsort(d, axis=1, kind="stable")
            dist[s : s + rows] = np.take_along_axis(d, index[s : s + rows], axis=1)
        return index, dist

    # -- equations (1) to (3) and frames --------------------------------------------------------
    def evaluate(self, P: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """F and G (equations 2 and 3) at points ``P`` (M,3), each rescaled per point by one
        positive factor (directions are exact)."""
        out = self._run(P, _compiled().EVALUATE)
        return np.ascontiguousarray(out[:, :3]), np.ascontiguousarray(out[:, 3:])

    def frames(self, P: ArrayLike) -> NDArray[np.float64]:
        """Orthonormal frames (M,3,3) at points ``P``; rows are g (width), f (length), n (thickness)."""
        return self._run(P, _compiled().FRAMES).reshape(-1, 3, 3)

    def directions(self, P: ArrayLike) -> NDArray[np.float64]:
        """Unit length directions f = F/|F| (M,3) at points ``P``."""
        return self._run(P, _compiled().DIRECTIONS)

    def deform_into(
        self,
        out: NDArray[np.float64],
        roots: NDArray[np.int64],
        s: NDArray[np.float64],
        base: int,
        layers: tuple[Any, ...],
    ) -> None:
        """FIELD.md's Algorithm 2 into ``out`` (M,J,3) in one compiled pass, for roots ``roots`` with
        scales ``s``; :func:`farmcoat.feather.deform` validates the arguments and flattens the
        template's layers into ``base`` and ``layers``."""
        with _compiled().threads():
            _compiled().deform_kernel(out, roots, s, base, layers, self._grid)

    # -- field lines (Algorithm 1) --------------------------------------------------------------
    def trace(self, starts: ArrayLike, step: float, count: int, method: str = "euler") -> NDArray[np.float64]:
        """Field lines from ``starts`` (S,3): ``count`` points each, the first being the start.

        ``method="euler"`` is FIELD.md's reference forward-Euler tracer; ``"rk4"`` is the classical
        fourth-order Runge-Kutta integration of the same unit direction field.
        """
        P = np.array(starts, dtype=np.float64).reshape(-1, 3)
        try:
            step = float(step)
        except (TypeError, ValueError):
            raise FarmcoatError(f"trace: step must be a number, got {step!r}") from None
        if not np.isfinite(step):
            raise FarmcoatError(f"trace: step must be finite, got {step!r}")
        if isinstance(count, bool) or not float(count).is_integer() or count < 1:
            raise FarmcoatError(f"trace: count must be an integer >= 1, got {count!r}")
        if method not in ("euler", "rk4"):
            raise FarmcoatError(f"trace: unknown method {method!r} (choose euler or rk4)")
        lines = np.empty((len(P), int(count), 3))
        for i in range(int(count)):
            lines[:, i] = P
            if i + 1 == count:
                break
            if method == "euler":
                P = P + step * self.directions(P)
            else:
                k1 = self.directions(P)
                k2 = self.directions(P + 0.5 * step * k1)
                k3 = self.directions(P + 0.5 * step * k2)
                k4 = self.directions(P + step * k3)
                P = P + step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return lines
