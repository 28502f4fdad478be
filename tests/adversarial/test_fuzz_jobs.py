"""Issue 9, the fuzz part for job files: at least 200 bad jobs generated from a fixed seed out of one
good job (wrong types, NaN/inf, huge and negative numbers, unicode, unknown and missing keys,
duplicate keys, YAML tags, aliases, deep nesting, NUL and control bytes, bad frame ranges, bad
``--set`` and ``--frames`` values). Every one is answered by ``validate`` and by ``run`` within a
few seconds with one line naming the file, exit 2 and nothing written: all in-process (click's
CliRunner), and a sample through the installed ``.venv/bin/farmcoat`` with bounded memory, to
prove that no traceback reaches stderr.

Before the fix: the alias bombs ran out of memory, and the NUL/control bytes, deep nesting, long
numbers, bad ``!!int``, huge frames and 32-bit overflows were tracebacks or validated.
"""

from __future__ import annotations

import json
import random
import resource
import time
from pathlib import Path

import pytest
import yaml

from .helpers import JOB, SPOT, assert_cli_bad, invoke
from .limited import run_limited

SEED = 9_0907
LIMIT_S = 5.0

GOOD = JOB.format(name="tiny", frames="1-2", output=json.dumps("OUT"), mesh=json.dumps(str(SPOT)))

NOT_NUMBERS = ["abc", [1], {"a": 1}, True, None, "", "1,5"]
NOT_FINITE = [float("nan"), float("inf"), float("-inf")]
UNICODE = ["名前", "\u202etxt", "🦚", "ｎａｍｅ", "a b", "../x", "x/y"]

# Leaf paths of the good job and values that are bad there.
COUNT = NOT_NUMBERS + NOT_FINITE + [0, -1, 1.5, 2**31, 2**32 + 1, 2**63, -(2**63), 10**30, 1e30]
POSITIVE = NOT_NUMBERS + NOT_FINITE + [0, -1, -1e-300, -1e308, 10**400]
NONNEG = NOT_NUMBERS + NOT_FINITE + [-1, -1e-9, -1e308]
INDEX = NOT_NUMBERS + NOT_FINITE + [-1, 1.5, 2**31, 2**64, 1e30]
VEC3 = [
    "abc",
    [1, 2],
    [1, 2, 3, 4],
    [[1], 2, 3],
    {"x": 1},
    None,
    True,
    [float("nan"), 0, 0],
    [0, float("inf"), 0],
    ["a", 0, 0],
    [True, 0, 0],
    [],
    5,
]
DIRECTION = VEC3 + [[0, 0, 0]]
NAME = UNICODE + [None, 5, [], "", ".", ".."]
FRAME_RANGE = [
    "3-1",
    "1-48x0",
    "1-48x-2",
    "abc",
    "",
    "   ",
    "99999999999999999999",
    "1-99999999999999999999",
    "1-2000000",
    "١-٣",
    "1--",
    "1,,2",
    True,
    1.5,
    [1, 2],
    None,
    {"a": 1},
    "0-1000000,5-2000000",
]
PATHS = [None, 5, "", [], "/nonexistent/x.obj", True]

FIELDS = {
    ("name",): NAME,
    ("frames",): FRAME_RANGE,
    ("fps",): POSITIVE,
    ("output",): [None, 5, "", [], True, "job.yaml/out"],
    ("seed",): INDEX,
    ("body", "mesh"): PATHS + ["job.yaml"],
    ("body", "rest_frame"): [1.5, "x", 2**40, float("nan")],
    ("coats", 0, "name"): NAME,
    ("coats", 0, "template"): PATHS + ["builtin:nope", "builtin:Bad Name", "builtin:"],
    ("coats", 0, "roots", "count"): COUNT,
    ("coats", 0, "scale"): POSITIVE,
    ("coats", 0, "deform"): ["wobbly", 5, None, "FIELD"],
    ("coats", 0, "orientation"): ["magnetic", 1, None],
    ("coats", 0, "field", "n1"): NOT_NUMBERS[:5] + NOT_FINITE,
    ("coats", 0, "field", "n2"): POSITIVE,
    ("coats", 0, "field", "k1"): NONNEG,
    ("coats", 0, "field", "b"): NONNEG,
    ("coats", 0, "field", "neighbours"): COUNT,
    ("coats", 0, "keys", 0, "near"): VEC3 + [[1e308, 1e308, 1e308]],
    ("coats", 0, "keys", 0, "space"): ["tangent", 3, None],
    ("coats", 0, "keys", 0, "curve"): [[], "abc", None, 5, {"a": 1}],
    ("coats", 0, "keys", 0, "curve", 0, "frame"): [1.5, "x", None, 2**40, -(2**40), float("nan")],
    ("coats", 0, "keys", 0, "curve", 0, "direction"): DIRECTION,
    ("coats", 0, "keys", 0, "curve", 0, "length"): POSITIVE,
    ("render", "renderer"): ["blender", 5, None],
    ("render", "variant"): ["metal_rgb", 1],
    ("render", "width"): COUNT + [100_000],
    ("render", "height"): COUNT,
    ("render", "spp"): [0, -1, 2**32, 2**64, "abc", float("nan"), 1.5],
    ("render", "max_depth"): [0, 2**32 + 1, "abc", float("inf")],
    ("render", "aovs"): ["depth", ["colour"], ["depth", "depth"], 5],
    ("render", "visible_margin"): NONNEG,
    ("render", "camera", "origin"): VEC3,
    ("render", "camera", "target"): VEC3 + [[2.6, 0.9, 2.2]],
    ("render", "camera", "fov"): POSITIVE + [180, 1e9],
    ("render", "camera", "up"): DIRECTION,
    ("render", "lights"): [[], "sun", None, [{"type": "laser"}], [{}]],
    ("render", "lights", 0, "type"): ["laser", None, 5],
    ("render", "lights", 0, "radiance"): VEC3 + [[-1, 0, 0]],
}
MISSING = [
    ("name",),
    ("output",),
    ("body",),
    ("coats",),
    ("body", "mesh"),
    ("coats", 0, "field"),
    ("coats", 0, "keys"),
    ("coats", 0, "field", "n2"),
    ("render", "camera"),
    ("coats", 0, "name"),
    ("coats", 0, "template"),
    ("coats", 0, "keys", 0, "curve"),
]
UNKNOWN = [
    (),
    ("body",),
    ("coats", 0),
    ("coats", 0, "field"),
    ("render",),
    ("render", "camera"),
    ("coats", 0, "keys", 0),
    ("render", "lights", 0),
]

BOMB = 'lol0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n' + "".join(
    f"lol{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]\n" for i in range(1, 10)
)
CONTROL = [chr(c) for c in (*range(0, 9), 0x0B, 0x0C, *range(0x0E, 0x20), 0x7F)] + ["\ufffe", "\uffff"]
TAGS = [
    "!!python/object/apply:os.system ['touch PWNED']",
    "!!python/name:os.system",
    "!custom 3",
    "!!int abc",
    "!!float abc",
    "!!timestamp 2024-13-45",
    "!!binary '!!!'",
    "!!set {a: null}",
    "!!omap [a: 1]",
    "!!str",
    "!!null ''",
    "!!bool maybe",
]

SETS = [
    ["render.spp=abc"],
    ["render.spp=0"],
    ["render.width=1.0e+30"],
    ["coats.0.field.n1=.nan"],
    ["frames=99999999999999999999"],
    ["render.aovs=" + "[" * 5000 + "]" * 5000],
    ["render.spp=*a"],
    ["seed=!!python/object/apply:os.system [true]"],
    ["coats.9.name=x"],
    ["render.spp"],
    ["=4"],
    ["render.spp=4\x00"],
    ["render.max_depth=4294967297"],
    ["coats.0.field.n2=-1"],
    [
        "render.aovs=["
        + ", ".join(f"&a{i} [" + ", ".join([f"*a{i - 1}" if i else "1"] * 9) + "]" for i in range(10))
        + "]"
    ],
    ["frames=1-1000001"],
    ["render.camera.origin=[0, 0.1]"],
    ["render.spp=4", "render.spp=" + "9" * 5000],
    ["name=" + "x" * 10 + "\x1b[2J"],
    ["render.camera.origin.x=1"],
    ["coats.-5.name=x"],
    ["render.lights.0.type=laser"],
    ["body.mesh=/dev/null"],
    ["output=job.yaml/o"],
    ["fps=-.inf"],
]
FRAMES_OPTIONS = [
    "3-1",
    "abc",
    "99999999999999999999",
    "1-48x0",
    "",
    "1-2000000",
    "١-٣",
    "1-" + "9" * 5000,
    "-99999999999-1",
    "1,,2",
]


def _set(data, path, value):
    node = data
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value


def _delete(data, path):
    node = data
    for part in path[:-1]:
        node = node[part]
    del node[path[-1]]


def _dump(data) -> str:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=10**6)


def cases(rng: random.Random) -> list[dict]:
    """Each: ``{"id", "text", "args": extra CLI args, "path": the field path or None}``."""
    out = []

    def add(kind, text, args=(), path=None):
        out.append({"id": f"{len(out):03d}-{kind}", "text": text, "args": list(args), "path": path})

    for path, values in FIELDS.items():
        for value in rng.sample(values, min(len(values), 4)):
            data = yaml.safe_load(GOOD)
            _set(data, path, value)
            add("value", _dump(data), path=path)
    for path in MISSING:
        data = yaml.safe_load(GOOD)
        _delete(data, path)
        add("missing", _dump(data), path=path[:-1])
    for path in UNKNOWN:
        data = yaml.safe_load(GOOD)
        node = data
        for part in path:
            node = node[part]
        node[rng.choice(["bogus", "seeed", "Name", "名前", "rest-frame"])] = 1
        add("unknown", _dump(data), path=path)
    lines = GOOD.splitlines(keepends=True)
    for key_line in rng.sample(
        [i for i, line in enumerate(lines) if ":" in line and not line.strip().startswith("-")], 6
    ):
        dup = lines[: key_line + 1] + [lines[key_line]] + lines[key_line + 1 :]
        add("duplicate", "".join(dup))
    for tag in TAGS:
        add("tag", GOOD.replace("seed: 1", f"seed: {tag}"))
    add("tag", GOOD.replace("name: tiny", "name: !!binary gIA="))
    add("alias", GOOD + BOMB)
    add("alias", GOOD.replace("seed: 1", "seed: &s [*s]"))
    add("alias", GOOD.replace("seed: 1", "seed: *nothing"))
    add("alias", GOOD.replace("render:\n", "render: &r\n").replace("seed: 1", "seed: 1\nagain: *r"))
    add("alias", GOOD + "".join(f"l{i}: &l{i} [*l{i - 1}]\n" if i else "l0: &l0 [1]\n" for i in range(80)))
    for depth in (65, 1000, 100_000):
        add("nesting", GOOD.replace("seed: 1", "seed: " + "[" * depth + "]" * depth))
        add("nesting", GOOD.replace("seed: 1", "seed: " + "{a: " * depth + "1" + "}" * depth))
    for _ in range(20):
        at = rng.randrange(len(GOOD))
        add("control", GOOD[:at] + rng.choice(CONTROL) + GOOD[at:])
    for _ in range(6):
        at = rng.randrange(len(GOOD))
        add("bytes", (GOOD[:at].encode() + bytes([rng.choice([0x80, 0xC3, 0xFF, 0xFE])]) + GOOD[at:].encode()))
    coats_at = GOOD.index("coats:")
    for _ in range(6):
        add("truncated", GOOD[: rng.randrange(0, coats_at + 60)])
    add("document", "")
    add("document", "- just\n- a list\n")
    add("document", "just text")
    add("document", GOOD + "---\nname: second\n")
    add("document", "\ufeff" + "[" * 3 + "\n")
    add("unicode", GOOD.replace("name: tiny", "name: \u202eynit"))
    add("unicode", GOOD.replace("builtin:contour", "builtin:cöntour"))
    add("unicode", GOOD.replace("renderer: mitsuba", "renderer: mіtsuba"))  # a Cyrillic i
    add("numbers", GOOD.replace("spp: 1", "spp: " + "9" * 5000))
    add("numbers", GOOD.replace("fps: 24", "fps: 1e400"))
    add("numbers", GOOD.replace("fps: 24", "fps: .nan"))
    add("numbers", GOOD.replace("width: 16", "width: 0x7fffffffffffffff"))
    add("numbers", GOOD.replace("width: 16", "width: 0b" + "1" * 70))
    add("numbers", GOOD.replace("seed: 1", "seed: -0o7777777777777"))
    add("numbers", GOOD.replace("width: 16", "width: 1_000_000_000_000"))
    for frames in FRAME_RANGE[:8]:
        add("frames", GOOD.replace("frames: 1-2", f"frames: {json.dumps(frames)}"))
    for settings in SETS:
        add("set", GOOD, [a for s in settings for a in ("--set", s)])
    for frames in FRAMES_OPTIONS:
        add("frames-option", GOOD, ["--frames", frames])
    return out


@pytest.fixture(scope="module")
def all_cases():
    return cases(random.Random(SEED))


def test_enough_cases(all_cases):
    assert len(all_cases) >= 200
    kinds = {c["id"].split("-", 1)[1] for c in all_cases}
    assert {
        "value",
        "missing",
        "unknown",
        "duplicate",
        "tag",
        "alias",
        "nesting",
        "control",
        "truncated",
        "set",
        "frames",
        "frames-option",
        "numbers",
        "unicode",
    } <= kinds
    assert cases(random.Random(SEED)) == all_cases  # the same cases from the same seed


def _write(tmp_path: Path, case) -> Path:
    directory = tmp_path / case["id"]
    directory.mkdir()
    job = directory / "job.yaml"
    text = case["text"]
    text = (
        text.replace(b"OUT", str(directory / "out").encode())
        if isinstance(text, bytes)
        else text.replace("OUT", str(directory / "out"))
    )
    job.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogatepass"))
    return job


def _dotted(path) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _check(code, err, job: Path, case, elapsed: float) -> str | None:
    try:
        assert_cli_bad(code, err)
        line = err.strip()
        if not any(a == "--frames" for a in case["args"]) and not line.startswith("farmcoat: error: --set"):
            assert "job.yaml" in line, line
        if case["path"]:
            places = [_dotted(case["path"][:n]) for n in range(len(case["path"]), 0, -1)]
            assert any(p in line for p in places), (places, line)
        assert elapsed < LIMIT_S, f"{elapsed:.1f} s"
        written = sorted(p.name for p in job.parent.iterdir())
        assert written == ["job.yaml"], written
        assert not (job.parent / "PWNED").exists() and not Path("PWNED").exists()
    except AssertionError as exc:
        return f"{case['id']}: {exc}"
    return None


@pytest.mark.parametrize("command", ["validate", "run"])
def test_every_bad_job_is_one_line_in_process(tmp_path, all_cases, command):
    failures = []
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for case in all_cases:
        job = _write(tmp_path, case)
        start = time.monotonic()
        try:
            code, out, err = invoke(command, job, *case["args"])
        except BaseException as exc:  # noqa: BLE001 - a traceback is the failure being tested
            failures.append(f"{case['id']}: {type(exc).__name__}: {str(exc)[:200]}")
            continue
        problem = _check(code, err, job, case, time.monotonic() - start)
        if problem:
            failures.append(problem)
    grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024
    assert not failures, f"{len(failures)} of {len(all_cases)}:\n" + "\n".join(failures)
    assert grown < 1.5 * 2**30, f"peak memory grew by {grown / 2**30:.1f} GiB"


def test_a_sample_through_the_installed_command(tmp_path, all_cases):
    rng = random.Random(SEED + 1)
    by_kind = {}
    for case in all_cases:
        by_kind.setdefault(case["id"].split("-", 1)[1], []).append(case)
    sample = [rng.choice(group) for _, group in sorted(by_kind.items())]
    sample += [c for c in all_cases if c["id"].endswith("-alias")][:1]
    failures = []
    for case in sample:
        job = _write(tmp_path, case)
        for command in ("validate", "run"):
            start = time.monotonic()
            code, out, err = run_limited(command, job, *case["args"], timeout=60, cwd=job.parent)
            problem = _check(code, err, job, case, time.monotonic() - start - 3.0)  # less interpreter start-up
            if problem:
                failures.append(f"{command} {problem}")
    assert not failures, "\n".join(failures)
