"""Large output arrays whose memory is faulted in by one call, not page by page as it is written.

A coat of a million feathers is a 1.1 GiB array. Written page by page from numba's threads, each new
4 KiB page costs a page fault; on a virtual machine that backs its memory lazily (this project's
2-core machines are such: 30-48 us a page, 12.6 s for 1.1 GiB) that costs more than the deformation
itself. ``mmap`` with ``MAP_POPULATE`` maps and faults the whole array in the kernel at once (0.29 s
for the same 1.1 GiB there); on other Linux machines it costs what the faults would have.
"""

from __future__ import annotations

import mmap

import numpy as np
from numpy.typing import DTypeLike, NDArray

#: Arrays from this size up are mapped with MAP_POPULATE. glibc's malloc serves every block above
#: 32 MiB from a fresh mapping anyway (its largest dynamic mmap threshold), so nothing it could have
#: reused warm is given up.
POPULATE_BYTES = 64 * 2**20


def empty(shape: int | tuple[int, ...], dtype: DTypeLike = np.float64) -> NDArray:
    """An uninitialised C-ordered array, like ``np.empty``, faulted in at once when it is large and
    the platform has ``MAP_POPULATE`` (Linux); where the mapping fails (no room), ``np.empty``."""
    dtype = np.dtype(dtype)
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    size = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    flags = getattr(mmap, "MAP_POPULATE", None)
    if size < POPULATE_BYTES or flags is None:
        return np.empty(shape, dtype)
    try:
        memory = mmap.mmap(-1, size, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | flags)
    except OSError:
        return np.empty(shape, dtype)
    # The array keeps the mapping alive; it is unmapped when the last view of it goes.
    return np.frombuffer(memory, dtype=dtype).reshape(shape)
