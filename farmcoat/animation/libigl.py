"""libigl's skinning files: ``.dmat`` dense matrices, ``.tgf`` skeletons, stacked LBS matrices."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from farmcoat.errors import FarmcoatError


def read_dmat(path) -> np.ndarray:
    """A ``.dmat`` matrix ``(rows, cols)`` float64.

    The header line is ``cols rows``; if it is ``0 0`` a second header follows and then
    little-endian float64 values, else the values follow as text. Either way column-major.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FarmcoatError(f"{path}: dmat: cannot read ({exc.strerror})") from None
    header, _, rest = data.partition(b"\n")
    try:
        cols, rows = (int(x) for x in header.split())
        if (cols, rows) == (0, 0):
            header, _, rest = rest.partition(b"\n")
            cols, rows = (int(x) for x in header.split())
            values = np.frombuffer(rest, dtype="<f8", count=min(cols * rows, len(rest) // 8))
        else:
            values = np.array(rest.decode("ascii").split(), dtype=np.float64)
    except ValueError:
        raise FarmcoatError(f"{path}: dmat: the header is not 'cols rows' or a value is not a number") from None
    if values.size != cols * rows:
        raise FarmcoatError(f"{path}: dmat: header says {rows} x {cols} but holds {values.size} values")
    return values.reshape((rows, cols), order="F").copy()


def read_tgf(path) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions ``(J, 3)`` and bones ``(B, 2)`` (0-based ``parent, child`` joints) of a ``.tgf``.

    The file holds a block of ``index x y z`` joint lines (1-based), a ``#`` line, a block of
    ``parent child`` bone lines and a ``#`` line; extra columns are ignored.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise FarmcoatError(f"{path}: tgf: cannot read ({exc})") from None
    blocks, current = [], []
    for number, line in enumerate(lines, 1):
        if line.strip().startswith("#"):
            blocks.append(current)
            current = []
        elif line.strip():
            current.append((number, line.split()))
    blocks.append(current)
    if len(blocks) < 2 or not blocks[0]:
        raise FarmcoatError(f"{path}: tgf: need a joint block, '#', a bone block")
    joints = np.zeros((len(blocks[0]), 3))
    for k, (number, fields) in enumerate(blocks[0]):
        try:
            if int(fields[0]) != k + 1:
                raise ValueError
            joints[k] = [float(v) for v in fields[1:4]]
        except (ValueError, IndexError):
            raise FarmcoatError(f"{path}: tgf joints (line {number}): expected '{k + 1} x y z'") from None
    bones = np.zeros((len(blocks[1]), 2), dtype=np.int64)
    for k, (number, fields) in enumerate(blocks[1]):
        try:
            bones[k] = [int(fields[0]) - 1, int(fields[1]) - 1]
        except (ValueError, IndexError):
            raise FarmcoatError(f"{path}: tgf bones (line {number}): expected 'parent child'") from None
        if bones[k].min() < 0 or bones[k].max() >= len(joints):
            raise FarmcoatError(f"{path}: tgf bones (line {number}): joint index out of 1..{len(joints)}")
    return joints, bones


def bone_parents(bones: np.ndarray) -> np.ndarray:
    """Each bone's parent bone (-1 for a root): the bone whose child joint is its parent joint."""
    by_child = {int(c): b for b, (_, c) in enumerate(bones)}
    return np.array([by_child.get(int(p), -1) for p, _ in bones], dtype=np.int64)


def lbs_transforms(stacked) -> np.ndarray:
    """libigl's stacked LBS matrix ``(4B, 3)`` (or a ``.dmat`` column of ``12B`` values,
    column-major) as ``B`` column-vector affine maps ``(B, 4, 4)``."""
    stacked = np.asarray(stacked, dtype=np.float64)
    if stacked.ndim == 1:
        stacked = stacked.reshape(-1, 3, order="F")
    rows = stacked.reshape(-1, 4, 3)  # bone b: [v, 1] @ rows[b]
    out = np.zeros((len(rows), 4, 4))
    out[:, :3, :] = rows.transpose(0, 2, 1)
    out[:, 3, 3] = 1.0
    return out


def lbs_deform(rest, weights, stacked) -> np.ndarray:
    """Linear blend skinning as libigl does it: ``v' = sum_b w[v, b] * [v, 1] @ T[4b:4b+4]``."""
    rest = np.asarray(rest, dtype=np.float64)
    mats = lbs_transforms(stacked)
    per_bone = np.einsum("bij,vj->bvi", mats[:, :3, :3], rest) + mats[:, None, :3, 3]
    return np.einsum("vb,bvi->vi", np.asarray(weights, dtype=np.float64), per_bone)
