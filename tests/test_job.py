import os
import pickle
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.job import Track, job_hash, load_job, read_mask, value_at

DATA = Path(__file__).parent / "data"
EXAMPLE = (DATA / "job.yaml").read_text()


@pytest.fixture
def shot(tmp_path):
    """A copy of the example job in its own directory, with its mesh beside it."""
    d = tmp_path / "shot"
    d.mkdir()
    shutil.copy(DATA / "octahedron.obj", d)
    (d / "job.yaml").write_text(EXAMPLE)
    return d


def edit(shot, old, new):
    assert old in EXAMPLE, old
    text = EXAMPLE.replace(old, new, 1)
    (shot / "job.yaml").write_text(text)
    return shot / "job.yaml", text


def line_of(text, snippet):
    return text[: text.index(snippet)].count("\n") + 1


def failure(path) -> str:
    with pytest.raises(FarmcoatError) as info:
        load_job(path)
    message = str(info.value)
    assert "\n" not in message
    return message


# -- a valid job -----------------------------------------------------------------------------------


def test_example_loads_with_absolute_paths(shot):
    job = load_job(shot / "job.yaml")
    assert job.name == "tiny"
    assert job.frame_list() == [1, 4, 7, 10, 12]
    assert job.path == shot / "job.yaml"
    assert job.output == shot.parent / "out" / "tiny"
    assert job.body.mesh == shot / "octahedron.obj" and job.body.mesh.is_absolute()
    assert job.coats[0].template == "builtin:contour"
    assert job.coats[1].template == shot / "octahedron.obj"
    assert job.source_text == EXAMPLE


def test_defaults(shot):
    job = load_job(shot / "job.yaml")
    down = job.coats[1]
    assert (down.orientation, down.deform, job.coats[0].orientation, job.coats[0].deform) == (
        "diffusion",
        "rigid",
        "heat",
        "field",
    )
    assert down.field.at(5) == {
        "n1": 0.5,
        "n2": 2.0,
        "k1": 8.0,
        "k2": 8.0,
        "b": 0.01,
        "neighbours": 10,
        "cutoff": "hard",
    }
    assert down.keys[0].space == "surface" and down.keys[0].interpolation == "smooth"
    assert job.render.variant == "auto" and job.render.half is True and job.render.png is False
    assert (job.check.warn, job.check.fail, job.check.hardfail, job.check.failpercent) == (0.01, 0.03, 0.5, 1.0)


def test_relative_paths_are_relative_to_the_job_file_not_the_cwd(shot, tmp_path, monkeypatch):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    job = load_job(os.path.relpath(shot / "job.yaml"))
    assert job.body.mesh == shot / "octahedron.obj"


def test_roots_forms(shot):
    job = load_job(shot / "job.yaml")
    assert job.coats[0].roots.mode == "every" and job.coats[0].roots.every == 2
    assert job.coats[1].roots.mode == "all"
    assert job.coats[1].roots.region.near == (0.0, 1.0, 0.0) and job.coats[1].roots.region.radius == 1.5
    for text, mode in (
        ("roots: all", "all"),
        ("roots: {count: 5}", "count"),
        ("roots: {spacing: 0.1}", "spacing"),
        ("roots: {indices: [0, 2]}", "indices"),
    ):
        path, _ = edit(shot, "roots: {every: 2}", text)
        assert load_job(path).coats[0].roots.mode == mode


def test_mask_file_is_resolved_and_read(shot):
    np.save(shot / "mask.npy", np.array([1, 0, 1, 0, 0, 1]))
    (shot / "mask.txt").write_text("1 0 1\n0 0 1\n")
    for name in ("mask.npy", "mask.txt"):
        path, _ = edit(shot, "roots: {every: 2}", f"roots: {{mask_file: {name}}}")
        job = load_job(path)
        assert job.coats[0].roots.mask_file == shot / name
        mask = read_mask(job.coats[0].roots.mask_file, 6)
        assert mask.tolist() == [True, False, True, False, False, True]


def test_bad_mask_contents(shot):
    (shot / "mask.txt").write_text("1 0 2 0 0 1\n")
    with pytest.raises(FarmcoatError, match="^here: the mask must hold only 0 and 1$"):
        read_mask(shot / "mask.txt", 6, where="here")
    with pytest.raises(FarmcoatError, match="^here: the mask has 6 values but the mesh has 7 vertices$"):
        read_mask(shot / "mask.txt", 7, where="here")


def test_keyframed_values(shot):
    job = load_job(shot / "job.yaml")
    coat = job.coats[0]
    assert coat.scale_at(6.5) == pytest.approx(1.5)  # list form: linear from 1 at frame 1 to 2 at 12
    assert coat.scale_at(-5) == 1.0 and coat.scale_at(99) == 2.0
    assert coat.field.at(6.5)["n2"] == pytest.approx(0.75)  # smooth: half-way at the middle
    assert coat.field.at(3.75)["n2"] == pytest.approx(1.0 - 0.5 * (3 * 0.25**2 - 2 * 0.25**3))
    assert isinstance(coat.field.n2, Track) and coat.field.n2.interpolation == "smooth"
    cam = job.render.camera.at(6.5)
    np.testing.assert_allclose(cam["origin"], [2.5, 0, 2.5])
    np.testing.assert_allclose(cam["target"], [0, 0, 0])
    assert cam["fov"] == 35.0
    np.testing.assert_allclose(value_at(coat.scale, [1, 12]), [1.0, 2.0])
    np.testing.assert_allclose(value_at(job.render.camera.target, [1, 2]), np.zeros((2, 3)))
    assert value_at(0.25, 7) == 0.25


def test_where_names_file_line_and_field(shot):
    job = load_job(shot / "job.yaml")
    line = line_of(EXAMPLE, "near: [0, 0.9")
    assert job.where("coats", 0, "keys", 1, "near") == f"{shot / 'job.yaml'}:{line}: coats[0].keys[1].near"
    err = job.error("vertex 99 is out of range", "coats", 1, "keys", 0, "vertex")
    line = line_of(EXAMPLE, "vertex: 4")
    assert str(err) == f"{shot / 'job.yaml'}:{line}: coats[1].keys[0].vertex: vertex 99 is out of range"


def test_key_curves(shot):
    job = load_job(shot / "job.yaml")
    first, second = job.key_curves(0)
    assert first.vertex == 0 and first.near is None and first.interpolation == "smooth"
    np.testing.assert_array_equal(first.frames, [1, 12])
    np.testing.assert_array_equal(first.directions, [[0, 1, 0], [0, 0, 1]])
    np.testing.assert_array_equal(first.lengths, [0.12, 0.06])
    assert second.vertex is None and second.space == "world"
    np.testing.assert_array_equal(second.near, [0, 0.9, 0.1])
    assert second.label == f"{shot / 'job.yaml'}:{line_of(EXAMPLE, '- near:')}: coats[0].keys[1]"


def test_a_single_frame_number(shot):
    path, _ = edit(shot, "frames: 1-10x3,12", "frames: 7")
    assert load_job(path).frame_list() == [7]


def test_sequence_pattern(shot):
    (shot / "frames").mkdir()
    for f in (1, 4, 7):
        shutil.copy(shot / "octahedron.obj", shot / "frames" / f"body_{f:04d}.obj")
    path, _ = edit(shot, "mesh: octahedron.obj", "mesh: octahedron.obj\n  sequence: frames/body_{frame:04d}.obj")
    job = load_job(path)
    assert str(job.body.sequence) == str(shot / "frames" / "body_{frame:04d}.obj")
    assert shot / "frames" / "body_0004.obj" in job.input_files()


# -- the job hash ----------------------------------------------------------------------------------


def test_hash_is_stable_across_processes(shot):
    here = job_hash(load_job(shot / "job.yaml"))
    code = "import sys; from farmcoat.job import job_hash, load_job; print(job_hash(load_job(sys.argv[1])))"
    there = subprocess.run(
        [sys.executable, "-c", code, str(shot / "job.yaml")], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert re.fullmatch(r"[0-9a-f]{64}", here) and here == there


def test_hash_survives_pickling_and_moving_the_shot(shot, tmp_path):
    job = load_job(shot / "job.yaml")
    again = pickle.loads(pickle.dumps(job))
    assert job_hash(again) == job_hash(job) and again.where("name") == job.where("name")
    moved = tmp_path / "deeper" / "shot"
    shutil.copytree(shot, moved)
    (tmp_path / "deeper" / "out").mkdir()
    assert job_hash(load_job(moved / "job.yaml")) == job_hash(job)


def test_hash_changes_with_a_value_or_a_file(shot):
    base = job_hash(load_job(shot / "job.yaml"))
    path, _ = edit(shot, "b: 0.01, neighbours: 4", "b: 0.02, neighbours: 4")
    assert job_hash(load_job(path)) != base
    (shot / "job.yaml").write_text(EXAMPLE)
    assert job_hash(load_job(shot / "job.yaml")) == base
    with open(shot / "octahedron.obj", "a") as fh:
        fh.write("# touched\n")
    assert job_hash(load_job(shot / "job.yaml")) != base


def test_comments_do_not_change_the_hash_but_do_change_the_source_hash(shot):
    job = load_job(shot / "job.yaml")
    path, _ = edit(shot, "seed: 3", "seed: 3   # same seed")
    other = load_job(path)
    assert job_hash(other) == job_hash(job)
    assert other.source_hash != job.source_hash


# -- bad input: one line naming the file, the line and the field ------------------------------------

BAD = {
    "keyframes out of order": (
        "- {frame: 12, direction: [0, 0, 1], length: 0.06}",
        "- {frame: 0, direction: [0, 0, 1], length: 0.06}",
        "coats[0].keys[0].curve[1].frame",
        "frame 0 comes after frame 1",
    ),
    "duplicate keyframe frames": (
        "- {frame: 12, direction: [0, 0, 1], length: 0.06}",
        "- {frame: 1, direction: [0, 0, 1], length: 0.06}",
        "coats[0].keys[0].curve[1].frame",
        r"frame 1 is given twice \(curve\[0\] and curve\[1\]\)",
    ),
    "zero direction": (
        "direction: [0, 0, 1], length: 0.06",
        "direction: [0, 0, 0], length: 0.06",
        "coats[0].keys[0].curve[1].direction",
        "must not be the zero vector",
    ),
    "two-number direction": (
        "direction: [0, 0, 1], length: 0.06",
        "direction: [0, 1], length: 0.06",
        "coats[0].keys[0].curve[1].direction",
        r"must be a list of 3 numbers \(got \[0, 1\]\)",
    ),
    "negative length": (
        "length: 0.06",
        "length: -0.06",
        "coats[0].keys[0].curve[1].length",
        r"must be > 0 \(got -0.06\)",
    ),
    "unknown key with a suggestion": (
        "interpolation: linear",
        "interpolaton: linear",
        "coats[0].keys[1].interpolaton",
        r"unknown key 'interpolaton' \(did you mean 'interpolation'\?\)",
    ),
    "unknown roots key with a suggestion": (
        "roots: {every: 2}",
        "roots: {evry: 2}",
        "coats[0].roots.evry",
        r"did you mean 'every'\?",
    ),
    "unknown key without a close match": (
        "seed: 3",
        "seed: 3\nflavour: mint",
        "flavour",
        r"unknown key 'flavour' \(known keys: name, frames, fps",
    ),
    "missing mesh file": ("mesh: octahedron.obj", "mesh: nowhere.obj", "body.mesh", "file not found: .*nowhere.obj"),
    "missing template file": (
        "template: octahedron.obj",
        "template: feathers/quill.obj",
        "coats[1].template",
        "file not found: .*feathers/quill.obj",
    ),
    "missing mask file": (
        "roots: {every: 2}",
        "roots: {mask_file: mask.npy}",
        "coats[0].roots.mask_file",
        "file not found: .*mask.npy",
    ),
    "missing envmap": (
        "- {type: constant, radiance: [0.2, 0.2, 0.2]}",
        "- {type: envmap, filename: sky.exr}",
        "render.lights[0].filename",
        "file not found: .*sky.exr",
    ),
    "n2 not positive": ("field: {n2: 2}", "field: {n2: 0}", "coats[1].field.n2", r"must be > 0 \(got 0\)"),
    "keyframed n2 not positive": (
        "{frame: 12, value: 0.5}]}",
        "{frame: 12, value: -0.5}]}",
        "coats[0].field.n2.curve[1].value",
        r"must be > 0 \(got -0.5\)",
    ),
    "negative k1": ("k1: 8, k2: 8, b: 0.01", "k1: -1, k2: 8, b: 0.01", "coats[0].field.k1", r"must be >= 0"),
    "zero neighbours": ("neighbours: 4", "neighbours: 0", "coats[0].field.neighbours", r"must be >= 1"),
    "fractional neighbours": (
        "neighbours: 4",
        "neighbours: 2.5",
        "coats[0].field.neighbours",
        "must be a whole number",
    ),
    "missing n2": ("field: {n2: 2}", "field: {n1: 2}", "coats[1].field.n2", "required, but missing"),
    "vertex and near": (
        "      - near: [0, 0.9, 0.1]",
        "      - near: [0, 0.9, 0.1]\n        vertex: 3",
        "coats[0].keys[1]",
        "give exactly one of vertex or near",
    ),
    "neither vertex nor near": (
        "      - vertex: 4\n",
        "      - space: surface\n",
        "coats[1].keys[0]",
        "give exactly one of vertex or near",
    ),
    "negative vertex": ("- vertex: 4", "- vertex: -4", "coats[1].keys[0].vertex", r"must be >= 0 \(got -4\)"),
    "no keyframes": (
        "curve: [{frame: 1, direction: [1, 0, 0], length: 0.2}]",
        "curve: []",
        "coats[1].keys[0].curve",
        r"needs at least 1 item \(got 0\)",
    ),
    "no keys": (
        "    keys:\n      - vertex: 4\n        curve: [{frame: 1, direction: [1, 0, 0], length: 0.2}]\n",
        "    keys: []\n",
        "coats[1].keys",
        r"needs at least 1 item \(got 0\)",
    ),
    "bad frame range": ("frames: 1-10x3,12", "frames: 1-10x0", "frames", r"1-10x0: step must be >= 1"),
    "frame range backwards": ("frames: 1-10x3,12", "frames: 10-1", "frames", r"10-1: end before start"),
    "wrong choice with a suggestion": (
        "orientation: diffusion",
        "orientation: difusion",
        "coats[1].orientation",
        r"must be 'heat' or 'diffusion' \(got 'difusion'\) \(did you mean 'diffusion'\?\)",
    ),
    "unknown interpolation": (
        "interpolation: linear",
        "interpolation: cubic",
        "coats[0].keys[1].interpolation",
        r"must be 'step', 'linear' or 'smooth' \(got 'cubic'\)",
    ),
    "unknown renderer": ("renderer: mitsuba", "renderer: blender", "render.renderer", r"'mitsuba' or 'povray'"),
    "unknown variant": ("spp: 4", "spp: 4\n  variant: cuda_rgb", "render.variant", r"did you mean 'cuda_ad_rgb'\?"),
    "unknown light type": (
        "{type: area, position: [0, 4, 0], size: 2}",
        "{type: spot, position: [0, 4, 0], size: 2}",
        "render.lights[2]",
        r"unknown type 'spot': must be 'constant', 'directional', 'envmap', 'area'",
    ),
    "light without a type": (
        "{type: area, position: [0, 4, 0], size: 2}",
        "{position: [0, 4, 0], size: 2}",
        "render.lights[2]",
        "needs a 'type' key",
    ),
    "material for an unknown coat": (
        "    contour: {type: principled",
        "    contuor: {type: principled",
        "render.coat_materials.contuor",
        r"no coat is named 'contuor' \(did you mean 'contour'\?\)",
    ),
    "duplicate coat name": (
        "  - name: down",
        "  - name: contour",
        "coats[1].name",
        "coat name 'contour' is used twice",
    ),
    "camera reaches its target": (
        "target: [0, 0, 0]",
        "target: [5, 0, 0]",
        "render.camera",
        "origin and target are the same point at frame 12",
        "camera:",
    ),
    "zero up vector": ("fov: 35", "fov: 35\n    up: [0, 0, 0]", "render.camera.up", "must not be the zero vector"),
    "up along the view": (
        "fov: 35",
        "fov: 35\n    up: [0, 0, -1]",
        "render.camera",
        "up is parallel to the view direction at frame 1",
        "camera:",
    ),
    "fov too wide": ("fov: 35", "fov: 180", "render.camera.fov", r"must be < 180 \(got 180\)"),
    "zero width": ("width: 64", "width: 0", "render.width", r"must be >= 1 \(got 0\)"),
    "zero spp": ("spp: 4", "spp: 0", "render.spp", r"must be >= 1 \(got 0\)"),
    "boolean for a number": ("spp: 4", "spp: true", "render.spp", r"must be a number \(got true\)"),
    "text for a number": ("fps: 24", "fps: fast", "fps", r"must be a number \(got 'fast'\)"),
    "infinite number": ("fps: 24", "fps: .inf", "fps", "must be a finite number"),
    "colour out of range": (
        "colour: [0.7, 0.6, 0.5]",
        "colour: [1.7, 0.6, 0.5]",
        "render.body_material.colour",
        r"in \[0, 1\]",
    ),
    "duplicate AOV": ("aovs: [depth, feather_id]", "aovs: [depth, depth]", "render.aovs[1]", "'depth' is listed twice"),
    "bad job name": ("name: tiny", "name: tiny shot", "name", "must use only letters, digits"),
    "sequence without a frame field": (
        "mesh: octahedron.obj",
        "mesh: octahedron.obj\n  sequence: frames/body.ply",
        "body.sequence",
        r"must contain \{frame\}",
    ),
    "animation and sequence": (
        "mesh: octahedron.obj",
        "mesh: octahedron.obj\n  animation: fold\n  sequence: f_{frame}.ply",
        "body.sequence",
        "give animation or sequence, not both",
    ),
    "roots given two ways": (
        "roots: {every: 2}",
        "roots: {every: 2, count: 5}",
        "coats[0].roots.count",
        r"give one of every, indices, mask_file, spacing, count \(got every and count\)",
    ),
    "roots as unknown text": ("roots: {every: 2}", "roots: most", "coats[0].roots", "must be 'all' or a mapping"),
    "bad builtin template name": (
        "template: builtin:contour",
        "template: builtin:Big Feather",
        "coats[0].template",
        "builtin:NAME",
    ),
    "thresholds out of order": (
        "check: {warn: 0.01, fail: 0.03}",
        "check: {warn: 0.1, fail: 0.03}",
        "check",
        r"need warn <= fail <= hardfail \(got 0.1, 0.03, 0.5\)",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input(shot, case):
    old, new, field, problem, *where = BAD[case]
    path, text = edit(shot, old, new)
    message = failure(path)
    match = re.fullmatch(rf"{re.escape(str(path))}:(\d+): {re.escape(field)}: (.*)", message)
    assert match, message
    assert re.search(problem, match.group(2)), message
    # The line reported is that of the deepest part of the field path written in the file: one of the
    # lines just written, or the given one.
    line = text.splitlines()[int(match.group(1)) - 1]
    if where:
        assert where[0] in line, (line, message)
    else:
        assert any(x.strip() in line for x in new.splitlines() if x.strip()), (line, message)


def test_line_numbers_are_exact(shot):
    path, text = edit(shot, "length: 0.06", "length: -0.06")
    assert failure(path).startswith(f"{path}:{line_of(text, 'length: -0.06')}: ")
    path, text = edit(shot, "field: {n2: 2}", "field: {n2: -2}")
    assert failure(path).startswith(f"{path}:{line_of(text, 'n2: -2')}: coats[1].field.n2")
    path, text = edit(shot, "spp: 4", "spp: 0")
    assert failure(path).startswith(f"{path}:{line_of(text, 'spp: 0')}: render.spp")


def test_malformed_yaml_gives_line_and_column(shot):
    path, text = edit(shot, "fps: 24", "fps: [24")
    assert re.fullmatch(rf"{re.escape(str(path))}:\d+:\d+: bad YAML: expected ',' or '\]'.*", failure(path))
    path, text = edit(shot, "seed: 3", "seed: 3\n  x: : y")
    assert failure(path).startswith(f"{path}:{line_of(text, '  x: : y')}:")


def test_duplicate_yaml_key(shot):
    path, text = edit(shot, "seed: 3", "seed: 3\nseed: 4")
    first, second = line_of(text, "seed: 3"), line_of(text, "seed: 4")
    assert failure(path) == f"{path}:{second}:1: bad YAML: duplicate key 'seed' (first given on line {first})"


def test_missing_job_file(tmp_path):
    assert re.fullmatch(
        r".*nothing\.yaml: cannot read the job file: No such file or directory", failure(tmp_path / "nothing.yaml")
    )


def test_empty_job_file(shot):
    (shot / "job.yaml").write_text("# nothing yet\n")
    assert failure(shot / "job.yaml").endswith("job.yaml:1: the job file is empty (expected name:, body:, coats:, ...)")


def test_job_file_that_is_not_a_mapping(shot):
    (shot / "job.yaml").write_text("- name: tiny\n")
    assert "the job file is a list, not a mapping" in failure(shot / "job.yaml")


def test_output_that_is_a_file(shot):
    (shot.parent / "out").write_text("not a directory")
    line = line_of(EXAMPLE, "output:")
    assert failure(shot / "job.yaml") == (
        f"{shot / 'job.yaml'}:{line}: output: exists and is not a directory: {shot.parent / 'out'}"
    )


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_output(shot):
    (shot.parent / "out").mkdir(mode=0o500)
    assert re.search(r"output: cannot write under .*/out$", failure(shot / "job.yaml"))


def test_several_problems_are_counted(shot):
    path, _ = edit(shot, "fps: 24", "fps: -1")
    path.write_text(path.read_text().replace("seed: 3", "seed: -3"))
    assert re.search(r"fps: must be > 0 \(got -1\) \(and 1 more problem\)$", failure(path))
