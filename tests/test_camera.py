import math

import numpy as np
import pytest

from farmcoat.camera import project, spheres_in_frustum
from farmcoat.errors import FarmcoatError
from farmcoat.render.scene import Camera

W, H = 64, 48


def front_camera(**kw):
    """At +5 z looking at the origin, up +y: image right is world +x."""
    return Camera(origin=np.array([0.0, 0.0, 5.0]), target=np.zeros(3), fov=60.0, **kw)


def test_project_centre_edges_and_depth():
    cam = front_camera()
    t = math.tan(math.radians(30.0))
    pts = np.array(
        [
            [0.0, 0.0, 0.0],  # target -> image centre
            [5 * t, 0.0, 0.0],  # right edge of the horizontal fov
            [-5 * t, 0.0, 0.0],  # left edge
            [0.0, 5 * t * H / W, 0.0],  # top edge (the vertical fov follows the aspect ratio)
            [1.0, -0.5, 2.0],  # nearer, right and below
        ]
    )
    xy, depth = project(cam, W, H, pts)
    s = W / 2 / (3 * t)  # pixels per unit at depth 3
    expected = [[32, 24], [64, 24], [0, 24], [32, 0], [32 + s, 24 + 0.5 * s]]
    np.testing.assert_allclose(xy, expected, atol=1e-9)
    np.testing.assert_allclose(depth, [5, 5, 5, 5, 3])


def test_project_rotated_camera_is_right_handed():
    # Looking down +x with +z up, image right is forward x up = x x z = -y.
    cam = Camera(origin=np.zeros(3), target=np.array([1.0, 0.0, 0.0]), up=np.array([0.0, 0.0, 1.0]), fov=90.0)
    xy, depth = project(cam, W, H, [[4.0, -1.0, 2.0]])
    np.testing.assert_allclose(xy[0], [32 + 0.25 * 32, 24 - 0.5 * 32])
    assert depth[0] == pytest.approx(4.0)


def test_project_behind_camera_has_negative_depth():
    _, depth = project(front_camera(), W, H, [[0.0, 0.0, 7.0]])
    assert depth[0] == pytest.approx(-2.0)


def test_spheres_inside_outside_straddling_behind():
    cam = front_camera()
    t = math.tan(math.radians(30.0))
    # The right side plane at depth 5 sits at x = 5t; its perpendicular distance from (x, 0, 0)
    # is (x - 5t) cos(30 deg).
    c30 = math.cos(math.radians(30.0))
    centres = np.array(
        [
            [0.0, 0.0, 0.0],  # inside
            [5 * t + 2.0, 0.0, 0.0],  # right of the frustum, 2 c30 = 1.73 from the plane
            [5 * t + 2.0, 0.0, 0.0],  # same centre, radius reaching across the plane
            [0.0, 0.0, 8.0],  # behind the camera
            [0.0, 0.0, 6.5],  # behind, but its radius reaches past the camera
        ]
    )
    radii = np.array([0.1, 2 * c30 - 0.01, 2 * c30 + 0.01, 1.0, 3.0])
    assert spheres_in_frustum(cam, W, H, centres, radii).tolist() == [True, False, True, False, True]


def test_spheres_near_and_far_planes():
    cam = front_camera(near=1.0, far=10.0)
    centres = np.array([[0.0, 0.0, 4.5], [0.0, 0.0, -6.0], [0.0, 0.0, -6.0]])
    radii = np.array([0.4, 0.9, 1.1])  # 0.5 before the near plane; 1 beyond the far plane
    assert spheres_in_frustum(cam, W, H, centres, radii).tolist() == [False, False, True]


def test_margin_widens_the_side_planes():
    cam = front_camera()
    t = math.tan(math.radians(30.0))
    centre = np.array([[0.0, 5 * t * H / W * 1.15, 0.0]])  # 15 % above the top edge at depth 5
    assert not spheres_in_frustum(cam, W, H, centre, [0.01])[0]
    assert not spheres_in_frustum(cam, W, H, centre, [0.01], margin=0.1)[0]
    assert spheres_in_frustum(cam, W, H, centre, [0.01], margin=0.2)[0]


def test_conservative_against_sampled_points():
    rng = np.random.default_rng(7)
    cam = Camera(
        origin=np.array([0.5, 1.0, 4.0]),
        target=np.array([0.0, 0.2, 0.0]),
        up=np.array([0.1, 1.0, 0.0]),
        fov=50.0,
        near=0.5,
        far=9.0,
    )
    m, k = 400, 300
    centres = rng.uniform(-6, 6, size=(m, 3)) + cam.origin
    radii = rng.uniform(0.05, 1.5, size=m)
    # Points in each ball: uniform directions, radii biased towards the surface.
    d = rng.normal(size=(m, k, 3))
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    pts = centres[:, None] + d * (radii[:, None, None] * rng.uniform(0, 1, size=(m, k, 1)) ** 0.2)
    xy, depth = project(cam, W, H, pts.reshape(-1, 3))
    seen = (
        (
            (depth >= cam.near)
            & (depth <= cam.far)
            & (xy[:, 0] >= 0)
            & (xy[:, 0] <= W)
            & (xy[:, 1] >= 0)
            & (xy[:, 1] <= H)
        )
        .reshape(m, k)
        .any(axis=1)
    )
    kept = spheres_in_frustum(cam, W, H, centres, radii)
    assert seen.sum() > 20 and (~kept).sum() > 100  # both outcomes are exercised
    assert not (seen & ~kept).any()  # never drops a sphere that meets the frustum
    assert (kept & ~seen).sum() < 0.25 * kept.sum()  # and keeps few that do not


def test_negative_margin_is_an_error():
    with pytest.raises(FarmcoatError, match="margin"):
        spheres_in_frustum(front_camera(), W, H, np.zeros((1, 3)), [1.0], margin=-0.1)


def test_radii_count_mismatch_is_an_error():
    with pytest.raises(FarmcoatError, match="radii: 2 radii for 1 centres"):
        spheres_in_frustum(front_camera(), W, H, np.zeros((1, 3)), [1.0, 2.0])


def test_camera_up_parallel_to_view_is_an_error():
    cam = Camera(origin=np.array([0.0, 5.0, 0.0]), target=np.zeros(3), up=np.array([0.0, 1.0, 0.0]))
    with pytest.raises(FarmcoatError, match="camera.up: is parallel"):
        project(cam, W, H, np.zeros((1, 3)))
