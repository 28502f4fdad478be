"""Barbs, rachis and strands as curves on deformed feathers (issue 12: close-ups).

A vaned template (one with ``uv``: ``u`` 0 at the outer edge, 0.5 on the rachis, 1 at the inner
edge; ``v`` 0 at the base, 1 at the tip; :mod:`farmcoat.templates`) gets, on each vane, ``barbs``
barbs at evenly spaced ``v``: each leaves the rachis at ``v0`` and runs to the vane's edge (or,
near the tip, to the tip), rising towards the tip so that it meets the rachis at
:data:`BARB_ANGLE` in the flat template. Its path is traced in the template's uv triangles and
stops where it leaves them, so barbs follow the template's outline. Every control point is a
fixed barycentric combination of one template triangle's vertices, worked out once per template:
on a deformed feather it is that combination of the deformed vertices, so a barb lies on the
deformed vane exactly as the cards do and inherits whatever the deformation guarantees them
(layers, non-intersection). The rachis is one more curve along ``u = 0.5``.

A template without uv (quills, fur clumps, scales) becomes one strand per feather along its
centre line: the centroid of each of the template's layers (the vertices as many edges from the
base vertex), with the layer's mean distance from it as the radius.

Radii taper from the rachis to the barb's tip and from the base to the tip of the rachis; each
feather's are its scale times the template's. Everything is vectorised over feathers and curves:
one matrix product maps every feather's vertices to every control point. Curves come out as
arrays of equal control-point count (:class:`Curves`), for Mitsuba's ``bsplinecurve`` and
``linearcurve`` (their file format: :func:`write_curve_file`) and USD's BasisCurves.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import FarmcoatError
from .feather import Template
from .fileio import atomic_path, write_failure

#: Angle (degrees) between a barb and the rachis in the flat template.
BARB_ANGLE = 45.0
#: Control points sampled on the vane per barb, and along the rachis.
BARB_POINTS = 6
RACHIS_POINTS = 12
#: Steps along a barb's uv path in which its exit from the vane is found, then bisected to a
#: tolerance (of the path's length).
TRACE_STEPS = 48
REACH_TOLERANCE = 1e-6
#: A barb's radius falls to this fraction of its root radius at its tip; the rachis's likewise.
BARB_TAPER = 0.4
RACHIS_TAPER = 0.3
#: The rachis's radius at the base, in barb root radii.
RACHIS_WIDTH = 2.0
#: Barbs per vane and the share of the space between barbs they fill, when not given.
DEFAULT_BARBS = 32
DEFAULT_COVERAGE = 0.6
#: Mitsuba's curve plugins: ``bspline`` (uniform cubic B-spline, ``bsplinecurve``) or ``linear``.
BASES = ("bspline", "linear")


@dataclass(frozen=True)
class Curves:
    """Curves of one kind, each with the same number of control points.

    ``points`` (C,K,3) and ``radii`` (C,K) are the control points as the ``basis`` wants them: a
    ``bspline`` curve carries one extra point at each end (the mirror of its second point through
    its first), so that the uniform B-spline starts and ends on the sampled points. ``feather``
    (C,): the index of each curve's feather among those given. Each curve has ``segments``
    segments, between consecutive sampled points; ``segment_uv`` (C,S,2) is the template uv at
    the middle of each (for colour patterns).
    """

    points: NDArray[np.float64]
    radii: NDArray[np.float64]
    feather: NDArray[np.int64]
    segment_uv: NDArray[np.float64]
    basis: str = "bspline"

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def segments(self) -> int:
        """Segments per curve (the sampled points less one, for both bases)."""
        return int(self.segment_uv.shape[1])


# -- the template's sample points ----------------------------------------------------------------------
def _locate(template: Template, uv: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """For each (Q,2) point in the template's uv: the template triangle holding it (Q,) and its
    barycentric coordinates there (Q,3); triangle -1 where none holds it. On an edge shared by two
    triangles the one whose smallest coordinate is largest wins (the first of equals)."""
    assert template.uv is not None
    tri = template.uv[template.faces]  # (T,3,2)
    a = tri[:, 0]
    e1, e2 = tri[:, 1] - a, tri[:, 2] - a
    d00, d01, d11 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    denom = d00 * d11 - d01 * d01
    ok = np.abs(denom) > 1e-14 * np.maximum(d00 * d11, 1e-300)  # triangles of no area in uv hold nothing
    safe = np.where(ok, denom, 1.0)
    best = np.full(len(uv), -1, dtype=np.int64)
    bary = np.zeros((len(uv), 3))
    for lo in range(0, len(uv), 2048):  # (chunk, T) at a time: bounded memory for any template
        p = uv[lo : lo + 2048, None, :] - a[None]
        d20, d21 = (p * e1).sum(2), (p * e2).sum(2)
        b1 = (d11 * d20 - d01 * d21) / safe
        b2 = (d00 * d21 - d01 * d20) / safe
        b = np.stack([1.0 - b1 - b2, b1, b2], axis=-1)
        worst = np.where(ok, b.min(axis=-1), -np.inf)
        t = np.argmax(worst, axis=1)
        rows = np.arange(len(t))
        inside = worst[rows, t] >= -1e-9
        best[lo : lo + len(t)] = np.where(inside, t, -1)
        # points on an edge may read -1e-10: clipped, and the rest scaled back to a sum of 1
        clipped = np.where(inside[:, None], np.clip(b[rows, t], 0.0, 1.0), 1.0 / 3.0)
        bary[lo : lo + len(t)] = clipped / clipped.sum(1, keepdims=True)
    return best, bary


def _weights(template: Template, uv: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(Q,J) weights putting each uv point on the template's vertices, and (Q,) whether it lies on
    the template at all (rows of points that do not are zero)."""
    tri, bary = _locate(template, uv)
    W = np.zeros((len(uv), len(template.vertices)))
    inside = tri >= 0
    rows = np.flatnonzero(inside)
    corners = template.faces[tri[rows]]  # (q,3)
    np.add.at(W, (np.repeat(rows, 3), corners.reshape(-1)), bary[rows].reshape(-1))
    return W, inside


@dataclass(frozen=True)
class _Layout:
    """Where a template's curves sample it: weights (Q,J) over the template's vertices of the
    Q = C*K control points of C curves, their radii (Q,) per unit feather scale and uv (Q,2)."""

    weights: NDArray[np.float64]
    radii: NDArray[np.float64]
    uv: NDArray[np.float64]
    curves: int
    points: int


def _reach(template: Template, start: NDArray[np.float64], end: NDArray[np.float64]) -> NDArray[np.float64]:
    """(C,) for straight uv segments from ``start`` to ``end`` (C,2): how far along each (0 to 1)
    the segment stays on the template from its start (-1 where the start is off it), found on
    :data:`TRACE_STEPS` steps and then bisected to :data:`REACH_TOLERANCE` of the segment."""
    C = len(start)
    a = np.linspace(0.0, 1.0, TRACE_STEPS)
    trace = start[:, None] + a[None, :, None] * (end - start)[:, None]
    inside = (_locate(template, trace.reshape(-1, 2))[0] >= 0).reshape(C, TRACE_STEPS)
    first_out = np.where(inside.all(axis=1), TRACE_STEPS, np.argmin(inside, axis=1))
    lo = np.where(first_out > 0, a[np.maximum(first_out - 1, 0)], -1.0)
    hi = a[np.minimum(first_out, TRACE_STEPS - 1)]
    leaves = (first_out > 0) & (first_out < TRACE_STEPS)
    while leaves.any() and (hi - lo)[leaves].max() > REACH_TOLERANCE:
        mid = 0.5 * (lo + hi)
        on = _locate(template, start + mid[:, None] * (end - start))[0] >= 0
        lo = np.where(leaves & on, mid, lo)
        hi = np.where(leaves & ~on, mid, hi)
    return lo


def _on_template(template: Template, uv: NDArray[np.float64]) -> NDArray[np.float64]:
    """(Q,3) the flat template's points at uv points that lie on it."""
    W, _ = _weights(template, uv)
    return np.asarray(W @ template.vertices, dtype=np.float64)


@functools.lru_cache(maxsize=32)
def _vane_layout(template: Template, barbs: int, coverage: float) -> tuple[_Layout, _Layout]:
    """The barbs' and the rachis's layouts on a vaned template (once per template object and
    setting: templates are not changed after they are made)."""
    v0 = np.tile((np.arange(barbs) + 0.5) / barbs, 2)
    side = np.repeat([-1.0, 1.0], barbs)  # the outer vane (u < 0.5) first
    root = np.stack([np.full_like(v0, 0.5), v0], -1)
    # The half width beside each root, in the flat template: the distance out to the vane's edge.
    edge = np.stack([0.5 + 0.5 * side, v0], -1)
    across = np.maximum(_reach(template, root, edge), 0)
    half = np.linalg.norm(
        _on_template(template, root + across[:, None] * (edge - root)) - _on_template(template, root), axis=1
    )
    length = float(np.ptp(template.vertices[:, 1])) or 1.0
    # v rises by (half / length) / tan(angle) across the vane, so the barb meets the rachis at the
    # angle; near the tip the barb ends at v = 1 before it reaches the edge.
    rise = half / length / np.tan(np.radians(BARB_ANGLE))
    top = np.where(rise > 0, np.minimum(1.0, (1.0 - v0) / np.maximum(rise, 1e-12)), 1.0)
    end = np.stack([0.5 + 0.5 * side * top, v0 + rise * top], -1)
    reach = _reach(template, root, end)
    # Each barb is sampled evenly over the part of its path that stays on the vane (to the
    # template's outline); a barb whose root is off the vane (uv that leave the rachis bare) has none.
    t = np.linspace(0.0, 1.0, BARB_POINTS)
    uv = root[:, None] + (t[None, :] * np.maximum(reach, 0)[:, None])[..., None] * (end - root)[:, None]
    C = len(root)
    W, on = _weights(template, uv.reshape(-1, 2))
    keep = (reach > 0) & on.reshape(C, BARB_POINTS).all(axis=1)
    spacing = length / barbs * np.sin(np.radians(BARB_ANGLE))  # between neighbouring barbs, across them
    r0 = 0.5 * coverage * spacing  # a barb's radius at the rachis
    radius = r0 * (1.0 - (1.0 - BARB_TAPER) * t)
    rows_kept = np.flatnonzero(keep)
    barb = _Layout(
        W.reshape(C, BARB_POINTS, -1)[rows_kept].reshape(-1, W.shape[1]),
        np.tile(radius, len(rows_kept)),
        uv[rows_kept].reshape(-1, 2),
        len(rows_kept),
        BARB_POINTS,
    )
    v = np.linspace(0.0, 1.0, RACHIS_POINTS)
    ruv = np.stack([np.full_like(v, 0.5), v], -1)
    RW, ron = _weights(template, ruv)
    if not ron.all():
        raise FarmcoatError(f"{template.name}: the rachis (u = 0.5) leaves the template's uv at v = {v[~ron][0]:.3g}")
    rachis = _Layout(RW, RACHIS_WIDTH * r0 * (1.0 - (1.0 - RACHIS_TAPER) * v), ruv, 1, RACHIS_POINTS)
    return barb, rachis


@functools.lru_cache(maxsize=32)
def _strand_layout(template: Template) -> _Layout:
    """One curve through the centroids of the template's layers (base vertex first)."""
    layer = template.layer_of
    count = int(layer.max()) + 1
    n = np.bincount(layer, minlength=count).astype(np.float64)
    W = np.zeros((count, len(template.vertices)))
    W[layer, np.arange(len(layer))] = 1.0 / n[layer]
    centre = W @ template.vertices
    spread = np.linalg.norm(template.vertices - centre[layer], axis=1)
    radius = np.bincount(layer, weights=spread, minlength=count) / n
    uv = np.stack([np.full(count, 0.5), np.linspace(0.0, 1.0, count)], -1)
    return _Layout(W, radius, uv, 1, count)


# -- curves on feathers -----------------------------------------------------------------------------------
def _check(
    template: Template, feathers: ArrayLike, scales: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    P = np.asarray(feathers, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (len(template.vertices), 3):
        raise FarmcoatError(
            f"barbs: feathers must be (M, {len(template.vertices)}, 3) for {template.name}, got shape {P.shape}"
        )
    s = np.asarray(scales, dtype=np.float64)
    s = np.full(len(P), float(s)) if s.ndim == 0 else s.reshape(-1)
    if s.shape != (len(P),) or not (np.isfinite(s).all() and (s >= 0).all()):
        raise FarmcoatError(f"barbs: scales must be one finite number >= 0 or one per feather ({len(P)})")
    return P, s


def _curves(layout: _Layout, P: NDArray[np.float64], scales: NDArray[np.float64], basis: str) -> Curves:
    """The layout's curves on every feather of ``P`` (M,J,3): (M * curves) curves, feather by feather."""
    M, C, K = len(P), layout.curves, layout.points
    points = np.matmul(layout.weights, P).reshape(M * C, K, 3)
    radii = (scales[:, None] * layout.radii[None, :]).reshape(M * C, K)
    uv = layout.uv.reshape(C, K, 2)
    mid = np.broadcast_to(0.5 * (uv[:, 1:] + uv[:, :-1]), (M, C, K - 1, 2)).reshape(M * C, K - 1, 2)
    if basis == "bspline":
        # Mirror points: a uniform cubic B-spline over (2 p0 - p1, p0, .., pn, 2 pn - pn-1) starts at p0
        # and ends at pn, with the direction of the first and last segments there.
        points = np.concatenate(
            [2 * points[:, :1] - points[:, 1:2], points, 2 * points[:, -1:] - points[:, -2:-1]], axis=1
        )
        radii = np.concatenate(
            [
                np.maximum(2 * radii[:, :1] - radii[:, 1:2], 0),
                radii,
                np.maximum(2 * radii[:, -1:] - radii[:, -2:-1], 0),
            ],
            axis=1,
        )
    return Curves(points, radii, np.repeat(np.arange(M, dtype=np.int64), C), np.ascontiguousarray(mid), basis)


def feather_curves(
    template: Template,
    feathers: ArrayLike,
    scales: ArrayLike,
    barbs: int = DEFAULT_BARBS,
    coverage: float = DEFAULT_COVERAGE,
    basis: str = "bspline",
) -> dict[str, Curves]:
    """The curves of deformed feathers ``feathers`` (M,J,3) of ``template``, each of size
    ``scales`` (one per feather, or one for all): ``{"barbs": .., "rachis": ..}`` for a template
    with uv (``barbs`` per vane, filling ``coverage`` of the space between them at their roots),
    ``{"strands": ..}`` for one without."""
    if basis not in BASES:
        raise FarmcoatError(f"barbs: unknown curve basis {basis!r} (choose from {', '.join(BASES)})")
    if isinstance(barbs, bool) or not isinstance(barbs, (int, np.integer)) or not 1 <= barbs <= 4096:
        raise FarmcoatError(f"barbs: {barbs!r} barbs per vane; must be an integer in 1..4096")
    if not 0 < float(coverage) <= 1:
        raise FarmcoatError(f"barbs: coverage {coverage!r} must be in (0, 1]")
    P, s = _check(template, feathers, scales)
    if template.uv is None:
        return {"strands": _curves(_strand_layout(template), P, s, basis)}
    barb, rachis = _vane_layout(template, int(barbs), float(coverage))
    return {"barbs": _curves(barb, P, s, basis), "rachis": _curves(rachis, P, s, basis)}


def curve_counts(
    template: Template, barbs: int = DEFAULT_BARBS, coverage: float = DEFAULT_COVERAGE, basis: str = "bspline"
) -> tuple[int, int]:
    """(curves, control points) that :func:`feather_curves` makes per feather of ``template``:
    what a frame's curves cost, known before any feather is deformed."""
    layouts = [_strand_layout(template)] if template.uv is None else _vane_layout(template, int(barbs), float(coverage))
    extra = 2 if basis == "bspline" else 0  # the mirrored end points
    return sum(x.curves for x in layouts), sum(x.curves * (x.points + extra) for x in layouts)


# -- Mitsuba's curve file -------------------------------------------------------------------------------------
def curve_file_text(curves: Curves, start: int = 0, stop: int | None = None) -> str:
    """Curves ``start:stop`` in Mitsuba's curve file format: one control point ``x y z radius`` a
    line, curves separated by an empty line."""
    pts = np.concatenate([curves.points, curves.radii[..., None]], axis=-1)[start:stop].astype(np.float32)
    if not len(pts):
        return ""
    line = "%.8g %.8g %.8g %.8g\n"
    # One format string per chunk: much faster than a Python loop over control points.
    text: str = ((line * pts.shape[1] + "\n") * len(pts)) % tuple(pts.reshape(-1).tolist())
    return text


def write_curve_file(path: str | os.PathLike[str], curves: Curves, chunk: int = 20000) -> Path:
    """Write ``curves`` to ``path`` for Mitsuba's ``bsplinecurve`` / ``linearcurve`` plugins
    (:func:`curve_file_text`), atomically, ``chunk`` curves at a time (bounded memory). Anything
    with ``points`` (C,K,3) and ``radii`` (C,K) will do (a render scene's curves)."""
    path = Path(path)
    if len(curves.points) == 0:
        raise FarmcoatError(f"{path}: no curves to write (Mitsuba refuses an empty curve file)")
    if not (np.isfinite(curves.points).all() and np.isfinite(curves.radii).all()):
        raise FarmcoatError(f"{path}: curves with NaN or infinite control points")
    with atomic_path(path) as tmp:
        try:
            with open(tmp, "w", encoding="ascii") as out:
                for lo in range(0, len(curves.points), chunk):
                    out.write(curve_file_text(curves, lo, lo + chunk))
        except OSError as exc:
            raise write_failure(path, exc) from None
    return path
