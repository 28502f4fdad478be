"""The smooth cut-off mode of the field (``cutoff="smooth"``) beside FIELD.md's exact sums.

Smooth: the K+1 nearest are found, R is the (K+1)-th distance and each of the K nearest terms is
weighted by (1 - (d_i / R)^2)^2, so F and G are continuous where the K nearest set changes.
"""

import shutil
from pathlib import Path

import numpy as np
import pytest

import farmcoat as fc
from farmcoat.errors import FarmcoatError
from farmcoat.job import load_job
from farmcoat.pipeline import frame_coat
from farmcoat.threads import ENV

from .test_field_fast import dense_sphere, grid_body, layer_by_layer, near_points

DATA = Path(__file__).parent / "data"


def smooth_oracle(field, P):
    """F and G of the smooth mode, brute force in numpy: every distance, a stable sort (ties by the
    lower index), the weights in the log domain (so nothing overflows) times the cut-off."""
    diff = P[:, None, :] - field.V[None, :, :]
    dist = np.sqrt((diff * diff).sum(axis=-1))
    order = np.argsort(dist, axis=1, kind="stable")
    K = field.K
    idx, d = order[:, :K], np.take_along_axis(dist, order[:, :K], axis=1)
    R = np.take_along_axis(dist, order[:, K : K + 1], axis=1)
    taper = np.where(d < R, (1 - (d / R) ** 2) ** 2, 0.0)
    d = np.maximum(d, field.eps)
    Ni = field.N[idx]
    a = field.n1 * (1.0 - ((P[:, None, :] - field.V[idx]) * Ni).sum(axis=-1) / field.n2)
    lw1, lw2 = -field.k1 * np.log(d), -field.k2 * np.log(d)
    top = np.maximum(lw1.max(axis=1), lw2.max(axis=1))[:, None]
    w1, w2 = np.exp(lw1 - top) * taper, np.exp(lw2 - top) * taper
    aw = ((a * w1)[..., None] * Ni).sum(axis=1)
    F = aw + (w2[..., None] * field.T[idx]).sum(axis=1)
    G = field.b * aw + (w2[..., None] * field.U[idx]).sum(axis=1)
    return F, G


def two_groups():
    """Two rows of three vertices a distance 2 apart, with different tangents: a point moving
    from one row to the other changes its 3 nearest from one row to the other."""
    V = np.array([[-1, -0.2, 0], [-1, 0.0, 0.05], [-1, 0.2, 0], [1, -0.3, 0], [1, 0.05, -0.05], [1, 0.25, 0]])
    N = np.tile([0, 0, 1.0], (6, 1))
    T = np.array([[0, 1.0, 0]] * 3 + [[1.0, 0, 0]] * 3)
    return V.astype(float), N, T


def largest_turn(frames):
    """The largest angle (radians) between consecutive frames, over their three rows."""
    dots = np.clip((frames[1:] * frames[:-1]).sum(axis=-1), -1, 1)
    return float(np.arccos(dots).max())


@pytest.mark.parametrize("samples", [2001, 8001])
def test_smooth_is_continuous_where_the_nearest_set_changes_and_hard_is_not(samples):
    V, N, T = two_groups()
    x = np.linspace(-0.5, 0.5, samples)
    path = np.stack([x, np.zeros_like(x), np.full_like(x, 0.4)], axis=1)
    step = x[1] - x[0]
    turns = {}
    for cutoff in ("hard", "smooth"):
        field = fc.VectorField(V, N, T, 0.5, 1.0, 2, 2, 0.01, neighbours=3, cutoff=cutoff)
        turns[cutoff] = largest_turn(field.frames(path))
    # Hard: the frame jumps (by ~33 degrees) between two samples however close they are.
    assert turns["hard"] > np.radians(20)
    # Smooth: Lipschitz along the path (about 82 radians per unit measured; a jump would not shrink
    # with the step).
    assert turns["smooth"] <= 150 * step, turns


@pytest.mark.parametrize(
    "n1, n2, k1, k2, b, K",
    [
        (0.5, 1.0, 8, 8, 0.01, 10),
        (1.0, 0.4, 8, 4, 0.01, 10),
        (0.7, 1.0, 2.5, 0.5, 0.2, 12),
        (0.5, 1.0, 60, 45, 0.01, 10),  # huge exponents: overflow unless rescaled
        (0.5, 1.0, 8, 8, 0.01, 1),
        (0.5, 1.0, 3, 3, 0.01, 161),  # K + 1 == N: every vertex searched, the farthest cut
    ],
)
def test_smooth_matches_a_numpy_transcription(blob, n1, n2, k1, k2, b, K):
    V, _, N, T, _ = blob
    field = fc.VectorField(V, N, T, n1, n2, k1, k2, b, neighbours=K, cutoff="smooth")
    P = np.concatenate([near_points(V, 300, 0.05, 1), near_points(V, 100, 0.6, 2), V[:20]])
    F, G = field.evaluate(P)
    Fo, Go = smooth_oracle(field, P)
    scale = np.linalg.norm(Fo, axis=1, keepdims=True) / np.linalg.norm(F, axis=1, keepdims=True)
    np.testing.assert_allclose(F * scale, Fo, rtol=1e-12, atol=1e-14 * np.abs(Fo).max())
    np.testing.assert_allclose(G * scale, Go, rtol=1e-12, atol=1e-14 * np.abs(Fo).max())
    # nearest() still gives the K nearest, as in the hard mode.
    hard = fc.VectorField(V, N, T, n1, n2, k1, k2, b, neighbours=K)
    for got, want in zip(field.nearest(P), hard.nearest(P)):
        np.testing.assert_array_equal(got, want)


def test_exact_ties_on_a_grid():
    """Rings of equidistant vertices: the (K+1)-th ties the K-th, and both weigh 0."""
    V, N, T = grid_body()
    h = np.arange(0, 6.5, 0.5)
    x, y, z = np.meshgrid(h, h, [0.0, 0.5, 3.0], indexing="ij")
    P = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    for K in (1, 4, 6, 9):
        field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01, neighbours=K, cutoff="smooth")
        F, G = field.evaluate(P)
        Fo, Go = smooth_oracle(field, P)
        live = np.linalg.norm(Fo, axis=1) > 0  # all K at R: every weight 0 (F falls back, never NaN)
        scale = np.linalg.norm(Fo[live], axis=1, keepdims=True) / np.linalg.norm(F[live], axis=1, keepdims=True)
        np.testing.assert_allclose(F[live] * scale, Fo[live], rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(F[~live], 0.0)
        assert np.isfinite(field.frames(P)).all()


def test_all_vertices_smooth_equals_hard_exactly(blob):
    V, _, N, T, s = blob
    P = near_points(V, 200, 0.3, 3)
    tpl = fc.Template.builtin("contour")
    for K in (len(V), len(V) + 50):
        hard = fc.VectorField(V, N, T, 1.0, 0.6, 3, 5, 0.2, neighbours=K)
        smooth = fc.VectorField(V, N, T, 1.0, 0.6, 3, 5, 0.2, neighbours=K, cutoff="smooth")
        for a, b in zip(hard.evaluate(P), smooth.evaluate(P)):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(hard.frames(P), smooth.frames(P))
        np.testing.assert_array_equal(fc.deform(hard, tpl, np.arange(20), s), fc.deform(smooth, tpl, np.arange(20), s))


@pytest.mark.parametrize(
    "body, size",
    [("blob", 0.4), ("sphere", 0.05), ("sphere", 3.0)],  # nearby lists; too many nearby: the grid
)
def test_smooth_deform_is_bit_identical_to_the_layer_by_layer_loop(blob, body, size):
    """The feathers' K+1 nearest (nearby lists, bounds from the previous layer) are exact."""
    V, N, T = (blob[0], blob[2], blob[3]) if body == "blob" else dense_sphere()
    field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01, neighbours=10, cutoff="smooth")
    tpl = fc.Template.builtin("contour")
    roots = np.arange(0, len(V), max(1, len(V) // 300))
    s = np.linspace(-0.75, 1.0, len(V)) * size
    np.testing.assert_array_equal(fc.deform(field, tpl, roots, s), layer_by_layer(field, tpl, roots, s[roots]))


def test_one_and_two_threads_agree(blob, monkeypatch):
    V, _, N, T, s = blob
    P = near_points(V, 700, 0.2, 4)
    tpl = fc.Template.builtin("contour")
    out = []
    for count in ("1", "2"):
        monkeypatch.setenv(ENV, count)
        field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01, neighbours=10, cutoff="smooth")
        out.append((field.evaluate(P), field.frames(P), fc.deform(field, tpl, np.arange(len(V)), s)))
    (e1, f1, d1), (e2, f2, d2) = out
    np.testing.assert_array_equal(e1[0], e2[0])
    np.testing.assert_array_equal(e1[1], e2[1])
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(d1, d2)


def test_bad_cutoff_argument(blob):
    V, _, N, T, _ = blob
    with pytest.raises(FarmcoatError, match=r"^field parameter cutoff: unknown 'soft' \(choose hard or smooth\)$"):
        fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01, cutoff="soft")


def test_job_field_cutoff(tmp_path):
    shutil.copy(DATA / "octahedron.obj", tmp_path)
    text = (DATA / "job.yaml").read_text()
    old = "b: 0.01, neighbours: 4}"
    assert old in text
    path = tmp_path / "job.yaml"
    path.write_text(text)
    assert load_job(path).coats[0].field.cutoff == "hard"
    path.write_text(text.replace(old, "b: 0.01, neighbours: 4, cutoff: smooth}"))
    assert load_job(path).coats[0].field.at(1)["cutoff"] == "smooth"
    path.write_text(text.replace(old, "b: 0.01, neighbours: 4, cutoff: soft}"))
    with pytest.raises(FarmcoatError) as info:
        load_job(path)
    line = text[: text.index(old)].count("\n") + 1
    assert str(info.value).startswith(f"{path}:{line}: coats[0].field.cutoff: must be 'hard' or 'smooth'")
    assert "\n" not in str(info.value)


def test_a_job_cutoff_reaches_the_field_deformation_and_not_rigid(tmp_path):
    shutil.copy(DATA / "octahedron.obj", tmp_path)
    path = tmp_path / "job.yaml"
    path.write_text((DATA / "job.yaml").read_text())

    def contour(cutoff, deform):
        # Slow decay (k = 2), so the other vertices weigh enough for the cut-off to show.
        ov = {"coats.0.field.k1": 2, "coats.0.field.k2": 2, "coats.0.field.cutoff": cutoff, "coats.0.deform": deform}
        job = load_job(path, {"render": None, **ov})
        return frame_coat(job, 1).grown[0]

    hard, smooth = contour("hard", "field"), contour("smooth", "field")
    assert (hard.field.cutoff, smooth.field.cutoff) == ("hard", "smooth")
    assert smooth.field.K < len(smooth.field.V)  # 4 of the octahedron's 6: there is a cut
    want = fc.deform(smooth.field, smooth.spec.template, smooth.roots, smooth.scales * smooth.spec.scale)
    np.testing.assert_array_equal(smooth.feathers, want)
    assert np.abs(hard.feathers - smooth.feathers).max() > 1e-4  # 3e-4: 0.3 % of a feather
    np.testing.assert_array_equal(contour("hard", "rigid").feathers, contour("smooth", "rigid").feathers)
