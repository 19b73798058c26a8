"""Stage 1, load: a glTF asset becomes world-space mesh instances, materials and lights.

Every mesh is placed through the node hierarchy (matrix or TRS, nested, instanced, and
EXT_mesh_gpu_instancing), so each placement is a `MeshInstance` of its own: instances are lit
differently and get lightmap charts of their own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import SceneError
from .gltf_document import GltfDocument, read_gltf
from .lights import Light, light_from_khr, lights_from_entries, load_lights_file
from .materials import DEFAULT_MATERIAL, Material, read_material
from .transforms import node_local_matrix, trs_matrix

_TRIANGLES, _STRIP, _FAN = 4, 5, 6


@dataclass(frozen=True)
class MeshInstance:
    """One placed glTF primitive. Vertex arrays keep the primitive's own vertex order."""

    name: str
    node: int  # glTF node index
    mesh: int  # glTF mesh index
    primitive: int  # index into the mesh's primitives
    gpu_instance: int  # EXT_mesh_gpu_instancing instance, or -1
    world_from_mesh: np.ndarray  # (4, 4) float64
    positions: np.ndarray  # (V, 3) float64, world
    normals: np.ndarray | None  # (V, 3) float64 unit, world; None where the asset has none
    uv0: np.ndarray | None  # (V, 2) float64, TEXCOORD_0
    uv1: np.ndarray | None  # (V, 2) float64, TEXCOORD_1 (the asset's own lightmap UVs)
    triangles: np.ndarray  # (F, 3) int64, counter-clockwise in world space, degenerates removed
    material: int  # index into Scene.materials (DEFAULT_MATERIAL's, after the asset's, where it names none)
    texcoords: tuple = ()  # every TEXCOORD_n, n from 0: (V, 2) float64 each, None where the primitive has none
    color: np.ndarray | None = None  # (V, 4) float64 linear RGBA, COLOR_0 (alpha 1 where it is RGB); None: none

    def texcoord(self, n: int) -> np.ndarray | None:
        """TEXCOORD_n (V, 2), or None where the primitive has none."""
        return self.texcoords[n] if n < len(self.texcoords) else None

    @property
    def mirrored(self) -> bool:
        """Negative determinant: the world winding is the reverse of the file's."""
        return bool(np.linalg.det(self.world_from_mesh[:3, :3]) < 0)


@dataclass(frozen=True)
class Scene:
    source: Path
    document: GltfDocument
    instances: tuple[MeshInstance, ...]
    materials: tuple[Material, ...]
    lights: tuple[Light, ...]
    bounds: np.ndarray  # (2, 3) float64, world min and max of all triangles
    added_lights: tuple[Light, ...] = ()  # the lights of `lights` that came from a lights file
    stats: dict = field(default_factory=dict)  # counts for the bake report

    @property
    def triangle_count(self) -> int:
        return sum(len(inst.triangles) for inst in self.instances)

    @property
    def extent(self) -> float:
        """Length of the bounding-box diagonal: the scene's scale."""
        return float(np.linalg.norm(self.bounds[1] - self.bounds[0]))


def load_scene(path: str | Path, lights_file: str | Path | None = None, extra_lights=()) -> Scene:
    """Read the asset at `path` (and extra lights from `lights_file`, then `extra_lights`: entries
    as a lights file lists them) into world space."""
    doc = read_gltf(path)
    stats = {
        "triangles_read": 0,
        "degenerate_triangles_skipped": 0,
        "non_finite_triangles_skipped": 0,
        "primitives_skipped": {},
        "mesh_instances": 0,
    }
    materials = tuple(read_material(doc, i) for i in range(len(doc.get("materials"))))
    instances: list[MeshInstance] = []
    lights: list[Light] = []
    khr_lights = doc.gltf.get("extensions", {}).get("KHR_lights_punctual", {}).get("lights", [])

    for node_index, world in _walk_nodes(doc):
        node = doc.get("nodes")[node_index]
        light_ref = node.get("extensions", {}).get("KHR_lights_punctual")
        if light_ref is not None:
            li = light_ref.get("light")
            if not isinstance(li, int) or not 0 <= li < len(khr_lights):
                raise SceneError(f"{doc.path.name}: node {node_index} names missing light {li}")
            spec = khr_lights[li]
            name = spec.get("name") or node.get("name") or f"light{li}"
            lights.append(light_from_khr(spec, world, name, f"{doc.path.name}: light {li}"))
        if "mesh" in node:
            for gpu_index, placed in gpu_instance_matrices(doc, node, world):
                instances.extend(
                    _read_mesh(doc, node_index, node["mesh"], placed, gpu_index, stats, len(materials))
                )

    if any(inst.material == len(materials) for inst in instances):  # a primitive without a material
        materials = materials + (DEFAULT_MATERIAL,)
    added = tuple(load_lights_file(lights_file)) if lights_file is not None else ()
    if extra_lights:
        added += tuple(lights_from_entries(extra_lights, f"{doc.path.name}: lights given inline"))
    lights.extend(added)
    if not instances:
        if stats["non_finite_triangles_skipped"]:
            raise SceneError(f"{doc.path.name}: every one of its {stats['non_finite_triangles_skipped']} triangles "
                             "touches a vertex whose position is NaN or infinite: nothing finite is left to bake")
        raise SceneError(f"{doc.path.name}: the asset has no triangles to bake")
    used = [inst.positions[np.unique(inst.triangles)] for inst in instances]
    mins = np.min([points.min(0) for points in used], 0)
    maxs = np.max([points.max(0) for points in used], 0)
    stats["mesh_instances"] = len(instances)
    stats["lights"] = len(lights)
    return Scene(
        source=doc.path,
        document=doc,
        instances=tuple(instances),
        materials=materials,
        lights=tuple(lights),
        bounds=np.stack([mins, maxs]),
        added_lights=added,
        stats=stats,
    )


def _walk_nodes(doc: GltfDocument):
    """Yield (node index, (4, 4) world_from_node) for every node of the default scene."""
    nodes = doc.get("nodes")
    scenes = doc.get("scenes")
    if scenes:
        scene_index = doc.gltf.get("scene", 0)
        if not 0 <= scene_index < len(scenes):
            raise SceneError(f"{doc.path.name}: default scene {scene_index} does not exist")
        roots = scenes[scene_index].get("nodes", [])
    else:
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    stack = [(r, np.eye(4), ()) for r in reversed(roots)]
    while stack:
        index, parent, ancestors = stack.pop()
        if not isinstance(index, int) or not 0 <= index < len(nodes):
            raise SceneError(f"{doc.path.name}: node {index} does not exist")
        if index in ancestors:
            raise SceneError(f"{doc.path.name}: node {index} is its own ancestor")
        world = parent @ node_local_matrix(nodes[index], f"{doc.path.name}: node {index}")
        yield index, world
        for child in reversed(nodes[index].get("children", [])):
            stack.append((child, world, ancestors + (index,)))


def gpu_instance_matrices(doc: GltfDocument, node: dict, world: np.ndarray):
    """(instance index, world matrix) pairs: one (-1, world) unless EXT_mesh_gpu_instancing."""
    ext = node.get("extensions", {}).get("EXT_mesh_gpu_instancing")
    if ext is None:
        yield -1, world
        return
    attrs = ext.get("attributes", {})
    columns = {k: doc.accessor(attrs[k]) for k in ("TRANSLATION", "ROTATION", "SCALE") if k in attrs}
    if not columns:
        yield -1, world
        return
    count = min(len(v) for v in columns.values())
    for i in range(count):
        local = trs_matrix(
            columns["TRANSLATION"][i] if "TRANSLATION" in columns else (0, 0, 0),
            columns["ROTATION"][i] if "ROTATION" in columns else (0, 0, 0, 1),
            columns["SCALE"][i] if "SCALE" in columns else (1, 1, 1),
        )
        yield i, world @ local


def _read_mesh(doc, node_index, mesh_index, world, gpu_index, stats, material_count):
    meshes = doc.get("meshes")
    if not isinstance(mesh_index, int) or not 0 <= mesh_index < len(meshes):
        raise SceneError(f"{doc.path.name}: node {node_index} names missing mesh {mesh_index}")
    mesh = meshes[mesh_index]
    mesh_name = mesh.get("name") or f"mesh{mesh_index}"
    node_name = doc.get("nodes")[node_index].get("name") or f"node{node_index}"
    linear = world[:3, :3]
    det = np.linalg.det(linear)
    normal_matrix = np.linalg.inv(linear).T if abs(det) > 1e-300 else None
    for prim_index, prim in enumerate(mesh.get("primitives", [])):
        where = f"{doc.path.name}: mesh '{mesh_name}' primitive {prim_index}"
        mode = prim.get("mode", _TRIANGLES)
        if mode not in (_TRIANGLES, _STRIP, _FAN):
            skipped = stats["primitives_skipped"]
            key = f"mode {mode} (points or lines)"
            skipped[key] = skipped.get(key, 0) + 1
            continue
        attributes = primitive_attributes(doc, prim, where)
        local = attributes.get("POSITION")
        if local is None:
            raise SceneError(f"{where}: no POSITION attribute")
        local = np.asarray(local, dtype=np.float64)
        if "indices" in attributes:
            flat = np.asarray(attributes["indices"], dtype=np.int64).reshape(-1)
        else:
            flat = np.arange(len(local), dtype=np.int64)
        if flat.size and (flat.min() < 0 or flat.max() >= len(local)):
            raise SceneError(f"{where}: indices point past the {len(local)} vertices")
        triangles = _unroll(flat, mode)
        stats["triangles_read"] += len(triangles)
        with np.errstate(over="ignore", invalid="ignore"):  # a huge position may overflow: dropped below
            positions = local @ linear.T + world[:3, 3]
        # A triangle touching a vertex at NaN or Inf (in the file, or overflowing in the world)
        # has no place: it is dropped and counted, the rest of the primitive bakes.
        finite = np.all(np.isfinite(positions), axis=1)
        touches = ~np.all(finite[triangles], axis=1) if len(triangles) else np.zeros(0, bool)
        stats["non_finite_triangles_skipped"] += int(touches.sum())
        triangles = triangles[~touches]
        positions = np.where(finite[:, None], positions, 0.0)
        if det < 0:
            triangles = triangles[:, [0, 2, 1]]
        keep = _non_degenerate(positions, triangles)
        stats["degenerate_triangles_skipped"] += int((~keep).sum())
        triangles = triangles[keep]
        if len(triangles) == 0:
            continue
        normals = None
        if "NORMAL" in attributes and normal_matrix is not None:
            n = np.asarray(attributes["NORMAL"], dtype=np.float64) @ normal_matrix.T
            length = np.linalg.norm(n, axis=1, keepdims=True)
            ok = np.isfinite(length) & (length > 1e-12)
            normals = np.where(ok, n / np.where(ok, length, 1.0), 0.0)  # zero rows: use geometric
        sets = sorted(int(k.split("_")[1]) for k in attributes if k.startswith("TEXCOORD_") and k[9:].isdigit())
        texcoords = tuple(_as_uv(attributes.get(f"TEXCOORD_{n}"), len(local), where)
                          for n in range(sets[-1] + 1 if sets else 0))
        if "material" not in prim:
            material = material_count  # glTF's default (white), which load_scene puts after the asset's own
        else:
            material = prim["material"]
            if isinstance(material, bool) or not isinstance(material, int) or not 0 <= material < material_count:
                raise SceneError(f"{where}: names missing material {material!r} (the asset has {material_count})")
        yield MeshInstance(
            name=f"{node_name}/{mesh_name}/{prim_index}" + (f"#{gpu_index}" if gpu_index >= 0 else ""),
            node=node_index,
            mesh=mesh_index,
            primitive=prim_index,
            gpu_instance=gpu_index,
            world_from_mesh=world,
            positions=positions,
            normals=normals,
            uv0=texcoords[0] if texcoords else None,
            uv1=texcoords[1] if len(texcoords) > 1 else None,
            triangles=triangles,
            material=material,
            texcoords=texcoords,
            color=_as_color(attributes.get("COLOR_0"), len(local), where),
        )


def primitive_attributes(doc: GltfDocument, prim: dict, where: str) -> dict[str, np.ndarray]:
    """Every vertex attribute of a primitive, plus "indices", decoded (Draco included)."""
    draco = prim.get("extensions", {}).get("KHR_draco_mesh_compression")
    if draco is not None:
        return _decode_draco(doc, draco, where)
    out = {name: doc.accessor(index) for name, index in prim.get("attributes", {}).items()}
    if "indices" in prim:
        out["indices"] = doc.accessor(prim["indices"])
    return out


def _decode_draco(doc, draco, where) -> dict[str, np.ndarray]:
    try:
        import DracoPy
    except ImportError:
        raise SceneError(f"{where}: Draco-compressed, and DracoPy is not installed (pip install DracoPy)") from None
    try:
        mesh = DracoPy.decode(bytes(doc.view_bytes(draco["bufferView"])))
    except Exception as exc:  # DracoPy raises its own types for corrupt data
        raise SceneError(f"{where}: Draco data does not decode ({exc})") from None
    by_id = {a["unique_id"]: a["data"] for a in mesh.attributes}
    out = {}
    for name, uid in draco.get("attributes", {}).items():
        if uid not in by_id:
            raise SceneError(f"{where}: Draco attribute {name} (id {uid}) is missing")
        out[name] = np.asarray(by_id[uid])
    out["indices"] = np.asarray(mesh.faces).reshape(-1)
    return out


def _unroll(flat: np.ndarray, mode: int) -> np.ndarray:
    """(F, 3) triangles from a list, strip or fan of indices (glTF 2.0 §3.7.2.1)."""
    if mode == _TRIANGLES:
        n = len(flat) // 3 * 3
        return flat[:n].reshape(-1, 3)
    if len(flat) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    i = np.arange(len(flat) - 2)
    if mode == _STRIP:
        odd = i % 2
        return np.stack([flat[i], flat[i + 1 + odd], flat[i + 2 - odd]], axis=1)
    return np.stack([flat[i + 1], flat[i + 2], np.full_like(i, flat[0])], axis=1)


def _non_degenerate(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Mask of triangles whose area is not negligible against their own edge lengths."""
    p = positions[triangles]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    cross = np.linalg.norm(np.cross(e1, e2), axis=1)
    longest2 = np.max(
        [np.sum(e1 * e1, 1), np.sum(e2 * e2, 1), np.sum((p[:, 2] - p[:, 1]) ** 2, 1)], axis=0
    )
    # A sliver whose height is below 1e-7 of its longest edge has no usable normal.
    return np.isfinite(cross) & (cross > 1e-7 * longest2) & (longest2 > 0)


def _as_color(values, count: int, where: str):
    """COLOR_0 (V, 3 or 4), float or normalized integers (already in [0, 1]), as (V, 4) RGBA."""
    if values is None:
        return None
    color = np.asarray(values, dtype=np.float64)
    if color.ndim != 2 or color.shape[1] not in (3, 4) or len(color) != count:
        raise SceneError(f"{where}: COLOR_0 has the wrong shape {color.shape} (RGB or RGBA per vertex)")
    if color.shape[1] == 3:
        color = np.concatenate([color, np.ones((count, 1))], axis=1)
    return np.clip(np.nan_to_num(color, nan=1.0), 0.0, 1.0)


def _as_uv(values, count: int, where: str):
    if values is None:
        return None
    uv = np.asarray(values, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or len(uv) != count:
        raise SceneError(f"{where}: a TEXCOORD attribute has the wrong shape {uv.shape}")
    if not np.all(np.isfinite(uv)):
        raise SceneError(f"{where}: a TEXCOORD attribute holds NaN or Inf")
    return uv
