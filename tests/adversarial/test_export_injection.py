"""Issue 9 item 11: `export --slurm` must never let a job value, path, override or #SBATCH
option run a command: every value is quoted, and control characters are refused in one line."""

from __future__ import annotations

import json
import os
import re
import shutil
import string
import subprocess

import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.farm import export_slurm, slurm_script

from .helpers import assert_cli_bad, invoke, raises_one_line, write_job

CONTROL = [chr(c) for c in range(32) if chr(c) not in "\t"] + ["\t", "\x7f"]


def _run(script, tmp_path, index=1):
    stub = tmp_path / "stub"
    stub.write_text('#!/bin/sh\nfor a in "$@"; do printf "%s\\n" "$a"; done\n')
    stub.chmod(0o755)
    env = {**os.environ, "SLURM_ARRAY_TASK_ID": str(index), "FARMCOAT": str(stub)}
    return subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True, timeout=60, cwd=tmp_path)


def _sbatch_lines(text):
    return [line for line in text.splitlines() if line.startswith("#SBATCH")]


def sbatch_words(line: str) -> list[str]:
    """The words sbatch reads from an ``#SBATCH`` line (its _get_argument in src/sbatch/opt.c:
    single or double quotes group, a backslash escapes the next character, even inside quotes)."""
    words, word, quote, escape, started = [], [], None, False, False
    for c in line.removeprefix("#SBATCH"):
        if escape:
            word.append(c)
            escape = False
        elif c == "\\":
            escape = started = True
        elif quote:
            if c == quote:
                quote = None
            else:
                word.append(c)
        elif c in "\"'":
            quote, started = c, True
        elif c.isspace():
            if started or word:
                words.append("".join(word))
            word, started = [], False
        else:
            word.append(c)
            started = True
    if started or word:
        words.append("".join(word))
    return words


def slurm_filename(pattern: str, job_id: int = 77, task: int = 3, name: str = "farmcoat-tiny") -> str:
    """The file slurmstepd opens for array task ``task`` of job ``job_id`` given ``#SBATCH --output=
    pattern`` (_create_batch_fname and remove_path_slashes in src/slurmd/common/fname.c): with a
    backslash anywhere, the pattern less its escaping backslashes and nothing replaced; else ``%%``
    is one %, and %A %a %j %x (with an optional width, %5j) are replaced."""
    if "\\" in pattern:
        return re.sub(r"\\(.?)", r"\1", pattern)
    values = {"A": job_id, "a": task, "j": job_id + task, "x": name}

    def one(m: re.Match) -> str:
        if m.group() == "%%":
            return "%"
        value = values[m.group(2)]
        return str(value).zfill(int(m.group(1) or 0)) if isinstance(value, int) else value

    return re.sub(r"%%|%([0-9]*)([Aajx])", one, pattern)


def _output_file(text: str) -> str:
    """The log file of array task 3 of job 77 as SLURM names it from the script ``text``."""
    (line,) = [line for line in _sbatch_lines(text) if line.startswith("#SBATCH --output=")]
    (word,) = sbatch_words(line)
    return slurm_filename(word.removeprefix("--output="))


def test_slurm_filename_reads_patterns_as_slurm_does():
    assert slurm_filename("/l/slurm-%A_%a.out") == "/l/slurm-77_3.out"
    assert slurm_filename("/l/%%j-%j-%5a-%x") == "/l/%j-80-00003-farmcoat-tiny"
    assert slurm_filename("/l\\%j/\\\\x-%A") == "/l%j/\\x-%A"


@pytest.mark.parametrize("part", ["%j", "%x", "%A_%a", "%%", "100%", "%5j", "%"])
def test_percent_in_the_output_is_a_literal_in_the_slurm_log_name(tmp_path, part):
    out = tmp_path / f"out {part} end"
    job = write_job(tmp_path / "job.yaml", output=str(out))
    assert _output_file(slurm_script(job)) == str(out / "logs" / "slurm-tiny-77_3.out")


def test_a_backslash_in_the_output_is_refused_for_the_slurm_log_name(tmp_path):
    job = write_job(tmp_path / "job.yaml")
    raises_one_line(lambda: slurm_script(job, out_dir=str(tmp_path / "a\\b")), "--out", "backslash", "--sbatch output")
    text = slurm_script(job, out_dir=str(tmp_path / "a\\b"), sbatch={"output": "/logs/%x-%A_%a.out"})
    assert _output_file(text) == "/logs/farmcoat-tiny-77_3.out"  # the site's own pattern, as given


@pytest.mark.parametrize(
    "options",
    [
        {"output": "o\ntouch INJECTED\n#"},
        {"out_dir": "OUT/a\nb"},
        {"out_dir": "OUT/a\\b"},
        {"sbatch": {"part ition": "x"}},
        {"sbatch": {"partition": "a\nb"}},
        {"chunk": 0},
        {"farmcoat": "farm\ncoat"},
        {"farmcoat": ""},
        {"script": "OUT/a\nb.sbatch"},  # written into the submit script beside it
    ],
)
def test_a_refused_slurm_export_creates_nothing(tmp_path, options):
    options = {k: v.replace("OUT", str(tmp_path / "out")) if isinstance(v, str) else v for k, v in options.items()}
    job = write_job(tmp_path / "job.yaml", output=options.pop("output", str(tmp_path / "out" / "o")))
    with pytest.raises(FarmcoatError):
        export_slurm(job, **options)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job.yaml"]


def test_newline_in_output_is_refused(tmp_path):
    job = write_job(tmp_path / "job.yaml", output="o\ntouch INJECTED\n#")
    raises_one_line(lambda: export_slurm(job, tmp_path / "job.sbatch"), "output")
    assert not (tmp_path / "job.sbatch").exists()
    assert not (tmp_path / "INJECTED").exists()


@pytest.mark.parametrize("char", ["\n", "\r", "\0", "\x1b", "\x07", "\x7f"])
def test_control_characters_in_out_dir_refused(tmp_path, char):
    job = write_job(tmp_path / "job.yaml")
    raises_one_line(lambda: slurm_script(job, out_dir=str(tmp_path / f"a{char}b")), "out")


@pytest.mark.parametrize("char", ["\n", "\r", "\x0b", "\x0c", "\x1f"])
def test_control_characters_in_sbatch_values_refused(tmp_path, char):
    job = write_job(tmp_path / "job.yaml")
    raises_one_line(lambda: slurm_script(job, sbatch={"partition": f"render{char}touch X"}), "partition")
    raises_one_line(lambda: slurm_script(job, sbatch={f"part{char}ition": "render"}), "sbatch")


def test_control_characters_in_overrides_refused(tmp_path):
    job = write_job(tmp_path / "job.yaml")
    raises_one_line(lambda: slurm_script(job, overrides={"name\n": "x"}), "name")


def test_control_characters_in_the_job_path_refused(tmp_path):
    weird = tmp_path / "a\nb"
    weird.mkdir()
    job = write_job(weird / "job.yaml", output=str(tmp_path / "out"))
    raises_one_line(lambda: slurm_script(job), "job")


def test_sbatch_values_are_quoted(tmp_path):
    job = write_job(tmp_path / "job.yaml")
    text = slurm_script(job, sbatch={"partition": "render; touch INJECTED", "comment": "$(touch INJECTED2) `x`"})
    lines = _sbatch_lines(text)
    assert "#SBATCH --partition='render; touch INJECTED'" in lines
    assert "#SBATCH --comment='$(touch INJECTED2) `x`'" in lines
    result = _run(_write(tmp_path, text), tmp_path)
    assert result.returncode == 0, result.stderr
    assert not (tmp_path / "INJECTED").exists() and not (tmp_path / "INJECTED2").exists()


def test_sbatch_keys_must_be_option_names(tmp_path):
    job = write_job(tmp_path / "job.yaml")
    raises_one_line(lambda: slurm_script(job, sbatch={"part ition": "x"}), "sbatch")
    raises_one_line(lambda: slurm_script(job, sbatch={"x=1 --wrap": "y"}), "sbatch")


def _write(tmp_path, text):
    path = tmp_path / "job.sbatch"
    path.write_text(text)
    return path


def test_shell_metacharacters_in_paths_and_overrides_stay_literal(tmp_path):
    meta = tmp_path / "o'ut $(touch INJECTED) `touch INJECTED` ;touch INJECTED &"
    job = write_job(tmp_path / "job.yaml", output=str(meta))
    script = export_slurm(
        job, tmp_path / "job.sbatch", out_dir=str(meta), overrides={"render.spp": 2, "output": str(meta)}
    )
    result = _run(script, tmp_path)
    assert result.returncode == 0, result.stderr
    args = result.stdout.splitlines()
    assert args[:4] == ["frame", str(job), "--frame", "1"]
    assert args[args.index("--out") + 1] == str(meta)
    assert f"output={json.dumps(str(meta))}" in args
    assert not (tmp_path / "INJECTED").exists()
    # every #SBATCH line is one shell word after the option name
    for line in _sbatch_lines(script.read_text()):
        assert "\n" not in line


def test_every_printable_punctuation_in_output_is_safe(tmp_path):
    punct = "".join(c for c in string.punctuation if c not in "/\\") + " \u00e9"  # backslash: refused, above
    out = tmp_path / f"out{punct}"
    job = write_job(tmp_path / "job.yaml", output=str(out))
    script = export_slurm(job, tmp_path / "job.sbatch", out_dir=str(out))
    result = _run(script, tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[result.stdout.splitlines().index("--out") + 1] == str(out)
    assert _output_file(script.read_text()) == str(out / "logs" / "slurm-tiny-77_3.out")


def test_sbatch_values_with_every_punctuation_read_back_exactly(tmp_path):
    job = write_job(tmp_path / "job.yaml")
    values = {"comment": string.punctuation, "partition": "a b\\c'd\"e", "time": "00:30:00"}
    text = slurm_script(job, sbatch=values)
    for key, value in values.items():
        (line,) = [line for line in _sbatch_lines(text) if line.startswith(f"#SBATCH --{key}=")]
        assert sbatch_words(line) == [f"--{key}={value}"], line


@pytest.mark.skipif(shutil.which("bash") is None, reason="bash needed")
def test_cli_export_refuses_injected_output(tmp_path):
    job = write_job(tmp_path / "job.yaml", output="o\ntouch INJECTED\n#")
    code, out, err = invoke("export", job, "--slurm", "--script", tmp_path / "job.sbatch")
    assert_cli_bad(code, err, "job.yaml")
    assert not (tmp_path / "job.sbatch").exists()
    code, out, err = invoke(
        "export",
        write_job(tmp_path / "ok.yaml"),
        "--slurm",
        "--script",
        tmp_path / "j2.sbatch",
        "--sbatch",
        "partition=a\nb",
    )
    assert_cli_bad(code, err, "partition")
    assert not (tmp_path / "j2.sbatch").exists()
