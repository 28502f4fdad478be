import numpy as np

from farmcoat.render.colours import face_colours, feather_colours
from farmcoat.render.scene import Material, MeshItem


def test_zero_variation_is_the_plain_colour():
    c = feather_colours(Material(colour=(0.2, 0.4, 0.6), variation=0.0), np.arange(5))
    np.testing.assert_array_equal(c, np.tile([0.2, 0.4, 0.6], (5, 1)))


def test_colour_depends_only_on_seed_and_id():
    mat = Material(colour=(0.5, 0.4, 0.3), variation=0.6, seed=11)
    ids = np.arange(1000)
    full = feather_colours(mat, ids)
    # A subset in another order (as after visible-only culling) gets the very same colours.
    pick = np.array([999, 3, 500, 3, 42])
    np.testing.assert_array_equal(feather_colours(mat, pick), full[pick])
    assert len(np.unique(full, axis=0)) == 1000  # every feather differs
    other_seed = feather_colours(Material(colour=(0.5, 0.4, 0.3), variation=0.6, seed=12), ids)
    assert np.abs(other_seed - full).max() > 0.1


def test_variation_bounds_and_spread():
    mat = Material(colour=(0.5, 0.5, 0.5), variation=0.4, seed=1)
    c = feather_colours(mat, np.arange(20000))
    ratio = c / 0.5
    # brightness within 1 +- v, tint within 1 +- 0.3 v
    assert ratio.min() >= (1 - 0.4) * (1 - 0.12) - 1e-12 and ratio.max() <= (1 + 0.4) * (1 + 0.12) + 1e-12
    assert ratio.min() < 0.6 and ratio.max() > 1.4  # the range is actually used
    assert abs(c.mean() - 0.5) < 0.01  # unbiased


def test_no_feather_faces_keep_the_colour():
    c = feather_colours(Material(colour=(0.3, 0.2, 0.1), variation=1.0), np.array([-1, 5, -1]))
    np.testing.assert_array_equal(c[[0, 2]], [[0.3, 0.2, 0.1]] * 2)
    assert not np.allclose(c[1], [0.3, 0.2, 0.1])


def test_face_colours_of_a_mesh_item():
    faces = np.zeros((4, 3), np.int64)
    plain = MeshItem("m", np.zeros((1, 3)), faces, Material(colour=(0.5, 0.5, 0.5)))
    assert face_colours(plain) is None  # one colour for the whole mesh
    given = MeshItem("m", np.zeros((1, 3)), faces, face_colours=np.full((4, 3), 0.25))
    np.testing.assert_array_equal(face_colours(given), np.full((4, 3), 0.25))
    mat = Material(colour=(0.5, 0.5, 0.5), variation=0.5, seed=2)
    no_ids = face_colours(MeshItem("m", np.zeros((1, 3)), faces, mat))
    np.testing.assert_array_equal(no_ids, feather_colours(mat, np.zeros(4, np.int64)))  # one feather, id 0
    ids = face_colours(MeshItem("m", np.zeros((1, 3)), faces, mat, feather_id=np.array([0, 0, 1, 1])))
    assert np.array_equal(ids[0], ids[1]) and not np.array_equal(ids[1], ids[2])
