"""A cache on disk of arrays computed from an input file, keyed by the file's bytes.

Every ``farmcoat frame`` process (a farm task, an array job) would otherwise parse the same mesh
anew, importing the library that reads it. The parsed arrays are kept as ``.npz`` files under
``FARMCOAT_CACHE`` (default ``$XDG_CACHE_HOME/farmcoat``, else ``~/.cache/farmcoat``; ``off`` turns
the cache off), each named by a hash of the file's bytes and of what was computed from them (the
reader and its library's version), so an edited file or a new reader is a new entry and an entry
is never stale. Entries are written atomically, each with a SHA-256 of its key and arrays (names,
dtypes, shapes and bytes) in the zip's comment. One that is not what was stored (cannot be read,
is cut short, lacks the digest, has arrays edited, left out or declared larger than the file) is
a miss: computed anew and written again, never used and never an error. A cache that cannot be
written is passed over: it only saves time, and the arrays are the same either way. Processes
that miss the same entry at once (the workers of a shot starting together) compute it once: the
first holds a lock on it while it computes and stores, the others wait for the lock, then read
what it stored.

Housekeeping: a hit sets the entry's modification time, so that it is the entry's last use.
:func:`entries` lists the cache, :func:`prune` removes entries by age or least recently used first
down to a size, and every store prunes the cache down to ``FARMCOAT_CACHE_MAX`` (default 8 GiB).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import math
import os
import re
import stat
import time
import zipfile
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from .errors import EnvironmentFailure, FarmcoatError
from .fileio import atomic_path, file_sha256

ENV = "FARMCOAT_CACHE"
MAX_ENV = "FARMCOAT_CACHE_MAX"
DEFAULT_MAX = 8 * 2**30

MESH, LEVELS, TEMPORARY = "mesh", "levels plan", "temporary"
#: A temporary file younger than this may belong to a writer still at work: prune leaves it.
TEMPORARY_AGE = 3600.0

_KEY = r"(?:levels-)?[0-9a-f]{64}"
_ENTRY_NAME = re.compile(rf"{_KEY}\.npz")
#: fileio.atomic_path's temporaries: ``.NAME.`` + mkstemp's random letters + ``.tmp`` + the extension.
_TEMPORARY_NAME = re.compile(rf"\.{_KEY}\.npz\.[A-Za-z0-9_]+\.tmp\.npz")
#: The lock held while an entry is computed (see _computing); one left by a killed process is a temporary.
_LOCK_NAME = re.compile(rf"\.{_KEY}\.lock")
_SIZE = re.compile(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*(?:([kmgt])(?:i?b)?|b)?\s*", re.IGNORECASE)
_SIZE_HELP = "a size in bytes, or with K, M, G or T (powers of 1024), e.g. 500M, 8G, 1.5GiB"
#: A size no file (so no cache) reaches: the largest offset of a POSIX file.
_MAX_SIZE = 2**63
#: The start of an entry's zip comment; the digest's hex digits follow.
_DIGEST_TAG = b"farmcoat cache entry, sha256 "
#: Bytes of an array read (and hashed, while they are in the processor's cache) at a time.
_CHUNK = 2**22


@dataclasses.dataclass(frozen=True)
class Entry:
    """One file of the cache: ``last_used`` is its modification time (POSIX seconds), ``kind``
    :data:`MESH`, :data:`LEVELS` or :data:`TEMPORARY` (a write that has not finished, or died)."""

    path: Path
    size: int
    last_used: float
    kind: str


def cache_dir() -> Path | None:
    """Where entries live, or None when ``FARMCOAT_CACHE`` is ``off``."""
    value = os.environ.get(ENV, "").strip()
    if value.lower() == "off":
        return None
    if value:
        return Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "farmcoat"


def parse_size(text: str) -> int:
    """Bytes in ``text``: a number, optionally with K, M, G or T (and ``B`` or ``iB``), powers of
    1024, any case: ``"500M"``, ``"8g"``, ``"1.5GiB"``, ``"4096"``. Else a one-line FarmcoatError."""
    match = _SIZE.fullmatch(text)
    if match is None:
        raise FarmcoatError(f"{text[:40]!r}: not {_SIZE_HELP}")
    number, unit = match.groups()
    size = Fraction(number) * 1024 ** ("kmgt".index(unit.lower()) + 1 if unit else 0)  # exact: no float rounding
    # A fraction of a byte is a slip (0.5 meant as GiB), not 0: that would be no bound, or prune all.
    if size.denominator != 1 and (not unit or size < 1):
        raise FarmcoatError(
            f"{text[:40]!r}: not a size: a fraction of a byte (a number alone counts bytes: 0.5G is half a GiB)"
        )
    if size >= _MAX_SIZE:
        raise FarmcoatError(f"{text[:40]!r}: not a size: more than 8 EiB")
    return int(size)


def format_size(n: float) -> str:
    """``n`` bytes in words: ``512 B``, ``3.0 KiB``, ``70.4 MiB``, ``1.5 GiB``."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024:
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"


def cache_limit() -> int | None:
    """``FARMCOAT_CACHE_MAX`` in bytes (default :data:`DEFAULT_MAX`), or None for no bound (``0``
    or ``off``)."""
    given = os.environ.get(MAX_ENV, "").strip()
    if not given:
        return DEFAULT_MAX
    if given.lower() == "off":
        return None
    try:
        limit = parse_size(given)
    except FarmcoatError as exc:
        raise FarmcoatError(f"{MAX_ENV}={exc}; 0 or off for no bound") from None
    return limit or None


def file_key(path: str | os.PathLike[str], *what: str) -> str:
    """The entry name for ``what`` computed from the file at ``path``: a SHA-256 of both."""
    return hashlib.sha256("\0".join((*what, file_sha256(path))).encode()).hexdigest()


def cached_arrays(
    key: str,
    compute: Callable[[], dict[str, np.ndarray]],
    names: Collection[str] | None = None,
    folder: Path | None = None,
) -> dict[str, np.ndarray]:
    """The arrays stored under ``key``, or ``compute()``'s, stored for next time (then the cache is
    pruned to ``FARMCOAT_CACHE_MAX``, least recently used first, sparing this entry). ``names``,
    where given, are the names ``compute`` returns: an entry holding others is a miss. An error
    that ``compute`` raises is raised, and nothing is stored. ``folder``: a folder of its own to
    keep the entry in instead of the cache (a run's shot plan), never pruned nor turned off."""
    limit = None
    if folder is None:
        folder = cache_dir()
        if folder is None:
            return compute()
        limit = cache_limit()  # a bad bound is refused before any work
    entry = folder / f"{key}.npz"
    arrays = _read(entry, key, names)
    if arrays is not None:
        return arrays
    with _computing(folder, key):
        arrays = _read(entry, key, names)  # stored meanwhile by the process this one waited for
        if arrays is not None:
            return arrays
        arrays = compute()
        try:
            _write(entry, key, arrays)
        except EnvironmentFailure:
            return arrays  # no room or no permission: the next process computes them too
    if limit is not None:
        _remove(entries(), max_bytes=limit, keep=entry)
    return arrays


def _write(entry: Path, key: str, arrays: Mapping[str, np.ndarray]) -> None:
    """Store ``arrays`` under ``key`` at ``entry``, atomically: an ``.npz`` (a ``NAME.npy`` for each
    array, in C order, not compressed) with, in the zip's comment, the SHA-256 of ``key`` and of
    each array's :func:`_describe` and bytes, in the order stored."""
    digest = hashlib.sha256(key.encode())
    with atomic_path(entry) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as zf:
        for name, given in arrays.items():
            a = np.asarray(given, order="C")  # the bytes hashed are the bytes written
            digest.update(_describe(name, a.dtype, a.shape))
            digest.update(_bytes(a))
            with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, a, allow_pickle=False)
        zf.comment = _DIGEST_TAG + digest.hexdigest().encode()


def _read(entry: Path, key: str, names: Collection[str] | None) -> dict[str, np.ndarray] | None:
    """The arrays of ``entry``, marked as just used; None when there is none or it is not what
    :func:`_write` stored under ``key`` with ``names`` (see :func:`_load`): it is computed and
    written again."""
    if not entry.is_file():
        return None
    try:
        with open(entry, "rb") as f:
            arrays = _load(f, key, names)
    except Exception:  # noqa: BLE001 (zipfile and numpy raise many types for bytes they cannot parse)
        return None  # a miss, whatever is wrong: the cache only saves time
    if arrays is None:
        return None
    try:
        os.utime(entry)  # the last use, for pruning least recently used first
    except OSError:
        pass  # a read-only cache is still a cache
    return arrays


def _load(f: Any, key: str, names: Collection[str] | None) -> dict[str, np.ndarray] | None:
    """The arrays in the open entry ``f``, or None unless it is as :func:`_write` made it: ``.npy``
    members, stored, none declaring more bytes than it holds (so nothing is allocated for a size
    the file cannot back), the names ``names`` (where given), and the digest matching ``key`` and
    what was read. Each array is read into its own memory and hashed as it is read."""
    size = os.fstat(f.fileno()).st_size
    with zipfile.ZipFile(f) as zf:
        if not zf.comment.startswith(_DIGEST_TAG):
            return None  # not farmcoat's, or written before entries had a digest
        infos = zf.infolist()
        stored = [info.filename.removesuffix(".npy") for info in infos]
        if (
            any(not _written(info) for info in infos)
            or sum(info.file_size for info in infos) > size
            or len(set(stored)) != len(infos)
            or (names is not None and set(stored) != set(names))
        ):
            return None
        digest = hashlib.sha256(key.encode())
        arrays = {}
        for name, info in zip(stored, infos, strict=True):
            with zf.open(info) as member:
                a = _load_array(member, info.file_size, name, digest)
            if a is None:
                return None
            arrays[name] = a
        if zf.comment != _DIGEST_TAG + digest.hexdigest().encode():
            return None
    return arrays


def _written(info: zipfile.ZipInfo) -> bool:
    """Whether the zip member ``info`` is one that :func:`_write` makes: ``NAME.npy``, stored."""
    stored = info.compress_type == zipfile.ZIP_STORED and info.file_size == info.compress_size
    return stored and info.filename.endswith(".npy")


def _load_array(member: Any, length: int, name: str, digest: Any) -> np.ndarray | None:
    """The array in the ``.npy`` file ``member`` (of ``length`` bytes), fed to ``digest`` as
    :func:`_write` fed it; None for one :func:`_write` would not have written, or whose header
    declares other than the bytes there are."""
    version = np.lib.format.read_magic(member)
    if version == (1, 0):
        shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(member)
    elif version == (2, 0):
        shape, fortran_order, dtype = np.lib.format.read_array_header_2_0(member)
    else:
        return None
    if fortran_order or dtype.hasobject or member.tell() + math.prod(shape) * dtype.itemsize != length:
        return None
    digest.update(_describe(name, dtype, shape))
    a = np.empty(shape, dtype)
    flat = _bytes(a)
    for start in range(0, len(flat), _CHUNK):
        chunk = flat[start : start + _CHUNK]
        if member.readinto(chunk) != len(chunk):
            return None
        digest.update(chunk)
    return a


def _describe(name: str, dtype: np.dtype, shape: tuple[int, ...]) -> bytes:
    """What the digest takes of an array besides its bytes."""
    return repr((name, np.lib.format.dtype_to_descr(dtype), tuple(shape))).encode()


def _bytes(a: np.ndarray) -> memoryview:
    """The bytes of the C-contiguous array ``a``, a view (no copy)."""
    return a.reshape(-1).view(np.uint8).data


@contextlib.contextmanager
def _computing(folder: Path, key: str) -> Iterator[None]:
    """Hold ``key``'s lock (an exclusive ``flock`` on ``.KEY.lock``) while its entry is computed and
    stored; the lock file is removed before the lock is let go, once the entry is there. A process
    that opened it before then gets the lock next and reads the entry; one that comes after finds
    the entry first. Where no lock can be had (a read-only folder, a file system without locks),
    nothing is held and each process computes for itself, as it would without the cache."""
    path = folder / f".{key}.lock"
    fd = _locked(path)
    try:
        yield
    finally:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(path)
            os.close(fd)


def _locked(path: Path) -> int | None:
    """A descriptor of ``path`` (made if need be) holding an exclusive lock, which the kernel lets
    go if this process dies; None when none can be had."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
    except OSError:
        os.close(fd)
        return None
    return fd


def entries() -> list[Entry]:
    """farmcoat's files in the cache (entries, and temporaries that :func:`~farmcoat.fileio.atomic_path`
    left), least recently used first, ties by name; other files in the folder are not listed."""
    folder = cache_dir()
    if folder is None:
        return []
    try:
        listing = list(os.scandir(folder))
    except OSError:  # not made yet (or not a folder): nothing cached
        return []
    found = []
    for item in listing:
        kind = _kind(item.name)
        if kind is None:
            continue
        try:
            info = item.stat(follow_symlinks=False)
        except OSError:
            continue  # removed since the listing
        if stat.S_ISREG(info.st_mode):  # a link or folder under an entry's name is not farmcoat's
            found.append(Entry(Path(item.path), info.st_size, info.st_mtime, kind))
    return sorted(found, key=lambda e: (e.last_used, e.path.name))


def prune(
    max_bytes: int | None = None,
    older_than: float | None = None,
    everything: bool = False,
    now: float | None = None,
) -> tuple[list[Entry], int]:
    """Remove every entry (``everything``), or those not used for ``older_than`` seconds, then the
    least recently used until the entries take at most ``max_bytes``; temporaries older than an
    hour go too. ``(removed, bytes freed)``. Files that are not farmcoat's are never touched, and
    one that another process removed first, or that cannot be removed, is passed over."""
    return _remove(entries(), max_bytes=max_bytes, older_than=older_than, everything=everything, now=now)


def summarise(found: Sequence[Entry]) -> str:
    """Count and size per kind: ``2 mesh (1.2 KiB), 1 levels plan (70.0 MiB)``, or ``nothing``."""
    parts = []
    for kind in (MESH, LEVELS, TEMPORARY):
        sizes = [e.size for e in found if e.kind == kind]
        if sizes:
            parts.append(f"{len(sizes)} {kind} ({format_size(sum(sizes))})")
    return ", ".join(parts) or "nothing"


def describe(now: float | None = None) -> str:
    """``farmcoat cache info``: the folder (or that the cache is off), the bound, the entries and
    their size per kind, and the least and most recent use."""
    folder = cache_dir()
    if folder is None:
        return f"cache: off ({ENV}=off)"
    limit = cache_limit()
    found = entries()
    now = time.time() if now is None else now
    lines = [
        f"cache: {folder}",
        f"bound: {format_size(limit)} ({MAX_ENV})" if limit else f"bound: none ({MAX_ENV})",
        f"entries: {summarise(found)}",
        f"total: {format_size(sum(e.size for e in found))}",
    ]
    used = [e for e in found if e.kind != TEMPORARY]
    if used:
        lines += [f"least recently used: {_when(used[0], now)}", f"most recently used: {_when(used[-1], now)}"]
    return "\n".join(lines)


def _when(e: Entry, now: float) -> str:
    """When ``e`` was last used (local time), how many days before ``now``, and its name."""
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(e.last_used))
    return f"{when}, {(now - e.last_used) / 86400:.1f} days ago ({e.path.name})"


def _kind(name: str) -> str | None:
    """What the file called ``name`` in the cache folder is, or None when it is not farmcoat's."""
    if _ENTRY_NAME.fullmatch(name):
        return LEVELS if name.startswith("levels-") else MESH
    return TEMPORARY if _TEMPORARY_NAME.fullmatch(name) or _LOCK_NAME.fullmatch(name) else None


def _remove(
    found: Sequence[Entry],
    max_bytes: int | None = None,
    older_than: float | None = None,
    everything: bool = False,
    now: float | None = None,
    keep: Path | None = None,
) -> tuple[list[Entry], int]:
    """:func:`prune` over the listing ``found`` (least recently used first), sparing ``keep``."""
    now = time.time() if now is None else now
    removed: list[Entry] = []
    freed = 0

    def unlink(e: Entry) -> bool:
        """Remove ``e``: False when it cannot be (no permission). One gone already (another process
        pruned it) is gone, though neither removed nor freed here."""
        nonlocal freed
        try:
            os.unlink(e.path)
        except FileNotFoundError:
            return True
        except OSError:
            return False
        removed.append(e)
        freed += e.size
        return True

    kept: list[Entry] = []
    for e in found:
        if e.kind == TEMPORARY:
            if now - e.last_used > TEMPORARY_AGE:
                unlink(e)
        elif e.path == keep or not (everything or (older_than is not None and now - e.last_used >= older_than)):
            kept.append(e)
        elif not unlink(e):
            kept.append(e)
    if max_bytes is not None:
        total = sum(e.size for e in kept)
        for e in kept:
            if total <= max_bytes:
                break
            if e.path != keep and unlink(e):
                total -= e.size
    return removed, freed
