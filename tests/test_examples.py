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
    assert out.read_bytes() == (ROOT / "scenes" / scene / mesh).read_bytes()
