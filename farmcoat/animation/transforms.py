"""Rigid-transform math in glTF conventions: quaternions are ``(x, y, z, w)``, matrices act on
column vectors (``p' = M @ p``) and a node's local matrix is ``T @ R @ S``."""

from __future__ import annotations

import numpy as np

from farmcoat.geometry import times_columns, vector_length


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` for quaternions ``(..., 4)``; ``q`` need not be unit."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def trs_matrix(translation, rotation, scale) -> np.ndarray:
    """The 4x4 matrix ``T @ R @ S`` (broadcast over leading dimensions)."""
    t = np.asarray(translation, dtype=np.float64)
    r = quat_to_matrix(rotation)
    s = np.asarray(scale, dtype=np.float64)
    shape = np.broadcast_shapes(t.shape[:-1], r.shape[:-2], s.shape[:-1])
    m = np.zeros(shape + (4, 4))
    m[..., :3, :3] = r * s[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def slerp(q0, q1, u) -> np.ndarray:
    """Spherical interpolation from unit quaternion ``q0`` to ``q1`` at ``u`` in [0, 1], along
    the shorter arc (as the glTF spec's reference implementation)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    d = float(times_columns(q0, q1))  # (not np.dot: BLAS's bits depend on the CPU)
    if d < 0.0:
        q1, d = -q1, -d
    if d > 1.0 - 1e-9:
        # Nearly equal: the sine ratio is 0/0, linear interpolation is exact to rounding.
        q = (1.0 - u) * q0 + u * q1
    else:
        a = np.arccos(d)
        q = (np.sin((1.0 - u) * a) * q0 + np.sin(u * a) * q1) / np.sin(a)
    return q / vector_length(q)


def decompose(matrices) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Split affine matrices ``(..., 4, 4)`` into translation, unit quaternion and scale.

    The scale is the column lengths (one negated where the determinant is negative) and the
    rotation is the nearest proper rotation to the remaining linear part. Returns
    ``(t, q, s, residual)`` where ``residual`` is the largest absolute entry of
    ``R @ diag(s) - linear``: zero for an exact TRS matrix, larger where there is shear.
    """
    m = np.asarray(matrices, dtype=np.float64)
    lin = m[..., :3, :3]
    s = np.linalg.norm(lin, axis=-2)
    s[..., 0] *= np.where(np.linalg.det(lin) < 0, -1.0, 1.0)
    u, _, vt = np.linalg.svd(lin / s[..., None, :])
    r = u @ vt
    from scipy.spatial.transform import Rotation  # here: a static mesh's frame never loads scipy.spatial

    flat = r.reshape(-1, 3, 3)
    q = Rotation.from_matrix(flat).as_quat().reshape(r.shape[:-2] + (4,))
    residual = float(np.abs(r * s[..., None, :] - lin).max(initial=0.0))
    return m[..., :3, 3].copy(), q, s, residual
