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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib
import scipy.sparse

from farmcoat.animation.body import Body
from farmcoat.animation.transforms import slerp, trs_matrix
from farmcoat.errors import FarmcoatError

_DTYPE = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_PATH_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}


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
            return out / np.linalg.norm(out)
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


class GltfScene:
    """A parsed glTF file: its node hierarchy, mesh parts and animations, ready to pose."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise FarmcoatError(f"{self.path}: glTF: file not found")
        try:
            self.gltf = pygltflib.GLTF2().load(str(self.path))
        except Exception as exc:  # pygltflib raises many types for malformed files
            raise FarmcoatError(f"{self.path}: glTF: cannot parse ({type(exc).__name__}: {exc})") from None
        if self.gltf is None:
            raise FarmcoatError(f"{self.path}: glTF: no JSON chunk")
        self._buffers = [self._buffer(i, b) for i, b in enumerate(self.gltf.buffers)]
        self._hierarchy()
        built = [self._part(n) for n in self.scene_nodes if self.gltf.nodes[n].mesh is not None]
        if not built:
            raise FarmcoatError(f"{self.path}: meshes: the scene has no mesh node")
        self.parts = [part for part, _ in built]
        offsets = np.cumsum([0] + [len(p.positions) for p in self.parts])
        self.faces = np.concatenate([faces + o for (_, faces), o in zip(built, offsets)])
        if len(self.faces) == 0:
            raise FarmcoatError(f"{self.path}: meshes: has no faces")
        self.animation_names = [a.name or f"animation_{i}" for i, a in enumerate(self.gltf.animations)]

    # -- file structure -------------------------------------------------------------------------

    def _buffer(self, index: int, buffer) -> bytes:
        where = f"{self.path}: buffers[{index}]"
        if buffer.uri is None:
            blob = self.gltf.binary_blob()
            if blob is None:
                raise FarmcoatError(f"{where}: no uri and no GLB binary chunk")
            return bytes(blob)
        if buffer.uri.startswith("data:"):
            header, _, payload = buffer.uri.partition(",")
            try:
                if not header.endswith(";base64"):
                    raise ValueError
                return base64.b64decode(payload, validate=True)
            except ValueError:
                raise FarmcoatError(f"{where}: uri: not a base64 data URI") from None
        file = self.path.parent / urllib.parse.unquote(buffer.uri)
        if not file.is_file():
            raise FarmcoatError(f"{where}: uri: buffer file {file} not found")
        return file.read_bytes()

    def _view(self, view_index, byte_offset, dtype: np.dtype, count: int, width: int, where: str):
        """``(count, width)`` elements of ``dtype`` read from a bufferView (respecting its stride)."""
        try:
            view = self.gltf.bufferViews[view_index]
            data = self._buffers[view.buffer]
        except (IndexError, TypeError):
            raise FarmcoatError(f"{where}: bufferView {view_index} does not exist") from None
        element = dtype.itemsize * width
        stride = view.byteStride or element
        start = (view.byteOffset or 0) + (byte_offset or 0)
        need = stride * (count - 1) + element if count else 0
        if (byte_offset or 0) + need > view.byteLength or start + need > len(data):
            raise FarmcoatError(f"{where}: reads past the end of bufferView {view_index}")
        if count == 0:
            return np.zeros((0, width), dtype)
        return np.ndarray((count, width), dtype, data, start, (stride, dtype.itemsize)).copy()

    def accessor(self, index: int) -> np.ndarray:
        """Accessor ``index`` as ``(count, width)`` (``(count, 4, 4)`` for MAT4): float64 for float
        or normalized components, int64 otherwise; sparse substitutions applied."""
        where = f"{self.path}: accessors[{index}]"
        try:
            acc = self.gltf.accessors[index]
        except (IndexError, TypeError):
            raise FarmcoatError(f"{where}: does not exist") from None
        if acc.componentType not in _DTYPE or acc.type not in _WIDTH:
            raise FarmcoatError(f"{where}: unsupported componentType {acc.componentType} / type {acc.type}")
        dtype, width = np.dtype(_DTYPE[acc.componentType]), _WIDTH[acc.type]
        if acc.bufferView is None:
            raw = np.zeros((acc.count, width), dtype)
        else:
            raw = self._view(acc.bufferView, acc.byteOffset, dtype, acc.count, width, where)
        if acc.sparse is not None and acc.sparse.count:
            sp = acc.sparse
            rows = self._view(
                sp.indices.bufferView, sp.indices.byteOffset, np.dtype(_DTYPE[sp.indices.componentType]),
                sp.count, 1, where + ".sparse.indices",
            ).ravel()
            if rows.max() >= acc.count:
                raise FarmcoatError(f"{where}: sparse index {rows.max()} >= count {acc.count}")
            raw[rows] = self._view(sp.values.bufferView, sp.values.byteOffset, dtype, sp.count, width,
                                   where + ".sparse.values")
        if acc.componentType == 5126:
            out = raw.astype(np.float64)
        elif acc.normalized:
            out = np.maximum(raw / _NORM[acc.componentType], -1.0)
        else:
            out = raw.astype(np.int64)
        if acc.type == "MAT4":
            out = out.reshape(-1, 4, 4).transpose(0, 2, 1)
        return out

    def _hierarchy(self) -> None:
        """Parents, all nodes parent-first, the scene's nodes, every node's rest local transform."""
        nodes = self.gltf.nodes
        self.parent = np.full(len(nodes), -1)
        for i, node in enumerate(nodes):
            for c in node.children or []:
                if not 0 <= c < len(nodes) or self.parent[c] != -1 or c == i:
                    raise FarmcoatError(f"{self.path}: nodes[{i}].children: bad or shared child {c}")
                self.parent[c] = i
        self.order = self._descendants([i for i in range(len(nodes)) if self.parent[i] == -1])
        if len(self.order) != len(nodes):
            raise FarmcoatError(f"{self.path}: nodes: the hierarchy has a cycle")
        if self.gltf.scenes:
            scene = self.gltf.scenes[self.gltf.scene or 0]
            if any(not 0 <= r < len(nodes) for r in scene.nodes or []):
                raise FarmcoatError(f"{self.path}: scenes[{self.gltf.scene or 0}].nodes: bad node index")
            self.scene_nodes = self._descendants(list(scene.nodes or []))
        else:
            self.scene_nodes = self.order
        self.rest_t = np.array([n.translation or [0.0, 0.0, 0.0] for n in nodes], dtype=np.float64).reshape(-1, 3)
        self.rest_r = np.array([n.rotation or [0.0, 0.0, 0.0, 1.0] for n in nodes], dtype=np.float64).reshape(-1, 4)
        self.rest_s = np.array([n.scale or [1.0, 1.0, 1.0] for n in nodes], dtype=np.float64).reshape(-1, 3)
        self.matrix_nodes = {i: np.array(n.matrix, dtype=np.float64).reshape(4, 4).T
                             for i, n in enumerate(nodes) if n.matrix is not None}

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
        try:
            mesh = self.gltf.meshes[node.mesh]
        except IndexError:
            raise FarmcoatError(f"{where}.mesh: mesh {node.mesh} does not exist") from None
        if not mesh.primitives:
            raise FarmcoatError(f"{self.path}: meshes[{node.mesh}].primitives: empty")
        positions, faces, deltas, joints, weights, offset = [], [], [], [], [], 0
        n_targets = None
        for p, prim in enumerate(mesh.primitives):
            pw = f"{self.path}: meshes[{node.mesh}].primitives[{p}]"
            if prim.mode not in (None, pygltflib.TRIANGLES):
                raise FarmcoatError(f"{pw}.mode: {prim.mode} is not TRIANGLES (4)")
            if _attribute(prim.attributes, "POSITION") is None:
                raise FarmcoatError(f"{pw}.attributes: no POSITION")
            pos = self.accessor(_attribute(prim.attributes, "POSITION"))
            if prim.indices is None:
                tri = np.arange(len(pos))
            else:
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
                        raise FarmcoatError(f"{pw}.targets[{k}].POSITION: shape {delta.shape} is not "
                                            f"the POSITION shape {pos.shape}")
                    deltas[-1][k] = delta
            if node.skin is not None:
                joints.append(self._skin_sets(prim.attributes, "JOINTS", pw))
                weights.append(self._skin_sets(prim.attributes, "WEIGHTS", pw))
                if joints[-1].shape != weights[-1].shape or len(joints[-1]) != len(pos):
                    raise FarmcoatError(f"{pw}.attributes: JOINTS_n and WEIGHTS_n sets do not match")
            positions.append(pos)
            faces.append(tri.reshape(-1, 3) + offset)
            offset += len(pos)
        positions, faces, deltas = np.concatenate(positions), np.concatenate(faces), np.concatenate(deltas, axis=1)
        node_weights = self._json["nodes"][n].get("weights") if len(deltas) else None
        defaults = node_weights or mesh.weights or [0.0] * len(deltas)
        if len(defaults) != len(deltas):
            raise FarmcoatError(f"{where}.weights: {len(defaults)} default weights for {len(deltas)} morph targets")
        part = _Part(n, positions, deltas, np.array(defaults, dtype=np.float64))
        if node.skin is not None:
            self._attach_skin(part, node.skin, np.concatenate(joints), np.concatenate(weights))
        return part, faces

    @functools.cached_property
    def _json(self) -> dict:
        """The raw JSON, for the fields pygltflib drops (a node's morph ``weights``)."""
        data = self.path.read_bytes()
        if data[:4] == b"glTF":
            (length,) = struct.unpack("<I", data[12:16])
            data = data[20:20 + length]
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
                raise FarmcoatError(f"{where}.inverseBindMatrices: {len(part.inverse_bind)} matrices "
                                    f"for {len(part.joints)} joints")
        used = weights != 0
        if np.any(joints[used] >= len(part.joints)):
            raise FarmcoatError(f"{where}: a vertex weights joint {joints[used].max()}, the skin has "
                                f"{len(part.joints)} joints")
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
            if not 0 <= node < len(self.gltf.nodes):
                raise FarmcoatError(f"{where}.target.node: node {node} does not exist")
            if node in self.matrix_nodes and path != "weights":
                raise FarmcoatError(f"{where}.target: node {node} has a matrix, which cannot be animated")
            try:
                sampler = anim.samplers[channel.sampler]
            except (IndexError, TypeError):
                raise FarmcoatError(f"{where}.sampler: sampler {channel.sampler} does not exist") from None
            interpolation = sampler.interpolation or "LINEAR"
            if interpolation not in ("LINEAR", "STEP", "CUBICSPLINE"):
                raise FarmcoatError(f"{where}: interpolation {interpolation!r} is not LINEAR, STEP or CUBICSPLINE")
            times = self.accessor(sampler.input).ravel().astype(np.float64)
            if len(times) == 0 or np.any(np.diff(times) <= 0):
                raise FarmcoatError(f"{where}: sampler input times are empty or not increasing")
            values = self.accessor(sampler.output)
            width = _PATH_WIDTH.get(path) or len(self._part_of(node, where).default_weights)
            if width == 0:
                raise FarmcoatError(f"{where}.target: 'weights' channel on node {node}, whose mesh has no "
                                    "morph targets")
            per_key = 3 * width if interpolation == "CUBICSPLINE" else width
            if values.size != len(times) * per_key:
                raise FarmcoatError(f"{where}: sampler output has {values.size} values, expected "
                                    f"{len(times)} keys x {per_key}")
            shape = (len(times), 3, width) if interpolation == "CUBICSPLINE" else (len(times), width)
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
                world[n] = world[self.parent[n]] @ local[n]
        return np.concatenate([self._deform(part, world, morph.get(part.node)) for part in self.parts])

    def bind_pose(self) -> np.ndarray:
        """Vertices with default morph weights, skinned parts unskinned (their stored positions),
        unskinned parts placed by their nodes' stored transforms."""
        posed = self.pose()
        out, start = [], 0
        for part in self.parts:
            p = part.positions + np.tensordot(part.default_weights, part.deltas, axes=1)
            out.append(p if part.joints is not None else posed[start:start + len(p)])
            start += len(p)
        return np.concatenate(out)

    @staticmethod
    def _deform(part: _Part, world: np.ndarray, weights: np.ndarray | None) -> np.ndarray:
        w = part.default_weights if weights is None else weights
        p = part.positions + np.tensordot(w, part.deltas, axes=1)
        if part.joints is None:
            m = world[part.node]
            return p @ m[:3, :3].T + m[:3, 3]
        joint_mats = world[part.joints] @ part.inverse_bind  # (J, 4, 4)
        per_vertex = (part.skin_weights @ joint_mats[:, :3, :].reshape(len(joint_mats), 12)).reshape(-1, 3, 4)
        return np.einsum("vij,vj->vi", per_vertex[:, :, :3], p) + per_vertex[:, :, 3]


def load_gltf(path, *, animation: str | None = None, rest_frame=None, fps: float = 24.0) -> Body:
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
        raise FarmcoatError(f"{scene.path}: animation: no animation named {animation!r} "
                            f"(available: {', '.join(map(repr, names)) or 'none'})")
    if not fps > 0:
        raise FarmcoatError(f"{scene.path}: fps: {fps} must be positive")
    if index is None:
        still = scene.pose()
        body = Body(scene.path, scene.faces, scene.bind_pose(), None, lambda frame: still)
    else:
        channels = scene.channels(index)
        if channels and not scene.moves_mesh(channels):
            moved = sorted({node for node, _, _ in channels})
            reason = ("no mesh has a skin" if all(p.joints is None for p in scene.parts)
                      else "none of them is a skin joint")
            raise FarmcoatError(f"{scene.path}: animation {names[index]!r}: moves nodes {moved} but no mesh "
                                f"follows them ({reason}, and no mesh node is below them)")
        times = np.concatenate([s.times for _, _, s in channels]) if channels else np.zeros(1)
        # The tolerance absorbs float32 key times (k / fps is rarely exact); time is clamped anyway.
        first = int(np.ceil(times.min() * fps - 1e-4))
        last = max(first, int(np.floor(times.max() * fps + 1e-4)))
        body = Body(scene.path, scene.faces, scene.bind_pose(), (first, last),
                    lambda frame: scene.pose(channels, frame / fps))
    if rest_frame is not None:
        body.rest_vertices = body.vertices_at(rest_frame)
    return body
