"""Choosing the Mitsuba 3 variant (CUDA, LLVM or scalar) safely.

Dr.Jit's LLVM backend aborts the whole process when it loads a libLLVM that is too old (15 and
older crash while compiling kernels), and it picks whatever ``libLLVM.so`` it finds first. So we
look for libLLVM ourselves, read each candidate's version from its ELF ``SONAME`` (or, failing
that, its file name) *without loading it*, and point ``DRJIT_LIBLLVM_PATH`` at the newest one
>= 16 before Mitsuba is imported. A CUDA GPU is probed in a separate process, because a broken
driver can take the prober down with it.

``auto`` prefers ``cuda_ad_rgb``, then ``llvm_ad_rgb``, then ``scalar_rgb`` (with a warning:
scalar rendering is one core and slow).
"""

from __future__ import annotations

import functools
import glob
import os
import platform
import re
import shutil
import struct
import subprocess
import sys
import warnings
from importlib import metadata
from pathlib import Path

from farmcoat.errors import FarmcoatError

VARIANTS = ("cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")
MIN_LLVM = 16
ENV = "DRJIT_LIBLLVM_PATH"

_SYSTEM_GLOBS = ("/usr/lib/*/libLLVM*.so*", "/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/lib/libLLVM*.so*")
# libLLVM.so.19.1, libLLVM-19.so.1, libLLVM-16.0.6.so, libLLVM.so; not libLLVMCore.a and friends.
_NAME = re.compile(r"^libLLVM(?:-(\d+(?:\.\d+)*))?\.so((?:\.\d+)*)$")
_DT_SONAME, _SHT_DYNAMIC = 14, 6


def parse_llvm_version(name: str) -> tuple[int, int, int] | None:
    """Version from a libLLVM file name or SONAME: the ``-X.Y.Z`` part if present, else the
    ``.so.X.Y`` suffix (``libLLVM-19.so.1`` is 19, its ``.1`` being the ABI number)."""
    m = _NAME.match(Path(name).name)
    if not m:
        return None
    digits = m.group(1) or m.group(2).lstrip(".")
    if not digits:
        return None
    parts = [int(p) for p in digits.split(".")][:3]
    return tuple(parts + [0] * (3 - len(parts)))


def elf_soname(path) -> str | None:
    """The DT_SONAME of a 64-bit little-endian ELF shared object, read from its section table
    (never loaded); None if the file is not such an ELF or has no SONAME."""
    try:
        with open(path, "rb") as f:
            ident = f.read(64)
            if len(ident) < 64 or ident[:4] != b"\x7fELF" or ident[4] != 2 or ident[5] != 1:
                return None
            (shoff,) = struct.unpack_from("<Q", ident, 0x28)
            shentsize, shnum = struct.unpack_from("<HH", ident, 0x3A)
            f.seek(shoff)
            table = f.read(shentsize * shnum)
            sections = [struct.unpack_from("<IIQQQQIIQQ", table, i * shentsize) for i in range(shnum)]
            for _, kind, _, _, offset, size, link, *_ in sections:
                if kind != _SHT_DYNAMIC:
                    continue
                f.seek(offset)
                dyn = f.read(size)
                tags = struct.iter_unpack("<qQ", dyn[: len(dyn) // 16 * 16])
                name_off = next((val for tag, val in tags if tag == _DT_SONAME), None)
                if name_off is None:
                    return None
                f.seek(sections[link][4] + name_off)
                return f.read(256).split(b"\0", 1)[0].decode("ascii", "replace")
    except (OSError, struct.error, IndexError):
        return None
    return None


def library_version(path) -> tuple[int, int, int] | None:
    """A libLLVM's version from its SONAME, else from its (resolved) file name."""
    soname = elf_soname(path)
    for name in (soname, Path(os.path.realpath(path)).name, Path(path).name):
        version = parse_llvm_version(name) if name else None
        if version:
            return version
    return None


@functools.lru_cache(maxsize=1)
def _ldconfig_lines() -> tuple[str, ...]:
    """``ldconfig -p`` output lines (the dynamic linker's cache), empty if unavailable."""
    exe = shutil.which("ldconfig") or "/sbin/ldconfig"
    try:
        return tuple(subprocess.run([exe, "-p"], capture_output=True, text=True, timeout=10).stdout.splitlines())
    except (OSError, subprocess.SubprocessError):
        return ()


def _ldconfig_paths(library: str) -> list[str]:
    return [line.split("=>")[-1].strip() for line in _ldconfig_lines() if library in line and "=>" in line]


def libllvm_candidates(dirs=None) -> list[tuple[str, tuple[int, int, int] | None, str]]:
    """Every libLLVM shared library found, as ``(resolved path, version or None, where found)``,
    de-duplicated by resolved path. ``dirs`` replaces the system search (ldconfig and the usual
    lib folders); ``$DRJIT_LIBLLVM_PATH`` is always looked at first."""
    found: list[tuple[str, str]] = []
    if os.environ.get(ENV):
        found.append((os.environ[ENV], ENV))
    if dirs is None:
        found += [(p, "ldconfig") for p in _ldconfig_paths("libLLVM")]
        found += [(p, "search") for pattern in _SYSTEM_GLOBS for p in sorted(glob.glob(pattern))]
    else:
        found += [(str(p), "search") for d in dirs for p in sorted(Path(d).glob("libLLVM*.so*"))]
    seen, result = set(), []
    for path, where in found:
        real = os.path.realpath(path)
        if real in seen or not _NAME.match(Path(path).name) or not os.path.isfile(real):
            continue
        seen.add(real)
        result.append((real, library_version(path), where))
    return result


def find_libllvm(dirs=None) -> tuple[str, tuple[int, int, int]] | None:
    """The libLLVM Dr.Jit should use: ``$DRJIT_LIBLLVM_PATH`` if it is >= 16, else the newest
    candidate >= 16; None if there is none."""
    usable = [(p, v, w) for p, v, w in libllvm_candidates(dirs) if v and v[0] >= MIN_LLVM]
    if not usable:
        return None
    from_env = [c for c in usable if c[2] == ENV]
    path, version, _ = from_env[0] if from_env else max(usable, key=lambda c: c[1])
    return path, version


_CUDA_PROBE = (
    "import mitsuba as mi, drjit as dr; mi.set_variant('cuda_ad_rgb'); "
    "print((dr.cuda.Float([1.0, 2.0]) + 1).numpy().sum())"
)


def _cuda_driver_present() -> bool:
    """Cheap check before the costly probe: an NVIDIA tool or the CUDA driver library exists."""
    if shutil.which("nvidia-smi"):
        return True
    return bool(_ldconfig_paths("libcuda.so")) or bool(glob.glob("/usr/lib/*/libcuda.so*"))


@functools.lru_cache(maxsize=1)
def cuda_status() -> tuple[bool, str]:
    """(works, why): whether ``cuda_ad_rgb`` runs a tiny kernel, tried in a child process."""
    if not _cuda_driver_present():
        return False, "no NVIDIA driver (no nvidia-smi, no libcuda.so)"
    try:
        proc = subprocess.run([sys.executable, "-c", _CUDA_PROBE], capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        return False, "CUDA probe timed out"
    if proc.returncode == 0 and proc.stdout.strip() == "5.0":
        return True, "CUDA probe ran a kernel"
    last = (proc.stderr.strip().splitlines() or [f"exit code {proc.returncode}"])[-1]
    return False, f"CUDA probe failed: {last}"


def _use_llvm(path: str) -> str:
    """Point Dr.Jit at ``path``; say so, and warn in the reason if Dr.Jit is already loaded."""
    os.environ[ENV] = path
    late = " (drjit was already imported: the setting may come too late)" if "drjit" in sys.modules else ""
    return f"{ENV}={path}{late}"


def choose_variant(requested: str = "auto") -> tuple[str, list[str]]:
    """Resolve ``requested`` (``auto`` or one of :data:`VARIANTS`) to a variant this machine can
    run; returns it with the reasons (lines for ``farmcoat doctor``). Sets ``DRJIT_LIBLLVM_PATH``
    when the LLVM variant is chosen."""
    if requested not in ("auto",) + VARIANTS:
        raise FarmcoatError(f"variant: unknown {requested!r} (valid: auto, {', '.join(VARIANTS)})")
    reasons = []
    if requested in ("auto", "cuda_ad_rgb"):
        ok, why = cuda_status()
        reasons.append(f"cuda: {why}")
        if ok:
            return "cuda_ad_rgb", reasons
        if requested == "cuda_ad_rgb":
            raise FarmcoatError(f"variant: cuda_ad_rgb is not usable here ({why})")
    if requested in ("auto", "llvm_ad_rgb"):
        llvm = find_libllvm()
        if llvm:
            path, version = llvm
            reasons.append(f"llvm: using libLLVM {'.'.join(map(str, version))} at {path}")
            reasons.append(f"llvm: {_use_llvm(path)}")
            return "llvm_ad_rgb", reasons
        reasons.append(f"llvm: no libLLVM >= {MIN_LLVM} found")
        if requested == "llvm_ad_rgb":
            raise FarmcoatError(f"variant: llvm_ad_rgb needs libLLVM >= {MIN_LLVM}; none found (set {ENV})")
    if requested == "auto":
        warnings.warn(
            "farmcoat: no CUDA GPU and no libLLVM >= 16; rendering with the slow scalar_rgb variant", stacklevel=2
        )
        reasons.append("fallback: scalar_rgb (single-threaded, slow)")
    return "scalar_rgb", reasons


_ACTIVE: dict[str, str] = {}  # requested -> variant set in this process


def set_variant(requested: str = "auto") -> str:
    """Choose (once per process and request) and activate a Mitsuba variant; returns its name."""
    if requested not in _ACTIVE:
        _ACTIVE[requested] = choose_variant(requested)[0]
    variant = _ACTIVE[requested]
    import mitsuba as mi  # only now: DRJIT_LIBLLVM_PATH must be set before drjit loads

    if mi.variant() != variant:
        mi.set_variant(variant)
    return variant


def set_thread_count(threads: int | None) -> None:
    """Limit Dr.Jit's worker threads (so several render processes can share the cores)."""
    if threads is None:
        return
    if int(threads) < 1:
        raise FarmcoatError(f"threads: {threads} must be >= 1")
    import drjit as dr

    dr.set_thread_count(int(threads))


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def doctor_report() -> str:
    """A multi-line description of the rendering environment and the variant ``auto`` picks."""
    lines = [
        f"python: {platform.python_version()} ({sys.executable})",
        f"mitsuba: {_version('mitsuba')}",
        f"drjit: {_version('drjit')}",
        f"{ENV}: {os.environ.get(ENV, '(unset)')}",
        "libLLVM candidates:",
    ]
    chosen = find_libllvm()
    for path, version, where in libllvm_candidates():
        v = ".".join(map(str, version)) if version else "unknown version"
        if chosen and chosen[0] == path:
            verdict = "USED"
        elif version and version[0] >= MIN_LLVM:
            verdict = "usable"
        else:
            verdict = f"too old or unknown (< {MIN_LLVM}): never loaded"
        lines.append(f"  {path}: {v} [{where}] {verdict}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        variant, reasons = choose_variant("auto")
    lines += [f"  {r}" for r in reasons]
    lines.append(f"variant: {variant}")
    return "\n".join(lines)
