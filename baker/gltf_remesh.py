"""The baked asset's meshes: every placed primitive re-indexed through the atlas's vertex split.

Each placement of a primitive gets its own mesh with TEXCOORD_1 set to its lightmap UVs, and
TEXCOORD_0 where it had none (the lightmap UVs serve: glTF numbers texture coordinates from 0).
Placements of one primitive share one split, refined across them, so positions, normals and
indices are written once; every distinct array is written once. An asset's own TEXCOORD_1 that
the unwrap replaced moves up to TEXCOORD_2 (and TEXCOORD_n to n + 1), and the material textures
that read them follow. EXT_mesh_gpu_instancing instances become child nodes.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass

import numpy as np

from .gltf_write import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GlbBuilder
from .scene import Scene, primitive_attributes
from .unwrap import Atlas

# Vertex attributes glTF allows as float32 (JOINTS_n are integers and keep their type).
_FLOAT_SEMANTICS = ("POSITION", "NORMAL", "TANGENT", "TEXCOORD_", "COLOR_", "WEIGHTS_")


def shift_own_uv1(gltf: dict) -> bool:
    """Make room for the lightmap at TEXCOORD_1 where the asset has its own: materials that
    read TEXCOORD_n, n >= 1, read n + 1 (the primitives' sets move alike in `remesh`)."""
    has_uv1 = any("TEXCOORD_1" in prim.get("attributes", {})
                  for mesh in gltf.get("meshes", []) for prim in mesh.get("primitives", []))
    if not has_uv1:
        return False

    def retarget(value):
        if isinstance(value, dict):
            if isinstance(value.get("index"), int) and value.get("texCoord", 0) >= 1:
                value["texCoord"] += 1
            for key, child in value.items():
                # KHR_texture_transform's own texCoord overrides its textureInfo's: it moves too.
                if key == "KHR_texture_transform" and isinstance(child, dict) and child.get("texCoord", 0) >= 1:
                    child["texCoord"] += 1
                elif key != "extras":
                    retarget(child)
        elif isinstance(value, list):
            for child in value:
                retarget(child)

    retarget(gltf.get("materials", []))
    return True


def remesh(scene: Scene, atlas: Atlas, gltf: dict, builder: GlbBuilder, shift_uv: bool) -> list[tuple[dict, int]]:
    """Give every placed node its own mesh of re-indexed primitives; return the baked ones,
    each with the atlas page it reads (a placement whose charts lie on several pages becomes a
    primitive per page)."""
    doc = scene.document
    placed = {(inst.node, inst.gpu_instance, inst.primitive): i for i, inst in enumerate(scene.instances)}
    splits = shared_splits(scene, atlas)
    writer = _AttributeWriter(doc, builder)
    meshes = gltf.setdefault("meshes", [])
    new_meshes: dict[tuple[int, int], int] = {}  # (node, gpu instance) -> mesh index
    baked = []
    for node, gpu in sorted({(node, gpu) for node, gpu, _ in placed}):
        source_mesh = doc.get("meshes")[doc.get("nodes")[node]["mesh"]]
        mesh = {k: copy.deepcopy(v) for k, v in source_mesh.items() if k != "primitives"}
        mesh["primitives"] = []
        for p, prim in enumerate(source_mesh["primitives"]):
            if (node, gpu, p) not in placed:  # points, lines, or all-degenerate: kept as they were
                mesh["primitives"].append(copy.deepcopy(prim))
                continue
            i = placed[(node, gpu, p)]
            page = atlas.instances[i].page
            page = np.zeros(len(splits[i].triangles), np.int64) if page is None else page
            for k in np.unique(page):
                faces = None if len(np.unique(page)) == 1 else np.flatnonzero(page == k)
                new = writer.primitive(prim, scene.instances[i], splits[i], shift_uv, faces)
                mesh["primitives"].append(new)
                baked.append((new, int(k)))
        meshes.append(mesh)
        new_meshes[(node, gpu)] = len(meshes) - 1
    nodes = gltf["nodes"]
    for (node, gpu), mesh_index in new_meshes.items():
        if gpu < 0:
            nodes[node]["mesh"] = mesh_index
    _expand_gpu_instances(doc, nodes, new_meshes)
    return baked


@dataclass(frozen=True)
class SharedSplit:
    """One vertex split for every placement of a primitive, and each placement's lightmap UVs.

    The atlas splits each placement's vertices at its own seams; corners that share a vertex in
    every placement share one here (the placements' splits refined together), so positions,
    normals and indices are written once and only TEXCOORD_1 once per placement."""

    vertex_source: np.ndarray  # (V',) int64 the input vertex each written vertex copies
    triangles: np.ndarray  # (F, 3) int64 into the V' vertices, in the file's winding
    uv: np.ndarray  # (V', 2) float64 this placement's lightmap uv


def shared_splits(scene: Scene, atlas: Atlas) -> list[SharedSplit]:
    """A SharedSplit for each scene instance (parallel to scene.instances)."""
    groups: dict[tuple, list[int]] = {}
    file_triangles = [inst.triangles[:, [0, 2, 1]] if inst.mirrored else inst.triangles for inst in scene.instances]
    meshes = scene.document.get("meshes")
    for i, inst in enumerate(scene.instances):
        prim = meshes[inst.mesh]["primitives"][inst.primitive]
        # Primitives of different meshes may read the same accessors: the same geometry.
        data = json.dumps({k: prim.get(k) for k in ("attributes", "indices", "targets", "mode")} |
                          {"draco": prim.get("extensions", {}).get("KHR_draco_mesh_compression")}, sort_keys=True)
        groups.setdefault((data, _digest(file_triangles[i])), []).append(i)
    out: list[SharedSplit | None] = [None] * len(scene.instances)
    for members in groups.values():
        corners = []  # each placement's split vertex at every corner, in the file's winding
        for i in members:
            triangles = atlas.instances[i].triangles
            corners.append((triangles[:, [0, 2, 1]] if scene.instances[i].mirrored else triangles).reshape(-1))
        unique, inverse = np.unique(np.stack(corners, axis=1), axis=0, return_inverse=True)
        triangles = inverse.reshape(-1, 3)
        vertex_source = atlas.instances[members[0]].vertex_source[unique[:, 0]]
        for column, i in enumerate(members):
            out[i] = SharedSplit(vertex_source, triangles, atlas.instances[i].uv[unique[:, column]])
    return out


class _AttributeWriter:
    """Writes re-indexed vertex attributes: every distinct array once (placements that share
    a split share all but their UVs, and meshes whose data is equal share it too)."""

    def __init__(self, doc, builder: GlbBuilder):
        self.doc, self.builder = doc, builder
        self.written: dict[tuple, int] = {}

    def primitive(self, prim: dict, inst, split: SharedSplit, shift_uv: bool, faces=None) -> dict:
        """The baked primitive of a placement: every attribute re-indexed, its lightmap UVs, and
        the triangles `faces` ((n,) rows of split.triangles; None: all)."""
        where = f"{self.doc.path.name}: mesh {inst.mesh} primitive {inst.primitive}"
        draco = "KHR_draco_mesh_compression" in prim.get("extensions", {})
        attributes = primitive_attributes(self.doc, prim, where)
        attributes.pop("indices", None)
        out = {k: copy.deepcopy(v) for k, v in prim.items()
               if k not in ("attributes", "indices", "targets", "extensions")}
        extensions = {k: copy.deepcopy(v) for k, v in prim.get("extensions", {}).items()
                      if k != "KHR_draco_mesh_compression"}
        if extensions:
            out["extensions"] = extensions
        source = split.vertex_source
        # The split keeps every vertex in its place (the asset's own TEXCOORD_1): the input's
        # accessors serve as they are.
        identity = not draco and len(source) == len(inst.positions) and np.array_equal(source, np.arange(len(source)))
        new_attributes = {}
        for name, values in attributes.items():
            target_name = _shifted(name) if shift_uv else name
            fixed = None
            if name == "NORMAL":
                fixed = _unit_normals(np.asarray(values, dtype=np.float64), attributes["POSITION"],
                                      split.triangles, source)
            if identity and fixed is None:
                new_attributes[target_name] = prim["attributes"][name]
                continue
            values = values if fixed is None else fixed
            new_attributes[target_name] = self._vertex_accessor(values, name, source)
        new_attributes["TEXCOORD_1"] = self._accessor(split.uv.astype(np.float32))
        new_attributes.setdefault("TEXCOORD_0", new_attributes["TEXCOORD_1"])
        out["attributes"] = dict(sorted(new_attributes.items()))
        if "targets" in prim:
            out["targets"] = [{name: self._vertex_accessor(self.doc.accessor(index), name, source)
                               for name, index in target.items()} for target in prim["targets"]]
        index_type = np.uint16 if len(source) <= 65535 else np.uint32  # 65535 is primitive restart
        triangles = split.triangles if faces is None else split.triangles[faces]
        out["indices"] = self._accessor(triangles.reshape(-1).astype(index_type), target=ELEMENT_ARRAY_BUFFER)
        out.pop("mode", None)  # triangles, the default
        return out

    def _vertex_accessor(self, values, name: str, source: np.ndarray) -> int:
        values = np.asarray(values)[source]
        if name.startswith(_FLOAT_SEMANTICS) or values.dtype.kind == "f":
            values = values.astype(np.float32)
        return self._accessor(values, with_bounds=(name == "POSITION"))

    def _accessor(self, array: np.ndarray, target: int = ARRAY_BUFFER, with_bounds: bool = False) -> int:
        """The accessor of `array`, written the first time these exact values are asked for."""
        key = (_digest(array), array.dtype.str, array.shape, target, with_bounds)
        if key not in self.written:
            self.written[key] = self.builder.add_accessor(array, target=target, with_bounds=with_bounds)
        return self.written[key]


def _shifted(name: str) -> str:
    """TEXCOORD_n for n >= 1 moves to n + 1, out of the lightmap's way."""
    if name.startswith("TEXCOORD_") and int(name.split("_")[1]) >= 1:
        return f"TEXCOORD_{int(name.split('_')[1]) + 1}"
    return name


def _digest(array: np.ndarray) -> str:
    return hashlib.blake2b(np.ascontiguousarray(array).tobytes(), digest_size=16).hexdigest()


def _unit_normals(normals: np.ndarray, positions, triangles: np.ndarray, source: np.ndarray):
    """None where every normal is of unit length; else the normals with bad ones (zero, non-
    finite, not unit) normalized, or replaced by the area-weighted normal of their faces.

    positions (V, 3) mesh-local; triangles (F, 3) into the split vertices, `source` mapping
    those to the V input vertices."""
    length = np.linalg.norm(normals, axis=1)
    bad = ~np.isfinite(length) | (np.abs(length - 1.0) > 1e-4)
    if not bad.any():
        return None
    fixed = np.where(np.isfinite(normals), normals, 0.0)
    fixed = np.where((length > 1e-12)[:, None], fixed / np.where(length > 1e-12, length, 1.0)[:, None], 0.0)
    corners = np.asarray(positions, dtype=np.float64)[source[triangles]]
    face = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    accumulated = np.zeros((len(normals), 3))
    for k in range(3):
        np.add.at(accumulated, source[triangles[:, k]], face)
    norm = np.linalg.norm(accumulated, axis=1, keepdims=True)
    smooth = np.where(norm > 0, accumulated / np.where(norm > 0, norm, 1.0), [0.0, 0.0, 1.0])
    zero = np.linalg.norm(fixed, axis=1) < 0.5
    return np.where(zero[:, None], smooth, fixed)


def _expand_gpu_instances(doc, nodes: list, new_meshes: dict) -> None:
    """Replace each EXT_mesh_gpu_instancing node's mesh by one child node per instance, placed
    by the instance's translation, rotation and scale."""
    for node_index in sorted({n for n, g in new_meshes if g >= 0}):
        node = nodes[node_index]
        attributes = node["extensions"]["EXT_mesh_gpu_instancing"]["attributes"]
        columns = {key.lower(): doc.accessor(attributes[key]) for key in ("TRANSLATION", "ROTATION", "SCALE")
                   if key in attributes}
        instances = {i: {key: [float(str(np.float32(v))) for v in values[i]] for key, values in columns.items()}
                     for i in range(min(len(v) for v in columns.values()))}
        node.pop("mesh", None)
        node.get("extensions", {}).pop("EXT_mesh_gpu_instancing", None)
        if not node.get("extensions"):
            node.pop("extensions", None)
        children = node.setdefault("children", [])
        for gpu, trs in sorted(instances.items()):
            if (node_index, gpu) not in new_meshes:
                continue
            nodes.append({"name": f"{node.get('name', f'node{node_index}')}#{gpu}",
                          "mesh": new_meshes[(node_index, gpu)], **trs})
            children.append(len(nodes) - 1)
