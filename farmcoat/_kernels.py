"""Compiled kernels of the vector field (numba): an exact K-nearest search on a uniform grid, fused
with FIELD.md's equations (1) to (3), the frame construction and the feather deformation.

Every query point is handled on its own, start to finish, so its result does not depend on the other
points or on the number of threads: it is bit-identical for any thread count. The kernels write into
arrays allocated by the caller (numpy), so nothing large is allocated in compiled code.

The grid (:class:`FieldGrid`) sorts the body's vertices by cell; the vertices of a run of cells along z are
contiguous, so a search scans whole z-rows at once. A point searches square shells of cells around its
own cell, nearest shell first, skipping rows that cannot hold a better vertex, and stops when the K-th
best distance is below the distance from the point to the outside of the shells searched (less a small
slack for rounding), or when the shells cover the grid. When K vertices within some radius of the
point are known beforehand (in a feather: the neighbours of the vertex one template edge back), one
box around that sphere is scanned instead. Distances are ``sqrt((dx*dx + dy*dy) + dz*dz)``, the order
numpy sums a length-3 axis in, and ties go to the lower vertex index, so the K chosen are exactly
those of FIELD.md whichever way they were found.

A feather (``deform_kernel``) first gathers the vertices near its root once, bucketed by their
distance from the root (:class:`Nearby`); each of its points then scans only the buckets that can
hold its K nearest, and falls back to the grid when the gathered vertices might not hold them all;
the few scanned vertices within the point's bound are ordered by counting ranks (see _listed).

The small helpers are inlined (``inline="always"``). The per-point and per-feather functions, which
allocate nothing, are compiled without numba's reference counting (``_nrt=False``, as numba's own
string helpers are): in their loops numba counted references to the arrays handed to the helpers,
an atomic increment and decrement each time, which took up to a third of the deformation's time.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

from .threads import env_threads

# error_model="numpy": no zero-division checks (every divisor here is positive by construction).
_OPTS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}
_INLINE = {**_OPTS, "inline": "always"}
#: For functions that allocate nothing (see the module's docstring). ``_nrt`` is numba's private
#: option: where a numba lacks it, the kernels compile with counting (slower, the same results).
_UNCOUNTED = {**_OPTS, "_nrt": False} if hasattr(numba.core.cpu.CPUTargetOptions, "_nrt") else _OPTS
#: Points (field_kernel, nearest_kernel) and feathers (deform_kernel) per parallel work item.
POINTS_PER_BLOCK = 256
FEATHERS_PER_BLOCK = 4
#: A feather's nearby vertices (:class:`Nearby`): distance buckets, and how many vertices fit (a
#: feather with more near its root, one much larger than the vertex spacing, uses the grid).
SHELLS = 32
NEARBY = 1024
#: A point with at most this many gathered vertices within its bound ranks them all against each
#: other (branch-free; see _listed), with more it keeps a sorted best list as the grid search does.
RANKED = 64
#: Kernel modes: what ``field_kernel`` writes per point (its row width). numpy ints, which numba
#: types as int64 rather than as literals (a literal would compile ``_point`` once more).
EVALUATE, FRAMES, DIRECTIONS = np.int64(0), np.int64(1), np.int64(2)
WIDTH = {EVALUATE: 6, FRAMES: 9, DIRECTIONS: 3}
#: FIELD.md's threshold for a width direction that is (nearly) parallel to the length direction.
PARALLEL = 1e-9
#: Cell side in units of the median distance from a vertex to its (K+1)-th nearest.
_CELL_SIDE = 1.4
#: At most this many cells per vertex: bounds the grid's memory for sparse, spread-out bodies.
_CELLS_PER_VERTEX = 16
#: A search whose radius is known to be at most this many cells scans one box instead of shells.
_BOX = 2.0
#: Relative slack (of the coordinates' magnitude) in every "cannot be nearer" test: it covers the
#: rounding of cell assignments and distances, so a vertex skipped never ties the K-th.
_SLACK = 1e-9
#: A squared distance above ``d_K^2 * _SQUARED`` has a rounded square root above ``d_K``.
_SQUARED = 1.0 + 1e-12


class FieldGrid(NamedTuple):
    """What the kernels know of the field.

    The body's vertices are bucketed in cubic cells of side ``h`` from ``origin`` (``dims`` cells):
    ``start[c] : start[c + 1]`` are the positions of the vertices of cell ``c = (ix * ny + iy) * nz + iz``.
    ``V`` (N,3) and ``NTU`` (N,9: normal, tangent, U = T x N) are in position order, ``order[q]`` is the
    vertex index at position ``q`` and ``rank`` its inverse. ``scale`` is the coordinates' magnitude
    (for the slack); ``params`` are n1, n2, k1, k2, b, eps; ``ik1``, ``ik2`` are k1, k2 as whole numbers
    (or -1); ``K`` is the number of neighbours searched (``K == N``: all vertices). ``smooth``: the
    cut-off mode, where K is one more than the neighbours summed and each term is weighted by
    ``(1 - (d / R)^2)^2``, R the distance of the K-th (see _sums).
    """

    origin: np.ndarray
    h: float
    dims: np.ndarray
    start: np.ndarray
    order: np.ndarray
    rank: np.ndarray
    V: np.ndarray
    NTU: np.ndarray
    scale: float
    K: int
    params: np.ndarray
    ik1: int
    ik2: int
    smooth: bool


def _whole(k: float) -> int:
    """k as an int when it is a whole number (powers by squaring), else -1 (powers by pow)."""
    return int(k) if float(k).is_integer() and k < 2**62 else -1


def build_grid(V, N, T, U, K, n1, n2, k1, k2, b, eps, smooth=False) -> FieldGrid:
    """The grid and constants for the kernels. The cell side is about the typical distance to the
    K-th nearest vertex, so that most searches end after the first shell (27 cells). ``smooth``: K
    nearest are searched and weighted by the smooth cut-off (K is then the neighbours summed + 1)."""
    extent = V.max(axis=0) - V.min(axis=0)
    # K >= N: one cell (extent / h < 1 on every axis), positions are vertex indices.
    h = 2.0 * float(extent.max()) + 1.0 if K >= len(V) else _CELL_SIDE * _typical_distance(V, K, extent)
    params = np.array([n1, n2, k1, k2, b, eps], dtype=np.float64)
    return _bucketed(V, np.concatenate([N, T, U], axis=1), K, h, params, _whole(k1), _whole(k2), bool(smooth))


def _bucketed(V, NTU, K, h, params, ik1, ik2, smooth) -> FieldGrid:
    """V (and its rows NTU) sorted into cells of side about h (larger if that makes too many)."""
    lo, hi = V.min(axis=0), V.max(axis=0)
    extent = hi - lo
    limit = _CELLS_PER_VERTEX * len(V) + 64
    while np.prod(np.floor(extent / h) + 1) > limit:
        h *= max(float(np.cbrt(np.prod(np.floor(extent / h) + 1) / limit)), 1.1)
    dims = np.floor(extent / h).astype(np.int64) + 1
    cell = np.minimum(np.floor((V - lo) / h).astype(np.int64), dims - 1)
    ids = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    order = np.argsort(ids, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    start = np.zeros(int(dims.prod()) + 1, dtype=np.int64)
    np.cumsum(np.bincount(ids, minlength=int(dims.prod())), out=start[1:])
    return FieldGrid(
        lo.copy(),
        float(h),
        dims,
        start,
        order,
        rank,
        np.ascontiguousarray(V[order]),
        np.ascontiguousarray(NTU[order]),
        float(np.abs(V).max() + extent.max()),
        int(K),
        params,
        ik1,
        ik2,
        smooth,
    )


def _typical_distance(V: np.ndarray, K: int, extent: np.ndarray) -> float:
    """The median distance from a vertex to its (K+1)-th nearest (a query point lies between
    vertices; a vertex is its own nearest), over a fixed sample, found by ``nearest_kernel`` on a
    grid with the spacing of a cube (so no k-d tree library is loaded for it). K < N."""
    cube = max(float(extent.max()) / np.cbrt(len(V)), 1e-300)
    probe = _bucketed(V, np.zeros((len(V), 9)), K + 1, cube, np.zeros(6), -1, -1, False)
    sample = V[np.linspace(0, len(V) - 1, min(len(V), 2048)).astype(np.int64)]
    index = np.empty((len(sample), K + 1), dtype=np.int64)
    dist = np.empty((len(sample), K + 1))
    with threads():
        nearest_kernel(sample, index, dist, probe)
    h = float(np.median(dist[:, K]))
    # Many coincident vertices can make the median zero; fall back to the spacing of a cube.
    return h if h > 0 else cube


@contextmanager
def threads():
    """Threads for the kernels run inside: ``FARMCOAT_THREADS`` if set (worker processes sharing a
    machine divide its cores), else every core numba sees. Work items are handed out one at a time,
    so a thread slowed by other load does not hold up the rest."""
    pool = numba.config.NUMBA_NUM_THREADS
    count = env_threads() or pool
    before = numba.get_num_threads()
    numba.set_num_threads(min(count, pool))
    try:
        with numba.parallel_chunksize(1):
            yield
    finally:
        numba.set_num_threads(before)


# -- the K nearest -------------------------------------------------------------------------------
@njit(**_INLINE)
def _limit(d):
    """Squared distances above this have a rounded square root above ``d``: they cannot tie or
    beat d (infinite when d is so small that its square would lose precision)."""
    return np.inf if d < 1e-140 else d * d * _SQUARED


@njit(**_INLINE)
def _scan(p0, p1, p2, first, last, V, order, count, K, bd, bo, bq, limit):
    """Offer the vertices at positions first..last-1 of V (indices ``order``) to the best list
    (bd, bo, bq), kept sorted by (distance, index); vertices whose squared distance is above
    ``limit`` are skipped. Returns the list's new size and limit."""
    for q in range(first, last):
        dx = p0 - V[q, 0]
        dy = p1 - V[q, 1]
        dz = p2 - V[q, 2]
        d2 = (dx * dx + dy * dy) + dz * dz
        if d2 > limit:
            continue
        d = np.sqrt(d2)
        o = order[q]
        if count == K:
            if d > bd[K - 1] or (d == bd[K - 1] and o > bo[K - 1]):
                continue
            i = K - 1
        else:
            i = count
            count += 1
        while i > 0 and (bd[i - 1] > d or (bd[i - 1] == d and bo[i - 1] > o)):
            bd[i] = bd[i - 1]
            bo[i] = bo[i - 1]
            bq[i] = bq[i - 1]
            i -= 1
        bd[i] = d
        bo[i] = o
        bq[i] = q
        if count == K:
            limit = _limit(bd[K - 1])
    return count, limit


@njit(**_INLINE)
def _cell(x, lo, h):
    # Clamped before the cast: a point far outside only needs a cell index far outside the grid.
    c = np.floor((x - lo) / h)
    return np.int64(min(max(c, -1e15), 1e15))


@njit(**_INLINE)
def _slack(grid, p0, p1, p2):
    return _SLACK * (grid.scale + max(abs(p0), abs(p1), abs(p2)))


@njit(**_INLINE)
def _gap(x, lo, hi):
    """Distance from x to the interval [lo, hi]."""
    return max(lo - x, x - hi, 0.0)


@njit(**_INLINE)
def _box(p0, p1, p2, radius, grid, bd, bo, bq):
    """The K nearest of p into (bd, bo, bq) when they are known to lie within ``radius`` of p:
    one pass over the cells of the box around that sphere, skipping rows beyond the K-th best."""
    K, h, origin, start, V, order = grid.K, grid.h, grid.origin, grid.start, grid.V, grid.order
    ny, nz = grid.dims[1], grid.dims[2]
    slack = _slack(grid, p0, p1, p2)
    wide = radius + slack
    x0, x1 = max(_cell(p0 - wide, origin[0], h), 0), min(_cell(p0 + wide, origin[0], h), grid.dims[0] - 1)
    y0, y1 = max(_cell(p1 - wide, origin[1], h), 0), min(_cell(p1 + wide, origin[1], h), ny - 1)
    z0, z1 = max(_cell(p2 - wide, origin[2], h), 0), min(_cell(p2 + wide, origin[2], h), nz - 1)
    count, limit = 0, _limit(radius)
    for ix in range(x0, x1 + 1):
        gx = _gap(p0, origin[0] + ix * h, origin[0] + (ix + 1) * h)
        for iy in range(y0, y1 + 1):
            reach = (bd[K - 1] if count == K else radius) + slack
            gy = _gap(p1, origin[1] + iy * h, origin[1] + (iy + 1) * h)
            if gx * gx + gy * gy <= reach * reach:
                base = (ix * ny + iy) * nz
                count, limit = _scan(
                    p0, p1, p2, start[base + z0], start[base + z1 + 1], V, order, count, K, bd, bo, bq, limit
                )


@njit(**_UNCOUNTED)
def _knn(p0, p1, p2, grid, bd, bo, bq, radius):
    """The K nearest vertices of p into (bd, bo, bq), sorted by (distance, index). ``radius`` is
    known to hold them (np.inf if nothing is known): when it spans few cells one box is scanned."""
    K, h, origin, start, V, order = grid.K, grid.h, grid.origin, grid.start, grid.V, grid.order
    if radius <= _BOX * h:
        _box(p0, p1, p2, radius, grid, bd, bo, bq)
        return
    nx, ny, nz = grid.dims[0], grid.dims[1], grid.dims[2]
    cx, cy, cz = _cell(p0, origin[0], h), _cell(p1, origin[1], h), _cell(p2, origin[2], h)
    slack = _slack(grid, p0, p1, p2)
    count, limit = 0, _limit(radius)
    # The first shell that meets the grid.
    r = max(0, -cx, cx - (nx - 1), -cy, cy - (ny - 1), -cz, cz - (nz - 1))
    while True:
        x0, x1 = max(cx - r, 0), min(cx + r, nx - 1)
        y0, y1 = max(cy - r, 0), min(cy + r, ny - 1)
        for ix in range(x0, x1 + 1):
            gx = _gap(p0, origin[0] + ix * h, origin[0] + (ix + 1) * h)
            for iy in range(y0, y1 + 1):
                # Rows, and cells along z, farther than the K-th best (with the slack) are skipped.
                reach = (bd[K - 1] if count == K else radius) + slack
                gy = _gap(p1, origin[1] + iy * h, origin[1] + (iy + 1) * h)
                if gx * gx + gy * gy > reach * reach:
                    continue
                z0, z1 = max(cz - r, 0), min(cz + r, nz - 1)
                if reach < np.inf:
                    z0, z1 = max(z0, _cell(p2 - reach, origin[2], h)), min(z1, _cell(p2 + reach, origin[2], h))
                # On the shell's sides a whole row is new; inside them only its two cells along z.
                whole = ix == cx - r or ix == cx + r or iy == cy - r or iy == cy + r
                for part in range(1 if whole or r == 0 else 2):
                    first, last = (z0, z1) if whole else (cz - r, cz - r) if part == 0 else (cz + r, cz + r)
                    first, last = max(first, z0), min(last, z1)
                    if first <= last:
                        base = (ix * ny + iy) * nz
                        count, limit = _scan(
                            p0,
                            p1,
                            p2,
                            start[base + first],
                            start[base + last + 1],
                            V,
                            order,
                            count,
                            K,
                            bd,
                            bo,
                            bq,
                            limit,
                        )
        if cx - r <= 0 and cy - r <= 0 and cz - r <= 0 and cx + r >= nx - 1 and cy + r >= ny - 1 and cz + r >= nz - 1:
            return
        if count == K:
            # Distance from p to the outside of the shells searched; negative if p lies outside them.
            bound = min(
                p0 - (origin[0] + (cx - r) * h),
                (origin[0] + (cx + r + 1) * h) - p0,
                p1 - (origin[1] + (cy - r) * h),
                (origin[1] + (cy + r + 1) * h) - p1,
                p2 - (origin[2] + (cz - r) * h),
                (origin[2] + (cz + r + 1) * h) - p2,
            )
            if bd[K - 1] < bound - slack:
                return
        r += 1


@njit(**_INLINE)
def _all(p0, p1, p2, grid, bd, bo, bq):
    """K == N: every vertex, in index order (one cell, so positions are indices); returns the slot
    of the nearest, the first in (distance, index) order."""
    V = grid.V
    near = 0
    for q in range(V.shape[0]):
        dx = p0 - V[q, 0]
        dy = p1 - V[q, 1]
        dz = p2 - V[q, 2]
        bd[q] = np.sqrt((dx * dx + dy * dy) + dz * dz)
        bo[q] = q
        bq[q] = q
        if bd[q] < bd[near]:
            near = q
    return near


# -- equations (1) to (3) and the frame ----------------------------------------------------------
@njit(**_INLINE)
def _power(x, k, ik):
    """x ** k for 0 <= x <= 1: by squaring when k is the whole number ``ik`` (>= 0), else by pow."""
    if ik < 0:
        return x**k
    if ik in (1, 2, 4, 8):
        # The loop's own squares (its product is 1.0 times the last), without its branches: the
        # paper's k = 8 is every shipped job's, and in the sums the loop had cost 7 % of a feather.
        x2 = x * x
        x4 = x2 * x2
        return x4 * x4 if ik == 8 else x4 if ik == 4 else x2 if ik == 2 else x
    return _squaring(x, ik)


@njit(**_INLINE)
def _squaring(x, ik):
    """x ** ik (ik >= 0) by squaring, the lowest bit first."""
    out = 1.0
    while ik:
        if ik & 1:
            out *= x
        ik >>= 1
        if ik:
            x *= x
    return out


@njit(**_INLINE)
def _sums(p0, p1, p2, near, bd, bq, V, NTU, params, K, ik1, ik2, smooth):
    """F and G at p over slots 0..K-1, times one common factor ``dmin^kc`` (kc the larger exponent
    when dmin < 1, else the smaller: the largest weight of the point), so no weight exceeds 1.

    ``smooth``: every term (normal and tangent, in F and G) is also weighted by the cut-off
    ``(1 - (d_i / R)^2)^2``, 0 when ``d_i >= R``, R the largest of the K distances: in effect the
    K - 1 nearest are summed, and a vertex leaving or entering them weighs 0 as it does, so F and G
    are continuous in p. The cut-off is at most 1, so the rescaled weights still do not exceed 1."""
    n1, n2, k1, k2, b, eps = params[0], params[1], params[2], params[3], params[4], params[5]
    dmin = max(bd[near], eps)
    kc = max(k1, k2) if dmin < 1.0 else min(k1, k2)
    c1 = 1.0 if kc == k1 else dmin ** (kc - k1)
    c2 = 1.0 if kc == k2 else dmin ** (kc - k2)
    cut = 0.0
    if smooth:
        # The K-th of a sorted list, the farthest of all N in index order (_all): the largest.
        for i in range(K):
            cut = max(cut, bd[i])
    sa0 = sa1 = sa2 = st0 = st1 = st2 = su0 = su1 = su2 = 0.0
    for i in range(K):
        q = bq[i]
        ratio = dmin / max(bd[i], eps)
        w1 = c1 * _power(ratio, k1, ik1)
        w2 = w1 if k1 == k2 else c2 * _power(ratio, k2, ik2)
        if smooth:
            x = bd[i] / cut if bd[i] < cut else 1.0
            taper = (1.0 - x * x) * (1.0 - x * x)
            w1 *= taper
            w2 *= taper
        dx = p0 - V[q, 0]
        dy = p1 - V[q, 1]
        dz = p2 - V[q, 2]
        dperp = (dx * NTU[q, 0] + dy * NTU[q, 1]) + dz * NTU[q, 2]
        aw = n1 * (1.0 - dperp / n2) * w1
        sa0 += aw * NTU[q, 0]
        sa1 += aw * NTU[q, 1]
        sa2 += aw * NTU[q, 2]
        st0 += w2 * NTU[q, 3]
        st1 += w2 * NTU[q, 4]
        st2 += w2 * NTU[q, 5]
        su0 += w2 * NTU[q, 6]
        su1 += w2 * NTU[q, 7]
        su2 += w2 * NTU[q, 8]
    return sa0 + st0, sa1 + st1, sa2 + st2, b * sa0 + su0, b * sa1 + su1, b * sa2 + su2


@njit(**_INLINE)
def _norm(x, y, z):
    return np.sqrt((x * x + y * y) + z * z)


@njit(**_INLINE)
def _direction(F0, F1, F2, q, NTU):
    """f = F / |F|; the nearest vertex's normal when F cancels exactly (measure zero)."""
    length = _norm(F0, F1, F2)
    if length > 0:
        return F0 / length, F1 / length, F2 / length
    return NTU[q, 0], NTU[q, 1], NTU[q, 2]


@njit(**_INLINE)
def _reject(x0, x1, x2, f0, f1, f2):
    """x - (x . f) f, its length, and |x|."""
    dot = (x0 * f0 + x1 * f1) + x2 * f2
    r0, r1, r2 = x0 - dot * f0, x1 - dot * f1, x2 - dot * f2
    return r0, r1, r2, _norm(r0, r1, r2), _norm(x0, x1, x2)


@njit(**_INLINE)
def _width(G0, G1, G2, f0, f1, f2, q, NTU):
    """g = normalise(G - (G . f) f), with FIELD.md's fallbacks when G is parallel to f: the nearest
    vertex's U, then N x f, then (N parallel to f as well) any unit vector perpendicular to f."""
    r0, r1, r2, length, full = _reject(G0, G1, G2, f0, f1, f2)
    if length > PARALLEL * full:
        return r0 / length, r1 / length, r2 / length
    r0, r1, r2, length, full = _reject(NTU[q, 6], NTU[q, 7], NTU[q, 8], f0, f1, f2)
    if length > PARALLEL * full:
        return r0 / length, r1 / length, r2 / length
    n0, n1, n2 = NTU[q, 0], NTU[q, 1], NTU[q, 2]
    r0, r1, r2 = n1 * f2 - n2 * f1, n2 * f0 - n0 * f2, n0 * f1 - n1 * f0
    length = _norm(r0, r1, r2)
    if length > 0:
        return r0 / length, r1 / length, r2 / length
    a0, a1 = (1.0, 0.0) if abs(f0) < 0.9 else (0.0, 1.0)
    r0, r1, r2 = a1 * f2, -a0 * f2, a0 * f1 - a1 * f0
    length = _norm(r0, r1, r2)
    return r0 / length, r1 / length, r2 / length


@njit(**_INLINE)
def _frame(p0, p1, p2, near, bd, bq, V, NTU, params, K, ik1, ik2, smooth, mode, out, row):
    """What ``mode`` asks of p, from its K nearest (grid positions bq, distances bd; ``near`` the
    slot of the nearest): EVALUATE writes F, G into out (6 numbers), FRAMES the rows g, f, n (9),
    DIRECTIONS f (3)."""
    F0, F1, F2, G0, G1, G2 = _sums(p0, p1, p2, near, bd, bq, V, NTU, params, K, ik1, ik2, smooth)
    if mode == EVALUATE:
        out[row, 0], out[row, 1], out[row, 2], out[row, 3], out[row, 4], out[row, 5] = F0, F1, F2, G0, G1, G2
        return
    q = bq[near]
    f0, f1, f2 = _direction(F0, F1, F2, q, NTU)
    if mode == DIRECTIONS:
        out[row, 0], out[row, 1], out[row, 2] = f0, f1, f2
        return
    g0, g1, g2 = _width(G0, G1, G2, f0, f1, f2, q, NTU)
    out[row, 0], out[row, 1], out[row, 2] = g0, g1, g2
    out[row, 3], out[row, 4], out[row, 5] = f0, f1, f2
    out[row, 6], out[row, 7], out[row, 8] = g1 * f2 - g2 * f1, g2 * f0 - g0 * f2, g0 * f1 - g1 * f0


@njit(**_UNCOUNTED)
def _point(p0, p1, p2, grid, bd, bo, bq, radius, mode, out, row):
    """Everything about one point p, by ``mode`` (see _frame); (bd, bo, bq) receive its K nearest,
    known to lie within ``radius`` (see _knn)."""
    if grid.K == grid.V.shape[0]:
        near = _all(p0, p1, p2, grid, bd, bo, bq)
    else:
        _knn(p0, p1, p2, grid, bd, bo, bq, radius)
        near = 0
    _frame(
        p0, p1, p2, near, bd, bq, grid.V, grid.NTU, grid.params, grid.K, grid.ik1, grid.ik2, grid.smooth, mode, out, row
    )


# -- parallel drivers ------------------------------------------------------------------------------
@njit(**_INLINE)
def _scratch(K):
    """A point's K nearest (distances, vertex indices, grid positions), and one spare slot where
    _listed drops the vertices ranked K and beyond."""
    return np.empty(K + 1), np.empty(K + 1, dtype=np.int64), np.empty(K + 1, dtype=np.int64)


@njit(parallel=True, **_OPTS)
def field_kernel(P, mode, out, grid):
    """``_point`` for every point of P (M,3), into the rows of out (M, WIDTH[mode])."""
    M = P.shape[0]
    for block in prange((M + POINTS_PER_BLOCK - 1) // POINTS_PER_BLOCK):
        bd, bo, bq = _scratch(grid.K)
        first = block * POINTS_PER_BLOCK
        for m in range(first, min(M, first + POINTS_PER_BLOCK)):
            _point(P[m, 0], P[m, 1], P[m, 2], grid, bd, bo, bq, np.inf, mode, out, m)


@njit(**_OPTS)
def _nearest(p0, p1, p2, grid, bd, bo, bq, index, dist):
    """The K nearest of one point into its rows of ``index`` and ``dist`` (_knn inlined once)."""
    _knn(p0, p1, p2, grid, bd, bo, bq, np.inf)
    index[:] = bo[: grid.K]
    dist[:] = bd[: grid.K]


@njit(parallel=True, **_OPTS)
def nearest_kernel(P, index, dist, grid):
    """The K (< N) nearest vertices of each point of P, sorted by (distance, index)."""
    M = P.shape[0]
    for block in prange((M + POINTS_PER_BLOCK - 1) // POINTS_PER_BLOCK):
        bd, bo, bq = _scratch(grid.K)
        for m in range(block * POINTS_PER_BLOCK, min(M, (block + 1) * POINTS_PER_BLOCK)):
            _nearest(P[m, 0], P[m, 1], P[m, 2], grid, bd, bo, bq, index[m], dist[m])


@njit(**_INLINE)
def _radius(p0, p1, p2, V, known, j):
    """The farthest from p of the vertices at grid positions ``known[j]``: p's K nearest lie within it."""
    # sqrt is monotonic, so the root of the largest square is the largest distance, exactly.
    far = 0.0
    for k in range(known.shape[1]):
        q = known[j, k]
        dx = p0 - V[q, 0]
        dy = p1 - V[q, 1]
        dz = p2 - V[q, 2]
        far = max(far, (dx * dx + dy * dy) + dz * dz)
    return np.sqrt(far)


class Nearby(NamedTuple):
    """The vertices within some distance R of a feather's root (one per work item, reused), bucketed
    by their distance r from the root into ``SHELLS`` shells of width R / SHELLS: shell b is slots
    ``ptr[b] : ptr[b + 1]``. ``V`` (coordinates), ``order`` (vertex indices) and ``pos`` (grid
    positions) per slot; ``at`` and ``shell`` are the bucketing's scratch, then a point's hits in
    _listed (their slots and vertex indices, ``dist`` their distances)."""

    V: np.ndarray
    order: np.ndarray
    pos: np.ndarray
    at: np.ndarray
    shell: np.ndarray
    ptr: np.ndarray
    dist: np.ndarray


@njit(**_OPTS)
def _nearby():
    """Room for NEARBY vertices."""
    return Nearby(
        np.empty((NEARBY, 3)),
        np.empty(NEARBY, dtype=np.int64),
        np.empty(NEARBY, dtype=np.int64),
        np.empty(NEARBY, dtype=np.int64),
        np.empty(NEARBY, dtype=np.int64),
        np.empty(SHELLS + 1, dtype=np.int64),
        np.empty(NEARBY),
    )


@njit(**_INLINE)
def _gather(c0, c1, c2, R, grid, near):
    """The vertices within R of c into ``near``, bucketed by distance (distances computed as _scan
    does); False when there are more than it holds."""
    h, origin, start, V, order = grid.h, grid.origin, grid.start, grid.V, grid.order
    ny, nz = grid.dims[1], grid.dims[2]
    wide = R + _slack(grid, c0, c1, c2)
    x0, x1 = max(_cell(c0 - wide, origin[0], h), 0), min(_cell(c0 + wide, origin[0], h), grid.dims[0] - 1)
    y0, y1 = max(_cell(c1 - wide, origin[1], h), 0), min(_cell(c1 + wide, origin[1], h), ny - 1)
    z0, z1 = max(_cell(c2 - wide, origin[2], h), 0), min(_cell(c2 + wide, origin[2], h), nz - 1)
    limit, per, ptr = _limit(R), SHELLS / R, near.ptr
    ptr[:] = 0
    n = 0
    for ix in range(x0, x1 + 1):
        gx = _gap(c0, origin[0] + ix * h, origin[0] + (ix + 1) * h)
        for iy in range(y0, y1 + 1):
            gy = _gap(c1, origin[1] + iy * h, origin[1] + (iy + 1) * h)
            if gx * gx + gy * gy > wide * wide:
                continue
            base = (ix * ny + iy) * nz
            for q in range(start[base + z0], start[base + z1 + 1]):
                dx = c0 - V[q, 0]
                dy = c1 - V[q, 1]
                dz = c2 - V[q, 2]
                d2 = (dx * dx + dy * dy) + dz * dz
                if d2 > limit or np.sqrt(d2) > R:
                    continue
                if n == NEARBY:
                    return False
                b = min(np.int64(np.sqrt(d2) * per), SHELLS - 1)
                near.at[n], near.shell[n] = q, b
                ptr[b + 1] += 1
                n += 1
    # A counting sort by shell; ptr[b] is shell b's next free slot while placing.
    for b in range(SHELLS):
        ptr[b + 1] += ptr[b]
    for i in range(n):
        b, q = near.shell[i], near.at[i]
        k = ptr[b]
        ptr[b] = k + 1
        near.V[k, 0], near.V[k, 1], near.V[k, 2] = V[q, 0], V[q, 1], V[q, 2]
        near.order[k], near.pos[k] = order[q], q
    for b in range(SHELLS, 0, -1):
        ptr[b] = ptr[b - 1]
    ptr[0] = 0
    return True


@njit(**_INLINE)
def _listed(p0, p1, p2, c0, c1, c2, R, near, K, slack, bd, bo, bq, radius):
    """The K nearest of p, known to lie within ``radius``, from the vertices within R of c (the
    arrays of a :class:`Nearby` filled by _gather) when those surely hold them: True if so, with grid
    positions in bq. p's K nearest lie within |p - c| + radius of c, so only the shells that reach
    that far are scanned, and all of them are listed when that is at most R. With no radius known
    (the base vertex), the first shells holding K vertices bound c's K nearest, and so p's.

    The vertices within ``radius`` (the hits: slots ``hq``, distances ``hd``, indices ``ho``) are
    few, about K + 2 in a feather: each one's rank in (distance, index) order is counted against
    all of them without branches, which is cheaper than inserting them one by one into a sorted
    list (mispredicted branches); the K of rank below K are the same K, in the same order."""
    NV, Norder, Npos, ptr = near.V, near.order, near.pos, near.ptr
    hq, hd, ho = near.at, near.dist, near.shell
    dx = p0 - c0
    dy = p1 - c1
    dz = p2 - c2
    delta = np.sqrt((dx * dx + dy * dy) + dz * dz) + slack
    per = SHELLS / R
    if radius == np.inf:
        # The shells up to b hold at least K vertices within (b + 1) / per of c.
        for b in range(SHELLS):
            if ptr[b + 1] >= K:
                radius = delta + (b + 1) / per
                break
    if not delta + radius <= R:  # also when fewer than K were gathered (radius still infinite)
        return False
    last = min(np.int64((delta + radius) * per), SHELLS - 1)
    limit, hits = _limit(radius), 0
    for q in range(ptr[last + 1]):
        dx = p0 - NV[q, 0]
        dy = p1 - NV[q, 1]
        dz = p2 - NV[q, 2]
        d2 = (dx * dx + dy * dy) + dz * dz
        # Written always, kept (the count moves on) only when within the limit: no branch.
        hq[hits], hd[hits] = q, d2
        hits += np.int64(d2 <= limit)
    if hits < K:
        return False
    if hits > RANKED:
        _scan(p0, p1, p2, 0, ptr[last + 1], NV, Norder, 0, K, bd, bo, bq, limit)
        for i in range(K):
            bq[i] = Npos[bq[i]]
        return True
    for i in range(hits):
        hd[i] = np.sqrt(hd[i])
        ho[i] = Norder[hq[i]]
    for i in range(hits):
        di, oi = hd[i], ho[i]
        # Ranks are distinct: vertex indices are.
        rank = 0
        for k in range(hits):
            rank += np.int64((hd[k] < di) | ((hd[k] == di) & (ho[k] < oi)))
        # Ranks K and above land in the scratch's spare slot: no branch.
        rank = min(rank, K)
        bd[rank], bo[rank], bq[rank] = di, oi, Npos[hq[i]]
    return True


@njit(**_UNCOUNTED)
def _feather(out, w, sm, base, layers, grid, bd, bo, bq, B, known, near, R):
    """Algorithm 2 for one feather into ``out`` (J,3): root at grid position ``w``, scale ``sm``.
    ``B`` holds the frames of a layer's parents and ``known`` the K nearest (grid positions) of each
    template vertex evaluated so far: the farthest of those of a point's ``source``, one template
    edge away, bounds its own K nearest. Those are sought among the vertices within ``R`` of the
    root (``near``, gathered unless R is 0) when those surely hold them, else in the grid (one small
    box around that bound)."""
    t_base, parents, parent_ptr, vertices, vertex_ptr, pair_ptr, pair_parent, pair_slot, offset, source = layers
    V, NTU = grid.V, grid.NTU
    c0, c1, c2 = V[w, 0], V[w, 1], V[w, 2]
    listed = R > 0 and _gather(c0, c1, c2, R, grid, near)
    K = grid.K
    params, ik1, ik2 = grid.params, grid.ik1, grid.ik2
    # The root frame has rows U, T, N: the base vertex is v + s * t_base @ R.
    for d in range(3):
        out[base, d] = V[w, d] + sm * ((t_base[0] * NTU[w, 6 + d] + t_base[1] * NTU[w, 3 + d]) + t_base[2] * NTU[w, d])
    for L in range(parent_ptr.shape[0] - 1):
        first = parent_ptr[L]
        for i in range(first, parent_ptr[L + 1]):
            j = parents[i]
            p0, p1, p2 = out[j, 0], out[j, 1], out[j, 2]
            radius = np.inf if source[j] < 0 or grid.K == V.shape[0] else _radius(p0, p1, p2, V, known, source[j])
            if listed and _listed(p0, p1, p2, c0, c1, c2, R, near, K, _slack(grid, p0, p1, p2), bd, bo, bq, radius):
                _frame(p0, p1, p2, 0, bd, bq, V, NTU, params, K, ik1, ik2, grid.smooth, FRAMES, B, i - first)
            else:
                _point(p0, p1, p2, grid, bd, bo, bq, radius, FRAMES, B, i - first)
            for k in range(grid.K):
                known[j, k] = bq[k]
        for v in range(vertex_ptr[L], vertex_ptr[L + 1]):
            a0 = a1 = a2 = 0.0
            for e in range(pair_ptr[v], pair_ptr[v + 1]):
                k, f = pair_parent[e], pair_slot[e]
                o0, o1, o2 = offset[e, 0], offset[e, 1], offset[e, 2]
                a0 += out[k, 0] + sm * ((o0 * B[f, 0] + o1 * B[f, 3]) + o2 * B[f, 6])
                a1 += out[k, 1] + sm * ((o0 * B[f, 1] + o1 * B[f, 4]) + o2 * B[f, 7])
                a2 += out[k, 2] + sm * ((o0 * B[f, 2] + o1 * B[f, 5]) + o2 * B[f, 8])
            count = pair_ptr[v + 1] - pair_ptr[v]
            j = vertices[v]
            out[j, 0], out[j, 1], out[j, 2] = a0 / count, a1 / count, a2 / count


@njit(**_INLINE)
def _parent_reach(layers):
    """A bound, per unit scale, on the distance from the root of every point whose frame is
    evaluated (the base vertex, and the vertices of every layer but the last)."""
    t_base, vertex_ptr, pair_ptr, offset = layers[0], layers[4], layers[5], layers[8]
    reach = _norm(t_base[0], t_base[1], t_base[2])
    for L in range(vertex_ptr.shape[0] - 2):
        longest = 0.0
        for e in range(pair_ptr[vertex_ptr[L]], pair_ptr[vertex_ptr[L + 1]]):
            longest = max(longest, _norm(offset[e, 0], offset[e, 1], offset[e, 2]))
        reach += longest
    return reach


@njit(**_OPTS)
def _feathers(out, roots, s, base, layers, grid, first, last, widest, reach):
    """Feathers first..last-1 of deform_kernel (one work item), with scratch of their own (made here,
    not in the parallel loop's body: numba's parallel lowering crashes on a NamedTuple of arrays
    built there)."""
    bd, bo, bq = _scratch(grid.K)
    B = np.empty((widest, 9))
    known = np.empty((out.shape[1], grid.K), dtype=np.int64)
    near = _nearby()
    for m in range(first, last):
        # A point at D from the root has its K nearest within D + d_K of the root (_listed checks
        # that, point by point); D is at most s * reach and the cell side h is about d_K. Of the
        # R tried on the owl this one (2 s * reach + h gathers more) was the fastest. K == N: no
        # search at all.
        R = abs(s[m]) * reach + grid.h if grid.K < grid.V.shape[0] else 0.0
        _feather(out[m], grid.rank[roots[m]], s[m], base, layers, grid, bd, bo, bq, B, known, near, R)


@njit(parallel=True, **_OPTS)
def deform_kernel(out, roots, s, base, layers, grid):
    """FIELD.md's Algorithm 2 for every feather: ``out`` (M,J,3) gets the feathers at ``roots`` with
    scales ``s``. ``layers`` is the template as flat tables: its base vertex ``t_base`` (template
    vertex ``base``); per layer ``L`` its parents ``parents[parent_ptr[L]:parent_ptr[L+1]]`` and
    vertices ``vertices[vertex_ptr[L]:vertex_ptr[L+1]]``; vertex ``v`` of that list averages the
    predictions ``pair_ptr[v]:pair_ptr[v+1]``, each from template vertex ``pair_parent`` (whose frame
    is slot ``pair_slot`` of the layer's parents) along the template edge ``offset``; ``source[j]``
    is an assigned neighbour of template vertex j (-1 for the base)."""
    parent_ptr = layers[2]
    widest = 0
    for L in range(parent_ptr.shape[0] - 1):
        widest = max(widest, parent_ptr[L + 1] - parent_ptr[L])
    reach, M = _parent_reach(layers), roots.shape[0]
    for block in prange((M + FEATHERS_PER_BLOCK - 1) // FEATHERS_PER_BLOCK):
        first = block * FEATHERS_PER_BLOCK
        _feathers(out, roots, s, base, layers, grid, first, min(M, first + FEATHERS_PER_BLOCK), widest, reach)
