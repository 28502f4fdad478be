"""Writing glTF: numpy arrays become accessors in one packed buffer, saved as .glb or .gltf."""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np
import pygltflib

from farmcoat.fileio import atomic_path, atomic_write_text

_COMPONENT = {
    np.dtype(np.int8): pygltflib.BYTE,
    np.dtype(np.uint8): pygltflib.UNSIGNED_BYTE,
    np.dtype(np.int16): pygltflib.SHORT,
    np.dtype(np.uint16): pygltflib.UNSIGNED_SHORT,
    np.dtype(np.uint32): pygltflib.UNSIGNED_INT,
    np.dtype(np.float32): pygltflib.FLOAT,
}
_TYPE = {1: pygltflib.SCALAR, 2: pygltflib.VEC2, 3: pygltflib.VEC3, 4: pygltflib.VEC4, 16: pygltflib.MAT4}


class GlbBuilder:
    """Collects a :class:`pygltflib.GLTF2` document and its binary data.

    Fill ``gltf`` (nodes, meshes, skins, animations...) with pygltflib objects and get the
    accessor indices they refer to from :meth:`add`; :meth:`save` writes the file.
    """

    def __init__(self, generator: str = "farmcoat"):
        self.gltf = pygltflib.GLTF2(asset=pygltflib.Asset(generator=generator, version="2.0"))
        self._blob = bytearray()

    def add(self, array, *, target: int | None = None, bounds: bool = False, normalized: bool = False) -> int:
        """Append ``array`` as a new accessor and return its index.

        ``array`` is ``(n,)`` (SCALAR), ``(n, k)`` for k in 2, 3, 4 (VECk) or ``(n, 4, 4)`` (MAT4,
        given as ordinary row-major matrices; stored column-major as glTF wants). Its dtype picks
        the component type (float32, int8/uint8, int16/uint16, uint32). ``bounds`` writes min/max,
        which glTF requires for POSITION and animation inputs; ``target`` is the bufferView target.
        """
        array = np.asarray(array)
        if array.ndim == 3:
            array = array.transpose(0, 2, 1).reshape(len(array), 16)
        width = 1 if array.ndim == 1 else array.shape[1]
        data = np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<"))
        self._blob += b"\0" * (-len(self._blob) % 4)
        view = pygltflib.BufferView(buffer=0, byteOffset=len(self._blob), byteLength=data.nbytes, target=target)
        self._blob += data.tobytes()
        self.gltf.bufferViews.append(view)
        accessor = pygltflib.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1,
            componentType=_COMPONENT[data.dtype.newbyteorder("=")],
            normalized=normalized or None,
            count=len(data),
            type=_TYPE[width],
        )
        if bounds:
            flat = data.reshape(len(data), width).astype(np.float64)
            accessor.min = flat.min(axis=0).tolist()
            accessor.max = flat.max(axis=0).tolist()
        self.gltf.accessors.append(accessor)
        return len(self.gltf.accessors) - 1

    def save(self, path) -> None:
        """Write the document atomically: a ``.gltf`` path gets JSON with the buffer embedded as a
        data URI, anything else one binary ``.glb``."""
        if Path(path).suffix.lower() == ".gltf":
            uri = pygltflib.DATA_URI_HEADER + base64.b64encode(bytes(self._blob)).decode("ascii")
            self.gltf.buffers = [pygltflib.Buffer(byteLength=len(self._blob), uri=uri)]
            atomic_write_text(path, self.gltf.gltf_to_json())
            return
        self.gltf.buffers = [pygltflib.Buffer(byteLength=len(self._blob))]
        self.gltf.set_binary_blob(bytes(self._blob))
        with atomic_path(path, suffix=".glb") as tmp:
            self.gltf.save_binary(str(tmp))
