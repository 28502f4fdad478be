"""Compiled kernels of the level-set construction (:mod:`farmcoat.levels`), numba.

The rest-pose kernels (patches and foot points, conflict slots) run once per shot; the per-frame
kernels (clearance, feathers, culling radii) handle each feather or vertex on its own, start to
finish, so results do not depend on the thread count or on which other feathers are computed.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_OPTS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}
_INLINE = {**_OPTS, "inline": "always"}
FEATHERS_PER_BLOCK = 16


@njit(**_INLINE)
def _dot3(a, b):
    """a . b of two 3-vectors in a fixed order: numba's ``@`` on arrays calls BLAS (ddot), whose
    kernels, picked by CPU, round differently, and foot points' ties hang on these bits."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


# -- closest point on a triangle (Ericson, Real-Time Collision Detection 5.1.5) -------------------
@njit(**_INLINE)
def _closest_bary(p, a, b, c):
    """Barycentric coordinates (u, v, w) of the point of triangle abc closest to p."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = _dot3(ab, ap)
    d2 = _dot3(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0
    bp = p - b
    d3 = _dot3(ab, bp)
    d4 = _dot3(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return 1.0 - v, v, 0.0
    cp = p - c
    d5 = _dot3(ab, cp)
    d6 = _dot3(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return 1.0 - w, 0.0, w
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 0.0, 1.0 - w, w
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return 1.0 - v - w, v, w


@njit(**_INLINE)
def _closest_on_face(px, py, pz, V, F, f):
    """``_closest_bary`` for face f of (V, F) in scalar arithmetic (no temporaries, for the hot
    loops): (squared distance, u, v, w)."""
    a, b, c = F[f, 0], F[f, 1], F[f, 2]
    ax, ay, az = V[a, 0], V[a, 1], V[a, 2]
    abx, aby, abz = V[b, 0] - ax, V[b, 1] - ay, V[b, 2] - az
    acx, acy, acz = V[c, 0] - ax, V[c, 1] - ay, V[c, 2] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    bpx, bpy, bpz = apx - abx, apy - aby, apz - abz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    cpx, cpy, cpz = apx - acx, apy - acy, apz - acz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    if d1 <= 0.0 and d2 <= 0.0:
        v, w = 0.0, 0.0
    elif d3 >= 0.0 and d4 <= d3:
        v, w = 1.0, 0.0
    elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v, w = d1 / (d1 - d3), 0.0
    elif d6 >= 0.0 and d5 <= d6:
        v, w = 0.0, 1.0
    elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        v, w = 0.0, d2 / (d2 - d6)
    elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        v = 1.0 - w
    else:
        denom = 1.0 / (va + vb + vc)
        v, w = vb * denom, vc * denom
    u = 1.0 - v - w
    x, y, z = v * abx + w * acx - apx, v * aby + w * acy - apy, v * abz + w * acz - apz
    return x * x + y * y + z * z, u, v, w


# -- rest pose: patches and foot points ------------------------------------------------------------
@njit(parallel=True, **_OPTS)
def foot_points(V, F, vf_ptr, vf_idx, fv_ptr, fv_idx, roots, radius, targets, face_out, bary_out):
    """For feather m (root vertex ``roots[m]``), its patch: the faces reachable from the root's faces
    over shared vertices while all their vertices lie within ``radius[m]`` of the root (so a part of
    the body that is near in space but not connected to the root within that ball is never in it).
    Each target point ``targets[m, j]`` gets the closest point of the patch: face and barycentrics.
    ``vf`` (vertex -> faces) and ``fv`` (face -> faces sharing a vertex) are CSR tables."""
    M, J = targets.shape[0], targets.shape[1]
    nf = F.shape[0]
    nblocks = (M + FEATHERS_PER_BLOCK - 1) // FEATHERS_PER_BLOCK
    for block in prange(nblocks):
        stamp = np.full(nf, -1, dtype=np.int64)
        queue = np.empty(nf, dtype=np.int64)
        centre = np.empty((nf, 3))
        reach = np.empty(nf)
        for m in range(block * FEATHERS_PER_BLOCK, min(M, (block + 1) * FEATHERS_PER_BLOCK)):
            w = roots[m]
            r2 = radius[m] * radius[m]
            head = 0
            tail = 0
            for e in range(vf_ptr[w], vf_ptr[w + 1]):
                f = vf_idx[e]
                if stamp[f] != m:
                    stamp[f] = m
                    queue[tail] = f
                    tail += 1
            while head < tail:
                f = queue[head]
                head += 1
                for e in range(fv_ptr[f], fv_ptr[f + 1]):
                    g = fv_idx[e]
                    if stamp[g] == m:
                        continue
                    inside = True
                    for k in range(3):
                        d = V[F[g, k]] - V[w]
                        if _dot3(d, d) > r2:
                            inside = False
                    if inside:
                        stamp[g] = m
                        queue[tail] = g
                        tail += 1
            # Each patch face's bounding sphere, so that most faces are ruled out for a target by
            # one distance: a face whose sphere lies farther than a known bound cannot hold the
            # closest point (nor tie with it).
            for qi in range(tail):
                f = queue[qi]
                for k in range(3):
                    centre[qi, k] = (V[F[f, 0], k] + V[F[f, 1], k] + V[F[f, 2], k]) / 3.0
                r2 = 0.0
                for corner in range(3):
                    d = V[F[f, corner]] - centre[qi]
                    r2 = max(r2, _dot3(d, d))
                reach[qi] = np.sqrt(r2)
            # Faces sorted by their centres' x: a target need only visit the slab of faces whose
            # centres lie within its bound plus the largest sphere of x.
            by_x = np.argsort(centre[:tail, 0], kind="mergesort")
            xs = centre[by_x, 0]
            rmax = reach[:tail].max()
            seed = 0  # the previous target's face (template order is coherent in space)
            # Closest point over the patch (ties: first face in BFS order, which is deterministic).
            for j in range(J):
                p = targets[m, j]
                f = queue[seed]
                a, b, c = V[F[f, 0]], V[F[f, 1]], V[F[f, 2]]
                u, v, t = _closest_bary(p, a, b, c)
                x = u * a + v * b + t * c - p
                bound = np.sqrt(_dot3(x, x))
                slab = (bound + rmax) * (1.0 + 1e-9)
                lo = np.searchsorted(xs, p[0] - slab, side="left")
                hi = np.searchsorted(xs, p[0] + slab, side="right")
                best = np.inf
                best_qi = tail
                for k in range(lo, hi):
                    qi = by_x[k]
                    dc = p - centre[qi]
                    lim = (bound + reach[qi]) * (1.0 + 1e-9)  # slack for rounding: ties are kept
                    if _dot3(dc, dc) > lim * lim:
                        continue
                    f = queue[qi]
                    a, b, c = V[F[f, 0]], V[F[f, 1]], V[F[f, 2]]
                    u, v, t = _closest_bary(p, a, b, c)
                    x = u * a + v * b + t * c - p
                    d = _dot3(x, x)
                    if d < best or (d == best and qi < best_qi):
                        best = d
                        best_qi = qi
                        face_out[m, j] = f
                        bary_out[m, j, 0], bary_out[m, j, 1], bary_out[m, j, 2] = u, v, t
                seed = best_qi


@njit(parallel=True, **_OPTS)
def tracked_feet(V, F, fv_ptr, fv_idx, roots, radius, targets, seed_face, face_out, bary_out):
    """Foot points that follow their targets: from each point's seed face (its foot in a nearby key
    state), step to whichever face of feather m's patch (as in ``foot_points``: every corner within
    ``radius[m]`` of ``roots[m]``) sharing a vertex with the current one holds a strictly closer
    point, until none does. A local closest point on the branch of the seed, so a foot moves
    continuously as its target moves (the global closest point can jump across a ridge or a
    hollow). Ties keep the first face in table order."""
    M, J = targets.shape[0], targets.shape[1]
    for m in prange(M):
        w = roots[m]
        wx, wy, wz = V[w, 0], V[w, 1], V[w, 2]
        r2 = radius[m] * radius[m]
        for j in range(J):
            px, py, pz = targets[m, j, 0], targets[m, j, 1], targets[m, j, 2]
            f = seed_face[m, j]
            best, u, v, t = _closest_on_face(px, py, pz, V, F, f)
            for _ in range(F.shape[0]):
                g_best = f
                for e in range(fv_ptr[f], fv_ptr[f + 1]):
                    g = fv_idx[e]
                    inside = True
                    for k in range(3):
                        dx, dy, dz = V[F[g, k], 0] - wx, V[F[g, k], 1] - wy, V[F[g, k], 2] - wz
                        if dx * dx + dy * dy + dz * dz > r2:
                            inside = False
                    if not inside:
                        continue
                    d, gu, gv, gt = _closest_on_face(px, py, pz, V, F, g)
                    if d < best:
                        best, u, v, t = d, gu, gv, gt
                        g_best = g
                if g_best == f:
                    break
                f = g_best
            face_out[m, j] = f
            bary_out[m, j, 0], bary_out[m, j, 1], bary_out[m, j, 2] = u, v, t


@njit(**_OPTS)
def assign_slots(order, lam_slot, nb_ptr, nb_idx, err, unit, theta, slot_out):
    """Greedy level slots: in ``order``, feather m takes the largest integer s <= lam_slot[m] such that
    every conflicting feather n already assigned is at least k(m, n) slots away, where
    k = max(1, ceil((err[m] + err[n]) / unit + theta)): the level gap ``unit`` (alpha delta) times the
    slots apart, less the thickness band theta, must exceed both feathers' discretisation errors."""
    M = order.shape[0]
    assigned = np.zeros(M, dtype=np.bool_)
    for oi in range(M):
        m = order[oi]
        s = lam_slot[m]
        while True:
            ok = True
            for e in range(nb_ptr[m], nb_ptr[m + 1]):
                n = nb_idx[e]
                if assigned[n]:
                    k = max(1.0, np.ceil((err[m] + err[n]) / unit + theta))
                    if abs(s - slot_out[n]) < k:
                        ok = False
                        s = slot_out[n] - np.int64(k)  # the first slot below its exclusion zone
                        break
            if ok:
                break
        slot_out[m] = s
        assigned[m] = True


# -- per frame -------------------------------------------------------------------------------------
@njit(parallel=True, **_OPTS)
def feathers_kernel(out, rows, V, N, F, face, bary, height, rho, beta):
    """Feather m = plan row ``rows[m]``: vertex j is its foot point on the moved surface, lifted along
    the interpolated unit normal by ``height * rho(foot)``. The foot point is Phong tessellation's
    (Boubekeur and Alexa 2008) at its barycentrics: the flat point blended by ``beta`` with the mean
    of its projections onto the corners' tangent planes, a smooth surface without the facets' kinks."""
    M, J = out.shape[0], out.shape[1]
    for m in prange(M):
        r = rows[m]
        for j in range(J):
            f = face[r, j]
            i0, i1, i2 = F[f, 0], F[f, 1], F[f, 2]
            u, v, w = bary[r, j, 0], bary[r, j, 1], bary[r, j, 2]
            x0 = (u * V[i0, 0] + v * V[i1, 0]) + w * V[i2, 0]
            x1 = (u * V[i0, 1] + v * V[i1, 1]) + w * V[i2, 1]
            x2 = (u * V[i0, 2] + v * V[i1, 2]) + w * V[i2, 2]
            d0 = ((x0 - V[i0, 0]) * N[i0, 0] + (x1 - V[i0, 1]) * N[i0, 1]) + (x2 - V[i0, 2]) * N[i0, 2]
            d1 = ((x0 - V[i1, 0]) * N[i1, 0] + (x1 - V[i1, 1]) * N[i1, 1]) + (x2 - V[i1, 2]) * N[i1, 2]
            d2 = ((x0 - V[i2, 0]) * N[i2, 0] + (x1 - V[i2, 1]) * N[i2, 1]) + (x2 - V[i2, 2]) * N[i2, 2]
            y0 = x0 - beta * ((u * d0 * N[i0, 0] + v * d1 * N[i1, 0]) + w * d2 * N[i2, 0])
            y1 = x1 - beta * ((u * d0 * N[i0, 1] + v * d1 * N[i1, 1]) + w * d2 * N[i2, 1])
            y2 = x2 - beta * ((u * d0 * N[i0, 2] + v * d1 * N[i1, 2]) + w * d2 * N[i2, 2])
            n0 = (u * N[i0, 0] + v * N[i1, 0]) + w * N[i2, 0]
            n1 = (u * N[i0, 1] + v * N[i1, 1]) + w * N[i2, 1]
            n2 = (u * N[i0, 2] + v * N[i1, 2]) + w * N[i2, 2]
            length = np.sqrt((n0 * n0 + n1 * n1) + n2 * n2)
            if length > 0:
                n0, n1, n2 = n0 / length, n1 / length, n2 / length
            k = (u * rho[i0] + v * rho[i1]) + w * rho[i2]
            h = height[r, j] * k
            out[m, j, 0] = y0 + h * n0
            out[m, j, 1] = y1 + h * n1
            out[m, j, 2] = y2 + h * n2


@njit(parallel=True, **_OPTS)
def radii_kernel(out, rows, roots, V, F, pf_ptr, pf_idx, hmax, beta):
    """Culling radius of feather m: over its patch faces (those of its foot points), the farthest
    corner from the root plus ``beta`` times the longest edge (Phong's offset from the flat point is
    at most that), plus its largest height."""
    for m in prange(rows.shape[0]):
        r = rows[m]
        w = roots[m]
        best = 0.0
        for e in range(pf_ptr[r], pf_ptr[r + 1]):
            f = pf_idx[e]
            far = 0.0
            edge = 0.0
            for k in range(3):
                a = F[f, k]
                b = F[f, (k + 1) % 3]
                dx = V[a, 0] - V[w, 0]
                dy = V[a, 1] - V[w, 1]
                dz = V[a, 2] - V[w, 2]
                far = max(far, np.sqrt((dx * dx + dy * dy) + dz * dz))
                dx = V[a, 0] - V[b, 0]
                dy = V[a, 1] - V[b, 1]
                dz = V[a, 2] - V[b, 2]
                edge = max(edge, np.sqrt((dx * dx + dy * dy) + dz * dz))
            best = max(best, far + beta * edge)
        out[m] = best + hmax[r] * (1.0 + 1e-12) + 1e-12 * best


@njit(parallel=True, **_OPTS)
def clearance_kernel(out, V, N, reach, origin, cell, dims, cell_ptr, cell_idx, cosine, edge):
    """Per vertex v, the least distance to a vertex u within ``reach[v]`` in front of it
    ((u - v) . N_v > edge |u - v|): another layer of the body facing this one (a fold, a crease),
    each distance divided by a weight that is 1 within ``cosine`` of the normal and falls smoothly
    to 0 at ``edge``; inf if none.
    The vertices are binned in a uniform grid (``origin``, ``cell``, ``dims``; CSR ``cell_ptr`` /
    ``cell_idx`` in x-major cell order); each vertex visits only the cells its own reach overlaps,
    and the minimum does not depend on the order of the visit."""
    for v in prange(V.shape[0]):
        best = np.inf
        r = reach[v]
        if r > 0:
            lo = np.empty(3, np.int64)
            hi = np.empty(3, np.int64)
            for k in range(3):
                lo[k] = max(0, int(np.floor((V[v, k] - r - origin[k]) / cell)))
                hi[k] = min(dims[k] - 1, int(np.floor((V[v, k] + r - origin[k]) / cell)))
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    for k in range(lo[2], hi[2] + 1):
                        c = (i * dims[1] + j) * dims[2] + k
                        for e in range(cell_ptr[c], cell_ptr[c + 1]):
                            u = cell_idx[e]
                            dx = V[u, 0] - V[v, 0]
                            dy = V[u, 1] - V[v, 1]
                            dz = V[u, 2] - V[v, 2]
                            d = np.sqrt((dx * dx + dy * dy) + dz * dz)
                            along = (dx * N[v, 0] + dy * N[v, 1]) + dz * N[v, 2]
                            if d < r and along > edge * d:
                                # Weighted by a smoothstep of the angle off the normal, which is 0
                                # at the cone's edge: a vertex entering the cone moves the distance
                                # in from infinity continuously (no pops).
                                s = min(1.0, (along / d - edge) / (cosine - edge))
                                w = s * s * (3.0 - 2.0 * s)
                                if d < best * w:
                                    best = d / w
        out[v] = best


# -- footprint overlap (rest pose, once per shot) ---------------------------------------------------
@njit(**_INLINE)
def _segment_distance_2d(p0, p1, q0, q1):
    """Least distance between 2D segments p0p1 and q0q1 (0 when they cross)."""
    d1x, d1y = p1[0] - p0[0], p1[1] - p0[1]
    d2x, d2y = q1[0] - q0[0], q1[1] - q0[1]
    rx, ry = p0[0] - q0[0], p0[1] - q0[1]
    den = d1x * d2y - d1y * d2x
    if den != 0.0:
        s = (d2x * ry - d2y * rx) / den
        t = (d1x * ry - d1y * rx) / den
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            return 0.0
    best = np.inf
    # endpoint to segment, four ways
    for k in range(4):
        if k == 0:
            px, py, ax, ay, bx, by = p0[0], p0[1], q0[0], q0[1], q1[0], q1[1]
        elif k == 1:
            px, py, ax, ay, bx, by = p1[0], p1[1], q0[0], q0[1], q1[0], q1[1]
        elif k == 2:
            px, py, ax, ay, bx, by = q0[0], q0[1], p0[0], p0[1], p1[0], p1[1]
        else:
            px, py, ax, ay, bx, by = q1[0], q1[1], p0[0], p0[1], p1[0], p1[1]
        ex, ey = bx - ax, by - ay
        ll = ex * ex + ey * ey
        t = 0.0 if ll == 0.0 else min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / ll))
        dx, dy = px - (ax + t * ex), py - (ay + t * ey)
        d = np.sqrt(dx * dx + dy * dy)
        if d < best:
            best = d
    return best


@njit(**_INLINE)
def _inside_any(p, Q, tri):
    """Is 2D point p inside (or on) any triangle of the soup Q[tri]?"""
    for f in range(tri.shape[0]):
        a, b, c = Q[tri[f, 0]], Q[tri[f, 1]], Q[tri[f, 2]]
        d1 = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
        d2 = (c[0] - b[0]) * (p[1] - b[1]) - (c[1] - b[1]) * (p[0] - b[0])
        d3 = (a[0] - c[0]) * (p[1] - c[1]) - (a[1] - c[1]) * (p[0] - c[0])
        neg = d1 < 0 or d2 < 0 or d3 < 0
        pos = d1 > 0 or d2 > 0 or d3 > 0
        if not (neg and pos):
            return True
    return False


@njit(parallel=True, **_OPTS)
def footprints_overlap(X, Nr, cand_a, cand_b, bedges, tri, margin, out):
    """For each candidate pair (a, b) of footprints (foot points X (M,J,3) on the rest surface, root
    normals Nr (M,3)): do they overlap or come within ``margin`` of each other, seen along the mean of
    the two root normals? Overlap is decided on the template's triangles ``tri`` (any vertex of one
    inside the other) and the boundary edges ``bedges`` (crossing or within the margin). Surface
    regions that share a point share its projection, so this never misses a real overlap."""
    J = X.shape[1]
    for e in prange(cand_a.shape[0]):
        a, b = cand_a[e], cand_b[e]
        n = Nr[a] + Nr[b]
        ln = np.sqrt(_dot3(n, n))
        if ln < 1e-12:  # opposite normals: keep the conflict, it costs only a level
            out[e] = True
            continue
        n = n / ln
        u = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = u - _dot3(u, n) * n
        u = u / np.sqrt(_dot3(u, u))
        w = np.cross(n, u)
        P = np.empty((J, 2))
        Q = np.empty((J, 2))
        for j in range(J):
            P[j, 0], P[j, 1] = _dot3(X[a, j], u), _dot3(X[a, j], w)
            Q[j, 0], Q[j, 1] = _dot3(X[b, j], u), _dot3(X[b, j], w)
        hit = _inside_any(P[0], Q, tri) or _inside_any(Q[0], P, tri)
        if not hit:
            for i in range(bedges.shape[0]):
                for k in range(bedges.shape[0]):
                    if (
                        _segment_distance_2d(P[bedges[i, 0]], P[bedges[i, 1]], Q[bedges[k, 0]], Q[bedges[k, 1]])
                        <= margin
                    ):
                        hit = True
                        break
                if hit:
                    break
        out[e] = hit


# -- the level function's Poisson solve ------------------------------------------------------------
@njit(**_INLINE)
def _remove_means(x, comp, count):
    """Subtract from ``x`` its plain mean over each connected component (labels ``comp``, sizes
    ``count``), in index order: what the Laplacian cannot see."""
    sums = np.zeros(count.shape[0])
    for i in range(x.shape[0]):
        sums[comp[i]] += x[i]
    for i in range(x.shape[0]):
        x[i] -= sums[comp[i]] / count[comp[i]]


@njit(**_INLINE)
def _dot(a, b):
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * b[i]
    return total


@njit(**_INLINE)
def _matvec(ptr, idx, val, x, out):
    # One thread: a few hundred short products, where starting threads would cost more.
    for i in range(out.shape[0]):
        total = 0.0
        for e in range(ptr[i], ptr[i + 1]):
            total += val[e] * x[idx[e]]
        out[i] = total


@njit(**_OPTS)
def laplacian_solve(ptr, idx, val, b, comp, count, tol, max_iter, x):
    """Solve L x = b for a symmetric positive semidefinite Laplacian L (CSR ``ptr, idx, val``) whose
    null space is the constants on each connected component (labels ``comp``, sizes ``count``), by
    conjugate gradients preconditioned with L's diagonal, from x = 0, the part of ``b`` that L cannot
    reach removed and the residual kept free of it. Every sum is taken in index order in plain IEEE
    arithmetic (no BLAS, no fast-math), so the result is the same bit for bit on any CPU and thread
    count. Stops when |r| <= tol |b|; returns the iterations used (max_iter + 1 when it did not)."""
    n = b.shape[0]
    inv_diag = np.ones(n)
    for i in range(n):
        for e in range(ptr[i], ptr[i + 1]):
            if idx[e] == i and val[e] > 0.0:
                inv_diag[i] = 1.0 / val[e]
    r = b.copy()
    _remove_means(r, comp, count)
    goal = tol * np.sqrt(_dot(r, r))
    z = r * inv_diag
    p = z.copy()
    q = np.zeros(n)
    rz = _dot(r, z)
    x[:] = 0.0
    for it in range(max_iter + 1):
        if np.sqrt(_dot(r, r)) <= goal:
            return it
        _matvec(ptr, idx, val, p, q)
        pq = _dot(p, q)
        if pq <= 0.0:
            return it
        step = rz / pq
        for i in range(n):
            x[i] += step * p[i]
            r[i] -= step * q[i]
        _remove_means(r, comp, count)
        for i in range(n):
            z[i] = r[i] * inv_diag[i]
        rz_next = _dot(r, z)
        beta = rz_next / rz
        rz = rz_next
        for i in range(n):
            p[i] = z[i] + beta * p[i]
    return max_iter + 1
