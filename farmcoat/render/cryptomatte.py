"""Cryptomatte ID mattes (Psyop's specification, version 1.2) for coats and feathers.

A Cryptomatte layer ``NAME`` holds ranks of (ID, coverage) pairs per pixel, two ranks to an RGBA
channel set: ``NAME00.R`` = ID of rank 0, ``.G`` = its coverage, ``.B`` = ID of rank 1, ``.A`` = its
coverage, then ``NAME01`` for ranks 2 and 3, and so on; ranks go by coverage, largest first. An ID is
the MurmurHash3_x86_32 (seed 0) of the object's name as a float32 bit pattern, its exponent nudged off
0 and 255 so it is never a denormal, infinity or NaN. The header names each layer under
``cryptomatte/<key>/`` (key: the first 7 hex digits of the hash of the layer name): ``name``,
``hash`` = ``MurmurHash3_32``, ``conversion`` = ``uint32_to_float32`` and ``manifest`` (JSON, name ->
8 hex digits of the bits of its float32 ID, the value in the pixels; :func:`name_ids` makes both).

Coverage comes from real per-sample weights: :func:`encode` takes, per pixel, the object each of its
S samples hit (the samples of a box filter, equal weights by default), so edges are soft and the
coverages of a covered pixel sum to 1.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import mmh3
import numpy as np
from numpy.typing import ArrayLike, NDArray

from farmcoat.errors import FarmcoatError

#: ranks written by default (3 RGBA channel sets, the specification's usual depth)
RANKS = 6


def name_hash(name: str) -> int:
    """MurmurHash3_x86_32 of ``name`` (UTF-8, seed 0) as an unsigned 32-bit integer."""
    return int(mmh3.hash(name.encode("utf-8"), 0, signed=False))


def hash_to_float(hashes: ArrayLike) -> NDArray[np.float32]:
    """The specification's uint32 -> float32 conversion: flip the lowest exponent bit when the
    exponent is 0 or 255, then reinterpret the bits."""
    h = np.asarray(hashes, dtype=np.uint32).copy()
    exponent = (h >> np.uint32(23)) & np.uint32(255)
    h[(exponent == 0) | (exponent == 255)] ^= np.uint32(1 << 23)
    return h.view(np.float32)


def name_ids(names: Sequence[str]) -> NDArray[np.float32]:
    """The float32 IDs of ``names``, as the pixels and the manifest carry them."""
    return hash_to_float(np.array([name_hash(n) for n in names], dtype=np.uint32))


def layer_key(layer: str) -> str:
    """The metadata key of a Cryptomatte layer: the first 7 hex digits of its name's hash."""
    return f"{name_hash(layer):08x}"[:7]


def manifest(names: Sequence[str]) -> dict[str, str]:
    """``{name: 8 hex digits of the bits of its float32 ID}`` for the objects of a layer.

    The bits after the conversion, not the raw hash: they differ where the hash's exponent is 0 or 255,
    and a decoder looks the pixels' IDs up by these digits."""
    bits = name_ids(names).view(np.uint32)
    return {name: f"{int(b):08x}" for name, b in zip(names, bits.tolist())}


def metadata(layer: str, names: Sequence[str]) -> dict[str, str]:
    """The EXR header attributes that describe Cryptomatte ``layer`` and its objects."""
    key = f"cryptomatte/{layer_key(layer)}"
    return {
        f"{key}/name": layer,
        f"{key}/hash": "MurmurHash3_32",
        f"{key}/conversion": "uint32_to_float32",
        f"{key}/manifest": json.dumps(manifest(names), sort_keys=True, separators=(",", ":")),
    }


def encode(
    samples: ArrayLike, names: Sequence[str], layer: str, weights: ArrayLike | None = None, ranks: int = RANKS
) -> tuple[dict[str, NDArray[np.float32]], dict[str, str]]:
    """The channels and header attributes of Cryptomatte ``layer``.

    ``samples`` (H, W, S) holds, per pixel, the index into ``names`` of the object each sample hit
    (-1: nothing); ``weights`` (S,) are the samples' filter weights (default equal, summing to 1).
    Objects no sample hit are left out of the manifest.
    """
    ids = np.asarray(samples, dtype=np.int64)
    if ids.ndim != 3 or ids.shape[2] < 1:
        raise FarmcoatError(f"cryptomatte {layer}: samples: expected (H, W, S), got shape {ids.shape}")
    if ids.size and (ids.min() < -1 or ids.max() >= len(names)):
        raise FarmcoatError(f"cryptomatte {layer}: samples: object indices must lie in -1..{len(names) - 1}")
    if ranks < 2 or ranks % 2:
        raise FarmcoatError(f"cryptomatte {layer}: ranks: must be an even number >= 2 (got {ranks})")
    H, W, S = ids.shape
    w = np.full(S, 1.0 / S) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (S,) or not np.isfinite(w).all() or (w < 0).any():
        raise FarmcoatError(f"cryptomatte {layer}: weights: need {S} finite weights >= 0")
    w = w / w.sum() if w.sum() > 0 else w
    # Coverage of the object under each sample (its weight summed over the samples that hit it), kept at
    # the first sample of each object so that every object of a pixel appears once.
    same = ids[..., :, None] == ids[..., None, :]
    coverage = (same * w[None, None, None, :]).sum(axis=-1)
    first = ~np.triu(same, k=1).any(axis=-2)
    score = np.where(first & (ids >= 0), coverage, -1.0)
    # Largest coverage first; ties by object index (deterministic).
    order = np.lexsort((ids, -score), axis=-1)[..., :ranks]
    rank_ids = np.take_along_axis(ids, order, axis=-1)
    rank_cov = np.take_along_axis(score, order, axis=-1)
    if rank_ids.shape[-1] < ranks:  # fewer samples than ranks: pad with empty ranks
        pad = ranks - rank_ids.shape[-1]
        rank_ids = np.concatenate([rank_ids, np.full((H, W, pad), -1)], axis=-1)
        rank_cov = np.concatenate([rank_cov, np.full((H, W, pad), -1.0)], axis=-1)
    empty = rank_cov <= 0
    floats = name_ids(names)
    id_values = np.where(empty, np.float32(0.0), floats[np.where(empty, 0, rank_ids)] if len(names) else 0.0)
    cov_values = np.where(empty, 0.0, rank_cov).astype(np.float32)
    channels: dict[str, NDArray[np.float32]] = {}
    for level in range(ranks // 2):
        a, b = 2 * level, 2 * level + 1
        for suffix, values in (
            ("R", id_values[..., a]),
            ("G", cov_values[..., a]),
            ("B", id_values[..., b]),
            ("A", cov_values[..., b]),
        ):
            channels[f"{layer}{level:02d}.{suffix}"] = np.ascontiguousarray(values, dtype=np.float32)
    hit = np.unique(ids[ids >= 0])
    return channels, metadata(layer, [names[i] for i in hit])


def feather_names(coat_names: Sequence[str], feather_coat: ArrayLike, feather_index: ArrayLike) -> list[str]:
    """Stable object names of feathers: ``COAT/ID`` with the feather's id within its coat (the same
    feather keeps its name, and so its matte, on every frame)."""
    coats = np.asarray(feather_coat, dtype=np.int64)
    index = np.asarray(feather_index, dtype=np.int64)
    return [f"{coat_names[c]}/{i}" for c, i in zip(coats.tolist(), index.tolist())]
