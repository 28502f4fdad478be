"""Per-feather colour variation shared by every renderer, so Mitsuba and POV-Ray colour a coat alike.

A feather's colour depends only on the material (``colour``, ``variation``, ``seed``), its base
colour (the colour map or region at its root, when given) and its own id, through a counter-based
hash: culling other feathers (``visible_only``) or reordering faces never changes it, and the same
input gives the same colours bit for bit on every platform.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser: a well-mixed uint64 hash of each element (wrapping arithmetic)."""
    x = x + _GOLDEN
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def _uniforms(seed: int, ids, count: int) -> np.ndarray:
    """(len(ids), count) floats in [0, 1), a deterministic function of ``(seed, id, column)``."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1).astype(np.uint64)
    base = _splitmix64(_splitmix64(np.full(1, seed & 0xFFFFFFFFFFFFFFFF, dtype=np.uint64)) ^ ids)
    h = _splitmix64(base[:, None] ^ np.arange(1, count + 1, dtype=np.uint64)[None, :] * _GOLDEN)
    return (h >> np.uint64(11)).astype(np.float64) * 2.0**-53  # top 53 bits -> exact doubles


def _bases(material, count: int, base) -> np.ndarray:
    """(count,3): ``base`` given per id, or ``material.colour`` for every id."""
    if base is None:
        return np.repeat(np.asarray(material.colour, dtype=np.float64).reshape(1, 3), count, axis=0)
    return np.array(base, dtype=np.float64).reshape(count, 3)


def feather_colours(material, feather_id, base=None) -> np.ndarray:
    """(F,3) linear RGB in [0, 1]: the base colour jittered per feather id (one id per face).

    ``base`` (F,3) is each face's base colour (its feather root's colour map or region colour);
    None: ``material.colour`` for all. A face with id -1 (no feather) keeps its base.

    With ``v = material.variation`` and four uniforms ``u0..u3`` per feather, the colour is
    ``clip(base * (1 + v (2 u0 - 1)) * (1 + 0.3 v (2 u_c - 1)), 0, 1)`` for channel ``c`` = 1..3:
    an overall brightness change of up to ``v`` and a per-channel tint of up to ``0.3 v``. ``v = 0``
    returns the base exactly.
    """
    ids = np.asarray(feather_id, dtype=np.int64).reshape(-1)
    base = _bases(material, ids.shape[0], base)
    v = float(material.variation)
    if v == 0.0:
        return base
    u = _uniforms(material.seed, ids, 4)
    jitter = (1.0 + v * (2.0 * u[:, :1] - 1.0)) * (1.0 + 0.3 * v * (2.0 * u[:, 1:] - 1.0))
    return np.where(ids[:, None] < 0, base, np.clip(base * jitter, 0.0, 1.0))


def face_colours(item) -> np.ndarray | None:
    """(F,3) per-face colours of a MeshItem: ``face_colours`` if given, else the base colours
    (``base_colours``, or the material colour) jittered per feather when there are base colours
    or ``variation > 0`` (a mesh without ``feather_id`` is one feather, id 0), else None (one
    colour for the whole mesh)."""
    if item.face_colours is not None:
        return np.asarray(item.face_colours, dtype=np.float64)
    if item.base_colours is not None or item.material.variation > 0:
        ids = np.zeros(len(item.faces), np.int64) if item.feather_id is None else item.feather_id
        return feather_colours(item.material, ids, item.base_colours)
    return None


# -- patterns across a feather (from the template's uv) ---------------------------------------------
def _smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def vertex_feather_ids(faces, feather_id, vertex_count: int) -> np.ndarray:
    """(V,) the feather id of each vertex (that of a face using it; -1 for unused vertices)."""
    ids = np.full(vertex_count, -1, dtype=np.int64)
    faces = np.asarray(faces, dtype=np.int64)
    ids[faces.reshape(-1)] = np.repeat(np.asarray(feather_id, dtype=np.int64), 3)
    return ids


def tip_weight(material, v) -> np.ndarray:
    """How much of ``tip_colour`` shows at height ``v``: ``smoothstep(1 - tip_length, 1, v)``
    (``v`` itself when ``tip_length`` is 1, a gradient from base to tip); 0 without a tip colour."""
    v = np.asarray(v, dtype=np.float64)
    if material.tip_colour is None:
        return np.zeros_like(v)
    length = float(material.tip_length)
    return np.clip(v, 0.0, 1.0) if length >= 1 else _smoothstep(1.0 - max(length, 1e-6), 1.0, v)


def bar_weight(material, u, v) -> np.ndarray:
    """How much of ``bar_colour`` shows at ``(u, v)``: ``bars`` chevron bands,
    ``smoothstep(e - 0.08, e + 0.08, c)`` with ``c = 0.5 + 0.5 cos(2 pi bars (v + 0.12 a))``,
    ``a = |2u - 1|`` and ``e = 1 - bar_width``; none below ``v = 0.05``."""
    u, v = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))
    if material.bars <= 0:
        return np.zeros_like(u)
    a = np.abs(2.0 * u - 1.0)
    c = 0.5 + 0.5 * np.cos(2.0 * np.pi * material.bars * (v + 0.12 * a))
    edge = 1.0 - float(material.bar_width)
    return _smoothstep(edge - 0.08, edge + 0.08, c) * (v > 0.05)


def blend_colours(material, ids, base=None) -> tuple[np.ndarray, np.ndarray]:
    """(tip, bar) colours per id, jittered per feather exactly as :func:`feather_colours` jitters
    the base colour (same uniforms), so a feather's tip and bars shift with its body colour. The
    bar colour defaults to the base colour at 40 %; a missing tip colour gives the base colour.
    ``base``: as for :func:`feather_colours`."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    base = _bases(material, ids.shape[0], base)
    fixed = lambda c: np.broadcast_to(np.asarray(c, dtype=np.float64), base.shape)  # noqa: E731
    tip = base if material.tip_colour is None else fixed(material.tip_colour)
    bar = 0.4 * base if material.bar_colour is None else fixed(material.bar_colour)
    return feather_colours(material, ids, tip), feather_colours(material, ids, bar)


def pattern_colours(material, ids, uv, base=None, feather=None) -> np.ndarray:
    """(len(uv),3) linear RGB at points ``uv`` of feathers ``ids``: the feather's colour, blended
    towards its bar colour by :func:`bar_weight`, then towards its tip colour by
    :func:`tip_weight` (what Mitsuba's textures compute per shading point, for renderers that
    colour per vertex). ``base``: as for :func:`feather_colours`, per point. ``feather`` (len(uv),),
    when given: ``ids`` and ``base`` are one per feather and ``feather`` picks each point's (the
    per-feather colours are then worked out once a feather, not once a point)."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    colour = feather_colours(material, ids, base)
    tip, bar = blend_colours(material, ids, base)
    if feather is not None:
        colour, tip, bar = colour[feather], tip[feather], bar[feather]
    out = colour + (bar - colour) * bar_weight(material, uv[:, 0], uv[:, 1])[:, None]
    return np.clip(out + (tip - out) * tip_weight(material, uv[:, 1])[:, None], 0.0, 1.0)


def vertex_colours(item) -> np.ndarray | None:
    """(V,3) per-vertex colours of a MeshItem whose material is patterned and that has ``uv``,
    else None."""
    if item.uv is None or not item.material.patterned:
        return None
    fid = np.zeros(len(item.faces), np.int64) if item.feather_id is None else item.feather_id
    ids = vertex_feather_ids(item.faces, fid, len(item.vertices))
    base = None
    if item.base_colours is not None:  # a feather's faces share one base colour: any face's will do
        base = np.asarray(item.material.colour, dtype=np.float64) * np.ones((len(item.vertices), 3))
        base[np.asarray(item.faces).reshape(-1)] = np.repeat(np.asarray(item.base_colours, dtype=np.float64), 3, 0)
    return pattern_colours(item.material, np.maximum(ids, 0), item.uv, base)


def vane_opacity(material, width: int = 128, height: int = 256) -> np.ndarray:
    """(height, width) opacity in [0, 1] over the vane's uv square (row 0 at v = 0, column 0 at
    u = 0): the texture of ``material.outline`` and ``material.barbs``.

    With ``a = |2u - 1|``: barbs leave the rachis towards the tip, along lines of constant
    ``phase = barbs (v - 0.35 a)``; the outline is a soft edge from ``1 - outline`` to 1 in ``a``,
    serrated at each barb's end (the edge moves in by up to ``outline / 2`` between barbs); the gap
    between two barbs is ``barb_gap`` transparent, fading in from ``a = 0.04`` so the rachis stays
    whole. Both are 1 (opaque) when 0.
    """
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    a = np.abs(2.0 * u[None, :] - 1.0)
    V = v[:, None]
    opacity = np.ones((height, width))
    between = np.zeros((height, width))
    if material.barbs > 0:
        phase = material.barbs * (V - 0.35 * a)
        between = 0.5 - 0.5 * np.cos(2.0 * np.pi * phase)  # 0 on a barb, 1 midway between two
        gap = _smoothstep(0.55, 0.95, between) * _smoothstep(0.02, 0.06, a)
        opacity = opacity * (1.0 - float(material.barb_gap) * gap)
    if material.outline > 0:
        width_edge = float(material.outline)
        edge = 1.0 - width_edge * (0.25 + 0.5 * between)  # serrated: the barbs reach further out
        opacity = opacity * (1.0 - _smoothstep(edge - 0.5 * width_edge, np.minimum(edge + 0.05, 1.0), a))
        # and the tip rounds off over the last rows
        opacity = opacity * (1.0 - _smoothstep(1.0 - 0.5 * width_edge, 1.0, V) * _smoothstep(0.0, 0.6, a))
    return np.clip(opacity, 0.0, 1.0)
