import os
from pathlib import Path

import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.render import variant

SYSTEM_DIR = Path("/usr/lib/x86_64-linux-gnu")


@pytest.fixture(autouse=True)
def _no_env(monkeypatch):
    # The tests decide what DRJIT_LIBLLVM_PATH holds. setenv first so that monkeypatch restores the
    # original value even after choose_variant wrote a fake library's path into os.environ.
    monkeypatch.setenv(variant.ENV, "")
    monkeypatch.delenv(variant.ENV)


@pytest.mark.parametrize(
    "name, version",
    [
        ("libLLVM.so.19.1", (19, 1, 0)),
        ("libLLVM-19.so.1", (19, 0, 0)),
        ("libLLVM-16.0.6.so", (16, 0, 6)),
        ("libLLVM-14.so", (14, 0, 0)),
        ("/usr/lib/llvm-17/lib/libLLVM-17.so.1", (17, 0, 0)),
        ("libLLVM.so", None),
        ("libLLVMCore.a", None),
        ("libLLVMSupport.so.19", None),
    ],
)
def test_parse_llvm_version(name, version):
    assert variant.parse_llvm_version(name) == version


def _fake_libs(directory: Path, names):
    directory.mkdir(parents=True, exist_ok=True)
    for n in names:
        (directory / n).write_bytes(b"not an ELF file")  # never loaded, only named
    return directory


def test_fake_directory_picks_newest_usable(tmp_path):
    d = _fake_libs(tmp_path / "lib", ["libLLVM-15.so", "libLLVM-17.so.1", "libLLVMCore.a"])
    path, version = variant.find_libllvm(dirs=[d])
    assert version == (17, 0, 0) and path == str(d / "libLLVM-17.so.1")


def test_fake_directory_with_only_old_versions(tmp_path):
    d = _fake_libs(tmp_path / "lib", ["libLLVM-14.so.1", "libLLVM-15.so"])
    assert variant.find_libllvm(dirs=[d]) is None
    assert sorted(v for _, v, _ in variant.libllvm_candidates(dirs=[d])) == [(14, 0, 0), (15, 0, 0)]


def test_env_path_wins_when_usable(tmp_path, monkeypatch):
    d = _fake_libs(tmp_path / "lib", ["libLLVM-18.so"])
    env = _fake_libs(tmp_path / "mine", ["libLLVM-17.so"]) / "libLLVM-17.so"
    monkeypatch.setenv(variant.ENV, str(env))
    assert variant.find_libllvm(dirs=[d]) == (str(env), (17, 0, 0))


def test_env_path_too_old_is_ignored(tmp_path, monkeypatch):
    d = _fake_libs(tmp_path / "lib", ["libLLVM-18.so"])
    env = _fake_libs(tmp_path / "mine", ["libLLVM-15.so"]) / "libLLVM-15.so"
    monkeypatch.setenv(variant.ENV, str(env))
    assert variant.find_libllvm(dirs=[d])[1] == (18, 0, 0)


def test_symlinks_are_deduplicated(tmp_path):
    d = _fake_libs(tmp_path / "lib", ["libLLVM-19.so.1"])
    os.symlink(d / "libLLVM-19.so.1", d / "libLLVM-19.so")
    assert len(variant.libllvm_candidates(dirs=[d])) == 1


@pytest.mark.skipif(not (SYSTEM_DIR / "libLLVM-14.so.1").is_file(), reason="needs Debian's libLLVM-14")
def test_soname_read_without_loading():
    assert variant.elf_soname(SYSTEM_DIR / "libLLVM-14.so.1") == "libLLVM-14.so.1"
    # libLLVM.so says nothing in its name; its SONAME does
    plain = Path("/usr/lib/llvm-14/lib/libLLVM.so")
    if plain.exists():
        assert variant.library_version(plain) == (14, 0, 0)
    assert variant.elf_soname(Path(variant.__file__)) is None  # not an ELF


@pytest.mark.skipif(
    not (SYSTEM_DIR / "libLLVM-19.so").exists(), reason="needs libLLVM-19 (this machine has 14, 15, 19)"
)
def test_system_search_picks_19_never_14_or_15():
    path, version = variant.find_libllvm()
    assert version[0] == 19
    assert "14" not in Path(path).name and "15" not in Path(path).name
    versions = {v[0] for _, v, _ in variant.libllvm_candidates() if v}
    assert {14, 15, 19} <= versions  # the old ones are seen, and passed over


def test_unknown_variant():
    with pytest.raises(
        FarmcoatError, match=r"variant: unknown 'cuda_rgb' \(valid: auto, cuda_ad_rgb, llvm_ad_rgb, scalar_rgb\)"
    ):
        variant.choose_variant("cuda_rgb")


def test_auto_prefers_llvm_without_gpu(monkeypatch, tmp_path):
    lib = _fake_libs(tmp_path, ["libLLVM-18.so.1"]) / "libLLVM-18.so.1"
    monkeypatch.setattr(variant, "cuda_status", lambda: (False, "no GPU"))
    monkeypatch.setattr(variant, "find_libllvm", lambda dirs=None: (str(lib), (18, 0, 0)))
    chosen, reasons = variant.choose_variant("auto")
    assert chosen == "llvm_ad_rgb"
    assert os.environ[variant.ENV] == str(lib)
    assert any("no GPU" in r for r in reasons) and any("18.0.0" in r for r in reasons)


def test_auto_prefers_cuda_when_it_works(monkeypatch):
    monkeypatch.setattr(variant, "cuda_status", lambda: (True, "CUDA probe ran a kernel"))
    assert variant.choose_variant("auto")[0] == "cuda_ad_rgb"


def test_auto_falls_back_to_scalar_with_warning(monkeypatch):
    monkeypatch.setattr(variant, "cuda_status", lambda: (False, "no GPU"))
    monkeypatch.setattr(variant, "find_libllvm", lambda dirs=None: None)
    with pytest.warns(UserWarning, match="scalar_rgb"):
        assert variant.choose_variant("auto")[0] == "scalar_rgb"


def test_explicit_llvm_without_library(monkeypatch):
    monkeypatch.setattr(variant, "find_libllvm", lambda dirs=None: None)
    with pytest.raises(FarmcoatError, match="llvm_ad_rgb needs libLLVM >= 16"):
        variant.choose_variant("llvm_ad_rgb")


def test_explicit_cuda_without_gpu(monkeypatch):
    monkeypatch.setattr(variant, "cuda_status", lambda: (False, "no NVIDIA driver"))
    with pytest.raises(FarmcoatError, match="cuda_ad_rgb is not usable here .no NVIDIA driver"):
        variant.choose_variant("cuda_ad_rgb")


def test_explicit_scalar_needs_nothing(monkeypatch):
    monkeypatch.setattr(variant, "cuda_status", lambda: pytest.fail("scalar must not probe CUDA"))
    assert variant.choose_variant("scalar_rgb")[0] == "scalar_rgb"


def test_bad_thread_count():
    with pytest.raises(FarmcoatError, match="threads: 0 must be >= 1"):
        variant.set_thread_count(0)


def test_doctor_report_lists_candidates_and_choice(monkeypatch):
    monkeypatch.setattr(variant, "cuda_status", lambda: (False, "no NVIDIA driver"))
    text = variant.doctor_report()
    assert "mitsuba: " in text and "drjit: " in text and "python: " in text
    assert "cuda: no NVIDIA driver" in text
    assert text.splitlines()[-1].startswith("variant: ")
    if (SYSTEM_DIR / "libLLVM-19.so").exists():
        assert "USED" in next(line for line in text.splitlines() if "19.1" in line)
        assert "too old" in next(line for line in text.splitlines() if "libLLVM-14" in line)
