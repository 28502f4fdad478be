"""Large output arrays faulted in at once (farmcoat.buffers)."""

import mmap
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

import farmcoat as fc
from farmcoat import buffers
from farmcoat.cli import main

linux_only = pytest.mark.skipif(not hasattr(mmap, "MAP_POPULATE"), reason="MAP_POPULATE is Linux's")


def _mapping(array: np.ndarray) -> object:
    """The object at the end of an array's base chain (through numpy's memoryview of a buffer)."""
    while isinstance(array, np.ndarray) and array.base is not None:
        array = array.base
    return array.obj if isinstance(array, memoryview) else array


def test_small_arrays_are_plain_numpy():
    a = buffers.empty((100, 49, 3))
    assert a.flags.owndata and a.shape == (100, 49, 3) and a.dtype == np.float64


@linux_only
def test_large_arrays_are_mapped_writable_and_behave_as_numpy():
    shape = (buffers.POPULATE_BYTES // (49 * 3 * 8) + 1, 49, 3)
    a = buffers.empty(shape)
    assert isinstance(_mapping(a), mmap.mmap)
    assert a.shape == shape and a.dtype == np.float64
    assert a.flags.writeable and a.flags.c_contiguous and a.flags.aligned
    a[:] = 2.5
    a[-1, -1, -1] = 7.0
    assert a.sum() == 2.5 * (a.size - 1) + 7.0
    b = pickle.loads(pickle.dumps(a[-2:]))  # what a spawned worker sends back
    assert np.array_equal(b, a[-2:])
    ints = buffers.empty(buffers.POPULATE_BYTES // 4, np.int32)
    assert ints.dtype == np.int32 and ints.shape == (buffers.POPULATE_BYTES // 4,)


@linux_only
def test_mapping_that_fails_falls_back_to_numpy(monkeypatch):
    def no_room(*args, **kwargs):
        raise OSError(12, "Cannot allocate memory")

    monkeypatch.setattr(buffers.mmap, "mmap", no_room)
    a = buffers.empty(buffers.POPULATE_BYTES // 8)
    assert a.flags.owndata and a.size == buffers.POPULATE_BYTES // 8


@linux_only
def test_the_mapping_goes_with_the_last_view():
    a = buffers.empty(buffers.POPULATE_BYTES // 8)
    memory = _mapping(a)
    view = a[10:20]
    del a
    view[:] = 1.0
    with pytest.raises(BufferError):  # a view still exports it
        memory.close()
    del view
    memory.close()  # no array exports it any more
    assert memory.closed


def test_feathers_into_a_mapped_array_are_the_same_bit_for_bit(blob, monkeypatch):
    V, F, N, T, s = blob
    field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01)
    template = fc.Template.builtin("contour")
    roots = np.arange(0, len(V), 3)
    plain = fc.deform(field, template, roots, s)
    monkeypatch.setattr(buffers, "POPULATE_BYTES", 1)
    mapped = fc.deform(field, template, roots, s)
    if hasattr(mmap, "MAP_POPULATE"):
        assert isinstance(_mapping(mapped), mmap.mmap)
    assert np.array_equal(plain, mapped)


@pytest.mark.parametrize(("given", "pages"), [(None, "0 False"), ("1", "1 True")])
def test_small_pages_unless_numpy_is_told_otherwise(given, pages):
    env = {k: v for k, v in os.environ.items() if k != buffers.HUGEPAGE_ENV}
    if given is not None:
        env[buffers.HUGEPAGE_ENV] = given
    code = (
        "import os; from farmcoat import buffers; buffers.small_pages_by_default(); import numpy; "
        "print(os.environ['NUMPY_MADVISE_HUGEPAGE'], numpy._core.multiarray._get_madvise_hugepage())"
    )
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert done.stdout.split("\n")[0] == pages


def test_every_command_sets_small_pages_before_it_runs(monkeypatch, tmp_path):
    monkeypatch.delenv(buffers.HUGEPAGE_ENV, raising=False)
    result = CliRunner().invoke(main, ["validate", str(tmp_path / "missing.yaml")])
    assert result.exit_code == 2
    assert os.environ[buffers.HUGEPAGE_ENV] == "0"
    monkeypatch.setenv(buffers.HUGEPAGE_ENV, "1")
    CliRunner().invoke(main, ["validate", str(tmp_path / "missing.yaml")])
    assert os.environ[buffers.HUGEPAGE_ENV] == "1"


@pytest.mark.parametrize("value", ["maybe", "", "1.5"])
def test_a_value_numpy_cannot_read_is_one_line(monkeypatch, tmp_path, value):
    monkeypatch.setenv(buffers.HUGEPAGE_ENV, value)
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["frame", "jobs/demo.yaml", "--frame", "1", "--out", str(out)])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    want = f"farmcoat: error: NUMPY_MADVISE_HUGEPAGE={value!r}: must be 0 (small pages) or 1 (numpy's huge pages)"
    assert lines == [want]
    assert "Traceback" not in result.output and not out.exists()
