"""Writing GLB files: a binary buffer builder and an atomic GLB writer.

Used by the baked-asset export, by `tools/make_assets.py` and by the tests' scene builders, so
every glTF file baker makes goes through one writer.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from .atomic import atomic_write_bytes

_COMPONENT_TYPES = {
    np.dtype(np.int8): 5120,
    np.dtype(np.uint8): 5121,
    np.dtype(np.int16): 5122,
    np.dtype(np.uint16): 5123,
    np.dtype(np.uint32): 5125,
    np.dtype(np.float32): 5126,
}
_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963


class GlbBuilder:
    """Collects bufferViews and accessors of one binary buffer for a glTF JSON document."""

    def __init__(self, gltf: dict):
        self.gltf = gltf
        self.data = bytearray()
        gltf.setdefault("bufferViews", [])
        gltf.setdefault("accessors", [])

    def add_view(self, blob: bytes, target: int | None = None) -> int:
        """Append raw bytes as a bufferView (4-byte aligned); return its index."""
        self.data.extend(b"\0" * (-len(self.data) % 4))
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(blob)}
        if target is not None:
            view["target"] = target
        self.data.extend(blob)
        self.gltf["bufferViews"].append(view)
        return len(self.gltf["bufferViews"]) - 1

    def add_accessor(self, array: np.ndarray, target: int | None = ARRAY_BUFFER,
                     normalized: bool = False, with_bounds: bool = False) -> int:
        """Append an (N,) or (N, k) array as a tightly packed accessor; return its index.

        float64 is stored as float32 and int64 as uint32, glTF's widest types.
        """
        array = np.asarray(array)
        if array.dtype == np.float64:
            array = array.astype(np.float32)
        elif array.dtype.kind in "iu" and array.dtype.itemsize > 4:
            array = array.astype(np.uint32)
        array = np.ascontiguousarray(array)
        width = 1 if array.ndim == 1 else array.shape[1]
        accessor = {
            "bufferView": self.add_view(array.tobytes(), target),
            "componentType": _COMPONENT_TYPES[array.dtype],
            "count": int(array.shape[0]),
            "type": _TYPES[width],
        }
        if normalized:
            accessor["normalized"] = True
        if with_bounds and len(array):
            flat = array.reshape(len(array), -1)
            accessor["min"] = flat.min(0).tolist()
            accessor["max"] = flat.max(0).tolist()
        self.gltf["accessors"].append(accessor)
        return len(self.gltf["accessors"]) - 1

    def glb_bytes(self) -> bytes:
        """The whole document as GLB 2.0: header, JSON chunk, BIN chunk."""
        gltf = dict(self.gltf)
        if self.data:  # the GLB's own buffer first; any others (such as meshopt's fallback) after it
            gltf["buffers"] = [{"byteLength": len(self.data)}] + list(gltf.get("buffers", []))[1:]
        else:
            gltf.pop("buffers", None)
            gltf.pop("bufferViews", None)
        text = json.dumps(gltf, separators=(",", ":")).encode("utf-8")
        text += b" " * (-len(text) % 4)
        binary = bytes(self.data) + b"\0" * (-len(self.data) % 4)
        chunks = struct.pack("<II", len(text), 0x4E4F534A) + text
        if binary:
            chunks += struct.pack("<II", len(binary), 0x004E4942) + binary
        return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks

    def write(self, path: str | Path) -> None:
        atomic_write_bytes(path, self.glb_bytes())
