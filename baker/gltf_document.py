"""glTF 2.0 container reading: the JSON, its buffers, typed accessors and images.

trimesh reads glTF too, but it drops what a lightmap baker needs (TEXCOORD_1, triangle fans,
EXT_mesh_gpu_instancing, the nodes that carry lights), so the document is read here and every
accessor is decoded to a numpy array exactly as the specification lays it out.
"""

from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from .errors import SceneError

_GLB_MAGIC = b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942

_COMPONENT_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_TYPE_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
# KHR_mesh_quantization needs nothing of its own: its integer attributes are decoded as
# normalized or plain integers like any accessor. EXT_meshopt_compression's buffer views are
# decoded by meshoptimizer's own decoder (the `meshopt` package) when first read.
_MESHOPT = "EXT_meshopt_compression"


@dataclass(frozen=True)
class GltfDocument:
    """A parsed glTF asset: `gltf` is the JSON, `buffers` the bytes of every buffer."""

    path: Path
    gltf: dict
    buffers: tuple[bytes, ...]
    _decoded_views: dict = field(default_factory=dict, repr=False, compare=False)  # meshopt views, decoded

    def get(self, key: str) -> list:
        return self.gltf.get(key, [])

    def accessor(self, index: int) -> np.ndarray:
        """Decode accessor `index` to an array of shape (count, width) (or (count,) for SCALAR).

        Normalized integers become float32 in [0, 1] or [-1, 1]; sparse accessors are applied.
        """
        accessors = self.get("accessors")
        if not 0 <= index < len(accessors):
            raise SceneError(f"{self.path.name}: accessor {index} does not exist")
        acc = accessors[index]
        try:
            dtype = np.dtype(_COMPONENT_DTYPES[acc["componentType"]])
            width = _TYPE_WIDTHS[acc["type"]]
            count = int(acc["count"])
        except KeyError as exc:
            raise SceneError(f"{self.path.name}: accessor {index} has a bad or missing {exc}") from None
        if "bufferView" in acc:
            values = self._read_view(acc["bufferView"], acc.get("byteOffset", 0), dtype, width, count, index)
        else:
            values = np.zeros((count, width), dtype=dtype)
        if "sparse" in acc:
            values = self._apply_sparse(acc["sparse"], values, dtype, width, index)
        if acc.get("normalized", False) and dtype.kind in "iu":
            values = _normalize(values)
        return values[:, 0] if width == 1 else values

    def view_bytes(self, view_index: int) -> memoryview:
        """The bytes of buffer view `view_index` (decoded where EXT_meshopt_compression holds them)."""
        views = self.get("bufferViews")
        if not 0 <= view_index < len(views):
            raise SceneError(f"{self.path.name}: bufferView {view_index} does not exist")
        view = views[view_index]
        meshopt = view.get("extensions", {}).get(_MESHOPT)
        if meshopt is not None:
            if view_index not in self._decoded_views:
                self._decoded_views[view_index] = self._decode_meshopt(view_index, meshopt)
            return memoryview(self._decoded_views[view_index])
        return self._slice(view.get("buffer", 0), view.get("byteOffset", 0), view["byteLength"],
                           f"bufferView {view_index}")

    def _slice(self, buffer: int, start: int, length: int, what: str) -> memoryview:
        data = self._buffer(buffer)
        end = start + length
        if end > len(data):
            raise SceneError(
                f"{self.path.name}: {what} runs past the end of its buffer "
                f"({end} > {len(data)} bytes): the file is truncated"
            )
        return memoryview(data)[start:end]

    def _decode_meshopt(self, view_index: int, ext: dict) -> bytes:
        """The plain bytes of an EXT_meshopt_compression buffer view."""
        what = f"bufferView {view_index} (EXT_meshopt_compression)"
        try:
            import meshopt
        except ImportError:
            raise SceneError(f"{self.path.name}: {what} needs the meshopt package (pip install meshopt)") from None
        try:
            count, stride = int(ext["count"]), int(ext["byteStride"])
            compressed = self._slice(ext.get("buffer", 0), ext.get("byteOffset", 0), ext["byteLength"], what)
            decoded = meshopt.decode_gltf_buffer(bytes(compressed), count, stride, ext.get("mode", "ATTRIBUTES"),
                                                 ext.get("filter", "NONE"))
        except KeyError as exc:
            raise SceneError(f"{self.path.name}: {what} has no {exc}") from None
        except (ValueError, RuntimeError) as exc:  # the decoder's checks and corrupt data
            raise SceneError(f"{self.path.name}: {what} does not decode ({exc})") from None
        return np.ascontiguousarray(decoded).tobytes()

    def image_bytes(self, image_index: int) -> bytes:
        """The encoded bytes (PNG, JPEG, ...) of image `image_index`."""
        image = self.get("images")[image_index]
        if "bufferView" in image:
            return bytes(self.view_bytes(image["bufferView"]))
        if "uri" in image:
            return _read_uri(image["uri"], self.path.parent, f"image {image_index}")
        raise SceneError(f"{self.path.name}: image {image_index} has neither uri nor bufferView")

    def _buffer(self, index: int) -> bytes:
        if not 0 <= index < len(self.buffers):
            raise SceneError(f"{self.path.name}: buffer {index} does not exist")
        return self.buffers[index]

    def _read_view(self, view_index, offset, dtype, width, count, acc_index) -> np.ndarray:
        views = self.get("bufferViews")
        if not 0 <= view_index < len(views):
            raise SceneError(f"{self.path.name}: accessor {acc_index} names missing bufferView {view_index}")
        view = views[view_index]
        data = self.view_bytes(view_index)
        elem = dtype.itemsize * width
        stride = view.get("byteStride", 0) or elem
        needed = offset + (stride * (count - 1) + elem if count else 0)
        if needed > len(data):
            raise SceneError(
                f"{self.path.name}: accessor {acc_index} needs {needed} bytes of bufferView {view_index} but it "
                f"holds {len(data)}: the file is truncated or malformed"
            )
        raw = np.frombuffer(data, dtype=np.uint8, count=needed - offset if count else 0, offset=offset)
        if stride == elem:
            return raw.view(dtype).reshape(count, width).copy()
        rows = np.lib.stride_tricks.as_strided(raw, shape=(count, elem), strides=(stride, 1))
        return np.ascontiguousarray(rows).view(dtype).reshape(count, width)

    def _apply_sparse(self, sparse, values, dtype, width, acc_index) -> np.ndarray:
        n = int(sparse["count"])
        idx_spec, val_spec = sparse["indices"], sparse["values"]
        idx_dtype = np.dtype(_COMPONENT_DTYPES[idx_spec["componentType"]])
        idx = self._read_view(idx_spec["bufferView"], idx_spec.get("byteOffset", 0), idx_dtype, 1, n, acc_index)
        new = self._read_view(val_spec["bufferView"], val_spec.get("byteOffset", 0), dtype, width, n, acc_index)
        idx = idx[:, 0].astype(np.int64)
        if n and (idx.min() < 0 or idx.max() >= len(values)):
            raise SceneError(f"{self.path.name}: sparse accessor {acc_index} indexes outside its range")
        values = values.copy()
        values[idx] = new
        return values


def read_gltf(path: str | Path) -> GltfDocument:
    """Read a `.glb` or `.gltf` file with all its buffers. Raises SceneError on any defect."""
    path = Path(path)
    if not path.exists():
        raise SceneError(f"{path}: no such file")
    if not path.is_file():
        raise SceneError(f"{path}: not a file")
    data = path.read_bytes()
    gltf, bin_chunk = _parse_container(data, path)
    version = str(gltf["asset"].get("version", ""))
    if not version.startswith("2"):
        raise SceneError(f"{path}: glTF version {version or '?'} is not supported (2.0 is)")
    buffers = []
    for i, buf in enumerate(gltf.get("buffers", [])):
        if "uri" not in buf and buf.get("extensions", {}).get(_MESHOPT, {}).get("fallback"):
            buffers.append(b"")  # room for decoded views that no reader needs: they are decoded from another
            continue
        if "uri" in buf:
            blob = _read_uri(buf["uri"], path.parent, f"buffer {i}")
        elif i == 0 and bin_chunk is not None:
            blob = bin_chunk
        else:
            raise SceneError(f"{path}: buffer {i} has no uri and there is no GLB binary chunk")
        if len(blob) < buf.get("byteLength", 0):
            raise SceneError(
                f"{path}: buffer {i} holds {len(blob)} bytes but declares {buf['byteLength']}: "
                "it is truncated"
            )
        buffers.append(blob)
    return GltfDocument(path=path, gltf=gltf, buffers=tuple(buffers))


def parse_gltf_json(data: bytes, path: Path) -> dict:
    """The JSON of a `.glb` or `.gltf` file's bytes, without reading its buffers."""
    return _parse_container(data, path)[0]


def _parse_container(data: bytes, path: Path) -> tuple[dict, bytes | None]:
    """(the glTF JSON, the GLB's binary chunk or None) of a `.glb` or `.gltf` file's bytes."""
    if data[:4] == _GLB_MAGIC:
        gltf, bin_chunk = _parse_glb(data, path)
    else:
        bin_chunk = None
        try:
            gltf = json.loads(data.decode("utf-8-sig"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise SceneError(f"{path}: not a glTF file (neither GLB nor glTF JSON)") from None
    if not isinstance(gltf, dict) or "asset" not in gltf:
        raise SceneError(f"{path}: not a glTF file (no 'asset' object)")
    return gltf, bin_chunk


def _parse_glb(data: bytes, path: Path) -> tuple[dict, bytes | None]:
    if len(data) < 20:
        raise SceneError(f"{path}: truncated GLB ({len(data)} bytes)")
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise SceneError(f"{path}: GLB version {version} is not supported (2 is)")
    if length > len(data):
        raise SceneError(f"{path}: truncated GLB (header says {length} bytes, file has {len(data)})")
    offset, gltf, bin_chunk = 12, None, None
    while offset + 8 <= length:
        chunk_length, chunk_type = struct.unpack_from("<II", data, offset)
        start, end = offset + 8, offset + 8 + chunk_length
        if end > length:
            raise SceneError(f"{path}: truncated GLB (a chunk runs past the end of the file)")
        if chunk_type == _CHUNK_JSON and gltf is None:
            try:
                gltf = json.loads(data[start:end].decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError):
                raise SceneError(f"{path}: the GLB's JSON chunk is not valid JSON") from None
        elif chunk_type == _CHUNK_BIN and bin_chunk is None:
            bin_chunk = data[start:end]
        offset = end + (-end % 4)
    if gltf is None:
        raise SceneError(f"{path}: GLB without a JSON chunk")
    return gltf, bin_chunk


def _read_uri(uri: str, base: Path, what: str) -> bytes:
    if uri.startswith("data:"):
        head, _, payload = uri.partition(",")
        try:
            return base64.b64decode(payload) if head.endswith(";base64") else unquote(payload).encode()
        except ValueError:
            raise SceneError(f"{what}: malformed data URI") from None
    target = base / unquote(uri)
    if not target.is_file():
        raise SceneError(f"{what}: file '{unquote(uri)}' is missing beside the asset")
    return target.read_bytes()


def _normalize(values: np.ndarray) -> np.ndarray:
    info = np.iinfo(values.dtype)
    scaled = values.astype(np.float32) / np.float32(info.max)
    return np.maximum(scaled, -1.0) if info.min < 0 else scaled
