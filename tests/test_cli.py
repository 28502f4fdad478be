"""Bad input never crashes: one line naming the problem, exit code 2, no traceback, nothing written."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from farmcoat.cli import main

ROOT = Path(__file__).resolve().parents[1]
SPOT = ROOT / "scenes" / "assets" / "spot.obj"
WING = ROOT / "scenes" / "wing" / "wing.glb"

KEYS = "keys:\n  - vertex: 0\n    curve: [{frame: 1, direction: [0, 0, -1], length: 0.1}]\n"


def invoke(*args):
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    return result.exit_code, result.output


def assert_bad(code, output, *needles):
    lines = [line for line in output.strip().splitlines() if line]
    assert code == 2, output
    assert len(lines) == 1, output
    assert lines[0].startswith("farmcoat: error: ") or lines[0].startswith("Error: "), output
    assert "Traceback" not in output
    for needle in needles:
        assert needle in lines[0], output


def write_obj(path, V, F):
    lines = [f"v {x} {y} {z}" for x, y, z in V] + ["f " + " ".join(str(i + 1) for i in f) for f in F]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def sphere(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=2)
    return np.asarray(m.vertices), np.asarray(m.faces)


def coat_args(tmp_path, mesh, keys=KEYS, *extra):
    (tmp_path / "keys.yaml").write_text(keys)
    return ["coat", mesh, "--keys", tmp_path / "keys.yaml", "--out", tmp_path / "coat.ply", *extra]


def test_coat_writes_a_coat_and_its_guides(tmp_path):
    code, out = invoke(
        *coat_args(
            tmp_path,
            SPOT,
            KEYS,
            "--n2",
            "0.04",
            "--every",
            "4",
            "--arrows",
            tmp_path / "a.ply",
            "--field-lines",
            tmp_path / "l.obj",
        )
    )
    assert code == 0, out
    coat = trimesh.load(tmp_path / "coat.ply", process=False)
    assert len(coat.vertices) == 733 * 49  # ceil(2930 / 4) feathers of the 49-vertex contour
    assert trimesh.load(tmp_path / "a.ply", process=False).faces.shape == (2930 * 3, 3)
    assert (tmp_path / "l.obj").read_text().count("\nl ") == 733


MESHES = {
    "nan": (lambda V, F: (np.where(np.arange(len(V))[:, None] == 3, np.nan, V), F), "NaN"),
    "no-faces": (lambda V, F: (V, F[:0]), "no faces"),
    "degenerate": (
        lambda V, F: (
            np.concatenate([V, [[0, 0, 5], [0, 0, 6], [0, 0, 7]]]),
            np.concatenate([F, [[len(V), len(V) + 1, len(V) + 2]]]),
        ),
        "degenerate",
    ),
    "non-manifold": (
        lambda V, F: (np.concatenate([V, [[3.0, 3, 3]]]), np.concatenate([F, [[F[0, 0], F[0, 1], len(V)]]])),
        "non-manifold",
    ),
}


@pytest.mark.parametrize("case", sorted(MESHES))
def test_coat_bad_mesh(tmp_path, sphere, case):
    mutate, needle = MESHES[case]
    mesh = write_obj(tmp_path / "bad.obj", *mutate(*sphere))
    assert_bad(*invoke(*coat_args(tmp_path, mesh)), "bad.obj", needle)
    assert not (tmp_path / "coat.ply").exists()


BAD_KEYS = {
    "out-of-range": (
        "keys:\n  - vertex: 99999\n    curve: [{frame: 1, direction: [0, 0, -1], length: 0.1}]\n",
        "99999",
    ),
    "zero": ("keys:\n  - vertex: 0\n    curve: [{frame: 1, direction: [0, 0, 0], length: 0.1}]\n", "keys.yaml:3"),
    "parallel": ("keys:\n  - vertex: 0\n    curve: [{frame: 1, direction: VERTEX_NORMAL, length: 0.1}]\n", "normal"),
    "none": ("keys: []\n", "keys"),
    "negative-length": ("keys:\n  - vertex: 0\n    curve: [{frame: 1, direction: [0, 0, 1], length: -1}]\n", "length"),
    "malformed": ("keys:\n  - vertex: 0\n    curve: [{frame: 1, direction: [0, 0\n", "bad YAML"),
    "unknown-key": (
        "keys:\n  - vertx: 0\n    curve: [{frame: 1, direction: [0, 0, 1], length: 1}]\n",
        "did you mean 'vertex'",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_KEYS))
def test_coat_bad_keys(tmp_path, sphere, case):
    V, F = sphere
    keys, needle = BAD_KEYS[case]
    normal = V[0] / np.linalg.norm(V[0])
    keys = keys.replace("VERTEX_NORMAL", str(normal.tolist()))
    mesh = write_obj(tmp_path / "ball.obj", V, F)
    assert_bad(*invoke(*coat_args(tmp_path, mesh, keys)), needle)
    assert not (tmp_path / "coat.ply").exists()


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--n2", "0"], "n2"),
        (["--k1", "-1"], "k1"),
        (["--k2", "-2"], "k2"),
        (["--neighbours", "0"], "neighbours"),
        (["--template", "builtin:wing"], "unknown built-in 'wing'"),
        (["--template", "missing.obj"], "template file not found"),
        (["--every", "2", "--count", "5"], "every and count"),
        (["--every", "0"], "roots.every"),
    ],
)
def test_coat_bad_options(tmp_path, sphere, extra, needle):
    mesh = write_obj(tmp_path / "ball.obj", *sphere)
    assert_bad(*invoke(*coat_args(tmp_path, mesh, KEYS, *extra)), needle)
    assert not (tmp_path / "coat.ply").exists()


def test_coat_template_not_connected_to_its_base(tmp_path, sphere):
    mesh = write_obj(tmp_path / "ball.obj", *sphere)
    tpl = write_obj(
        tmp_path / "split.obj",
        [[0, 0, 0], [1, 1, 0], [-1, 1, 0], [0, 3, 0], [1, 4, 0], [-1, 4, 0]],
        [[0, 1, 2], [3, 4, 5]],
    )
    assert_bad(
        *invoke(*coat_args(tmp_path, mesh, KEYS, "--template", tpl)),
        "split.obj",
        "3 of 6 template vertices are not connected",
    )


def test_coat_unsupported_output_format(tmp_path, sphere):
    mesh = write_obj(tmp_path / "ball.obj", *sphere)
    (tmp_path / "keys.yaml").write_text(KEYS)
    assert_bad(
        *invoke("coat", mesh, "--keys", tmp_path / "keys.yaml", "--out", tmp_path / "coat.xyz"),
        "unsupported coat format .xyz",
    )
    assert not list(tmp_path.glob("*coat*"))


# -- job files -------------------------------------------------------------------------------------
GOOD_JOB = f"""name: shot
frames: 1-3
output: out
body:
  mesh: {WING}
  animation: fold
coats:
  - name: contour
    template: builtin:contour
    roots: {{count: 40}}
    field: {{n2: 0.05}}
    keys:
      - vertex: 10
        curve:
          - {{frame: 1, direction: [0, 0, -1], length: 0.2}}
          - {{frame: 3, direction: [0.2, 0, -1], length: 0.2}}
render:
  width: 32
  height: 24
  spp: 1
  camera: {{origin: [1.5, 3, 2], target: [1.5, 0, -0.2]}}
"""

BAD_JOBS = {
    "malformed-yaml": (lambda j: j.replace("frames: 1-3", "frames: [1-3"), "bad YAML"),
    "wrong-type": (lambda j: j.replace("{n2: 0.05}", "{n2: fast}"), "job.yaml:11: coats[0].field.n2"),
    "missing-mesh": (lambda j: j.replace(str(WING), "/nowhere/wing.glb"), "file not found"),
    "frame-outside": (lambda j: j.replace("frames: 1-3", "frames: 40-60"), "outside the animation"),
    "no-such-animation": (lambda j: j.replace("animation: fold", "animation: flap"), "fold"),
    "not-gltf": (lambda j: j.replace(str(WING), str(SPOT)), "not glTF"),
    "gltf-without-animation": (lambda j: j.replace(str(WING), "static.glb"), "fold"),
    "key-out-of-range": (lambda j: j.replace("vertex: 10", "vertex: 100000"), "100000"),
    "keyframes-out-of-order": (
        lambda j: j.replace("frame: 3, direction", "frame: 0, direction"),
        "must strictly increase",
    ),
    "keyframes-duplicated": (
        lambda j: j.replace("frame: 3, direction", "frame: 1, direction"),
        "must strictly increase",
    ),
    "unknown-key": (lambda j: j.replace("roots:", "rots:"), "did you mean 'roots'"),
    "unknown-renderer": (lambda j: j.replace("width: 32", "renderer: blender\n  width: 32"), "blender"),
    "unknown-variant": (lambda j: j.replace("width: 32", "variant: metal_rgb\n  width: 32"), "metal_rgb"),
    "zero-resolution": (lambda j: j.replace("width: 32", "width: 0"), "render.width"),
    "no-samples": (lambda j: j.replace("spp: 1", "spp: 0"), "render.spp"),
    "zero-up": (lambda j: j.replace("target: [1.5, 0, -0.2]}", "target: [1.5, 0, -0.2], up: [0, 0, 0]}"), "up"),
    "camera-inside-body": (lambda j: j.replace("origin: [1.5, 3, 2]", "origin: [0.5, 0.03, -0.1]"), "inside the body"),
    "output-not-a-directory": (lambda j: j.replace("output: out", "output: afile/out"), "not a directory"),
}


@pytest.mark.parametrize("case", sorted(BAD_JOBS))
@pytest.mark.parametrize("command", ["validate", "run"])
def test_bad_job(tmp_path, case, command):
    mutate, needle = BAD_JOBS[case]
    (tmp_path / "afile").write_text("not a directory")
    trimesh.creation.icosphere().export(tmp_path / "static.glb")
    job = tmp_path / "job.yaml"
    job.write_text(mutate(GOOD_JOB))
    before = sorted(tmp_path.rglob("*"))
    assert_bad(*invoke(command, job), needle)
    assert sorted(tmp_path.rglob("*")) == before  # nothing written


def test_missing_sequence_frame_and_topology_mismatch(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=1)
    for f in (1, 2, 4):
        trimesh.Trimesh(m.vertices * (1 + 0.01 * f), m.faces, process=False).export(tmp_path / f"b_{f:02d}.ply")
    job = GOOD_JOB.replace(f"mesh: {WING}\n  animation: fold", "mesh: b_01.ply\n  sequence: b_{frame:02d}.ply")
    job = job.replace("frames: 1-3", "frames: 1-4").replace("frame: 3, direction", "frame: 4, direction")
    job = job.replace("origin: [1.5, 3, 2]", "origin: [0, 0, 5]").replace("target: [1.5, 0, -0.2]", "target: [0, 0, 0]")
    (tmp_path / "job.yaml").write_text(job)
    assert_bad(*invoke("run", tmp_path / "job.yaml"), "sequence frame 3", "missing")
    trimesh.Trimesh(m.vertices[:-1], m.faces[:-5], process=False).export(tmp_path / "b_03.ply")
    assert_bad(*invoke("run", tmp_path / "job.yaml"), "b_03.ply", "vertices")
    assert not (tmp_path / "out").exists()
    trimesh.Trimesh(m.vertices * 1.03, m.faces, process=False).export(tmp_path / "b_03.ply")
    code, out = invoke("validate", tmp_path / "job.yaml")
    assert code == 0, out


def test_missing_povray_is_a_clear_error(tmp_path, monkeypatch):
    job = tmp_path / "job.yaml"
    job.write_text(GOOD_JOB.replace("width: 32", "renderer: povray\n  width: 32"))
    monkeypatch.setenv("PATH", str(tmp_path))
    assert_bad(*invoke("run", job), "povray not found")
    assert not (tmp_path / "out").exists()


def test_bad_frames_option(tmp_path):
    job = tmp_path / "job.yaml"
    job.write_text(GOOD_JOB)
    assert_bad(*invoke("run", job, "--frames", "3-1"), "--frames", "end before start")


def test_every_command_has_help():
    for command in main.commands:
        code, out = invoke(command, "--help")
        assert code == 0 and "Usage:" in out and len(out.splitlines()) > 3, command


def test_set_overrides_job_values(tmp_path):
    job = tmp_path / "job.yaml"
    job.write_text(GOOD_JOB)
    code, out = invoke("info", job, "--set", "render.width=64", "--set", "coats.0.roots.count=20")
    assert code == 0, out
    assert "64x24" in out and "20 feathers" in out
    assert_bad(*invoke("validate", job, "--set", "render.spp=0"), "(--set render.spp)", "render.spp")
    assert_bad(*invoke("validate", job, "--set", "coats.3.field.n1=1"), "there is no coats.3")
    assert_bad(*invoke("validate", job, "--set", "render.spp"), "expected KEY=VALUE")


TINY = ["--set", "render.width=8", "--set", "render.height=6", "--set", "render.spp=1"]
TINY += ["--set", "coats.0.roots={count: 20}"]


def test_frame_computes_a_chunk_in_one_process_as_single_frames_would(tmp_path):
    """``farmcoat frame --frames RANGE`` (a farm task's chunk) writes and records every frame of the
    range, each the same bit for bit as its own ``--frame N`` run."""
    from farmcoat.rundir import RunDir

    job = ROOT / "jobs" / "scales.yaml"
    code, out = invoke("frame", job, "--frames", "1-3", "--out", tmp_path / "chunk", *TINY)
    assert code == 0, out
    assert [line.split(":")[0] for line in out.strip().splitlines()] == ["frame 1", "frame 2", "frame 3"]
    chunk = RunDir(tmp_path / "chunk")
    assert sorted(chunk.records()) == ["1", "2", "3"]
    code, out = invoke("frame", job, "--frame", "2", "--out", tmp_path / "one", *TINY)
    assert code == 0, out
    name = "scales.0002.exr"
    assert (tmp_path / "chunk" / "frames" / name).read_bytes() == (tmp_path / "one" / "frames" / name).read_bytes()


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--frame", "1", "--frames", "1-2"], "one of them"),
        ([], "--frame N or --frames RANGE"),
        (["--frames", "3-1"], "--frames"),
    ],
)
def test_frame_needs_one_frame_or_one_range(tmp_path, args, needle):
    code, out = invoke("frame", ROOT / "jobs" / "scales.yaml", *args, "--out", tmp_path, *TINY)
    assert_bad(code, out, needle)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["export", "jobs/demo.yaml", "--slurm", "--chunk", "0"], "error: export: Invalid value for '--chunk'"),
        (["frame"], "error: frame: Missing argument 'JOB_FILE'"),
        (["nosuch"], "error: No such command 'nosuch'"),
        (["cache", "prune", "--bogus"], "error: cache prune: No such option '--bogus'"),
    ],
)
def test_usage_errors_are_one_line(args, needle):
    """click's own usage errors (option types, missing arguments) come out as one line, exit 2."""
    code, out = invoke(*args)
    assert_bad(code, out, needle)
    assert "Usage:" not in out
