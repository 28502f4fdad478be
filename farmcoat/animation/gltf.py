"""glTF 2.0 bodies: node hierarchy, skins, morph targets and keyframe animation.

pygltflib parses the file; everything else (accessors, sampling, skinning) is numpy, evaluated
as the glTF 2.0 specification describes:

* a node's local matrix is its ``matrix`` or ``T @ R @ S``; its global matrix is the parent's
  global times its local;
* a morphed position is ``base + sum_k w_k * delta_k`` with the node's (or mesh's) default
  weights unless a ``weights`` channel animates them;
* a skinned position is ``sum_j w_j * (global(joint_j) @ inverseBind_j) @ p`` with the weights of
  all ``JOINTS_n/WEIGHTS_n`` sets normalised to sum 1; the mesh node's own transform is ignored.
  An unskinned mesh is moved by its node's global matrix;
* samplers are STEP, LINEAR (slerp for rotations) or CUBICSPLINE (Hermite with the stored
  tangents scaled by the key interval; rotations normalised); time is clamped to each sampler's
  keys.

All primitives of all mesh nodes of the scene are concatenated (faces offset) into one body.
"""

from __future__ import annotations

import base64
import functools
import json
import struct
import urllib.parse
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib
import scipy.sparse

from farmcoat.animation.body import Body
from farmcoat.animation.transforms import slerp, trs_matrix
from farmcoat.errors import FarmcoatError
from farmcoat.geometry import coordinate_problem, times_columns, vector_length

_DTYPE = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_PATH_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}
_INDEX_TYPES = (5121, 5123, 5125)  # unsigned byte, short, int: the component types of indices
#: The most components (count x width) an accessor may hold: 2**26 values, 512 MiB as float64.
MAX_ACCESSOR_VALUES = 1 << 26
# Exceptions a malformed document can still raise deep inside pygltflib or numpy; they become
# one line naming the file (the targeted checks below name the field where they can).
_MALFORMED = (
    ValueError,
    TypeError,
    IndexError,
    KeyError,
    AttributeError,
    struct.error,
    OverflowError,
    ZeroDivisionError,
    RecursionError,
    MemoryError,
    UnicodeError,
)


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _int(value, where: str, *, minimum: int = 0, maximum: int | None = None, default=None):
    """``value`` as an int in ``minimum..maximum`` (None: ``default``, if one is given)."""
    if value is None and default is not None:
        return default
    if not _is_int(value):
        raise FarmcoatError(f"{where}: must be an integer (got {value!r:.60})")
    value = int(value)
    if value < minimum or (maximum is not None and value > maximum):
        top = "" if maximum is None else f"..{maximum}"
        raise FarmcoatError(f"{where}: {value} is out of range {minimum}{top}")
    return value


def _index(value, items, where: str) -> int:
    """``value`` as an index into ``items`` (a list from the document)."""
    count = len(items or [])
    if not _is_int(value) or not 0 <= int(value) < count:
        raise FarmcoatError(f"{where}: {value!r:.60} does not exist (there are {count})")
    return int(value)


def _numbers(value, length: int, where: str, default):
    """A list of ``length`` finite numbers (None: ``default``)."""
    if value is None:
        return list(default)
    if (
        not isinstance(value, (list, tuple))
        or len(value) != length
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise FarmcoatError(f"{where}: must be a list of {length} numbers (got {value!r:.80})")
    if not np.all(np.isfinite(np.asarray(value, dtype=np.float64))):
        raise FarmcoatError(f"{where}: numbers must be finite (got {value!r:.80})")
    if np.abs(np.asarray(value, dtype=np.float64)).max(initial=0) > 1e150:
        raise FarmcoatError(f"{where}: numbers beyond +-1e150 (got {value!r:.80})")
    return list(value)


def _uri_file(gltf_path: Path, uri, where: str) -> Path:
    """The file a relative glTF ``uri`` names, confined to the glTF's folder.

    Refused in one line: anything but a string, control characters, a scheme (``file:``,
    ``http:``...), an absolute path, a backslash, a ``..`` segment (also percent-encoded), and a
    path whose resolved target (following symlinks) lies outside the glTF's folder.
    """
    if not isinstance(uri, str) or not uri:
        raise FarmcoatError(f"{where}: must be a non-empty string (got {uri!r:.60})")
    text = urllib.parse.unquote(uri)
    if any(ord(c) < 32 or ord(c) == 127 for c in uri + text):
        raise FarmcoatError(f"{where}: {uri!r:.80} contains control characters")
    if urllib.parse.urlsplit(uri).scheme or ":" in text.split("/", 1)[0]:
        raise FarmcoatError(
            f"{where}: {uri!r:.80} is not a relative file path or a data: URI "
            "(schemes such as file: or http: are not read)"
        )
    if text.startswith("/") or "\\" in text:
        raise FarmcoatError(f"{where}: {uri!r:.80} is an absolute path; buffers must lie beside the glTF")
    if ".." in text.split("/"):
        raise FarmcoatError(f"{where}: {uri!r:.80} leaves the glTF's folder (a .. segment)")
    base = gltf_path.parent.resolve()
    file = gltf_path.parent / text
    try:
        target = file.resolve()
    except (OSError, RuntimeError) as exc:
        raise FarmcoatError(f"{where}: {uri!r:.80} cannot be resolved ({exc})") from None
    if not target.is_relative_to(base):
        raise FarmcoatError(
            f"{where}: {uri!r:.80} resolves to {target}, outside the glTF's folder {base} (a symbolic link escapes it)"
        )
    return target


def _parse(path: Path):
    """pygltflib's document of ``path``, or a one-line FarmcoatError."""
    if not path.is_file():
        raise FarmcoatError(f"{path}: glTF: file not found")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pygltflib warns about versions and then fails or not
            gltf = pygltflib.GLTF2().load(str(path))
    except Exception as exc:  # noqa: BLE001 (pygltflib raises many types for malformed files)
        raise FarmcoatError(f"{path}: glTF: cannot parse ({type(exc).__name__}: {_first_line(exc)})") from None
    if gltf is None:
        raise FarmcoatError(f"{path}: glTF: no JSON chunk")
    for field in ("buffers", "bufferViews", "accessors", "nodes", "meshes", "skins", "animations", "scenes", "images"):
        if not isinstance(getattr(gltf, field, None) or [], list):
            raise FarmcoatError(f"{path}: {field}: must be a list")
    return gltf


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0][:200] if lines else ""


def _external_files(path: Path, gltf) -> list[Path]:
    """The external buffer files of a parsed document (confined), checking image URIs too."""
    files = []
    for i, buffer in enumerate(gltf.buffers or []):
        uri = getattr(buffer, "uri", None)
        if uri is None or (isinstance(uri, str) and uri.startswith("data:")):
            continue
        file = _uri_file(path, uri, f"{path}: buffers[{i}].uri")
        if file not in files:
            files.append(file)
    for i, image in enumerate(gltf.images or []):
        uri = getattr(image, "uri", None)
        if uri is None or (isinstance(uri, str) and uri.startswith("data:")):
            continue
        _uri_file(path, uri, f"{path}: images[{i}].uri")
    return files


def gltf_input_files(path) -> list[Path]:
    """The external files (resolved paths, in order, no repeats) that loading the glTF ``path``
    reads besides itself: its non-embedded buffers (a ``.glb``'s own binary chunk and ``data:``
    URIs are inside the file). Images are not read by farmcoat and are not listed, but their
    URIs are checked like the buffers'. A job's input hash should cover these files too.

    Raises a one-line :class:`FarmcoatError` for an unreadable file or a URI that leaves the
    glTF's folder (see :func:`_uri_file`)."""
    path = Path(path)
    return _external_files(path, _parse(path))


def _attribute(attributes, name):
    """An attribute's accessor index; pygltflib gives primitives objects and targets dicts."""
    if isinstance(attributes, dict):
        return attributes.get(name)
    return getattr(attributes, name, None)


@dataclass
class _Sampler:
    """One channel's keys: ``values`` is ``(K, C)``, or ``(K, 3, C)`` (in-tangent, value,
    out-tangent) for CUBICSPLINE."""

    times: np.ndarray
    values: np.ndarray
    interpolation: str
    rotation: bool

    def __call__(self, t: float) -> np.ndarray:
        times, values = self.times, self.values
        cubic = self.interpolation == "CUBICSPLINE"
        if len(times) == 1 or t <= times[0]:
            out = values[0, 1] if cubic else values[0]
        elif t >= times[-1]:
            out = values[-1, 1] if cubic else values[-1]
        else:
            k = int(np.searchsorted(times, t, side="right")) - 1
            dt = times[k + 1] - times[k]
            u = (t - times[k]) / dt
            if self.interpolation == "STEP":
                out = values[k]
            elif cubic:
                u2, u3 = u * u, u * u * u
                out = (
                    (2 * u3 - 3 * u2 + 1) * values[k, 1]
                    + dt * (u3 - 2 * u2 + u) * values[k, 2]
                    + (-2 * u3 + 3 * u2) * values[k + 1, 1]
                    + dt * (u3 - u2) * values[k + 1, 0]
                )
            elif self.rotation:
                return slerp(values[k], values[k + 1], u)
            else:
                out = (1 - u) * values[k] + u * values[k + 1]
        if self.rotation:
            return out / vector_length(out)
        return np.array(out, dtype=np.float64)


@dataclass
class _Part:
    """One mesh node, its primitives concatenated; everything here is independent of time."""

    node: int
    positions: np.ndarray  # (V, 3)
    deltas: np.ndarray  # (K, V, 3) morph target position offsets
    default_weights: np.ndarray  # (K,)
    joints: np.ndarray | None = None  # node index of each skin joint
    inverse_bind: np.ndarray | None = None  # (J, 4, 4)
    skin_weights: scipy.sparse.csr_matrix | None = None  # (V, J), rows sum to 1
    uv: np.ndarray | None = None  # (V, 2) TEXCOORD_0, v up as in OBJ; None unless every primitive has it

    def morphed(self, weights: np.ndarray) -> np.ndarray:
        """The positions with the morph targets blended in by ``weights`` (K,)."""
        blend = times_columns(weights, self.deltas.reshape(len(self.deltas), self.positions.size))
        return self.positions + blend.reshape(self.positions.shape)


class GltfScene:
    """A parsed glTF file: its node hierarchy, mesh parts and animations, ready to pose."""

    def __init__(self, path):
        self.path = Path(path)
        self.gltf = _parse(self.path)
        self.input_files = _external_files(self.path, self.gltf)
        self._buffers = [self._buffer(i, b) for i, b in enumerate(self.gltf.buffers or [])]
        self._hierarchy()
        built = [self._part(n) for n in self.scene_nodes if self.gltf.nodes[n].mesh is not None]
        if not built:
            raise FarmcoatError(f"{self.path}: meshes: the scene has no mesh node")
        for part, _ in built:
            problem = coordinate_problem(part.positions, "POSITION values")
            if problem:
                raise FarmcoatError(f"{self.path}: nodes[{part.node}]: {problem}")
        self.parts = [part for part, _ in built]
        offsets = np.cumsum([0] + [len(p.positions) for p in self.parts])
        self.faces = np.concatenate([faces + o for (_, faces), o in zip(built, offsets)])
        if len(self.faces) == 0:
            raise FarmcoatError(f"{self.path}: meshes: has no faces")
        self.animation_names = [a.name or f"animation_{i}" for i, a in enumerate(self.gltf.animations)]

    # -- file structure -------------------------------------------------------------------------

    def _buffer(self, index: int, buffer) -> bytes:
        where = f"{self.path}: buffers[{index}]"
        length = _int(buffer.byteLength, f"{where}.byteLength", minimum=0)
        if buffer.uri is None:
            blob = self.gltf.binary_blob()
            if blob is None:
                raise FarmcoatError(f"{where}: no uri and no GLB binary chunk")
            data = bytes(blob)
        elif isinstance(buffer.uri, str) and buffer.uri.startswith("data:"):
            header, _, payload = buffer.uri.partition(",")
            try:
                if not header.endswith(";base64"):
                    raise ValueError
                data = base64.b64decode(payload, validate=True)
            except ValueError:
                raise FarmcoatError(f"{where}.uri: not a base64 data URI") from None
        else:
            file = _uri_file(self.path, buffer.uri, f"{where}.uri")
            if not file.is_file():
                raise FarmcoatError(f"{where}.uri: buffer file {file} not found")
            try:
                data = file.read_bytes()
            except OSError as exc:
                raise FarmcoatError(f"{where}.uri: cannot read {file} ({exc.strerror or exc})") from None
        if len(data) < length:
            raise FarmcoatError(f"{where}.byteLength: {length} bytes, but the buffer holds only {len(data)}")
        return data[:length] if length else data

    def _view(self, view_index, byte_offset, dtype: np.dtype, count: int, width: int, where: str):
        """``(count, width)`` elements of ``dtype`` read from a bufferView (respecting its stride)."""
        view_index = _index(view_index, self.gltf.bufferViews, f"{where}.bufferView")
        view = self.gltf.bufferViews[view_index]
        vw = f"{self.path}: bufferViews[{view_index}]"
        data = self._buffers[_index(view.buffer, self._buffers, f"{vw}.buffer")]
        view_offset = _int(view.byteOffset, f"{vw}.byteOffset", default=0)
        view_length = _int(view.byteLength, f"{vw}.byteLength")
        if view_offset + view_length > len(data):
            raise FarmcoatError(
                f"{vw}.byteLength: bytes {view_offset}..{view_offset + view_length} lie past the "
                f"end of buffer {view.buffer} ({len(data)} bytes)"
            )
        element = dtype.itemsize * width
        stride = _int(view.byteStride, f"{vw}.byteStride", minimum=4, maximum=252, default=0) or element
        if view.byteStride is not None and (stride % 4 or stride < element):
            raise FarmcoatError(
                f"{vw}.byteStride: {stride} is not a multiple of 4 at least the element size "
                f"{element} of the accessor that reads it"
            )
        byte_offset = _int(byte_offset, f"{where}.byteOffset", default=0)
        if byte_offset % dtype.itemsize:
            raise FarmcoatError(
                f"{where}.byteOffset: {byte_offset} is not a multiple of the component size {dtype.itemsize}"
            )
        start = view_offset + byte_offset
        need = stride * (count - 1) + element if count else 0
        if byte_offset + need > view_length or start + need > len(data):
            raise FarmcoatError(
                f"{where}: reads past the end of bufferView {view_index} ({count} elements of "
                f"{element} bytes from byte {byte_offset}; the view has {view_length} bytes)"
            )
        if count == 0:
            return np.zeros((0, width), dtype)
        return np.ndarray((count, width), dtype, data, start, (stride, dtype.itemsize)).copy()

    def accessor(self, index: int) -> np.ndarray:
        """Accessor ``index`` as ``(count, width)`` (``(count, 4, 4)`` for MAT4): float64 for float
        or normalized components, int64 otherwise; sparse substitutions applied."""
        where = f"{self.path}: accessors[{index}]"
        if not _is_int(index) or not 0 <= int(index) < len(self.gltf.accessors or []):
            raise FarmcoatError(f"{where}: does not exist (there are {len(self.gltf.accessors or [])} accessors)")
        acc = self.gltf.accessors[index]
        if not _is_int(acc.componentType) or acc.componentType not in _DTYPE:
            raise FarmcoatError(
                f"{where}.componentType: unsupported {acc.componentType!r:.40} (valid: {', '.join(map(str, _DTYPE))})"
            )
        if not isinstance(acc.type, str) or acc.type not in _WIDTH:
            raise FarmcoatError(f"{where}.type: unsupported {acc.type!r:.40} (valid: {', '.join(_WIDTH)})")
        dtype, width = np.dtype(_DTYPE[acc.componentType]), _WIDTH[acc.type]
        count = _int(acc.count, f"{where}.count")
        if count * width > MAX_ACCESSOR_VALUES:
            raise FarmcoatError(f"{where}.count: {count} x {width} values is over the limit of {MAX_ACCESSOR_VALUES}")
        if acc.bufferView is None:
            raw = np.zeros((count, width), dtype)
        else:
            raw = self._view(acc.bufferView, acc.byteOffset, dtype, count, width, where)
        if acc.sparse is not None:
            sp = acc.sparse
            sw = f"{where}.sparse"
            sparse_count = _int(sp.count, f"{sw}.count", minimum=1, maximum=count)
            if sp.indices is None or sp.values is None:
                raise FarmcoatError(f"{sw}: needs indices and values")
            if not _is_int(sp.indices.componentType) or sp.indices.componentType not in _INDEX_TYPES:
                raise FarmcoatError(
                    f"{sw}.indices.componentType: {sp.indices.componentType!r:.40} is not an "
                    f"unsigned integer type ({', '.join(map(str, _INDEX_TYPES))})"
                )
            rows = (
                self._view(
                    sp.indices.bufferView,
                    sp.indices.byteOffset,
                    np.dtype(_DTYPE[sp.indices.componentType]),
                    sparse_count,
                    1,
                    sw + ".indices",
                )
                .ravel()
                .astype(np.int64)
            )
            if rows.max() >= count:
                raise FarmcoatError(f"{sw}.indices: index {rows.max()} >= count {count}")
            raw[rows] = self._view(
                sp.values.bufferView, sp.values.byteOffset, dtype, sparse_count, width, sw + ".values"
            )
        if acc.componentType == 5126:
            out = raw.astype(np.float64)
            if not np.isfinite(out).all():
                raise FarmcoatError(f"{where}: holds NaN or infinite values")
        elif acc.normalized:
            out = np.maximum(raw / _NORM[acc.componentType], -1.0)
        else:
            out = raw.astype(np.int64)
        if acc.type == "MAT4":
            out = out.reshape(-1, 4, 4).transpose(0, 2, 1)
        return out

    def _hierarchy(self) -> None:
        """Parents, all nodes parent-first, the scene's nodes, every node's rest local transform."""
        nodes = self.gltf.nodes or []
        self.parent = np.full(len(nodes), -1)
        for i, node in enumerate(nodes):
            nw = f"{self.path}: nodes[{i}]"
            if not isinstance(node.children or [], list):
                raise FarmcoatError(f"{nw}.children: must be a list of node indices")
            for c in node.children or []:
                if not _is_int(c) or not 0 <= c < len(nodes) or self.parent[c] != -1 or c == i:
                    raise FarmcoatError(f"{nw}.children: bad or shared child {c!r:.40}")
                self.parent[c] = i
            if node.mesh is not None:
                _index(node.mesh, self.gltf.meshes, f"{nw}.mesh")
            if node.skin is not None:
                _index(node.skin, self.gltf.skins, f"{nw}.skin")
            node.translation = _numbers(node.translation, 3, f"{nw}.translation", [0.0, 0.0, 0.0])
            node.rotation = _numbers(node.rotation, 4, f"{nw}.rotation", [0.0, 0.0, 0.0, 1.0])
            node.scale = _numbers(node.scale, 3, f"{nw}.scale", [1.0, 1.0, 1.0])
            if node.matrix is not None:
                node.matrix = _numbers(node.matrix, 16, f"{nw}.matrix", None)
            if not np.linalg.norm(node.rotation) > 0:
                raise FarmcoatError(f"{nw}.rotation: the quaternion {node.rotation} is zero")
        self.order = self._descendants([i for i in range(len(nodes)) if self.parent[i] == -1])
        if len(self.order) != len(nodes):
            raise FarmcoatError(f"{self.path}: nodes: the hierarchy has a cycle")
        if self.gltf.scenes:
            scene = self.gltf.scenes[_index(self.gltf.scene or 0, self.gltf.scenes, f"{self.path}: scene")]
            if not isinstance(scene.nodes or [], list) or any(
                not _is_int(r) or not 0 <= r < len(nodes) for r in scene.nodes or []
            ):
                raise FarmcoatError(f"{self.path}: scenes[{self.gltf.scene or 0}].nodes: bad node index")
            self.scene_nodes = self._descendants(list(scene.nodes or []))
        else:
            self.scene_nodes = self.order
        self.rest_t = np.array([n.translation or [0.0, 0.0, 0.0] for n in nodes], dtype=np.float64).reshape(-1, 3)
        self.rest_r = np.array([n.rotation or [0.0, 0.0, 0.0, 1.0] for n in nodes], dtype=np.float64).reshape(-1, 4)
        self.rest_s = np.array([n.scale or [1.0, 1.0, 1.0] for n in nodes], dtype=np.float64).reshape(-1, 3)
        self.matrix_nodes = {
            i: np.array(n.matrix, dtype=np.float64).reshape(4, 4).T for i, n in enumerate(nodes) if n.matrix is not None
        }

    def _descendants(self, roots: list[int]) -> list[int]:
        """``roots`` and everything below them, each node after its parent."""
        out, stack = [], roots[::-1]
        while stack:
            n = stack.pop()
            out.append(n)
            stack.extend((self.gltf.nodes[n].children or [])[::-1])
        return out

    def _part(self, n: int) -> tuple[_Part, np.ndarray]:
        """The mesh of node ``n`` as a part, and its triangles."""
        node = self.gltf.nodes[n]
        where = f"{self.path}: nodes[{n}]"
        mesh = self.gltf.meshes[_index(node.mesh, self.gltf.meshes, f"{where}.mesh")]
        if not mesh.primitives or not isinstance(mesh.primitives, list):
            raise FarmcoatError(f"{self.path}: meshes[{node.mesh}].primitives: empty")
        positions, faces, deltas, joints, weights, uvs, offset = [], [], [], [], [], [], 0
        n_targets = None
        for p, prim in enumerate(mesh.primitives):
            pw = f"{self.path}: meshes[{node.mesh}].primitives[{p}]"
            if prim.mode not in (None, pygltflib.TRIANGLES):
                raise FarmcoatError(f"{pw}.mode: {prim.mode} is not TRIANGLES (4)")
            if _attribute(prim.attributes, "POSITION") is None:
                raise FarmcoatError(f"{pw}.attributes: no POSITION")
            pos = self.accessor(_attribute(prim.attributes, "POSITION"))
            if pos.ndim != 2 or pos.shape[1] != 3:
                raise FarmcoatError(
                    f"{pw}.attributes.POSITION: accessor {_attribute(prim.attributes, 'POSITION')} is not VEC3"
                )
            if prim.indices is None:
                tri = np.arange(len(pos))
            else:
                acc = (
                    self.gltf.accessors[prim.indices]
                    if _is_int(prim.indices) and 0 <= prim.indices < len(self.gltf.accessors or [])
                    else None
                )
                if acc is not None and (acc.componentType not in _INDEX_TYPES or acc.type != "SCALAR"):
                    raise FarmcoatError(
                        f"{pw}.indices: accessor {prim.indices} is not SCALAR unsigned integers "
                        f"(componentType {acc.componentType!r:.20}, type {acc.type!r:.20})"
                    )
                tri = self.accessor(prim.indices).ravel()
            if len(tri) % 3 or (len(tri) and (tri.min() < 0 or tri.max() >= len(pos))):
                raise FarmcoatError(f"{pw}.indices: not a whole number of triangles of valid vertices")
            targets = prim.targets or []
            if n_targets is None:
                n_targets = len(targets)
            elif len(targets) != n_targets:
                raise FarmcoatError(f"{pw}.targets: {len(targets)} morph targets, primitive 0 has {n_targets}")
            deltas.append(np.zeros((len(targets), len(pos), 3)))
            for k, target in enumerate(targets):
                if _attribute(target, "POSITION") is not None:
                    delta = self.accessor(_attribute(target, "POSITION"))
                    if delta.shape != pos.shape:
                        raise FarmcoatError(
                            f"{pw}.targets[{k}].POSITION: shape {delta.shape} is not the POSITION shape {pos.shape}"
                        )
                    deltas[-1][k] = delta
            if node.skin is not None:
                joints.append(self._skin_sets(prim.attributes, "JOINTS", pw))
                weights.append(self._skin_sets(prim.attributes, "WEIGHTS", pw))
                if joints[-1].shape != weights[-1].shape or len(joints[-1]) != len(pos):
                    raise FarmcoatError(f"{pw}.attributes: JOINTS_n and WEIGHTS_n sets do not match")
            if _attribute(prim.attributes, "TEXCOORD_0") is not None:
                uvs.append(self._texcoords(_attribute(prim.attributes, "TEXCOORD_0"), len(pos), pw))
            positions.append(pos)
            faces.append(tri.reshape(-1, 3) + offset)
            offset += len(pos)
        positions, faces, deltas = np.concatenate(positions), np.concatenate(faces), np.concatenate(deltas, axis=1)
        node_weights = self._json["nodes"][n].get("weights") if len(deltas) else None
        defaults = node_weights or mesh.weights or [0.0] * len(deltas)
        if len(defaults) != len(deltas):
            raise FarmcoatError(f"{where}.weights: {len(defaults)} default weights for {len(deltas)} morph targets")
        part = _Part(n, positions, deltas, np.array(defaults, dtype=np.float64))
        if len(uvs) == len(mesh.primitives):
            part.uv = np.concatenate(uvs)
        if node.skin is not None:
            self._attach_skin(part, node.skin, np.concatenate(joints), np.concatenate(weights))
        return part, faces

    def _texcoords(self, index, count: int, where: str) -> np.ndarray:
        """A primitive's ``TEXCOORD_0`` as ``(count, 2)`` with v up (glTF's v runs down the image,
        OBJ's up)."""
        uv = self.accessor(index)
        if uv.shape != (count, 2) or not np.issubdtype(uv.dtype, np.floating):
            raise FarmcoatError(
                f"{where}.attributes.TEXCOORD_0: accessor {index} is not {count} float or normalized VEC2 values"
            )
        return np.column_stack([uv[:, 0], 1.0 - uv[:, 1]])

    @property
    def uv(self) -> np.ndarray | None:
        """``(V, 2)`` texture coordinates (``TEXCOORD_0``, v up) of the concatenated vertices, or
        None unless every primitive of every mesh node has them."""
        if any(part.uv is None for part in self.parts):
            return None
        return np.concatenate([part.uv for part in self.parts])

    @functools.cached_property
    def _json(self) -> dict:
        """The raw JSON, for the fields pygltflib drops (a node's morph ``weights``)."""
        data = self.path.read_bytes()
        if data[:4] == b"glTF":
            (length,) = struct.unpack("<I", data[12:16])
            data = data[20 : 20 + length]
        return json.loads(data)

    def _skin_sets(self, attributes, kind: str, where: str) -> np.ndarray:
        """All ``KIND_0, KIND_1, ...`` attribute sets side by side as ``(V, 4 * sets)``."""
        sets, i = [], 0
        while _attribute(attributes, f"{kind}_{i}") is not None:
            sets.append(self.accessor(_attribute(attributes, f"{kind}_{i}")))
            i += 1
        if not sets:
            raise FarmcoatError(f"{where}.attributes: the node has a skin but there is no {kind}_0")
        return np.concatenate(sets, axis=1)

    def _attach_skin(self, part: _Part, skin_index: int, joints: np.ndarray, weights: np.ndarray) -> None:
        where = f"{self.path}: skins[{skin_index}]"
        try:
            skin = self.gltf.skins[skin_index]
        except IndexError:
            raise FarmcoatError(f"{where}: does not exist") from None
        part.joints = np.array(skin.joints, dtype=np.int64)
        if not len(part.joints) or part.joints.min() < 0 or part.joints.max() >= len(self.gltf.nodes):
            raise FarmcoatError(f"{where}.joints: missing or not valid node indices")
        if skin.inverseBindMatrices is None:
            part.inverse_bind = np.broadcast_to(np.eye(4), (len(part.joints), 4, 4))
        else:
            part.inverse_bind = self.accessor(skin.inverseBindMatrices)
            if len(part.inverse_bind) != len(part.joints):
                raise FarmcoatError(
                    f"{where}.inverseBindMatrices: {len(part.inverse_bind)} matrices for {len(part.joints)} joints"
                )
        used = weights != 0
        if np.any(joints[used] >= len(part.joints)):
            raise FarmcoatError(
                f"{where}: a vertex weights joint {joints[used].max()}, the skin has {len(part.joints)} joints"
            )
        total = weights.sum(axis=1)
        if np.any(total <= 0):
            bad = int(np.flatnonzero(total <= 0)[0])
            raise FarmcoatError(f"{where}: vertex {bad} (and {int((total <= 0).sum()) - 1} more) has no skin weight")
        rows = np.repeat(np.arange(len(weights)), weights.shape[1])
        part.skin_weights = scipy.sparse.csr_matrix(
            ((weights / total[:, None]).ravel()[used.ravel()], (rows[used.ravel()], joints[used])),
            shape=(len(weights), len(part.joints)),
        )

    # -- animation ------------------------------------------------------------------------------

    def channels(self, animation: int) -> list[tuple[int, str, _Sampler]]:
        """The ``(node, path, sampler)`` triples of an animation (unknown paths are skipped)."""
        anim = self.gltf.animations[animation]
        out = []
        for c, channel in enumerate(anim.channels):
            where = f"{self.path}: animations[{animation}].channels[{c}]"
            node, path = channel.target.node, channel.target.path
            if node is None or path not in ("translation", "rotation", "scale", "weights"):
                continue  # extensions (KHR_animation_pointer...) animate things a body does not have
            if not _is_int(node) or not 0 <= node < len(self.gltf.nodes):
                raise FarmcoatError(f"{where}.target.node: node {node!r:.40} does not exist")
            if node in self.matrix_nodes and path != "weights":
                raise FarmcoatError(f"{where}.target: node {node} has a matrix, which cannot be animated")
            if not _is_int(channel.sampler) or not 0 <= channel.sampler < len(anim.samplers or []):
                raise FarmcoatError(f"{where}.sampler: sampler {channel.sampler!r:.40} does not exist")
            sampler = anim.samplers[channel.sampler]
            interpolation = sampler.interpolation or "LINEAR"
            if interpolation not in ("LINEAR", "STEP", "CUBICSPLINE"):
                raise FarmcoatError(f"{where}: interpolation {interpolation!r} is not LINEAR, STEP or CUBICSPLINE")
            times = self.accessor(sampler.input).ravel().astype(np.float64)
            if len(times) == 0 or np.any(np.diff(times) <= 0):
                raise FarmcoatError(f"{where}: sampler input times are empty or not increasing")
            values = self.accessor(sampler.output)
            width = _PATH_WIDTH.get(path) or len(self._part_of(node, where).default_weights)
            if width == 0:
                raise FarmcoatError(
                    f"{where}.target: 'weights' channel on node {node}, whose mesh has no morph targets"
                )
            per_key = 3 * width if interpolation == "CUBICSPLINE" else width
            if not np.isfinite(values).all():
                raise FarmcoatError(f"{where}: sampler output holds NaN or infinite values")
            if np.abs(values).max(initial=0) > 1e150:
                raise FarmcoatError(f"{where}: sampler output holds values beyond +-1e150")
            if values.size != len(times) * per_key:
                raise FarmcoatError(
                    f"{where}: sampler output has {values.size} values, expected {len(times)} keys x {per_key}"
                )
            shape = (len(times), 3, width) if interpolation == "CUBICSPLINE" else (len(times), width)
            if path == "rotation" and not np.all(
                np.linalg.norm(values.reshape(shape), axis=-1)[
                    (slice(None), 1) if interpolation == "CUBICSPLINE" else (slice(None),)
                ]
                > 0
            ):
                raise FarmcoatError(f"{where}: sampler output has a zero rotation quaternion")
            out.append((node, path, _Sampler(times, values.reshape(shape), interpolation, path == "rotation")))
        return out

    def _part_of(self, node: int, where: str) -> _Part:
        for part in self.parts:
            if part.node == node:
                return part
        raise FarmcoatError(f"{where}.target: 'weights' channel on node {node}, which has no mesh in the scene")

    def moves_mesh(self, channels) -> bool:
        """Whether any channel reaches a mesh: its morph weights, a joint of its skin (or a
        joint's ancestor) or, when unskinned, its node or an ancestor."""
        targets = {node for node, path, _ in channels if path != "weights"}
        morphed = {node for node, path, _ in channels if path == "weights"}
        for part in self.parts:
            followers = part.joints if part.joints is not None else [part.node]
            chains = set()
            for n in followers:
                while n != -1:
                    chains.add(int(n))
                    n = self.parent[n]
            if part.node in morphed or chains & targets:
                return True
        return False

    def pose(self, channels=(), t: float = 0.0) -> np.ndarray:
        """Vertices ``(N, 3)`` of all parts at time ``t`` of the given channels (no channels:
        nodes at their stored transforms)."""
        tr, rot, sc = self.rest_t.copy(), self.rest_r.copy(), self.rest_s.copy()
        morph = {}
        for node, path, sampler in channels:
            value = sampler(t)
            if path == "translation":
                tr[node] = value
            elif path == "rotation":
                rot[node] = value
            elif path == "scale":
                sc[node] = value
            else:
                morph[node] = value
        local = trs_matrix(tr, rot, sc)
        for n, m in self.matrix_nodes.items():
            local[n] = m
        world = local.copy()
        for n in self.order:
            if self.parent[n] != -1:
                world[n] = times_columns(world[self.parent[n]], local[n])
        return np.concatenate([self._deform(part, world, morph.get(part.node)) for part in self.parts])

    def bind_pose(self) -> np.ndarray:
        """Vertices with default morph weights, skinned parts unskinned (their stored positions),
        unskinned parts placed by their nodes' stored transforms."""
        posed = self.pose()
        out, start = [], 0
        for part in self.parts:
            p = part.morphed(part.default_weights)
            out.append(p if part.joints is not None else posed[start : start + len(p)])
            start += len(p)
        return np.concatenate(out)

    @staticmethod
    def _deform(part: _Part, world: np.ndarray, weights: np.ndarray | None) -> np.ndarray:
        p = part.morphed(part.default_weights if weights is None else weights)
        if part.joints is None:
            m = world[part.node]
            return times_columns(p, m[:3, :3].T) + m[:3, 3]
        # (Every product here in a fixed order, not BLAS's: the posed body's last bits are the
        # plan's and coats' own, and must be the same on every farm node. The sparse product and
        # einsum below are numpy's and scipy's own loops, the same on any CPU.)
        joint_mats = times_columns(world[part.joints], part.inverse_bind)  # (J, 4, 4)
        per_vertex = (part.skin_weights @ joint_mats[:, :3, :].reshape(len(joint_mats), 12)).reshape(-1, 3, 4)
        return np.einsum("vij,vj->vi", per_vertex[:, :, :3], p) + per_vertex[:, :, 3]


def load_gltf(path, *, animation: str | None = None, rest_frame=None, fps: float = 24.0) -> Body:
    """A body from a .glb/.gltf file (see :func:`_load_gltf`); a malformed document that gets
    past the targeted checks still gives one line naming the file, never another exception."""
    try:
        body = _load_gltf(path, animation=animation, rest_frame=rest_frame, fps=fps)
    except FarmcoatError:
        raise
    except _MALFORMED as exc:
        raise FarmcoatError(f"{path}: glTF: malformed document ({type(exc).__name__}: {_first_line(exc)})") from None
    problem = coordinate_problem(body.rest_vertices, "rest vertices")
    if problem:
        raise FarmcoatError(f"{path}: glTF: {problem}")
    sampler = body._sampler
    if sampler is not None:

        def checked(frame, sampler=sampler):
            try:
                vertices = sampler(frame)
            except FarmcoatError:
                raise
            except _MALFORMED as exc:
                raise FarmcoatError(
                    f"{path}: frame {frame:g}: cannot pose ({type(exc).__name__}: {_first_line(exc)})"
                ) from None
            problem = coordinate_problem(vertices, "posed vertices")
            if problem:
                raise FarmcoatError(f"{path}: frame {frame:g}: {problem}")
            return vertices

        body._sampler = checked
    return body


def gltf_texcoords(path) -> np.ndarray | None:
    """``(F, 3, 2)`` texture coordinates (``TEXCOORD_0``, v up) of each corner of the body's
    triangles, in :func:`load_gltf`'s face order; None unless every primitive has them."""
    try:
        scene = GltfScene(path)
        return None if scene.uv is None else scene.uv[scene.faces]
    except FarmcoatError:
        raise
    except _MALFORMED as exc:
        raise FarmcoatError(f"{path}: glTF: malformed document ({type(exc).__name__}: {_first_line(exc)})") from None


def _load_gltf(path, *, animation: str | None = None, rest_frame=None, fps: float = 24.0) -> Body:
    """A body from a .glb/.gltf file.

    ``animation`` names the animation to play (default: the first, if any; without animations
    the body is static, posed by the stored node transforms). Frame ``f`` is time ``f / fps``
    seconds; ``frame_range`` is the whole frames inside the animation's keys. ``rest_vertices``
    is the bind pose, or the pose at ``rest_frame`` when given.
    """
    scene = GltfScene(path)
    names = scene.animation_names
    if animation is None:
        index = 0 if names else None
    elif animation in names:
        index = names.index(animation)
    else:
        raise FarmcoatError(
            f"{scene.path}: animation: no animation named {animation!r} "
            f"(available: {', '.join(map(repr, names)) or 'none'})"
        )
    if not fps > 0:
        raise FarmcoatError(f"{scene.path}: fps: {fps} must be positive")
    if index is None:
        still = scene.pose()
        body = Body(scene.path, scene.faces, scene.bind_pose(), None, lambda frame: still)
    else:
        channels = scene.channels(index)
        if channels and not scene.moves_mesh(channels):
            moved = sorted({node for node, _, _ in channels})
            reason = (
                "no mesh has a skin" if all(p.joints is None for p in scene.parts) else "none of them is a skin joint"
            )
            raise FarmcoatError(
                f"{scene.path}: animation {names[index]!r}: moves nodes {moved} but no mesh "
                f"follows them ({reason}, and no mesh node is below them)"
            )
        times = np.concatenate([s.times for _, _, s in channels]) if channels else np.zeros(1)
        # The tolerance absorbs float32 key times (k / fps is rarely exact); time is clamped anyway.
        first = int(np.ceil(times.min() * fps - 1e-4))
        last = max(first, int(np.floor(times.max() * fps + 1e-4)))
        body = Body(
            scene.path, scene.faces, scene.bind_pose(), (first, last), lambda frame: scene.pose(channels, frame / fps)
        )
    if rest_frame is not None:
        body.rest_vertices = body.vertices_at(rest_frame)
    return body
