"""Issue 9 item 12: a symlinked ``OUT/.manifest.lock`` (or temp file) must not create or touch a
file outside the output directory; it is refused in one line."""

from __future__ import annotations

import os
import signal
import stat

import pytest

from farmcoat.fileio import atomic_path, atomic_write_text, file_lock

from .helpers import raises_one_line


def _enter(path):
    def go():
        with file_lock(path):
            pass

    return go


def test_dangling_symlink_lock_creates_nothing_outside(tmp_path):
    out, outside = tmp_path / "out", tmp_path / "etc"
    out.mkdir()
    outside.mkdir()
    os.symlink(outside / "nologin", out / ".manifest.lock")
    raises_one_line(_enter(out / ".manifest.lock"), ".manifest.lock", "symbolic link")
    assert not (outside / "nologin").exists()


def test_symlink_to_an_existing_file_is_refused_and_untouched(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim"
    victim.write_text("keep")
    before = victim.stat()
    os.symlink(victim, out / ".manifest.lock")
    raises_one_line(_enter(out / ".manifest.lock"), ".manifest.lock", "symbolic link")
    assert victim.read_text() == "keep" and victim.stat().st_mtime_ns == before.st_mtime_ns


def test_fifo_lock_does_not_hang(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / ".manifest.lock")

    def hung(signum, frame):
        raise TimeoutError("opening the lock blocked on a FIFO")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(5)
    try:
        raises_one_line(_enter(out / ".manifest.lock"), ".manifest.lock")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def test_directory_lock_is_one_line(tmp_path):
    (tmp_path / ".manifest.lock").mkdir()
    raises_one_line(_enter(tmp_path / ".manifest.lock"), ".manifest.lock")


def test_lock_is_created_0644_and_reusable(tmp_path):
    old = os.umask(0o022)
    try:
        with file_lock(tmp_path / "out" / ".manifest.lock"):
            pass
        with file_lock(tmp_path / "out" / ".manifest.lock"):
            pass
    finally:
        os.umask(old)
    mode = stat.S_IMODE((tmp_path / "out" / ".manifest.lock").stat().st_mode)
    assert mode == 0o644
    assert stat.S_ISREG((tmp_path / "out" / ".manifest.lock").lstat().st_mode)


def test_atomic_write_over_a_symlink_replaces_the_link_not_its_target(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("keep")
    (tmp_path / "out").mkdir()
    os.symlink(victim, tmp_path / "out" / "manifest.json")
    atomic_write_text(tmp_path / "out" / "manifest.json", "{}")
    assert victim.read_text() == "keep"
    assert not (tmp_path / "out" / "manifest.json").is_symlink()


def test_temp_file_is_a_fresh_regular_file_with_umask_mode(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_path(tmp_path / "f.txt") as tmp:
            st = os.lstat(tmp)
            assert stat.S_ISREG(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o644
            tmp.write_text("x")
    finally:
        os.umask(old)
    assert (tmp_path / "f.txt").read_text() == "x"


def test_temp_file_swapped_for_a_symlink_is_not_chmodded_through(tmp_path, monkeypatch):
    """The temp file's mode is set on its descriptor, not by name (a symlink put in its place
    between creation and chmod would otherwise change the mode of its target)."""
    victim = tmp_path / "victim"
    victim.write_text("keep")
    os.chmod(victim, 0o600)
    import farmcoat.fileio as fileio

    real_mkstemp = fileio.tempfile.mkstemp

    def mkstemp(*args, **kwargs):
        fd, name = real_mkstemp(*args, **kwargs)
        os.unlink(name)
        os.symlink(victim, name)
        return fd, name

    monkeypatch.setattr(fileio.tempfile, "mkstemp", mkstemp)
    with pytest.raises(Exception):  # noqa: B017 (whatever the failed write raised)
        with atomic_path(tmp_path / "g.txt"):
            raise RuntimeError("stop")
    assert stat.S_IMODE(victim.stat().st_mode) == 0o600
