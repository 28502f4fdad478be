"""The example jobs in jobs/: each validates, describes itself, and grows sane coats at its first frame.

Nothing is rendered here (the renderers have their own tests); these are the checks `farmcoat
validate` and `farmcoat info` make, through the library, plus one frame's coats per job.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from farmcoat.job import load_job
from farmcoat.pipeline import Shot, describe, frame_coat

ROOT = Path(__file__).resolve().parents[1]
JOBS = sorted((ROOT / "jobs").glob("*.yaml"))
#: Scenes built here by a script that writes the committed mesh (or texture).
BUILT = [("porcupine", "porcupine.obj"), ("pinecone", "pinecone.obj"), ("spot", "spot_patches.png")]

_SHOTS: dict = {}


def shot_of(path: Path) -> Shot:
    """One Shot per job for the whole module (building one loads and checks the body)."""
    if path not in _SHOTS:
        _SHOTS[path] = Shot(load_job(path))
    return _SHOTS[path]


def test_the_examples_are_there():
    names = {p.stem for p in JOBS}
    assert {"demo", "wingfold", "elephant", "scales", "quills"} <= names


@pytest.mark.parametrize("path", JOBS, ids=lambda p: p.stem)
def test_example_validates_and_describes_its_coats(path):
    shot = shot_of(path)
    job = shot.job
    assert job.name == path.stem
    assert shot.frames == job.frame_list() and shot.frames
    text = describe(shot)
    for i, coat in enumerate(job.coats):
        count = len(shot.roots[i].select(shot.surface))
        assert f"coat {coat.name}: " in text
        assert f"{count} feathers" in text
        line = next(x for x in text.splitlines() if x.startswith(f"coat {coat.name}: "))
        assert f"deform {coat.deform}" in line and ("untangle" in line) == coat.untangle


@pytest.mark.parametrize("path", JOBS, ids=lambda p: p.stem)
def test_example_renders_at_preview_settings(path):
    # Each example must render in seconds: small images, few samples and frames.
    job = shot_of(path).job
    assert job.render is not None
    assert job.render.width <= 320 and job.render.height <= 240
    assert job.render.spp <= 16
    assert len(job.frame_list()) <= 6
    assert set(job.render.coat_materials) == {coat.name for coat in job.coats}
    assert job.output == ROOT / "out" / job.name


@pytest.mark.parametrize("path", JOBS, ids=lambda p: p.stem)
def test_example_first_frame_grows_sane_coats(path):
    shot = shot_of(path)
    frame = shot.frames[0]
    coats = frame_coat(shot, frame)
    assert np.isfinite(coats.vertices).all()
    for i, grown in enumerate(coats.grown):
        name = grown.spec.name
        expected = len(shot.coat_roots(i))  # the placement, less what a levels coat's max_stem leaves out
        assert expected == len(shot.roots[i].select(shot.surface)) or shot.job.coats[i].max_stem is not None
        assert coats.counts[name] == {"generated": expected, "placed": expected}, name
        # A sane count: at least a few dozen feathers, at most one per vertex of the body.
        assert 30 <= expected <= len(shot.surface.vertices), name
        feathers = grown.feathers
        assert feathers.shape == (expected, len(shot.templates[i].vertices), 3), name
        assert np.isfinite(feathers).all(), name
        # FIELD.md's bound (or a levels plan's): every feather lies within s * radius of its root
        # vertex, so none has flown off the body.
        roots = grown.surface.vertices[grown.roots]
        plan = shot.plan(i)
        if plan is None:
            reach = grown.scales[grown.roots] * float(grown.spec.scale) * shot.templates[i].radius
        else:
            reach = plan.radii(grown.surface.vertices, grown.roots)
        distance = np.linalg.norm(feathers - roots[:, None, :], axis=2).max(axis=1)
        assert (distance <= reach * (1 + 1e-9)).all(), name
        # Coats that should lie along the body do: the mean direction from the root into the
        # feather leaves the tangent plane by less than 40 degrees for most feathers (the
        # porcupine's quills stand up, n1 = 4, and flight feathers leave the wing's edge along
        # its normal, so they are left out).
        if shot.job.coats[i].template in ("builtin:contour", "builtin:clump", "builtin:scale"):
            assert np.median(_lift_degrees(grown)) < 40, name
        mesh = grown.coat()
        assert np.isfinite(mesh.vertices).all() and len(mesh.faces) == expected * len(shot.templates[i].faces)


def _lift_degrees(grown) -> np.ndarray:
    """Per feather, the angle (degrees) between its root's tangent plane and the direction from the
    root to the feather's centroid."""
    roots = grown.surface.vertices[grown.roots]
    towards = grown.feathers.mean(axis=1) - roots
    towards /= np.linalg.norm(towards, axis=1, keepdims=True)
    up = np.einsum("ij,ij->i", towards, grown.surface.normals[grown.roots])
    return np.degrees(np.arcsin(np.clip(up, -1, 1)))


#: A rebuilt OBJ's vertices may differ from the committed ones by this much times the mesh's bounding
#: diagonal, or by one unit of write_obj's last printed digit (1e-5) where that is more: the same
#: script rounds its last bits differently on another CPU (numpy's and libm's exp, log and sin, BLAS
#: products), which moves a coordinate's printed fifth decimal, or the sign of a coordinate printed
#: 0.00000 (rebuilt here, 44 of porcupine.obj's 2562 vertex lines differ from the committed ones,
#: each only in a zero's sign). A real change moves vertices by far more: porcupine's relaxation one
#: step shorter moves every vertex by more than 1e-6 of the diagonal, the median one by 1.3e-4.
OBJ_TOLERANCE = 1e-6
OBJ_STEP = 1e-5
#: A rebuilt PNG may differ from the committed one in the texels whose value rounds at a half (the
#: patches' soft edges), by one level: at most this share of the texels differ, and at most
#: PNG_OFF_BY_MORE by more than one level (a texel on a triangle's edge that another rounding covers
#: from the neighbouring triangle). The PNG's bytes are not compared: another zlib or Pillow
#: compresses the same pixels into other bytes.
PNG_CHANGED = 0.01
PNG_OFF_BY_MORE = 0.0005


def _obj(path: Path) -> tuple[np.ndarray, list[str]]:
    """An OBJ file's vertices (N,3) and its other lines (comments, faces), as text."""
    vertices, other = [], []
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            vertices.append([float(x) for x in line.split()[1:]])
        else:
            other.append(line)
    return np.array(vertices, dtype=np.float64).reshape(-1, 3), other


def assert_same_mesh(built: Path, committed: Path) -> None:
    """``built`` has ``committed``'s lines but its vertices (the same topology, comment and vertex
    count) and vertices within :data:`OBJ_TOLERANCE` of its bounding diagonal (or :data:`OBJ_STEP`)."""
    (v, other), (v0, other0) = _obj(built), _obj(committed)
    assert other == other0, f"{built}: faces or comments differ from {committed}"
    assert v.shape == v0.shape, f"{built}: {len(v)} vertices, {committed} has {len(v0)}"
    diagonal = float(np.linalg.norm(v0.max(axis=0) - v0.min(axis=0)))
    off = np.abs(v - v0).max(axis=1)
    limit = max(OBJ_TOLERANCE * diagonal, OBJ_STEP)
    assert off.max() <= limit, (
        f"{built}: vertex {int(off.argmax())} is {off.max():.3g} off {committed}'s (limit {limit:.3g}, "
        f"{OBJ_TOLERANCE:g} of the diagonal {diagonal:.4g}); {(off > limit).sum()} vertices over"
    )


def assert_same_image(built: Path, committed: Path) -> None:
    """``built`` decodes to ``committed``'s size and mode, with pixels within :data:`PNG_CHANGED`
    and :data:`PNG_OFF_BY_MORE`."""
    from PIL import Image

    with Image.open(built) as a, Image.open(committed) as b:
        assert (a.size, a.mode) == (b.size, b.mode), f"{built}: {a.size} {a.mode}, {committed}: {b.size} {b.mode}"
        off = np.abs(np.asarray(a, dtype=np.int16) - np.asarray(b, dtype=np.int16)).reshape(a.size[1], a.size[0], -1)
    off = off.max(axis=2)
    changed, more = (off > 0).mean(), (off > 1).mean()
    assert changed <= PNG_CHANGED and more <= PNG_OFF_BY_MORE, (
        f"{built}: {changed:.3%} of the pixels differ from {committed}'s (limit {PNG_CHANGED:.2%}), "
        f"{more:.3%} by more than 1 level (limit {PNG_OFF_BY_MORE:.2%}); largest {off.max()}"
    )


def assert_same_build(built: Path, committed: Path) -> None:
    """A build script's output matches the committed file numerically (meshes, images)."""
    (assert_same_image if committed.suffix == ".png" else assert_same_mesh)(built, committed)


@pytest.mark.parametrize("scene, mesh", BUILT, ids=[b[0] for b in BUILT])
def test_scene_script_builds_the_committed_mesh(tmp_path, scene, mesh):
    out = tmp_path / mesh
    subprocess.run(
        [sys.executable, str(ROOT / "scenes" / scene / "build.py"), "--out", str(out)],
        check=True,
        capture_output=True,
        cwd=ROOT,
        timeout=120,
    )
    assert_same_build(out, ROOT / "scenes" / scene / mesh)


def _write_obj_lines(path: Path, vertices: np.ndarray, other: list[str]) -> Path:
    """An OBJ of ``other``'s first (comment) line, ``vertices`` and the rest of ``other`` (faces)."""
    lines = other[:1] + [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in vertices] + other[1:]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_rebuilt_mesh_off_by_a_real_change_fails(tmp_path):
    committed = ROOT / "scenes" / "porcupine" / "porcupine.obj"
    v, other = _obj(committed)
    diagonal = np.linalg.norm(v.max(axis=0) - v.min(axis=0))
    # Rounding noise passes: every coordinate one printed unit off, or every zero's sign flipped.
    for name, noise in {"step": v + OBJ_STEP, "zeros": np.where(v == 0, -v, v)}.items():
        assert_same_build(_write_obj_lines(tmp_path / f"{name}.obj", noise, other), committed)
    moved = v.copy()
    moved[100, 1] += 1e-4 * diagonal  # one vertex, a ten-thousandth of the diagonal
    faces = other.copy()
    faces[5] = " ".join(faces[5].split()[:1] + faces[5].split()[1:][::-1])  # one triangle turned over
    for name, (vertices, lines) in {"moved": (moved, other), "turned": (v, faces)}.items():
        with pytest.raises(AssertionError):
            assert_same_build(_write_obj_lines(tmp_path / f"{name}.obj", vertices, lines), committed)
    with pytest.raises(AssertionError, match="vertices"):
        assert_same_build(_write_obj_lines(tmp_path / "fewer.obj", v[:-1], other), committed)


def test_a_rebuilt_image_off_by_a_real_change_fails(tmp_path):
    from PIL import Image

    committed = ROOT / "scenes" / "spot" / "spot_patches.png"
    pixels = np.asarray(Image.open(committed), dtype=np.int16)

    def saved(name: str, image: np.ndarray) -> Path:
        Image.fromarray(np.clip(image, 0, 255).astype(np.uint8), "RGB").save(tmp_path / name)
        return tmp_path / name

    # Rounding noise passes: the same pixels compressed otherwise, a texel in 200 one level off.
    noise = pixels.copy()
    noise.reshape(-1, 3)[::200] += 1
    assert_same_build(saved("noise.png", noise), committed)
    white = pixels + (pixels.sum(axis=2, keepdims=True) > 600)  # the white one level lighter
    patch = pixels.copy()
    patch[100:116, 200:216] = 255 - patch[100:116, 200:216]  # a blot of 16 x 16 texels (0.1%)
    for name, image in {"white.png": white, "patch.png": patch, "size.png": pixels[:-1]}.items():
        with pytest.raises(AssertionError):
            assert_same_build(saved(name, image), committed)
