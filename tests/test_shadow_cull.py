"""Culling that keeps the feathers able to shadow the view (issue 12): farmcoat.camera's
spheres_casting_into_frustum, on a camera looking down -z at the origin."""

from __future__ import annotations

import numpy as np

from farmcoat.camera import Camera, CullLight, cull_light, spheres_casting_into_frustum, spheres_in_frustum
from farmcoat.render.scene import Light

CAM = Camera(origin=np.array([0.0, 0.0, 5.0]), target=np.zeros(3), fov=40.0)
W, H = 64, 48
BOX = [[-3.0, -3.0, -3.0], [3.0, 3.0, 3.0]]
ABOVE = np.array([[0.0, 2.5, 0.0]])  # out of frame, above the view (half height 1.36 at depth 5)
R = np.array([0.1])
DOWN = CullLight("directional", direction=(0.0, -1.0, 0.0))
UP = CullLight("directional", direction=(0.0, 1.0, 0.0))


def _keep(centres, radii, lights, **kw):
    return spheres_casting_into_frustum(CAM, W, H, centres, radii, lights, bounds=BOX, **kw)


def test_a_sphere_up_the_light_from_the_view_is_kept_and_one_down_it_is_not():
    assert not spheres_in_frustum(CAM, W, H, ABOVE, R, margin=0.1)[0]
    assert _keep(ABOVE, R, [DOWN])[0]
    assert not _keep(ABOVE, R, [UP])[0]
    assert not _keep(-ABOVE, R, [DOWN])[0] and _keep(-ABOVE, R, [UP])[0]


def test_the_sweep_stops_at_reach():
    assert _keep(ABOVE, R, [DOWN], reach=2.0)[0]
    assert not _keep(ABOVE, R, [DOWN], reach=0.5)[0]


def test_area_light_keeps_spheres_between_the_view_and_its_square():
    lamp = CullLight("area", position=(0.0, 2.9, 0.0), target=(0.0, 0.0, 0.0), size=0.5)
    assert _keep(np.array([[0.0, 2.0, 0.0]]), R, [lamp])[0]
    assert not _keep(np.array([[2.8, -2.0, 0.0]]), R, [lamp])[0]


def test_an_opaque_occluder_caps_the_view_so_nothing_behind_it_is_kept():
    wall = np.array([[-5.0, -5.0, 1.0], [5.0, -5.0, 1.0], [5.0, 5.0, 1.0], [-5.0, 5.0, 1.0]])
    behind = np.array([[0.0, 2.5, -1.0]])
    assert _keep(behind, R, [DOWN])[0]
    assert not _keep(behind, R, [DOWN], occluder=(wall, [[0, 1, 2], [0, 2, 3]]))[0]
    assert _keep(np.array([[0.0, 2.5, 2.0]]), R, [DOWN], occluder=(wall, [[0, 1, 2], [0, 2, 3]]))[0]


def test_ambient_light_keeps_spheres_near_the_view_only():
    sky = CullLight("constant", power=1.0)
    sun = CullLight("directional", direction=(0.0, -1.0, 0.0), power=10.0)
    near = np.array([[2.0, 0.0, 0.0]])  # just out of frame (half width 1.82 at depth 5)
    assert not spheres_in_frustum(CAM, W, H, near, [0.15])[0]
    assert _keep(near, [0.15], [sky, sun])[0]
    assert not _keep(np.array([[2.9, 0.0, 0.0]]), [0.15], [sky, sun])[0]


def test_everything_in_the_frustum_is_kept_and_lights_convert():
    rng = np.random.default_rng(1)
    c, r = rng.uniform(-3, 3, (500, 3)), rng.uniform(0.01, 0.3, 500)
    lights = [Light(kind="directional", direction=(-0.2, -1.0, 0.8)), Light(kind="constant")]
    keep = _keep(c, r, lights)
    seen = spheres_in_frustum(CAM, W, H, c, r)
    assert (keep | ~seen).all() and keep.sum() > seen.sum()
    assert cull_light(lights[0]).kind == "directional" and cull_light(lights[1]).power > 0
