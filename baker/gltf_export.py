"""The baked asset: the input glTF as a self-contained GLB whose TEXCOORD_1 is the lightmap's.

Everything the input had is kept (materials, textures, animations, skins, extensions): its
buffers are copied whole and its images embedded, so the file stands alone. What changes:
- every placed primitive gets its own mesh copy, re-indexed through the atlas's vertex split
  (seams), with TEXCOORD_1 set to the lightmap UVs; an asset's own TEXCOORD_1 that --unwrap
  replaced moves to the next free TEXCOORD_n and the material textures that read it follow;
- EXT_mesh_gpu_instancing instances become child nodes (each needs charts of its own);
- lights given with --lights are added as KHR_lights_punctual nodes;
- `extras.baker` at the root names the lightmap image, what it stores and its texCoord.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from .gltf_write import ELEMENT_ARRAY_BUFFER, GlbBuilder
from .scene import Scene, gpu_instance_matrices, primitive_attributes
from .transforms import frame_around
from .unwrap import Atlas

_IMAGE_MIME = {b"\x89PNG": "image/png", b"\xff\xd8\xff": "image/jpeg", b"RIFF": "image/webp"}


def baked_gltf(scene: Scene, atlas: Atlas, lightmap_uri: str) -> GlbBuilder:
    """Build the baked GLB (not yet written) for `scene` laid out by `atlas`."""
    doc = scene.document
    gltf = copy.deepcopy(doc.gltf)
    builder = GlbBuilder(gltf)
    _copy_buffers(doc, gltf, builder)
    _embed_images(doc, gltf, builder)

    uv1_slot = _relocate_own_uv1(gltf) if atlas.source == "xatlas" else None
    new_meshes: dict[tuple[int, int], int] = {}  # (node, gpu instance) -> mesh index
    replaced = {(inst.node, inst.gpu_instance, inst.primitive): i for i, inst in enumerate(scene.instances)}
    meshes = gltf.setdefault("meshes", [])
    for node, gpu in sorted({(node, gpu) for node, gpu, _ in replaced}):
        source_mesh = doc.get("meshes")[doc.get("nodes")[node]["mesh"]]
        mesh = {k: v for k, v in source_mesh.items() if k != "primitives"}
        mesh["primitives"] = []
        for p, prim in enumerate(source_mesh["primitives"]):
            key = (node, gpu, p)
            if key not in replaced:  # points, lines, or all-degenerate: kept as they were
                mesh["primitives"].append(copy.deepcopy(prim))
                continue
            i = replaced[key]
            mesh["primitives"].append(
                _rebaked_primitive(doc, prim, scene.instances[i], atlas.instances[i], builder, uv1_slot)
            )
        meshes.append(mesh)
        new_meshes[(node, gpu)] = len(meshes) - 1

    nodes = gltf["nodes"]
    for (node, gpu), mesh_index in new_meshes.items():
        if gpu < 0:
            nodes[node]["mesh"] = mesh_index
    _expand_gpu_instances(doc, nodes, new_meshes)
    _drop_unused_extensions(gltf)
    if scene.added_lights:
        _add_lights(gltf, scene.added_lights)
    gltf.setdefault("extras", {})["baker"] = {
        "lightmap": lightmap_uri,
        "texCoord": 1,
        "stores": "irradiance E (linear RGB, W/m^2; not multiplied by albedo); "
        "outgoing radiance = albedo / pi * E",
    }
    gltf.setdefault("asset", {})["generator"] = "baker"
    return builder


def _copy_buffers(doc, gltf: dict, builder: GlbBuilder) -> None:
    """Put every input buffer into the one GLB buffer and re-point the bufferViews."""
    starts = []
    for blob in doc.buffers:
        builder.data.extend(b"\0" * (-len(builder.data) % 8))
        starts.append(len(builder.data))
        builder.data.extend(blob)
    for view in gltf.get("bufferViews", []):
        view["byteOffset"] = starts[view.get("buffer", 0)] + view.get("byteOffset", 0)
        view["buffer"] = 0
    gltf.pop("buffers", None)


def _embed_images(doc, gltf: dict, builder: GlbBuilder) -> None:
    for index, image in enumerate(gltf.get("images", [])):
        if "uri" not in image:
            continue
        blob = doc.image_bytes(index)
        image.pop("uri")
        image["bufferView"] = builder.add_view(blob)
        image.setdefault("mimeType", next((m for k, m in _IMAGE_MIME.items() if blob.startswith(k)), "image/png"))


def _relocate_own_uv1(gltf: dict) -> int | None:
    """Where an asset's own TEXCOORD_1 goes when the lightmap takes slot 1; retarget materials."""
    slots = [
        int(name.split("_")[1])
        for mesh in gltf.get("meshes", [])
        for prim in mesh.get("primitives", [])
        for name in prim.get("attributes", {})
        if name.startswith("TEXCOORD_")
    ]
    if 1 not in slots:
        return None
    slot = max(slots) + 1

    def retarget(value):
        if isinstance(value, dict):
            if "index" in value and value.get("texCoord") == 1:
                value["texCoord"] = slot
            for child in value.values():
                retarget(child)
        elif isinstance(value, list):
            for child in value:
                retarget(child)

    retarget(gltf.get("materials", []))
    return slot


def _rebaked_primitive(doc, prim, inst, chart, builder: GlbBuilder, uv1_slot) -> dict:
    where = f"{doc.path.name}: mesh {inst.mesh} primitive {inst.primitive}"
    attributes = primitive_attributes(doc, prim, where)
    attributes.pop("indices", None)
    out = {k: v for k, v in prim.items() if k not in ("attributes", "indices", "targets", "extensions")}
    extensions = {k: v for k, v in prim.get("extensions", {}).items() if k != "KHR_draco_mesh_compression"}
    if extensions:
        out["extensions"] = extensions
    source = chart.vertex_source
    new_attributes = {}
    for name, values in attributes.items():
        if name == "TEXCOORD_1" and uv1_slot is not None:
            name = f"TEXCOORD_{uv1_slot}"
        values = np.asarray(values)[source]
        if values.dtype.kind == "f":
            values = values.astype(np.float32)
        new_attributes[name] = builder.add_accessor(values, with_bounds=(name == "POSITION"))
    new_attributes["TEXCOORD_1"] = builder.add_accessor(chart.uv.astype(np.float32))
    out["attributes"] = new_attributes
    if "targets" in prim:
        out["targets"] = [
            {name: builder.add_accessor(doc.accessor(index)[source], with_bounds=(name == "POSITION"))
             for name, index in target.items()}
            for target in prim["targets"]
        ]
    triangles = chart.triangles
    if inst.mirrored:  # the loader turned these counter-clockwise in world space; undo it
        triangles = triangles[:, [0, 2, 1]]
    out["indices"] = builder.add_accessor(triangles.reshape(-1).astype(np.uint32), target=ELEMENT_ARRAY_BUFFER)
    out["mode"] = 4
    return out


def _expand_gpu_instances(doc, nodes: list, new_meshes: dict) -> None:
    """Replace each EXT_mesh_gpu_instancing node's mesh by one child node per instance."""
    for node_index in sorted({n for n, g in new_meshes if g >= 0}):
        node = nodes[node_index]
        instances = dict(gpu_instance_matrices(doc, doc.get("nodes")[node_index], np.eye(4)))
        node.pop("mesh", None)
        node.get("extensions", {}).pop("EXT_mesh_gpu_instancing", None)
        if not node.get("extensions"):
            node.pop("extensions", None)
        children = node.setdefault("children", [])
        for gpu, local in sorted(instances.items()):
            if (node_index, gpu) not in new_meshes:
                continue
            nodes.append({"name": f"{node.get('name', f'node{node_index}')}#{gpu}",
                          "mesh": new_meshes[(node_index, gpu)],
                          "matrix": local.T.reshape(-1).tolist()})
            children.append(len(nodes) - 1)


def _drop_unused_extensions(gltf: dict) -> None:
    """Declare Draco and GPU instancing only where a kept primitive or node still uses them."""
    still_used = set()
    for mesh in gltf.get("meshes", []):
        for prim in mesh.get("primitives", []):
            still_used.update(prim.get("extensions", {}))
    for node in gltf.get("nodes", []):
        still_used.update(node.get("extensions", {}))
    for key in ("extensionsUsed", "extensionsRequired"):
        if key in gltf:
            dropped = {"KHR_draco_mesh_compression", "EXT_mesh_gpu_instancing"} - still_used
            gltf[key] = [e for e in gltf[key] if e not in dropped]
            if not gltf[key]:
                gltf.pop(key)


def _add_lights(gltf: dict, lights) -> None:
    khr = gltf.setdefault("extensions", {}).setdefault("KHR_lights_punctual", {"lights": []})
    khr.setdefault("lights", [])
    used = gltf.setdefault("extensionsUsed", [])
    if "KHR_lights_punctual" not in used:
        used.append("KHR_lights_punctual")
    if not gltf.get("scenes"):
        children = {c for n in gltf.get("nodes", []) for c in n.get("children", [])}
        gltf["scenes"] = [{"nodes": [i for i in range(len(gltf.get("nodes", []))) if i not in children]}]
    scene_nodes = gltf["scenes"][gltf.get("scene", 0)].setdefault("nodes", [])
    for light in lights:
        spec = {"name": light.name, "type": light.kind, "color": light.color.tolist(), "intensity": light.intensity}
        if math.isfinite(light.range):
            spec["range"] = light.range
        if light.kind == "spot":
            spec["spot"] = {"innerConeAngle": light.inner_cone, "outerConeAngle": light.outer_cone}
        khr["lights"].append(spec)
        matrix = np.eye(4)
        z = -light.direction  # a light shines along its node's -Z
        y, x = frame_around(z)
        matrix[:3, 0], matrix[:3, 1], matrix[:3, 2], matrix[:3, 3] = x, y, z, light.position
        gltf["nodes"].append({"name": light.name, "matrix": matrix.T.reshape(-1).tolist(),
                              "extensions": {"KHR_lights_punctual": {"light": len(khr["lights"]) - 1}}})
        scene_nodes.append(len(gltf["nodes"]) - 1)
