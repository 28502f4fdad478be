"""The vector field around the body (FIELD.md, equations 1 to 3), its frames and its field lines.

``VectorField`` precomputes a k-d tree over the body's vertices, then answers many queries:
``evaluate`` (F and G), ``frames`` (rows g, f, n) and ``trace`` (field lines). Queries are vectorised
over points and processed in chunks so that memory stays bounded for any number of points.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .errors import FarmcoatError
from .geometry import bounding_diagonal

#: Points per chunk: bounds the (chunk, K, 3) temporaries to a few tens of MB.
CHUNK = 1 << 15
#: Extra k-d tree candidates beyond K, so that ties at the K-th distance can be resolved by index.
_EXTRA = 4
#: FIELD.md's threshold for a width direction that is (nearly) parallel to the length direction.
_PARALLEL = 1e-9


def _normalise(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    length = np.sqrt((v * v).sum(axis=-1))
    safe = np.where(length > 0, length, 1.0)
    return v / safe[..., None], length


def _check_parameters(n1, n2, k1, k2, b, neighbours) -> tuple:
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
    """

    def __init__(self, V, N, T, n1, n2, k1, k2, b, neighbours=10):
        self.V = np.ascontiguousarray(V, dtype=np.float64)
        self.N = np.ascontiguousarray(N, dtype=np.float64)
        self.T = np.ascontiguousarray(T, dtype=np.float64)
        if not (self.V.ndim == 2 and self.V.shape[1] == 3 and len(self.V) > 0):
            raise FarmcoatError(f"field: vertices must be a non-empty (N, 3) array, got shape {self.V.shape}")
        if self.N.shape != self.V.shape or self.T.shape != self.V.shape:
            raise FarmcoatError(
                f"field: normals {self.N.shape} and tangents {self.T.shape} must match vertices {self.V.shape}")
        self.n1, self.n2, self.k1, self.k2, self.b, self.neighbours = _check_parameters(
            n1, n2, k1, k2, b, neighbours)
        self.U = np.cross(self.T, self.N)
        self.eps = 1e-7 * bounding_diagonal(self.V)
        self.K = min(self.neighbours, len(self.V))
        self._tree = cKDTree(self.V) if self.K < len(self.V) else None

    # -- neighbours ---------------------------------------------------------------------------
    def nearest(self, P) -> tuple[np.ndarray, np.ndarray]:
        """The K nearest vertices of each point, ``(index (M,K), distance (M,K))``, nearest first.

        Ties are broken by the lower vertex index, so the choice is exact and reproducible.
        """
        P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
        if self._tree is None:
            return self._brute_nearest(P)
        count = min(self.K + _EXTRA, len(self.V))
        _, cand = self._tree.query(P, k=count, workers=-1)
        cand = cand.reshape(len(P), count)
        diff = P[:, None, :] - self.V[cand]
        dist = np.sqrt((diff * diff).sum(axis=-1))
        order = np.lexsort((cand, dist), axis=-1)
        cand = np.take_along_axis(cand, order, axis=-1)
        dist = np.take_along_axis(dist, order, axis=-1)
        # A vertex outside the candidates could tie the K-th distance only if the last candidate is
        # (to rounding) as near as the K-th one; such points are settled by brute force.
        if count < len(self.V):
            unsure = ~(dist[:, self.K - 1] * (1 + 1e-12) < dist[:, -1])
        else:
            unsure = np.zeros(len(P), dtype=bool)
        idx, d = cand[:, : self.K], dist[:, : self.K]
        if unsure.any():
            bi, bd = self._brute_nearest(P[unsure])
            idx, d = idx.copy(), d.copy()
            idx[unsure], d[unsure] = bi, bd
        return idx, d

    def _brute_nearest(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out_i = np.empty((len(P), self.K), dtype=np.int64)
        out_d = np.empty((len(P), self.K))
        rows = max(1, (1 << 22) // len(self.V))
        ids = np.arange(len(self.V))
        for s in range(0, len(P), rows):
            diff = P[s:s + rows, None, :] - self.V[None, :, :]
            dist = np.sqrt((diff * diff).sum(axis=-1))
            order = np.lexsort((np.broadcast_to(ids, dist.shape), dist), axis=-1)[:, : self.K]
            out_i[s:s + rows] = order
            out_d[s:s + rows] = np.take_along_axis(dist, order, axis=-1)
        return out_i, out_d

    # -- equations (1) to (3) -----------------------------------------------------------------
    def _sums(self, P: np.ndarray, idx: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = np.maximum(dist, self.eps)
        Ni = self.N[idx]
        dperp = ((P[:, None, :] - self.V[idx]) * Ni).sum(axis=-1)
        a = self.n1 * (1.0 - dperp / self.n2)
        # Weights d^-k rescaled by one common factor per point (the largest weight) against overflow.
        logd = np.log(d)
        lw1, lw2 = -self.k1 * logd, -self.k2 * logd
        top = np.maximum(lw1.max(axis=1), lw2.max(axis=1))[:, None]
        w1, w2 = np.exp(lw1 - top), np.exp(lw2 - top)
        aw = (a * w1)[..., None] * Ni
        F = aw.sum(axis=1) + (w2[..., None] * self.T[idx]).sum(axis=1)
        G = self.b * aw.sum(axis=1) + (w2[..., None] * self.U[idx]).sum(axis=1)
        return F, G

    def _chunks(self, P):
        P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
        for s in range(0, len(P), CHUNK):
            chunk = P[s:s + CHUNK]
            idx, dist = self.nearest(chunk)
            yield s, chunk, idx, dist

    def evaluate(self, P) -> tuple[np.ndarray, np.ndarray]:
        """F and G (equations 2 and 3) at points ``P`` (M,3), each rescaled per point by one
        positive factor (directions are exact)."""
        P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
        F, G = np.empty_like(P), np.empty_like(P)
        for s, chunk, idx, dist in self._chunks(P):
            F[s:s + len(chunk)], G[s:s + len(chunk)] = self._sums(chunk, idx, dist)
        return F, G

    # -- frames -------------------------------------------------------------------------------
    def _frames(self, P, idx, dist) -> np.ndarray:
        F, G = self._sums(P, idx, dist)
        near = idx[:, 0]
        f = self._length_direction(F, near)
        Gp = G - (G * f).sum(axis=1, keepdims=True) * f
        g, glen = _normalise(Gp)
        bad = ~(glen > _PARALLEL * np.sqrt((G * G).sum(axis=1)))
        if bad.any():
            g[bad] = self._fallback_width(f[bad], near[bad])
        n = np.cross(g, f)
        return np.stack([g, f, n], axis=1)

    def _length_direction(self, F: np.ndarray, near: np.ndarray) -> np.ndarray:
        f, flen = _normalise(F)
        # Exact cancellation of F is measure-zero; the nearest normal keeps the frame finite.
        zero = ~(flen > 0)
        if zero.any():
            f[zero] = self.N[near[zero]]
        return f

    def _fallback_width(self, f: np.ndarray, near: np.ndarray) -> np.ndarray:
        """FIELD.md's width when G is parallel to F: the nearest vertex's U, else N x f."""
        Un = self.U[near]
        Up = Un - (Un * f).sum(axis=1, keepdims=True) * f
        g, glen = _normalise(Up)
        bad = ~(glen > _PARALLEL * np.sqrt((Un * Un).sum(axis=1)))
        if bad.any():
            g[bad], length = _normalise(np.cross(self.N[near[bad]], f[bad]))
            # N parallel to f as well: any unit vector perpendicular to f keeps the frame finite.
            worst = ~(length > 0)
            if worst.any():
                fb = f[bad][worst]
                axis = np.where(np.abs(fb[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
                sub = g[bad]
                sub[worst] = _normalise(np.cross(axis, fb))[0]
                g[bad] = sub
        return g

    def frames(self, P) -> np.ndarray:
        """Orthonormal frames (M,3,3) at points ``P``; rows are g (width), f (length), n (thickness)."""
        P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
        out = np.empty((len(P), 3, 3))
        for s, chunk, idx, dist in self._chunks(P):
            out[s:s + len(chunk)] = self._frames(chunk, idx, dist)
        return out

    def directions(self, P) -> np.ndarray:
        """Unit length directions f = F/|F| (M,3) at points ``P``."""
        P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
        out = np.empty_like(P)
        for s, chunk, idx, dist in self._chunks(P):
            out[s:s + len(chunk)] = self._length_direction(self._sums(chunk, idx, dist)[0], idx[:, 0])
        return out

    # -- field lines (Algorithm 1) --------------------------------------------------------------
    def trace(self, starts, step, count, method="euler") -> np.ndarray:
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
