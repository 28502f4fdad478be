"""The disk cache of parsed meshes and levels plans (farmcoat.diskcache, used by farmcoat.animation.static
and farmcoat.levels), its housekeeping and `farmcoat cache`."""

import io
import os
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

from farmcoat import diskcache
from farmcoat.animation import static
from farmcoat.errors import FarmcoatError
from tests.test_cli import KEYS, assert_bad, coat_args, invoke

QUAD = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n"


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("FARMCOAT_CACHE", str(folder))
    return folder


def obj(tmp_path, text=QUAD, name="quad.obj"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_mesh_read_again_comes_from_the_cache(tmp_path, cache, monkeypatch):
    path = obj(tmp_path)
    V, F = static.read_mesh(path)
    assert len(list(cache.glob("*.npz"))) == 1

    def parse(_):
        raise AssertionError("parsed again")

    monkeypatch.setattr(static, "_parse_mesh", parse)
    V2, F2 = static.read_mesh(path)
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)
    assert V2.dtype == np.float64 and F2.dtype == np.int64


def test_an_edited_file_is_read_anew(tmp_path, cache):
    path = obj(tmp_path)
    static.read_mesh(path)
    path.write_text(QUAD.replace("v 1 1 0", "v 2 2 0"))
    V, _ = static.read_mesh(path)
    assert V[2].tolist() == [2.0, 2.0, 0.0]
    assert len(list(cache.glob("*.npz"))) == 2


def test_a_corrupt_entry_is_computed_and_written_again(tmp_path, cache):
    path = obj(tmp_path)
    want, _ = static.read_mesh(path)
    (entry,) = cache.glob("*.npz")
    entry.write_bytes(b"not a zip file")
    got, _ = static.read_mesh(path)
    np.testing.assert_array_equal(got, want)
    with np.load(entry) as stored:
        np.testing.assert_array_equal(stored["vertices"], want)


# -- entries that are not what was stored: a miss, computed and written again -----------------------------
def npy(a):
    """The bytes of ``a`` as an ``.npy`` file."""
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def declaring(shape, a):
    """An ``.npy`` file whose header declares ``shape`` (of ``a``'s dtype) but that holds ``a``'s bytes."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": a.dtype.str, "fortran_order": False, "shape": shape})
    return buf.getvalue() + a.tobytes()


def stored(entry):
    """The arrays in the entry ``entry``."""
    with np.load(entry, allow_pickle=False) as found:
        return {name: found[name] for name in found.files}


def edit(entry, **members):
    """Rewrite ``entry`` with the members named replaced by the ``.npy`` bytes given (None: left
    out), keeping the others and the zip's comment: an edit of the arrays that leaves all else."""
    with zipfile.ZipFile(entry) as zf:
        comment = zf.comment
        kept = {info.filename.removesuffix(".npy"): zf.read(info) for info in zf.infolist()}
    kept.update(members)
    with zipfile.ZipFile(entry, "w") as zf:
        for name, data in kept.items():
            if data is not None:
                zf.writestr(f"{name}.npy", data)
        zf.comment = comment


def scaled(entry):
    edit(entry, vertices=npy(stored(entry)["vertices"] * 2))


def without_vertices(entry):
    edit(entry, vertices=None)


def declaring_8_tib(entry):
    edit(entry, vertices=declaring((2**40,), stored(entry)["vertices"]))


def flattened(entry):
    edit(entry, vertices=npy(stored(entry)["vertices"].ravel()))


def truncated(entry):
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])


def unreadable(entry):
    entry.chmod(0)


def without_digest(entry):
    np.savez(entry, **stored(entry))  # as np.savez writes it (and farmcoat did before the digest)


@pytest.mark.parametrize(
    "tamper", [scaled, without_vertices, declaring_8_tib, flattened, truncated, unreadable, without_digest]
)
def test_a_mesh_entry_that_is_not_what_was_stored_is_parsed_and_written_again(tmp_path, cache, monkeypatch, tamper):
    if tamper is unreadable and os.geteuid() == 0:
        pytest.skip("root reads a file without read permission")
    path = obj(tmp_path)
    want = static.read_mesh(path)
    (entry,) = cache.glob("*.npz")
    tamper(entry)
    parsed = []
    parse = static._parse_mesh
    monkeypatch.setattr(static, "_parse_mesh", lambda p: parsed.append(p) or parse(p))
    for _ in range(2):  # a miss, then a hit on the entry written again
        got = static.read_mesh(path)
        assert parsed == [path]
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)
            assert a.dtype == b.dtype
    assert [e.path for e in diskcache.entries()] == [entry]
    for name, a in zip(("vertices", "faces"), want, strict=True):
        np.testing.assert_array_equal(stored(entry)[name], a)


def test_an_entry_under_another_key_is_a_miss(cache):
    diskcache.cached_arrays(key(1), lambda: {"x": np.arange(3.0)})
    (cache / f"{key(1)}.npz").rename(cache / f"{key(2)}.npz")  # the right arrays, but another key's
    got = diskcache.cached_arrays(key(2), lambda: {"x": np.arange(4.0)})
    np.testing.assert_array_equal(got["x"], np.arange(4.0))
    np.testing.assert_array_equal(stored(cache / f"{key(2)}.npz")["x"], np.arange(4.0))


def test_an_entry_without_a_name_asked_for_is_a_miss(cache):
    diskcache.cached_arrays(key(1), lambda: {"x": np.arange(3.0)})
    got = diskcache.cached_arrays(key(1), lambda: {"x": np.arange(3.0), "y": np.ones(2)}, names=("x", "y"))
    assert sorted(got) == ["x", "y"]
    assert sorted(stored(cache / f"{key(1)}.npz")) == ["x", "y"]


def test_every_dtype_and_shape_comes_back_as_stored(cache):
    made = {
        "scalar": np.float64(2.5),
        "flag": np.asarray(True),
        "empty": np.zeros((0, 3), np.int64),
        "fortran": np.asfortranarray(np.arange(12.0).reshape(3, 4)),
        "strided": np.arange(20, dtype=np.int32)[::3],
        "big-endian": np.arange(4, dtype=">u2"),
    }
    diskcache.cached_arrays(key(1), lambda: made)

    def compute():
        raise AssertionError("computed again")

    got = diskcache.cached_arrays(key(1), compute, names=made)
    assert list(got) == list(made)
    for name, a in made.items():
        assert got[name].dtype == np.asarray(a).dtype and got[name].shape == np.shape(a), name
        np.testing.assert_array_equal(got[name], a)


def test_off_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("FARMCOAT_CACHE", "off")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    static.read_mesh(obj(tmp_path))
    assert not (tmp_path / "xdg").exists()


def test_a_cache_that_cannot_be_written_is_passed_over(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("FARMCOAT_CACHE", str(blocker / "cache"))  # a folder inside a file: never made
    V, F = static.read_mesh(obj(tmp_path))
    assert V.shape == (4, 3) and F.shape == (2, 3)


def test_bad_meshes_are_refused_every_time(tmp_path, cache):
    # A mesh that parses but fails the checks: its arrays are kept, the checks run on every read.
    path = obj(tmp_path, "v 0 0 0\nv 1 0 0\nv 1 1 0\n", "no-faces.obj")
    for _ in range(2):
        with pytest.raises(FarmcoatError, match="no-faces.obj: mesh: has no faces"):
            static.read_mesh(path)
    # A file that does not parse leaves nothing behind.
    binary = tmp_path / "bad.obj"
    binary.write_bytes(bytes(range(256)) * 4)
    for _ in range(2):
        with pytest.raises(FarmcoatError, match="bad.obj: mesh: cannot read"):
            static.read_mesh(binary)
    assert len(list(cache.glob("*.npz"))) == 1


def test_a_cached_mesh_loads_without_trimesh_or_scipy_spatial(tmp_path, cache):
    """What a frame's process saves: neither trimesh nor the scipy.spatial it imports is loaded."""
    path = obj(tmp_path)
    static.read_mesh(path)
    code = (
        "import sys; from farmcoat.animation import load_body; load_body(sys.argv[1]); "
        "print('trimesh' in sys.modules, 'scipy.spatial' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


# -- housekeeping: last use, listing, pruning, the bound -------------------------------------------------
DAY = 86400.0
NOW = 1.7e9  # a fixed "now" (2023, in the past: a hit sets the real time): mtimes are set relative to it


def key(i, levels=False):
    return ("levels-" if levels else "") + f"{i:064x}"


def store(cache, name, used, n=100):
    """An entry ``name`` of ``n`` float64 values, last used at ``used``."""
    diskcache.cached_arrays(name, lambda: {"a": np.arange(n, dtype=np.float64)})
    path = cache / f"{name}.npz"
    os.utime(path, (used, used))
    return path


def names(found):
    return [e.path.name for e in found]


def test_a_hit_makes_an_entry_the_most_recently_used(cache):
    a, b, c = (store(cache, key(i), NOW - (3 - i) * DAY) for i in range(3))
    assert names(diskcache.entries()) == [a.name, b.name, c.name]
    before = time.time()

    def compute():
        raise AssertionError("computed again")

    got = diskcache.cached_arrays(key(0), compute)
    np.testing.assert_array_equal(got["a"], np.arange(100.0))
    found = diskcache.entries()
    assert names(found) == [b.name, c.name, a.name]
    assert found[-1].last_used >= before - 1  # (file systems keep coarser times than time.time)


def test_entries_are_farmcoats_files_only(cache):
    mesh = store(cache, key(1), NOW - 2 * DAY)
    plan = store(cache, key(2, levels=True), NOW - 1 * DAY, n=1000)
    tmp = cache / f".{key(3)}.npz.k2_9xq1a.tmp.npz"
    tmp.write_bytes(b"half written")
    os.utime(tmp, (NOW, NOW))
    foreign = ["notes.txt", f"{key(4)}.npy", f"{key(0xABC5).upper()}.npz", f"{key(6)[1:]}.npz", f"x{key(7)}.npz"]
    for name in foreign:
        (cache / name).write_bytes(b"not farmcoat's")
    (cache / f"{key(8)}.npz").mkdir()
    (cache / f"{key(9)}.npz").symlink_to(cache / "notes.txt")
    found = diskcache.entries()
    assert [(e.path, e.kind) for e in found] == [(mesh, "mesh"), (plan, "levels plan"), (tmp, "temporary")]
    assert [e.size for e in found] == [mesh.stat().st_size, plan.stat().st_size, len(b"half written")]
    assert [e.last_used for e in found] == [NOW - 2 * DAY, NOW - DAY, NOW]
    # Even --all leaves them alone (and the fresh temporary: a writer may be at work on it).
    removed, freed = diskcache.prune(everything=True, now=NOW)
    assert names(removed) == [mesh.name, plan.name]
    assert freed == found[0].size + found[1].size
    left = sorted(p.name for p in cache.iterdir())
    assert left == sorted([*foreign, f"{key(8)}.npz", f"{key(9)}.npz", tmp.name])
    assert (cache / "notes.txt").read_bytes() == b"not farmcoat's"


def test_ties_in_the_last_use_go_by_name(cache):
    paths = [store(cache, key(i, levels=i % 2 == 1), NOW) for i in reversed(range(8))]
    assert names(diskcache.entries()) == sorted(p.name for p in paths)


def test_prune_by_age(cache):
    paths = [store(cache, key(i), NOW - days * DAY) for i, days in enumerate([10, 5, 3, 1])]
    removed, freed = diskcache.prune(older_than=3 * DAY, now=NOW)
    assert names(removed) == [paths[0].name, paths[1].name, paths[2].name]  # 3 days unused: gone too
    assert freed == sum(e.size for e in removed)
    assert names(diskcache.entries()) == [paths[3].name]


def test_prune_by_size_removes_the_least_recently_used_first(cache):
    # Ties in the last use go by name: key(2) before key(3).
    paths = [store(cache, key(i), NOW - days * DAY) for i, days in enumerate([1, 4, 2, 2, 3])]
    size = paths[0].stat().st_size
    assert all(p.stat().st_size == size for p in paths)
    removed, freed = diskcache.prune(max_bytes=2 * size + size // 2, now=NOW)
    assert names(removed) == [paths[1].name, paths[4].name, paths[2].name]
    assert freed == 3 * size
    assert names(diskcache.entries()) == [paths[3].name, paths[0].name]
    assert diskcache.prune(max_bytes=2 * size, now=NOW) == ([], 0)  # at the bound: nothing to do
    removed, _ = diskcache.prune(max_bytes=0, now=NOW)
    assert names(removed) == [paths[3].name, paths[0].name]


def test_prune_by_age_then_size(cache):
    paths = [store(cache, key(i), NOW - days * DAY) for i, days in enumerate([9, 8, 2, 1, 0.5])]
    size = paths[0].stat().st_size
    removed, _ = diskcache.prune(max_bytes=2 * size, older_than=7 * DAY, now=NOW)
    assert names(removed) == [p.name for p in paths[:3]]
    assert names(diskcache.entries()) == [paths[3].name, paths[4].name]


def test_temporaries_older_than_an_hour_always_go(cache):
    entry = store(cache, key(0), NOW - DAY)
    old, fresh = (cache / f".{key(i)}.npz.abcd1234.tmp.npz" for i in (1, 2))
    for path, age in ((old, 3601), (fresh, 3599)):
        path.write_bytes(b"x" * 10)
        os.utime(path, (NOW - age, NOW - age))
    removed, freed = diskcache.prune(older_than=30 * DAY, now=NOW)
    assert names(removed) == [old.name] and freed == 10
    assert sorted(p.name for p in cache.iterdir()) == sorted([entry.name, fresh.name])


def test_a_file_another_process_removed_first_is_no_error(cache, monkeypatch):
    a, b = store(cache, key(0), NOW - 2 * DAY), store(cache, key(1), NOW - DAY)
    stale = diskcache.entries()
    a.unlink()  # pruned by another process after this one listed the folder
    monkeypatch.setattr(diskcache, "entries", lambda: stale)
    removed, freed = diskcache.prune(max_bytes=b.stat().st_size, now=NOW)
    assert removed == [] and freed == 0  # a's going brought the cache under the bound
    removed, freed = diskcache.prune(everything=True, now=NOW)
    assert names(removed) == [b.name] and freed == stale[1].size
    assert list(cache.iterdir()) == []


def test_prune_with_the_cache_off_or_not_made(tmp_path, monkeypatch):
    monkeypatch.setenv("FARMCOAT_CACHE", str(tmp_path / "never-made"))
    assert diskcache.entries() == [] and diskcache.prune(everything=True) == ([], 0)
    monkeypatch.setenv("FARMCOAT_CACHE", "off")
    assert diskcache.entries() == [] and diskcache.prune(everything=True) == ([], 0)


def test_every_store_prunes_to_the_bound(cache, monkeypatch):
    a = store(cache, key(0), NOW - 3 * DAY)
    b = store(cache, key(1), NOW - 2 * DAY)
    size = a.stat().st_size
    monkeypatch.setenv("FARMCOAT_CACHE_MAX", str(2 * size))
    c = store(cache, key(2), NOW - 1 * DAY)
    assert names(diskcache.entries()) == [b.name, c.name]
    # A hit stores nothing, so prunes nothing.
    monkeypatch.setenv("FARMCOAT_CACHE_MAX", "1")
    diskcache.cached_arrays(key(1), dict)
    assert names(diskcache.entries()) == [c.name, b.name]
    # The entry just written stays, even alone over the bound.
    d = store(cache, key(3), NOW)
    assert names(diskcache.entries()) == [d.name]


@pytest.mark.parametrize("value", ["0", "off", " OFF "])
def test_a_bound_of_0_or_off_is_no_bound(cache, monkeypatch, value):
    monkeypatch.setenv("FARMCOAT_CACHE_MAX", value)
    assert diskcache.cache_limit() is None
    for i in range(3):
        store(cache, key(i), NOW - i * DAY)
    assert len(diskcache.entries()) == 3


def test_the_default_bound(monkeypatch):
    monkeypatch.delenv("FARMCOAT_CACHE_MAX", raising=False)
    assert diskcache.cache_limit() == 8 * 2**30
    monkeypatch.setenv("FARMCOAT_CACHE_MAX", "1.5GiB")
    assert diskcache.cache_limit() == 3 * 2**29


@pytest.mark.parametrize("value, size", [("0.5G", 2**29), (".5GiB", 2**29), ("0.25t", 2**38), ("0.001K", 1)])
def test_a_fractional_bound_is_honoured(cache, monkeypatch, value, size):
    monkeypatch.setenv("FARMCOAT_CACHE_MAX", value)
    assert diskcache.cache_limit() == size
    assert invoke("cache", "info")[1].splitlines()[1] == f"bound: {diskcache.format_size(size)} (FARMCOAT_CACHE_MAX)"


BAD_BOUNDS = ["lots", "-1G", "nan", "8X", "0.5", "1.5", "0.5B", "0.0001K", "9" * 30 + "T"]


@pytest.mark.parametrize("value", BAD_BOUNDS)
def test_a_bad_bound_is_refused_before_any_work(cache, monkeypatch, value):
    monkeypatch.setenv("FARMCOAT_CACHE_MAX", value)

    def compute():
        raise AssertionError("computed")

    with pytest.raises(FarmcoatError) as info:
        diskcache.cached_arrays(key(0), compute)
    message = str(info.value)
    assert message.startswith(f"FARMCOAT_CACHE_MAX={value[:40]!r}: not a size") and "\n" not in message
    assert message.endswith("; 0 or off for no bound")
    assert not cache.exists()


@pytest.mark.parametrize(
    "text, size",
    [
        ("4096", 4096),
        ("0", 0),
        ("7B", 7),
        ("1k", 1024),
        ("1KB", 1024),
        ("1KiB", 1024),
        (".5K", 512),
        ("500M", 500 * 2**20),
        (" 3 mib ", 3 * 2**20),
        ("8G", 8 * 2**30),
        ("1.5GiB", 3 * 2**29),
        ("2t", 2 * 2**40),
    ],
)
def test_parse_size(text, size):
    assert diskcache.parse_size(text) == size


@pytest.mark.parametrize("text", ["", " ", "-1", "-1G", "+1G", "nan", "inf", "1e9", "G", "1X", "1iB", "1GG", "1.2.3"])
def test_parse_size_refuses_what_is_not_a_size(text):
    with pytest.raises(FarmcoatError, match="not a size") as info:
        diskcache.parse_size(text)
    assert str(info.value).startswith(repr(text)) and "\n" not in str(info.value)


@pytest.mark.parametrize("text", ["0.5", "1.5", "0.5B", "3.25b", "0.0001K"])
def test_parse_size_refuses_a_fraction_of_a_byte(text):
    """A number alone counts bytes: ``0.5`` is not half a GiB, nor 0 (no bound, or prune all)."""
    with pytest.raises(FarmcoatError) as info:
        diskcache.parse_size(text)
    why = "a fraction of a byte (a number alone counts bytes: 0.5G is half a GiB)"
    assert str(info.value) == f"{text!r}: not a size: {why}"


@pytest.mark.parametrize("text", ["8" * 400, "9" * 30 + "T", "8388608T"])
def test_parse_size_refuses_a_size_no_file_system_holds(text):
    with pytest.raises(FarmcoatError) as info:
        diskcache.parse_size(text)
    assert str(info.value) == f"{text[:40]!r}: not a size: more than 8 EiB"


def test_format_size():
    assert [diskcache.format_size(n) for n in (0, 1023, 1024, 3 * 2**29, 5 * 2**40)] == [
        "0 B",
        "1023 B",
        "1.0 KiB",
        "1.5 GiB",
        "5.0 TiB",
    ]


# -- farmcoat cache info / prune ------------------------------------------------------------------------
def test_cache_info(cache):
    assert invoke("cache", "info") == (
        0,
        f"cache: {cache}\nbound: 8.0 GiB (FARMCOAT_CACHE_MAX)\nentries: nothing\ntotal: 0 B\n",
    )
    old = store(cache, key(0), NOW - 2 * DAY)
    new = store(cache, key(1, levels=True), NOW - DAY, n=1000)
    sizes = old.stat().st_size, new.stat().st_size
    code, output = invoke("cache", "info")
    assert code == 0
    lines = output.splitlines()
    assert lines[:4] == [
        f"cache: {cache}",
        "bound: 8.0 GiB (FARMCOAT_CACHE_MAX)",
        f"entries: 1 mesh ({diskcache.format_size(sizes[0])}), 1 levels plan ({diskcache.format_size(sizes[1])})",
        f"total: {diskcache.format_size(sum(sizes))}",
    ]
    stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(NOW - 2 * DAY))
    assert lines[4].startswith(f"least recently used: {stamp}, ") and lines[4].endswith(f"days ago ({old.name})")
    assert lines[5].startswith("most recently used: ") and lines[5].endswith(f"({new.name})")
    assert len(lines) == 6


def test_cache_info_off(monkeypatch):
    monkeypatch.setenv("FARMCOAT_CACHE", "off")
    assert invoke("cache", "info") == (0, "cache: off (FARMCOAT_CACHE=off)\n")
    assert invoke("cache", "prune", "--all") == (0, "cache: off (FARMCOAT_CACHE=off), nothing to prune\n")


def test_cache_prune(cache):
    now = time.time()
    old = store(cache, key(0), now - 10 * DAY)
    plan = store(cache, key(1, levels=True), now - 1 * DAY, n=1000)
    old_size, plan_size = (diskcache.format_size(p.stat().st_size) for p in (old, plan))
    assert invoke("cache", "prune", "--older-than", "2.5") == (
        0,
        f"removed 1 mesh ({old_size}): freed {old_size}; left 1 levels plan ({plan_size})\n",
    )
    assert invoke("cache", "prune", "--max-size", "1G") == (
        0,
        f"removed nothing: freed 0 B; left 1 levels plan ({plan_size})\n",
    )
    assert invoke("cache", "prune", "--all") == (
        0,
        f"removed 1 levels plan ({plan_size}): freed {plan_size}; left nothing\n",
    )
    assert list(cache.iterdir()) == []


@pytest.mark.parametrize(
    "args, needles",
    [
        ((), ["give --max-size SIZE, --older-than DAYS or --all"]),
        (("--max-size", "lots"), ["--max-size: 'lots': not a size"]),
        (("--max-size", "-5M"), ["--max-size: '-5M': not a size"]),
        (("--max-size", "0.5"), ["--max-size: '0.5': not a size: a fraction of a byte"]),
        (("--older-than", "-1"), ["--older-than: '-1': must be a number of days >= 0"]),
        (("--older-than", "nan"), ["--older-than", "'nan'"]),
        (("--older-than", "inf"), ["--older-than", "'inf'"]),
        (("--older-than", "week"), ["--older-than", "'week'"]),
    ],
)
def test_cache_prune_refuses_bad_arguments(cache, args, needles):
    kept = store(cache, key(0), NOW - 100 * DAY)
    assert_bad(*invoke("cache", "prune", *args), *needles)
    assert kept.exists()


@pytest.mark.parametrize("value", ["8 gigs", *BAD_BOUNDS])
def test_cache_commands_refuse_a_bad_bound(cache, monkeypatch, value):
    monkeypatch.setenv("FARMCOAT_CACHE_MAX", value)
    assert_bad(*invoke("cache", "info"), f"FARMCOAT_CACHE_MAX={value[:40]!r}: not a size")


def test_a_command_that_reads_a_mesh_refuses_a_bad_bound(tmp_path, cache, monkeypatch):
    monkeypatch.setenv("FARMCOAT_CACHE_MAX", "0.5")
    args = coat_args(tmp_path, obj(tmp_path), KEYS.replace("[0, 0, -1]", "[1, 0, 0]"))  # (along the quad)
    assert_bad(*invoke(*args), "FARMCOAT_CACHE_MAX='0.5': not a size: a fraction of a byte")
    assert not (tmp_path / "coat.ply").exists() and not cache.exists()


# -- processes that miss the same entry at once ------------------------------------------------------
def counted_compute(log, seconds, fail=False):
    """A compute that notes each call in ``log`` (one line a call) and takes ``seconds``."""
    with open(log, "a") as f:
        f.write(f"{os.getpid()}\n")
    time.sleep(seconds)
    if fail:
        raise FarmcoatError("compute failed")
    return {"x": np.arange(5.0)}


def _miss_at_once(folder, name, log, barrier, out):
    os.environ["FARMCOAT_CACHE"] = str(folder)
    barrier.wait()
    arrays = diskcache.cached_arrays(name, lambda: counted_compute(log, 1.0))
    np.save(out, arrays["x"])


def test_processes_missing_the_same_entry_compute_it_once(tmp_path, cache):
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    barrier, log, name = ctx.Barrier(3), tmp_path / "computed.txt", key(11)
    outs = [tmp_path / f"out{i}.npy" for i in range(3)]
    procs = [ctx.Process(target=_miss_at_once, args=(cache, name, log, barrier, out)) for out in outs]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    assert [p.exitcode for p in procs] == [0, 0, 0]
    assert len(log.read_text().split()) == 1  # one computed; the two others waited, then read it
    for out in outs:
        np.testing.assert_array_equal(np.load(out), np.arange(5.0))
    assert sorted(p.name for p in cache.iterdir()) == [f"{name}.npz"]  # no lock file left


def test_a_failed_compute_lets_the_next_one_compute(tmp_path, cache):
    log, name = tmp_path / "computed.txt", key(12)
    with pytest.raises(FarmcoatError, match="compute failed"):
        diskcache.cached_arrays(name, lambda: counted_compute(log, 0, fail=True))
    assert not cache.exists() or list(cache.iterdir()) == []  # nothing stored, no lock left
    arrays = diskcache.cached_arrays(name, lambda: counted_compute(log, 0))
    np.testing.assert_array_equal(arrays["x"], np.arange(5.0))
    assert len(log.read_text().split()) == 2


def test_a_lock_left_by_a_killed_process_neither_blocks_nor_stays(tmp_path, cache):
    log, name = tmp_path / "computed.txt", key(13)
    cache.mkdir()
    stale = cache / f".{name}.lock"
    stale.write_bytes(b"")  # its process died, so nobody holds the lock
    os.utime(stale, (NOW - 3601, NOW - 3601))
    assert [(e.path, e.kind) for e in diskcache.entries()] == [(stale, "temporary")]
    removed, _ = diskcache.prune(older_than=30 * DAY, now=NOW)
    assert names(removed) == [stale.name]
    stale.write_bytes(b"")
    arrays = diskcache.cached_arrays(name, lambda: counted_compute(log, 0))
    np.testing.assert_array_equal(arrays["x"], np.arange(5.0))
    assert sorted(p.name for p in cache.iterdir()) == [f"{name}.npz"]
