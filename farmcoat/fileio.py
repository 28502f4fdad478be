"""Atomic file output: write to a temporary name beside the target, then rename.

A write that the system refuses (a full disk, a read-only file system, no permission, a
directory in the file's place) is one line naming the file: :class:`EnvironmentFailure`, since
the same write may pass once there is room. :func:`check_writable` is the up-front check a command
makes of its output directory (bad input, exit 2, before any work).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import EnvironmentFailure, FarmcoatError

#: Flags for opening a lock file: create it if missing, never follow a symbolic link in its
#: place, never block (a FIFO put there would otherwise hang the open), no inheritance.
_LOCK_FLAGS = os.O_CREAT | os.O_WRONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
#: The most bytes of one file name (ext4, XFS, btrfs, ZFS) and of a whole path (Linux's PATH_MAX,
#: less its terminating NUL).
NAME_MAX, PATH_MAX = 255, 4095
#: The random letters mkstemp puts in a temporary's name (tempfile's names are 8 letters long).
_RANDOM = "x" * 8


def path_problem(path: str | os.PathLike[str]) -> str | None:
    """Why no file can be made at ``path`` whatever the disk holds (a name longer than
    :data:`NAME_MAX` bytes, a path longer than :data:`PATH_MAX`), or None."""
    whole = os.fsencode(path)
    longest = max(whole.split(b"/"), key=len)
    if len(longest) > NAME_MAX:
        shown = longest[:40].decode(errors="replace")
        return f"a file name is {len(longest)} bytes ({shown}...), more than the {NAME_MAX} a file system holds"
    if len(whole) > PATH_MAX:
        return f"the path is {len(whole)} bytes, more than the {PATH_MAX} a path may have"
    return None


def _temporary_affixes(path: Path, suffix: str | None) -> tuple[str, str]:
    """The prefix and suffix of :func:`atomic_path`'s temporary for ``path`` (mkstemp puts random
    letters between them)."""
    ext = suffix if suffix is not None else "".join(path.suffixes[-1:])
    return f".{path.name}.", f".tmp{ext}"


def temporary_name(path: str | os.PathLike[str]) -> str:
    """The name of :func:`atomic_path`'s temporary for ``path`` (its random letters as ``x``): the
    longest name a write of ``path`` makes."""
    prefix, suffix = _temporary_affixes(Path(path), None)
    return prefix + _RANDOM + suffix


def write_failure(path: str | os.PathLike[str], exc: OSError) -> EnvironmentFailure:
    """The one-line error for a write to ``path`` that the system refused."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    return EnvironmentFailure(f"{path}: cannot write ({reason})")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` only if the block succeeds.

    The temporary name keeps the target's extension (or ``suffix``) so that libraries choosing a
    format by extension still work. On any exception the temporary file is removed, so a killed or
    failed write never leaves a truncated file under the real name. An :class:`OSError` (a full
    disk, a read-only directory) becomes a one-line :class:`EnvironmentFailure` naming ``path``.
    """
    path = Path(path)
    prefix, end = _temporary_affixes(path, suffix)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # mkstemp creates a new file (O_CREAT | O_EXCL, and O_NOFOLLOW): never one a symbolic link
        # points at. It makes the file private (0600); outputs get the usual permissions of the
        # umask, set on the descriptor so that nothing put in the temporary's place is changed.
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=end, dir=path.parent)
    except OSError as exc:
        raise write_failure(path, exc) from None
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
    finally:
        os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise write_failure(path, exc) from None
        raise


def check_writable(folder: str | os.PathLike[str], what: str = "output") -> Path:
    """Create ``folder`` if missing and prove that a file can be made in it (and removed), else a
    one-line :class:`FarmcoatError` (read-only file system, no permission, not a directory)."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".farmcoat-probe.", suffix=".tmp", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        reason = exc.strerror or str(exc) or type(exc).__name__
        raise FarmcoatError(f"{what}: {folder}: not writable ({reason})") from None
    return folder


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def file_sha256(path: str | os.PathLike[str]) -> str:
    """sha256 (hex) of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@contextlib.contextmanager
def file_lock(path: str | os.PathLike[str]) -> Iterator[None]:
    """An exclusive advisory lock (flock) on ``path``, held for the block: several processes that
    read, merge and rewrite one file take turns instead of dropping each other's changes."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise write_failure(path, exc) from None
    fd = _open_lock(path)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _open_lock(path: Path) -> int:
    """A descriptor of the lock file ``path`` (created 0644 if missing), refusing in one line a
    symbolic link, FIFO, directory or anything else that is not a regular file in its place, so
    that a planted link cannot make farmcoat create or touch a file elsewhere."""
    try:
        fd = os.open(path, _LOCK_FLAGS, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP or path.is_symlink():
            raise FarmcoatError(
                f"{path}: lock: is a symbolic link; refusing to follow it (remove it, farmcoat creates the lock itself)"
            ) from None
        if exc.errno == errno.ENXIO:
            raise FarmcoatError(f"{path}: lock: is a FIFO, not a regular file (remove it)") from None
        if exc.errno == errno.EISDIR:
            raise FarmcoatError(f"{path}: lock: is a directory, not a regular file (remove it)") from None
        # A full disk, a read-only file system, no permission: the environment's.
        raise EnvironmentFailure(f"{path}: lock: cannot open ({exc.strerror or exc})") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise FarmcoatError(f"{path}: lock: is not a regular file (remove it)")
    return fd
