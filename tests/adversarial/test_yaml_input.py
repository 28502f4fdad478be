"""Issue 9 items 5 and 6 (the YAML parsers): alias bombs, NUL and control bytes, 100,000 nested
brackets, numbers Python cannot hold and recursive aliases, in job files, keys files and ``--set``
values: each is one line naming the file and YAML line, exit 2, in bounded time and memory.

Before the fix: the alias bomb ran out of memory (record_lines expanded every alias), the NUL
byte was a ReaderError traceback (the loader was built outside the try), the brackets a
RecursionError, the long number and ``!!int abc`` a ValueError, the recursive alias validated.
"""

from __future__ import annotations

import time

import pytest

from farmcoat.job import load_job, load_keys_file

from .helpers import KEYS, SPOT, assert_cli_bad, invoke, raises_one_line, write_job
from .limited import run_limited

# 19 lines: 10 anchors of 9 aliases each, 9^9 (387 million) strings when expanded.
BOMB = 'lol0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n' + "".join(
    f"lol{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]\n" for i in range(1, 10)
)
DEEP = 100_000


def _job(tmp_path, extra: str = "", replace: tuple = ()) -> str:
    path = write_job(tmp_path / "job.yaml", frames="1")
    text = path.read_text()
    if replace:
        text = text.replace(*replace)
        assert text != path.read_text()
    path.write_text(text + extra)
    return path


# -- alias bombs --------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["validate", "run"])
def test_alias_bomb_in_a_job_file(tmp_path, command):
    job = _job(tmp_path, BOMB)
    start = time.monotonic()
    code, out, err = run_limited(command, job, timeout=60)
    assert_cli_bad(code, err, "job.yaml:", "bad YAML", "alias")
    assert time.monotonic() - start < 30
    assert not (tmp_path / "out").exists()


def test_alias_bomb_in_process_is_quick(tmp_path):
    # Only on the fixed code: the old one would take the test machine's memory.
    from farmcoat.job.yamltext import MAX_ALIAS_VALUES

    job = _job(tmp_path, BOMB)
    start = time.monotonic()
    text = raises_one_line(lambda: load_job(job), "job.yaml:", "alias", str(MAX_ALIAS_VALUES))
    assert time.monotonic() - start < 2
    assert ":28:" in text  # the line of the alias that passed the budget (lol5, 9^5 values)


def test_alias_bomb_in_a_keys_file(tmp_path):
    keys = tmp_path / "keys.yaml"
    keys.write_text(KEYS + BOMB)
    code, out, err = run_limited("coat", SPOT, "--keys", keys, "--out", tmp_path / "coat.ply", timeout=60)
    assert_cli_bad(code, err, "keys.yaml:", "alias")
    assert not (tmp_path / "coat.ply").exists()


def test_alias_bomb_in_a_set_value(tmp_path):
    job = _job(tmp_path)
    bomb = "[" + ", ".join(f"&a{i} [" + ", ".join([f"*a{i - 1}" if i else "1"] * 9) + "]" for i in range(10)) + "]"
    code, out, err = run_limited("validate", job, "--set", f"render.aovs={bomb}", timeout=60)
    assert_cli_bad(code, err, "--set render.aovs", "alias")


def test_an_alias_inside_its_own_anchor(tmp_path):
    job = _job(tmp_path, replace=("seed: 1", "seed: 1\nquality: &q {max_pairs: *q}"))
    assert_cli_bad(*invoke("validate", job)[::2], "job.yaml:", "alias *q is used inside its own anchor")


def test_modest_aliases_and_merge_keys_still_work(tmp_path):
    job = _job(
        tmp_path,
        replace=(
            "    field: {n1: 0.5, n2: 0.04, k1: 8, k2: 8, b: 0.01, neighbours: 10}",
            "    field: &f {n1: 0.5, n2: 0.04, k1: 8, k2: 8, b: 0.01, neighbours: 10}",
        ),
    )
    text = job.read_text().replace("render:\n", "check: &c {fail: 0.03}\nquality: {<<: {max_pairs: 3}}\nrender:\n")
    job.write_text(text)
    loaded = load_job(job)
    assert loaded.check.fail == 0.03 and loaded.quality.max_pairs == 3


# -- bytes YAML does not allow ---------------------------------------------------------------------------
@pytest.mark.parametrize("byte", ["\x00", "\x07", "\x1b", "\x7f", "\ufffe"])
def test_control_bytes_in_a_job_file(tmp_path, byte):
    job = _job(tmp_path, replace=("name: tiny", f"name: ti{byte}ny"))
    code, out, err = invoke("validate", job)
    assert_cli_bad(code, err, "job.yaml:1:", "bad YAML", "unacceptable character")


def test_nul_byte_in_a_keys_file(tmp_path):
    keys = tmp_path / "keys.yaml"
    keys.write_text(KEYS.replace("vertex: 0", "vertex: 0\x00"))
    raises_one_line(lambda: load_keys_file(keys), "keys.yaml:2:", "unacceptable character")
    code, out, err = invoke("coat", SPOT, "--keys", keys, "--out", tmp_path / "coat.ply")
    assert_cli_bad(code, err, "keys.yaml:2:", "unacceptable character")


def test_nul_byte_in_a_set_value(tmp_path):
    job = _job(tmp_path)
    code, out, err = invoke("validate", job, "--set", "render.spp=4\x00")
    assert_cli_bad(code, err, "--set render.spp", "unacceptable character")


def test_control_characters_in_a_set_key_are_escaped(tmp_path):
    job = _job(tmp_path)
    code, out, err = invoke("validate", job, "--set", "render.\x1b[2Jspp=4")
    assert_cli_bad(code, err, "--set", "no control characters")
    assert "\x1b" not in err


# -- nesting -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "nest",
    [
        "[" * DEEP + "]" * DEEP,
        "{a: " * DEEP + "1" + "}" * DEEP,
        "".join(f"\n{'  ' * (i + 1)}- " for i in range(2000)) + "1",
    ],
)
def test_deep_nesting_in_a_job_file(tmp_path, nest):
    job = _job(tmp_path, replace=("seed: 1", f"seed: {nest}"))
    start = time.monotonic()
    code, out, err = invoke("validate", job)
    assert_cli_bad(code, err, "job.yaml:", "bad YAML", "nested more than")
    assert time.monotonic() - start < 5


def test_deep_nesting_in_a_keys_file_and_a_set_value(tmp_path):
    keys = tmp_path / "keys.yaml"
    keys.write_text(KEYS + "more: " + "[" * DEEP + "]" * DEEP + "\n")
    raises_one_line(lambda: load_keys_file(keys), "keys.yaml:4:", "nested more than")
    job = _job(tmp_path)
    code, out, err = invoke("validate", job, "--set", "render.aovs=" + "[" * DEEP + "]" * DEEP)
    assert_cli_bad(code, err, "--set render.aovs", "nested more than")


def test_aliases_cannot_nest_deeper_than_the_limit(tmp_path):
    from farmcoat.job.yamltext import MAX_DEPTH

    levels = "".join(f"l{i}: &l{i} [*l{i - 1}]\n" if i else "l0: &l0 [1]\n" for i in range(MAX_DEPTH + 5))
    job = _job(tmp_path, levels)
    assert_cli_bad(*invoke("validate", job)[::2], "job.yaml:", "nests values more than")


# -- scalars Python cannot hold ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "value, needle",
    [
        ("9" * 5000, "more than 4300 digits"),
        ("!!int abc", "cannot read the value 'abc'"),
        ("!!float abc", "cannot read the value 'abc'"),
        ("!!timestamp 2024-99-99", "cannot read the value"),
        ("!!python/object/apply:os.system [touch PWNED]", "could not determine a constructor"),
        ("!custom 3", "could not determine a constructor"),
    ],
)
def test_scalars_python_cannot_hold(tmp_path, value, needle):
    job = _job(tmp_path, replace=("seed: 1", f"seed: {value}"))
    code, out, err = invoke("validate", job)
    assert_cli_bad(code, err, "job.yaml:5:", needle)
    assert not (tmp_path / "PWNED").exists()


def test_not_a_regular_file_and_too_big(tmp_path):
    code, out, err = invoke("validate", "/dev/zero")
    assert_cli_bad(code, err, "/dev/zero", "not a regular file")
    big = tmp_path / "big.yaml"
    with open(big, "w") as f:
        f.write("name: x\n" + "#" * (17 * 2**20) + "\n")
    code, out, err = invoke("validate", big)
    assert_cli_bad(code, err, "big.yaml", "larger than 16 MiB")


def test_crlf_job_files_hash_as_before(tmp_path):
    job = _job(tmp_path)
    lf = load_job(job)
    job.write_bytes(job.read_bytes().replace(b"\n", b"\r\n"))
    assert load_job(job).source_text == lf.source_text
