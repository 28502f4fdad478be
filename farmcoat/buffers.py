"""Memory for large arrays, in small pages faulted in by one call.

numpy asks the kernel for transparent huge pages (``madvise``) for every array of 4 MiB and up. On
a virtual machine that hands freed memory back to its host (free page reporting, as this project's
2-core machines do), each huge page comes from memory so handed back, and faulting it in costs
about 11 s a GiB (7.7-11.6 s measured), where small pages come first from memory the machine
still holds (0.34-0.36 s for the first GiB). A coat of a million feathers is a 1.1 GiB array.

:func:`empty` maps large arrays itself, without huge pages and with ``MAP_POPULATE`` (the pages
faulted in by the kernel in one call), whatever numpy's setting; :func:`small_pages_by_default`
turns numpy's huge pages off for the command line's processes (numpy's own
``NUMPY_MADVISE_HUGEPAGE``, read once, when numpy is imported), so its temporaries gain too.
"""

from __future__ import annotations

import mmap
import os
from collections.abc import MutableMapping
from typing import TYPE_CHECKING

from .errors import FarmcoatError

if TYPE_CHECKING:
    from numpy.typing import DTypeLike, NDArray

#: numpy's switch for its transparent huge pages ("0" off, "1" on).
HUGEPAGE_ENV = "NUMPY_MADVISE_HUGEPAGE"

#: Arrays from this size up are mapped here. glibc's malloc serves every block above 32 MiB from a
#: fresh mapping anyway (its largest dynamic mmap threshold), so nothing it could have reused warm
#: is given up.
POPULATE_BYTES = 64 * 2**20


def small_pages_by_default(environ: MutableMapping[str, str] = os.environ) -> None:
    """numpy without transparent huge pages in this process (if numpy is not imported yet) and the
    processes it starts, unless ``NUMPY_MADVISE_HUGEPAGE`` is set already. On these machines the
    bird at 1280x720 renders in 10.4-10.5 s with small pages against 13.6-15.7 s with huge ones.
    A value numpy cannot read (it takes an integer, and fails on its import otherwise) is an error."""
    value = environ.setdefault(HUGEPAGE_ENV, "0")
    try:
        int(value)
    except ValueError:
        raise FarmcoatError(f"{HUGEPAGE_ENV}={value!r}: must be 0 (small pages) or 1 (numpy's huge pages)") from None


def empty(shape: int | tuple[int, ...], dtype: DTypeLike = float) -> NDArray:
    """An uninitialised C-ordered array, like ``np.empty``; from :data:`POPULATE_BYTES` up (where
    the platform has ``MAP_POPULATE``: Linux) mapped in small pages faulted in at once. Where the
    mapping fails (no room), ``np.empty``."""
    import numpy as np  # not at import: the command line sets numpy's pages before numpy loads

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
