"""The compiled field (farmcoat._kernels) against a plain numpy transcription of FIELD.md.

The oracle below is brute force: every distance, a stable sort (ties by the lower index), the sums
rescaled in the log domain and the frame with its fallbacks, all vectorised. The kernels search a grid
and rescale by dmin^k, so agreement to ~1e-12 on awkward inputs (exact ties, K >= N, far points,
extreme exponents) shows the search is exact and the rescaling equivalent.
"""

import numpy as np
import pytest
import trimesh

import farmcoat as fc
from farmcoat import _kernels
from farmcoat.errors import FarmcoatError

from . import reference as ref


# -- the oracle ------------------------------------------------------------------------------------
def oracle_nearest(field, P):
    diff = P[:, None, :] - field.V[None, :, :]
    dist = np.sqrt((diff * diff).sum(axis=-1))
    idx = np.argsort(dist, axis=1, kind="stable")[:, : field.K]
    return idx, np.take_along_axis(dist, idx, axis=1)


def oracle_sums(field, P):
    idx, dist = oracle_nearest(field, P)
    d = np.maximum(dist, field.eps)
    Ni = field.N[idx]
    a = field.n1 * (1.0 - ((P[:, None, :] - field.V[idx]) * Ni).sum(axis=-1) / field.n2)
    lw1, lw2 = -field.k1 * np.log(d), -field.k2 * np.log(d)
    top = np.maximum(lw1.max(axis=1), lw2.max(axis=1))[:, None]
    w1, w2 = np.exp(lw1 - top), np.exp(lw2 - top)
    aw = ((a * w1)[..., None] * Ni).sum(axis=1)
    F = aw + (w2[..., None] * field.T[idx]).sum(axis=1)
    G = field.b * aw + (w2[..., None] * field.U[idx]).sum(axis=1)
    return F, G, idx[:, 0]


def unit(v):
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(length > 0, length, 1.0), length[..., 0]


def oracle_frames(field, P):
    F, G, near = oracle_sums(field, P)
    f, flen = unit(F)
    f[flen == 0] = field.N[near[flen == 0]]
    g, glen = unit(G - (G * f).sum(1, keepdims=True) * f)
    for i in np.flatnonzero(~(glen > 1e-9 * np.linalg.norm(G, axis=1))):
        Un, Nn = field.U[near[i]], field.N[near[i]]
        up = Un - (Un @ f[i]) * f[i]
        if not np.linalg.norm(up) > 1e-9 * np.linalg.norm(Un):
            up = np.cross(Nn, f[i])
        if not np.linalg.norm(up) > 0:
            up = np.cross([1.0, 0, 0] if abs(f[i, 0]) < 0.9 else [0, 1.0, 0], f[i])
        g[i] = up / np.linalg.norm(up)
    return np.stack([g, f, np.cross(g, f)], axis=1)


# -- bodies ------------------------------------------------------------------------------------------
def grid_body(n=7, spacing=1.0):
    """A flat regular grid: many exactly equidistant vertices."""
    x, y = np.meshgrid(np.arange(n) * spacing, np.arange(n) * spacing)
    V = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    N = np.tile([0, 0, 1.0], (len(V), 1))
    T = unit(np.stack([np.cos(V[:, 0]), np.sin(V[:, 0]), np.zeros(len(V))], axis=1))[0]
    return V, N, T


def near_points(V, count, spread, seed):
    rng = np.random.default_rng(seed)
    return V[rng.integers(0, len(V), count)] + spread * rng.normal(size=(count, 3))


def assert_field_matches(field, P, atol=1e-12):
    idx, dist = field.nearest(P)
    want_idx, want_dist = oracle_nearest(field, P)
    np.testing.assert_array_equal(idx, want_idx)
    np.testing.assert_array_equal(dist, want_dist)
    F, G = field.evaluate(P)
    Fo, Go, _ = oracle_sums(field, P)
    # One common factor for F and G: rescale both by the oracle's |F| over ours, then compare.
    scale = np.linalg.norm(Fo, axis=1, keepdims=True) / np.linalg.norm(F, axis=1, keepdims=True)
    np.testing.assert_allclose(F * scale, Fo, rtol=0, atol=atol * np.abs(Fo).max())
    np.testing.assert_allclose(G * scale, Go, rtol=0, atol=atol * np.abs(Fo).max())
    frames, want = field.frames(P), oracle_frames(field, P)
    # g = normalise(G - (G . f) f) loses the digits that cancel: its error grows as |G| / |G - (G . f) f|.
    Gp = Go - (Go * want[:, 1]).sum(axis=1, keepdims=True) * want[:, 1]
    Gn, Gpn = np.linalg.norm(Go, axis=1), np.linalg.norm(Gp, axis=1)
    conditioning = np.where(Gpn > 1e-9 * Gn, Gn / np.maximum(Gpn, 1e-300), 1.0)  # 1: a fallback width
    err = np.abs(frames - want).max(axis=(1, 2))
    assert (err <= atol + 1e-14 * conditioning).all(), err.max()
    np.testing.assert_array_equal(field.directions(P), frames[:, 1])


# -- the search and the sums -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "n1, n2, k1, k2, b, K",
    [
        (0.5, 1.0, 8, 8, 0.01, 10),  # the owl
        (1.0, 0.4, 8, 4, 0.01, 10),  # k1 > k2: G parallel to F at the roots (width fallback)
        (0.1, 6.0, 1, 8, 0.5, 3),  # k1 < k2
        (0.7, 1.0, 2.5, 0.5, 0.2, 12),  # exponents that are not whole numbers
        (0.5, 1.0, 0, 0, 0.1, 5),  # no decay at all
        (0.5, 1.0, 60, 45, 0.01, 10),  # huge exponents: d^-60 overflows unless rescaled
        (0.5, 1.0, 8, 8, 0.01, 1),  # the nearest vertex alone
    ],
)
def test_random_points_match_the_oracle(blob, n1, n2, k1, k2, b, K):
    V, _, N, T, _ = blob
    field = fc.VectorField(V, N, T, n1, n2, k1, k2, b, neighbours=K)
    P = np.concatenate([near_points(V, 300, 0.05, 1), near_points(V, 100, 0.6, 2), V[:20]])
    assert_field_matches(field, P)


def test_all_vertices_when_k_is_at_least_n(blob):
    V, _, N, T, _ = blob
    for K in (len(V), len(V) + 100):
        field = fc.VectorField(V, N, T, 1.0, 0.6, 3, 5, 0.2, neighbours=K)
        assert field.K == len(V)
        assert_field_matches(field, near_points(V, 60, 0.3, 3))


def test_exact_ties_on_a_grid_go_to_the_lower_index():
    V, N, T = grid_body()
    # On nodes, mid-edges, cell centres and above them: rings of exactly equidistant vertices.
    h = np.arange(0, 6.5, 0.5)
    x, y, z = np.meshgrid(h, h, [0.0, 0.5, 1.0, 3.0], indexing="ij")
    P = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    for K in (1, 4, 6, 9, 13, 48):
        field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01, neighbours=K)
        assert_field_matches(field, P)
        for p in P[::37]:
            assert field.nearest(p)[0][0].tolist() == ref.Field(V, N, T, 0.5, 1, 8, 8, 0.01, K=K).near(p)


def test_far_points_and_points_outside_the_grid(blob):
    V, _, N, T, _ = blob
    field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 4, 0.01, neighbours=10)
    rng = np.random.default_rng(4)
    P = np.concatenate([rng.normal(size=(50, 3)) * 30, [[1e6, -1e6, 3e5], [0, 0, 1e-300], [-40, 0, 0]]])
    assert_field_matches(field, P)


@pytest.mark.parametrize(
    "make",
    [
        # flat, a line, coincident vertices, and a sparse body (two clusters far apart: the grid is capped)
        lambda rng: np.c_[rng.random((300, 2)), np.zeros(300)],
        lambda rng: np.c_[np.linspace(0, 1, 200), np.zeros(200), np.zeros(200)],
        lambda rng: np.repeat(rng.random((40, 3)), 5, axis=0),
        lambda rng: np.concatenate([rng.random((200, 3)) * 0.01, 1000 + rng.random((200, 3)) * 0.01]),
    ],
)
def test_awkward_bodies(make):
    rng = np.random.default_rng(5)
    V = make(rng)
    N = unit(rng.normal(size=V.shape))[0]
    T = unit(np.cross(N, rng.normal(size=V.shape)))[0]
    field = fc.VectorField(V, N, T, 0.5, 1.0, 6, 6, 0.05, neighbours=7)
    scale = np.ptp(V, axis=0).max()
    P = np.concatenate([V[rng.integers(0, len(V), 100)] + 0.01 * scale * rng.normal(size=(100, 3)), V[:10]])
    assert_field_matches(field, P)


def test_grid_stays_small_for_a_sparse_body():
    rng = np.random.default_rng(6)
    V = np.concatenate([rng.random((100, 3)) * 1e-3, [[1e4, 1e4, 1e4]]])
    field = fc.VectorField(V, np.tile([0, 0, 1.0], (101, 1)), np.tile([1.0, 0, 0], (101, 1)), 0.5, 1, 8, 8, 0.01)
    assert field._grid.start.size <= 16 * len(V) + 65


# -- the frame's fallbacks -----------------------------------------------------------------------------
def test_width_fallbacks():
    """G parallel to f: U of the nearest vertex, else N x f, else any perpendicular unit vector."""
    z = (0.0, 0.0, 1.0)

    def width(G, f, N, U):
        NTU = np.array([[*N, 0.0, 0.0, 0.0, *U]])
        return np.array(_kernels._width(*G, *f, 0, NTU))

    np.testing.assert_array_equal(width((0, 0, 2.0), z, (1.0, 0, 0), (0, 3.0, 0)), [0, 1.0, 0])  # 1: U
    g = width((0, 0, 2.0), z, (1.0, 0, 0), (0, 0, 3.0))  # 2: U parallel to f too, so N x f
    np.testing.assert_allclose(g, np.cross([1.0, 0, 0], z), atol=0)
    g = width((0, 0, 2.0), z, (0, 0, 1.0), (0, 0, 0.0))  # 3: N parallel to f as well
    assert abs(g @ z) < 1e-15 and abs(np.linalg.norm(g) - 1) < 1e-15
    np.testing.assert_allclose(width((1.0, 0, 2.0), z, (1.0, 0, 0), (0, 3.0, 0)), [1.0, 0, 0], atol=0)


def test_degenerate_inputs_give_finite_frames():
    # T parallel to N makes U = 0 and F, G parallel to N at a root: the last fallback.
    V, N, _ = grid_body(4)
    field = fc.VectorField(V, N, N, 0.5, 1.0, 8, 8, 0.01, neighbours=4)
    fr = field.frames(V)
    assert np.isfinite(fr).all()
    np.testing.assert_allclose(fr, oracle_frames(field, V), atol=1e-12)
    np.testing.assert_allclose(np.einsum("mij,mkj->mik", fr, fr), np.broadcast_to(np.eye(3), fr.shape), atol=1e-12)


# -- determinism and threads ---------------------------------------------------------------------------
def test_bit_identical_for_any_thread_count_and_point_order(blob, monkeypatch):
    V, _, N, T, _ = blob
    field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01)
    P = near_points(V, 3000, 0.1, 7)
    tpl = fc.Template.builtin("contour")
    results = []
    for threads in ("1", "2"):
        monkeypatch.setenv("FARMCOAT_THREADS", threads)
        results.append((field.frames(P), fc.deform(field, tpl, np.arange(0, len(V), 2), 0.2)))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
    perm = np.random.default_rng(8).permutation(len(P))
    np.testing.assert_array_equal(field.frames(P[perm]), results[0][0][perm])


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5", "1025", "100000"])
def test_bad_thread_count(blob, monkeypatch, value):
    V, _, N, T, _ = blob
    field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01)
    monkeypatch.setenv("FARMCOAT_THREADS", value)
    with pytest.raises(FarmcoatError, match=f"FARMCOAT_THREADS: must be a whole number from 1 to 1024, got '{value}'"):
        field.frames(V[:3])


def test_non_finite_query_points(blob):
    V, _, N, T, _ = blob
    field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01)
    with pytest.raises(FarmcoatError, match="field: 2 query points are NaN or infinite"):
        field.frames([[0, 0, np.nan], [0, 0, 0], [np.inf, 0, 0]])


def test_non_finite_body(blob):
    V, _, N, T, _ = blob
    bad = N.copy()
    bad[3] = np.nan
    with pytest.raises(FarmcoatError, match="field: 1 normals are NaN or infinite"):
        fc.VectorField(V, bad, T, 0.5, 1.0, 8, 8, 0.01)


def test_body_at_one_point():
    with pytest.raises(FarmcoatError, match="all at one point"):
        fc.VectorField(np.ones((3, 3)), np.tile([0, 0, 1.0], (3, 1)), np.tile([1.0, 0, 0], (3, 1)), 0.5, 1, 8, 8, 0.01)


# -- the fused deformation -------------------------------------------------------------------------------
def layer_by_layer(field, template, roots, s):
    """Algorithm 2 one numpy step per layer on ``field.frames`` (each point searched on its own in
    the grid), with the kernel's order of operations, so the two agree bit for bit."""
    t = template.vertices
    U, T, N = field.U[roots], field.T[roots], field.N[roots]
    tb, sm = t[template.base], s[:, None]
    P = np.empty((len(roots), len(t), 3))
    P[:, template.base] = field.V[roots] + sm * ((tb[0] * U + tb[1] * T) + tb[2] * N)
    for layer in template.layers:
        B = field.frames(P[:, layer.parents].reshape(-1, 3)).reshape(len(roots), -1, 3, 3)
        for v, start, count in zip(layer.vertices, layer.starts, layer.counts):
            total = np.zeros((len(roots), 3))
            for e in range(start, start + count):
                k, rows = layer.pairs_parent[e], B[:, layer.pairs_slot[e]]
                o = t[v] - t[k]
                total += P[:, k] + sm * ((o[0] * rows[:, 0] + o[1] * rows[:, 1]) + o[2] * rows[:, 2])
            P[:, v] = total / count
    return P


def dense_sphere():
    """2562 vertices: more than a feather's nearby list holds when feathers span the body."""
    m = trimesh.creation.icosphere(subdivisions=4)
    V = np.asarray(m.vertices)
    N = fc.vertex_normals(V, m.faces)
    T = unit(np.cross(N, [0.3, 0.4, 0.87]))[0]
    return V, N, T


def clustered(blob):
    """The blob with 200 vertices packed 1e-4 apart just outside one of its vertices: a point near
    them has all 200 within its bound, far more than the kernel ranks (its sorted-list fallback)."""
    V, N, T = blob[0], blob[2], blob[3]
    rng = np.random.default_rng(5)
    cluster = V[0] + 0.15 * N[0] + 1e-4 * rng.standard_normal((200, 3))
    return (
        np.concatenate([V, cluster]),
        np.concatenate([N, np.tile(N[0], (200, 1))]),
        np.concatenate([T, np.tile(T[0], (200, 1))]),
    )


@pytest.mark.parametrize(
    "body, name, params, size",
    [
        ("blob", "contour", (0.5, 1.0, 8, 8, 0.01, 10), 0.4),
        ("blob", "quill", (1.0, 0.4, 8, 4, 0.01, 10), 0.4),
        ("blob", "clump", (0.7, 1.0, 3, 3, 0.2, 200), 0.4),  # K >= N: every vertex
        ("blob", "flight", (0.5, 1.0, 8, 8, 0.01, 6), 4.0),  # feathers larger than the body
        ("blob", "primary", (0.7, 1.0, 2.5, 0.5, 0.2, 12), 0.3),  # exponents that are not whole
        ("grid", "contour", (0.5, 1.0, 8, 8, 0.01, 9), 1.5),  # exact ties between vertices
        ("sphere", "contour", (0.5, 1.0, 8, 8, 0.01, 10), 0.05),  # small: the nearby lists
        ("sphere", "contour", (0.5, 1.0, 8, 8, 0.01, 10), 3.0),  # too many nearby: the grid
        ("cluster", "contour", (0.5, 1.0, 8, 8, 0.01, 10), 0.4),  # a point with 200 hits: ranked no more
    ],
)
def test_deform_is_bit_identical_to_the_layer_by_layer_loop(blob, body, name, params, size):
    bodies = {"blob": lambda: (blob[0], blob[2], blob[3]), "grid": grid_body, "sphere": dense_sphere}
    V, N, T = {**bodies, "cluster": lambda: clustered(blob)}[body]()
    field = fc.VectorField(V, N, T, *params[:5], neighbours=params[5])
    tpl = fc.Template.builtin(name)
    roots = np.arange(len(V))
    s = np.linspace(-0.75, 1.0, len(V)) * size
    np.testing.assert_array_equal(fc.deform(field, tpl, roots, s), layer_by_layer(field, tpl, roots, s))
    assert fc.deform(field, tpl, [], s).shape == (0, len(tpl.vertices), 3)


def test_the_cluster_has_points_with_more_hits_than_the_kernel_ranks(blob):
    """(The case above reaches the fallback: some evaluated point has more than RANKED vertices
    within the bound the kernel searches, 1.08 times its K-th distance.)"""
    from farmcoat._kernels import RANKED

    V, N, T = clustered(blob)
    field = fc.VectorField(V, N, T, 0.5, 1.0, 8, 8, 0.01, neighbours=10)
    P = fc.deform(field, fc.Template.builtin("contour"), np.arange(len(V)), np.linspace(-0.75, 1.0, len(V)) * 0.4)
    d = np.linalg.norm(P.reshape(-1, 1, 3) - V[None], axis=2)
    kth = np.sort(d, axis=1)[:, 9]
    assert ((d <= 1.08 * kth[:, None]).sum(axis=1) > RANKED).any()


def test_power_is_the_squaring_loop_bit_for_bit():
    """The straight-line squares for k in (1, 2, 4, 8) give the loop's products exactly."""
    xs = np.concatenate([np.random.default_rng(5).random(2000), [0.0, 1.0, 1e-300, 5e-324, 1 - 2**-53]])
    for ik in range(0, 20):
        got = np.array([_kernels._power(x, float(ik), ik) for x in xs])
        want = np.array([_kernels._squaring(x, ik) for x in xs])
        assert np.array_equal(got.view(np.int64), want.view(np.int64)), ik
    # Against plain Python too, for the powers of two (the loop's squares, the same rounding).
    for ik, squares in ((1, 0), (2, 1), (4, 2), (8, 3)):
        want = xs.copy()
        for _ in range(squares):
            want = want * want
        got = np.array([_kernels._power(x, float(ik), ik) for x in xs])
        assert np.array_equal(got.view(np.int64), want.view(np.int64)), ik
    # A k that is no whole number goes to pow.
    assert _kernels._power(0.5, 2.5, -1) == 0.5**2.5
