import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from farmcoat.errors import FarmcoatError
from farmcoat.keys import KeyCurve, SurfaceFrames, interpolate, key_vectors_at, resolve_key_vertices


def normals(V, F):
    """Area-weighted unit vertex normals (FIELD.md's definition), computed here independently."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for c in range(3):
        np.add.at(N, F[:, c], fn)
    return N / np.linalg.norm(N, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def sphere():
    mesh = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    return V, F, normals(V, F)


def top_vertex(V):
    return int(np.argmax(V[:, 1]))


def curve(vertex=None, near=None, frames=(1,), directions=((1, 0, 0),), lengths=(1.0,), **kw):
    return KeyCurve(vertex=vertex, near=near, frames=frames, directions=directions, lengths=lengths, **kw)


def angle_in(frame_rows, v):
    t, b, _ = frame_rows
    return np.degrees(np.arctan2(v @ b, v @ t))


# -- interpolate -------------------------------------------------------------------------------------


def test_step_holds_the_previous_keyframe():
    f, v = [1, 5, 9], [2.0, 4.0, 8.0]
    assert interpolate(f, v, 3, "step") == 2.0
    assert interpolate(f, v, 4.999, "step") == 2.0
    assert interpolate(f, v, 5, "step") == 4.0
    assert interpolate(f, v, 8, "step") == 4.0
    assert interpolate(f, v, 9, "step") == 8.0
    assert interpolate(f, v, 100, "step") == 8.0
    assert interpolate(f, v, -100, "step") == 2.0


def test_linear_at_mid_frames_and_clamped():
    f, v = [1, 5, 9], [2.0, 4.0, 8.0]
    np.testing.assert_allclose(interpolate(f, v, [3, 7, 0, 12], "linear"), [3.0, 6.0, 2.0, 8.0])


def test_smooth_two_keys_is_smoothstep():
    # Zero end tangents: with two keyframes the smooth curve is the cubic ease 3s^2 - 2s^3.
    s = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    got = interpolate([10, 30], [1.0, 3.0], 10 + 20 * s, "smooth")
    np.testing.assert_allclose(got, 1.0 + 2.0 * (3 * s**2 - 2 * s**3))


def test_smooth_interior_tangent_is_catmull_rom():
    f, v = np.array([0.0, 2.0, 6.0]), np.array([0.0, 1.0, 2.5])
    eps = 1e-6
    slope = (interpolate(f, v, 2 + eps, "smooth") - interpolate(f, v, 2 - eps, "smooth")) / (2 * eps)
    assert slope == pytest.approx((2.5 - 0.0) / (6.0 - 0.0), rel=1e-5)


def test_smooth_is_c1_at_keys_and_passes_through_them():
    f, v = [0, 3, 4, 10], [0.0, 2.0, 2.5, 1.0]
    np.testing.assert_allclose(interpolate(f, v, f, "smooth"), v)
    eps = 1e-6
    for k in f[1:-1]:
        left = (interpolate(f, v, k, "smooth") - interpolate(f, v, k - eps, "smooth")) / eps
        right = (interpolate(f, v, k + eps, "smooth") - interpolate(f, v, k, "smooth")) / eps
        assert left == pytest.approx(right, abs=1e-4)


def test_smooth_never_overshoots_a_keyframe():
    # Catmull-Rom alone overshoots here (a sharp step); the limited spline stays in each key interval.
    f, v = [0, 1, 2, 3, 4, 5], [0.05, 0.1, 5.0, 5.1, 0.02, 0.02]
    t = np.linspace(0, 5, 1001)
    got = interpolate(f, v, t, "smooth")
    k = np.clip(np.searchsorted(f, t, side="right") - 1, 0, 4)
    lo = np.minimum(np.take(v, k), np.take(v, k + 1))
    hi = np.maximum(np.take(v, k), np.take(v, k + 1))
    assert np.all(got >= lo - 1e-12) and np.all(got <= hi + 1e-12)
    assert got.min() > 0


def test_vectors_interpolate_per_component():
    got = interpolate([0, 10], [[0, 0, 0], [10, 20, -10]], [5, 2.5], "linear")
    np.testing.assert_allclose(got, [[5, 10, -5], [2.5, 5, -2.5]])
    assert interpolate([4], [[1, 2, 3]], [0, 9], "smooth").shape == (2, 3)


def test_unknown_mode():
    with pytest.raises(FarmcoatError, match="unknown mode 'cubic'"):
        interpolate([0, 1], [0, 1], 0.5, "cubic")


# -- surface frames --------------------------------------------------------------------------------


def test_surface_frames_are_orthonormal_right_handed_and_tangent(sphere):
    V, F, N = sphere
    keys = np.array([0, 7, 30, 101])
    rows = SurfaceFrames(V, F, keys, N).rest
    for R, n in zip(rows, N[keys]):
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[2], n, atol=1e-12)


def test_reference_tangent_points_at_the_lowest_index_neighbour(sphere):
    V, F, N = sphere
    key = 30
    nbrs = np.unique(F[np.any(F == key, axis=1)])
    first = nbrs[nbrs != key].min()
    e = V[first] - V[key]
    e -= (e @ N[key]) * N[key]
    np.testing.assert_allclose(SurfaceFrames(V, F, [key], N).rest[0, 0], e / np.linalg.norm(e), atol=1e-12)


def test_frames_fall_back_when_the_reference_neighbour_folds_onto_the_normal(sphere):
    V, F, N = sphere
    key = 30
    frames = SurfaceFrames(V, F, [key], N)
    nbrs = np.unique(F[np.any(F == key, axis=1)])
    first = nbrs[nbrs != key].min()
    posed = V.copy()
    posed[first] = V[key] + 0.1 * N[key]  # straight above the key vertex: no tangent direction
    np.testing.assert_allclose(frames.at(posed, N), frames.rest, atol=1e-12)


# -- key vectors -----------------------------------------------------------------------------------


def test_surface_keys_interpolate_the_angle_not_the_vector(sphere):
    V, F, N = sphere
    key = top_vertex(V)
    rest = SurfaceFrames(V, F, [key], N).rest[0]
    t, b, _ = rest
    d170 = np.cos(np.radians(170)) * t + np.sin(np.radians(170)) * b
    c = curve(key, frames=[0, 10], directions=[t, d170], lengths=[1.0, 0.5], interpolation="linear")
    previous = 0.0
    for frame in np.linspace(0, 10, 21):
        _, vec = key_vectors_at([c], frame, V, V, F, N, N)
        v = vec[0]
        # A lerp of the raw vectors would nearly vanish half-way; the angle path keeps the length.
        assert np.linalg.norm(v) == pytest.approx(1.0 - 0.05 * frame)
        assert abs(v @ N[key]) < 1e-12
        a = angle_in(rest, v)
        assert a == pytest.approx(17.0 * frame, abs=1e-9)
        assert a >= previous - 1e-9
        previous = a


def test_surface_angle_takes_the_shortest_arc(sphere):
    V, F, N = sphere
    key = top_vertex(V)
    rest = SurfaceFrames(V, F, [key], N).rest[0]
    t, b, _ = rest

    def at(deg):
        return np.cos(np.radians(deg)) * t + np.sin(np.radians(deg)) * b

    for start, end in ((10, 350), (160, 200), (200, 160)):
        c = curve(key, frames=[0, 10], directions=[at(start), at(end)], lengths=[1, 1], interpolation="linear")
        mid = start + ((end - start + 180) % 360 - 180) / 2
        for frame, deg in ((5, mid), (2.5, (start + mid) / 2)):
            _, vec = key_vectors_at([c], frame, V, V, F, N, N)
            np.testing.assert_allclose(vec[0], at(deg), atol=1e-12)


def test_keyframe_values_are_the_projected_directions(sphere):
    V, F, N = sphere
    keys = [3, 50, 120]
    d = np.array([[1.0, 0.2, 0.3], [0.0, 1.0, 1.0], [-1.0, 0.5, 0.0]])
    curves = [curve(k, frames=[1, 9], directions=[d[i], -d[i] + 0.3], lengths=[0.2, 0.4]) for i, k in enumerate(keys)]
    kv, vec = key_vectors_at(curves, 1, V, V, F, N, N)
    assert kv.tolist() == keys
    for i, k in enumerate(keys):
        p = d[i] - (d[i] @ N[k]) * N[k]
        np.testing.assert_allclose(vec[i], 0.2 * p / np.linalg.norm(p), atol=1e-12)


@pytest.mark.parametrize("mode", ["step", "linear", "smooth"])
def test_surface_keys_turn_with_the_mesh(sphere, mode):
    V, F, N = sphere
    R = Rotation.from_euler("xyz", [0.7, -1.1, 2.3]).as_matrix()
    curves = [
        curve(
            5,
            frames=[1, 6, 12],
            directions=[[1, 0, 0], [0, 0, 1], [0, 1, 1]],
            lengths=[0.1, 0.3, 0.2],
            interpolation=mode,
        ),
        curve(77, frames=[1, 12], directions=[[0, 1, 0], [1, 1, 0]], lengths=[0.5, 0.25], interpolation=mode),
    ]
    Vr, Nr = V @ R.T, N @ R.T
    for frame in (0, 3.5, 6, 9.25, 20):
        _, at_rest = key_vectors_at(curves, frame, V, V, F, N, N)
        _, turned = key_vectors_at(curves, frame, V, Vr, F, N, Nr)
        np.testing.assert_allclose(turned, at_rest @ R.T, atol=1e-12)


def test_surface_keys_follow_a_non_rigid_deformation(sphere):
    V, F, N = sphere
    # Twist about y: each height turns by its own angle, so no single rotation maps the mesh.
    angle = 0.8 * V[:, 1]
    c, s = np.cos(angle), np.sin(angle)
    posed = np.stack([c * V[:, 0] + s * V[:, 2], V[:, 1], -s * V[:, 0] + c * V[:, 2]], axis=1)
    Np = normals(posed, F)
    k = 40
    key = curve(k, frames=[1], directions=[[1, 0, 0]], lengths=[0.3])
    _, vec = key_vectors_at([key], 1, V, posed, F, N, Np)
    assert abs(vec[0] @ Np[k]) < 1e-12
    assert np.linalg.norm(vec[0]) == pytest.approx(0.3)
    # The key keeps its signed angle to the edge towards its lowest-index neighbour, carried along.
    nbrs = np.unique(F[np.any(F == k, axis=1)])
    j = nbrs[nbrs != k].min()

    def signed_angle(verts, n, v):
        e = verts[j] - verts[k]
        e -= (e @ n) * n
        return np.arctan2(np.cross(e, v) @ n, e @ v)

    _, rest_vec = key_vectors_at([key], 1, V, V, F, N, N)
    assert signed_angle(posed, Np[k], vec[0]) == pytest.approx(signed_angle(V, N[k], rest_vec[0]), abs=1e-12)
    assert not np.allclose(vec[0], rest_vec[0], atol=1e-3)  # the twist did move it


def test_world_keys_project_onto_the_current_tangent_plane(sphere):
    V, F, N = sphere
    R = Rotation.from_euler("zyx", [0.4, 0.2, -0.9]).as_matrix()
    Vr, Nr = V @ R.T, N @ R.T
    d = np.array([0.3, -1.0, 0.5])
    k = 60
    c = curve(k, frames=[1], directions=[d], lengths=[0.7], space="world")
    _, vec = key_vectors_at([c], 1, V, Vr, F, N, Nr)
    n = Nr[k]
    p = d - (d @ n) * n
    np.testing.assert_allclose(vec[0], 0.7 * p / np.linalg.norm(p), atol=1e-12)


def test_world_keys_slerp(sphere):
    V, F, N = sphere
    key = top_vertex(V)  # normal is +y: the xz-plane is the tangent plane
    c = curve(
        key, frames=[0, 10], directions=[[1, 0, 0], [0, 0, 1]], lengths=[1, 1], space="world", interpolation="linear"
    )
    Nt = N.copy()
    Nt[key] = [0, 1, 0]
    for frame, deg in ((5, 45), (2.5, 22.5)):
        _, vec = key_vectors_at([c], frame, V, V, F, Nt, Nt)
        np.testing.assert_allclose(vec[0], [np.cos(np.radians(deg)), 0, np.sin(np.radians(deg))], atol=1e-12)
    smooth = curve(key, frames=[0, 10], directions=[[1, 0, 0], [0, 0, 1]], lengths=[1, 1], space="world")
    _, vec = key_vectors_at([smooth], 2.5, V, V, F, Nt, Nt)
    eased = 90 * (3 * 0.25**2 - 2 * 0.25**3)
    np.testing.assert_allclose(vec[0], [np.cos(np.radians(eased)), 0, np.sin(np.radians(eased))], atol=1e-12)


def test_near_resolves_to_the_closest_rest_vertex(sphere):
    V, F, N = sphere
    target = 42
    c = curve(near=V[target] * 1.05 + 0.001)
    assert resolve_key_vertices([c], V).tolist() == [target]


def test_near_tie_takes_the_lowest_index():
    V = np.array([[0.0, 0, 0], [2.0, 0, 0], [1.0, 1.0, 0], [1.0, -1.0, 0]])
    got = resolve_key_vertices([curve(near=[1.0, 0.0, 0.0])], V)  # all four at distance 1
    assert got.tolist() == [0]
    got = resolve_key_vertices([curve(near=[1.5, 0.0, 0.0]), curve(vertex=3)], V[::-1].copy())
    assert got.tolist() == [2, 3]


# -- bad input -------------------------------------------------------------------------------------


def test_vertex_out_of_range(sphere):
    V, F, N = sphere
    with pytest.raises(FarmcoatError, match=rf"^job.yaml:9: coats\[0\].keys\[0\]: vertex {len(V)} is out of range"):
        resolve_key_vertices([curve(len(V), label="job.yaml:9: coats[0].keys[0]")], V)


def test_two_keys_on_one_vertex(sphere):
    V, F, N = sphere
    with pytest.raises(FarmcoatError, match="^k1: resolves to vertex 4, the same as k0"):
        resolve_key_vertices([curve(4, label="k0"), curve(near=V[4], label="k1")], V)


def test_surface_direction_along_the_normal_at_rest(sphere):
    V, F, N = sphere
    c = curve(9, frames=[1, 5], directions=[[1, 0, 0], N[9] * 2], lengths=[1, 1], label="job.yaml:20: coats[0].keys[2]")
    with pytest.raises(
        FarmcoatError,
        match=r"^job.yaml:20: coats\[0\].keys\[2\]: keyframe at frame 5: .* along the "
        "surface normal",
    ):
        key_vectors_at([c], 3, V, V, F, N, N)


def test_world_direction_along_the_current_normal(sphere):
    V, F, N = sphere
    c = curve(9, directions=[N[9]], space="world", label="key A")
    with pytest.raises(FarmcoatError, match="^key A: at frame 3 the world direction .* along the surface normal"):
        key_vectors_at([c], 3, V, V, F, N, N)


def test_world_directions_that_are_opposite(sphere):
    V, F, N = sphere
    c = curve(9, frames=[1, 5], directions=[[1, 0, 0], [-1, 0, 0]], lengths=[1, 1], space="world", label="key B")
    with pytest.raises(FarmcoatError, match="^key B: directions at frames 1 and 5 are opposite"):
        key_vectors_at([c], 3, V, V, F, N, N)


@pytest.mark.parametrize(
    "kwargs, problem",
    [
        (dict(frames=[1, 1], directions=[[1, 0, 0]] * 2, lengths=[1, 1]), "strictly increasing"),
        (dict(frames=[2, 1], directions=[[1, 0, 0]] * 2, lengths=[1, 1]), "strictly increasing"),
        (dict(directions=[[0, 0, 0]]), "non-zero"),
        (dict(lengths=[-1.0]), "length must be > 0"),
        (dict(space="local"), "space must be one of surface, world"),
        (dict(interpolation="cubic"), "interpolation must be one of step, linear, smooth"),
        (dict(near=[0, 0, 0]), "exactly one of vertex or near"),
    ],
)
def test_bad_key_curves(kwargs, problem):
    args = dict(vertex=1, frames=[1], directions=[[1, 0, 0]], lengths=[1.0], label="keyX")
    args.update(kwargs)
    with pytest.raises(FarmcoatError, match=f"^keyX: .*{problem}"):
        KeyCurve(**args)


def test_isolated_key_vertex_has_no_frame():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]])
    F = np.array([[0, 1, 2]])
    N = np.array([[0, 0, 1.0]] * 4)
    with pytest.raises(FarmcoatError, match="^key vertex 3: vertex 3 has no edge neighbour"):
        SurfaceFrames(V, F, [3], N)
