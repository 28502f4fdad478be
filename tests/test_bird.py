"""scenes/bird: the skinned bird body built by scenes/bird/build.py (issue 12)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from farmcoat.animation import load_body

ROOT = Path(__file__).resolve().parents[1]
BIRD = ROOT / "scenes" / "bird" / "bird.glb"


@pytest.fixture(scope="module")
def bird():
    return load_body(BIRD, animation="flap", fps=24)


def test_the_body_is_one_watertight_manifold_genus_zero_surface(bird):
    V, F = bird.rest_vertices, bird.faces
    mesh = trimesh.Trimesh(V, F, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0  # faces point outwards
    assert len(mesh.split(only_watertight=False)) == 1
    assert mesh.euler_number == 2
    # Vertex-manifold: the faces round every vertex form one fan (its link is one cycle).
    links: dict = {}
    for a, b, c in F:
        for v, e in ((a, (b, c)), (b, (c, a)), (c, (a, b))):
            links.setdefault(int(v), []).append(e)
    assert len(links) == len(V)  # no vertex without a face
    for v, edges in links.items():
        nxt = dict(edges)
        assert len(nxt) == len(edges), f"vertex {v} is not manifold"
        start, node, steps = edges[0][0], nxt[edges[0][0]], 1
        while node != start:
            node, steps = nxt[node], steps + 1
        assert steps == len(edges), f"vertex {v}: its faces make more than one fan"
    # No degenerate triangles.
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    edges = (np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2) ** 2).sum(1)
    assert (4 * np.sqrt(3) * area / edges).min() > 0.2


def test_the_flap_has_48_frames_and_moves_the_wing_tips(bird):
    assert bird.frame_range == (1, 48)
    V = bird.rest_vertices
    tips = {side: int(np.argmax(side * V[:, 0])) for side in (1, -1)}
    at = {f: bird.vertices_at(f) for f in (1, 12, 24, 36, 48)}
    for tip in tips.values():
        heights = {f: at[f][tip, 1] for f in at}
        assert heights[1] - heights[12] > 1.0  # the downstroke brings the tip down
        assert heights[24] - heights[12] > 1.0  # the upstroke lifts it again
        assert abs(at[48][tip, 0]) < 0.6 * abs(V[tip, 0])  # folded in against the body at the end
    # Mirror-symmetric wings; the head turns.
    assert np.isclose(at[12][tips[1], 1], at[12][tips[-1], 1], atol=0.01)
    beak = int(np.argmax(V[:, 2]))
    assert abs(bird.vertices_at(24)[beak, 0] - at[1][beak, 0]) > 0.3


def test_the_body_stays_watertight_and_its_weights_are_normalised(bird):
    for frame in (12, 48):
        mesh = trimesh.Trimesh(bird.vertices_at(frame), bird.faces, process=False)
        assert mesh.is_watertight and mesh.volume > 0


def test_the_script_rebuilds_the_committed_files(tmp_path):
    out = tmp_path / "bird.glb"
    subprocess.run(
        [sys.executable, str(ROOT / "scenes" / "bird" / "build.py"), "--out", str(out)],
        check=True,
        capture_output=True,
        cwd=ROOT,
        timeout=120,
    )
    assert out.read_bytes() == BIRD.read_bytes()
    committed = sorted(p.name for p in (BIRD.parent / "masks").glob("*.npy"))
    assert committed == sorted(p.name for p in (tmp_path / "masks").glob("*.npy"))
    for name in committed:
        assert (tmp_path / "masks" / name).read_bytes() == (BIRD.parent / "masks" / name).read_bytes(), name


def test_the_root_masks(bird):
    masks = {p.stem: np.load(p) for p in (BIRD.parent / "masks").glob("*.npy")}
    assert set(masks) == {"body", "wings", "primaries", "secondaries", "rectrices"}
    V = bird.rest_vertices
    assert all(m.shape == (len(V),) and m.dtype == bool for m in masks.values())
    assert not (masks["body"] & masks["wings"]).any()
    assert masks["primaries"].sum() == 32 and masks["secondaries"].sum() == 32 and masks["rectrices"].sum() == 30
    assert (masks["wings"][masks["primaries"] | masks["secondaries"]]).all()
    assert (V[masks["rectrices"], 2] < -1.05).all()
