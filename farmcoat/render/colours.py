"""Per-feather colour variation shared by every renderer, so Mitsuba and POV-Ray colour a coat alike.

A feather's colour depends only on the material (``colour``, ``variation``, ``seed``) and its own id,
through a counter-based hash: culling other feathers (``visible_only``) or reordering faces never
changes it, and the same input gives the same colours bit for bit on every platform.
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


def feather_colours(material, feather_id) -> np.ndarray:
    """(F,3) linear RGB in [0, 1]: ``material.colour`` jittered per feather id (one id per face).

    A face with id -1 (no feather) keeps ``colour``.

    With ``v = material.variation`` and four uniforms ``u0..u3`` per feather, the colour is
    ``clip(colour * (1 + v (2 u0 - 1)) * (1 + 0.3 v (2 u_c - 1)), 0, 1)`` for channel ``c`` = 1..3:
    an overall brightness change of up to ``v`` and a per-channel tint of up to ``0.3 v``. ``v = 0``
    returns ``colour`` exactly.
    """
    ids = np.asarray(feather_id, dtype=np.int64).reshape(-1)
    base = np.asarray(material.colour, dtype=np.float64).reshape(1, 3)
    v = float(material.variation)
    if v == 0.0:
        return np.repeat(base, ids.shape[0], axis=0)
    u = _uniforms(material.seed, ids, 4)
    jitter = (1.0 + v * (2.0 * u[:, :1] - 1.0)) * (1.0 + 0.3 * v * (2.0 * u[:, 1:] - 1.0))
    return np.where(ids[:, None] < 0, base, np.clip(base * jitter, 0.0, 1.0))


def face_colours(item) -> np.ndarray | None:
    """(F,3) per-face colours of a MeshItem: ``face_colours`` if given, else the material colour
    jittered per feather when ``variation > 0`` (a mesh without ``feather_id`` is one feather, id 0),
    else None (one colour for the whole mesh)."""
    if item.face_colours is not None:
        return np.asarray(item.face_colours, dtype=np.float64)
    if item.material.variation > 0:
        ids = np.zeros(len(item.faces), np.int64) if item.feather_id is None else item.feather_id
        return feather_colours(item.material, ids)
    return None
