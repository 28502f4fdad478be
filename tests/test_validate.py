import dataclasses

import numpy as np
import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.render.scene import Camera, Light, Material, MeshItem, Scene
from farmcoat.render.validate import validate_scene


def _scene(**changes) -> Scene:
    tri = MeshItem(
        "tri", np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float), np.array([[0, 1, 2]]), feather_id=np.array([4])
    )
    base = Scene([tri], Camera(np.array([0.0, 0.0, 5.0]), np.array([0.0, 0.0, 0.0])), width=8, height=6, spp=2)
    return dataclasses.replace(base, **changes)


def _camera(**changes) -> Camera:
    return dataclasses.replace(_scene().camera, **changes)


def _mesh(**changes) -> MeshItem:
    return dataclasses.replace(_scene().meshes[0], **changes)


def test_valid_scene_passes():
    validate_scene(_scene(aovs=("depth", "normal", "feather_id"), lights=[Light("area"), Light("directional")]))


BAD = {
    "width0": (dict(width=0), r"job.yaml: width: 0 must be an integer >= 1"),
    "height0": (dict(height=0), r"job.yaml: height: 0 must be an integer >= 1"),
    "width_float": (dict(width=6.5), r"job.yaml: width: 6.5 must be an integer"),
    "spp0": (dict(spp=0), r"job.yaml: spp: 0 must be an integer >= 1"),
    "seed_negative": (dict(seed=-1), r"job.yaml: seed: -1 must be an integer >= 0"),
    "max_depth0": (dict(max_depth=0), r"job.yaml: max_depth: 0 must be"),
    "integrator": (dict(integrator="bdpt"), r"job.yaml: integrator: unknown 'bdpt' \(valid: path, direct\)"),
    "aov": (dict(aovs=("depth", "albedo")), r"job.yaml: aovs: unknown 'albedo'"),
    "origin_is_target": (
        dict(camera=_camera(target=np.array([0.0, 0.0, 5.0]))),
        r"camera.target: equals camera.origin",
    ),
    "zero_up": (dict(camera=_camera(up=np.zeros(3))), r"camera.up: is the zero vector"),
    "parallel_up": (
        dict(camera=_camera(up=np.array([0.0, 0.0, -2.0]))),
        r"camera.up: is parallel to the view direction",
    ),
    "fov0": (dict(camera=_camera(fov=0.0)), r"camera.fov: 0.0 must be between 0 and 180"),
    "fov180": (dict(camera=_camera(fov=180.0)), r"camera.fov: 180.0 must be between 0 and 180"),
    "near_after_far": (dict(camera=_camera(near=10.0, far=1.0)), r"camera.near: 10.0 must be > 0 and < camera.far"),
    "origin_nan": (
        dict(camera=_camera(origin=np.array([0.0, np.nan, 1.0]))),
        r"camera.origin: .* is not three finite numbers",
    ),
    "light_kind": (dict(lights=[Light("spot")]), r"lights\[0\].kind: unknown light 'spot'"),
    "light_negative": (dict(lights=[Light("constant", radiance=(1, -1, 1))]), r"lights\[0\].radiance: .* must be >= 0"),
    "envmap_missing": (
        dict(lights=[Light("envmap", filename="/nonexistent/sky.exr")]),
        r"lights\[0\].filename: '/nonexistent/sky.exr' is not an image file",
    ),
    "directional_zero": (
        dict(lights=[Light("directional", direction=(0, 0, 0))]),
        r"lights\[0\].direction: is the zero vector",
    ),
    "area_facing_nowhere": (
        dict(lights=[Light("area", position=(1, 1, 1), target=(1, 1, 1))]),
        r"lights\[0\].target: equals the light position",
    ),
    "area_size0": (dict(lights=[Light("area", size=0.0)]), r"lights\[0\].size: 0.0 must be > 0"),
    "material_kind": (
        dict(meshes=[_mesh(material=Material("glass"))]),
        r"meshes\[0\] \(tri\).material.kind: unknown material 'glass'",
    ),
    "material_colour": (
        dict(meshes=[_mesh(material=Material(colour=(2, 0, 0)))]),
        r"material.colour: .* must be in \[0, 1\]",
    ),
    "roughness": (
        dict(meshes=[_mesh(material=Material(roughness=1.5))]),
        r"material.roughness: 1.5 must be in \[0, 1\]",
    ),
    "variation": (
        dict(meshes=[_mesh(material=Material(variation=-0.1))]),
        r"material.variation: -0.1 must be in \[0, 1\]",
    ),
    "vertices_shape": (
        dict(meshes=[_mesh(vertices=np.zeros((3, 2)))]),
        r"meshes\[0\] \(tri\).vertices: shape \(3, 2\) is not \(N, 3\)",
    ),
    "vertices_nan": (dict(meshes=[_mesh(vertices=np.full((3, 3), np.nan))]), r"vertices: contains NaN"),
    "faces_float": (
        dict(meshes=[_mesh(faces=np.array([[0.0, 1.0, 2.0]]))]),
        r"faces: shape \(1, 3\) of float64 is not integer",
    ),
    "faces_range": (dict(meshes=[_mesh(faces=np.array([[0, 1, 3]]))]), r"faces: index out of range for 3 vertices"),
    "feather_id_length": (
        dict(meshes=[_mesh(feather_id=np.array([1, 2]))]),
        r"feather_id: shape \(2,\) of int64 is not integer \(1,\)",
    ),
    "feather_id_range": (dict(meshes=[_mesh(feather_id=np.array([-5]))]), r"feather_id: ids must be in \[-1, "),
    "face_colours_shape": (dict(meshes=[_mesh(face_colours=np.ones((2, 3)))]), r"face_colours: must be \(1, 3\)"),
}


@pytest.mark.parametrize("changes, message", BAD.values(), ids=BAD.keys())
def test_bad_scene(changes, message):
    with pytest.raises(FarmcoatError, match=message) as info:
        validate_scene(_scene(**changes), source="job.yaml")
    assert "\n" not in str(info.value) and str(info.value).startswith("job.yaml: ")
