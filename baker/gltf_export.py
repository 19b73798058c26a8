"""The baked asset: the input glTF as a self-contained, lean GLB that carries its light.

Everything the input had is kept (nodes, materials, textures, animations, skins, extensions),
its images embedded so the file stands alone. What changes:
- every placed primitive gets its own mesh, re-indexed through the atlas's vertex split
  (seams), with TEXCOORD_1 set to the lightmap UVs, and TEXCOORD_0 where it had none (the
  lightmap UVs serve: glTF wants texture coordinates numbered from 0). Placements of one
  primitive share every accessor but their UVs where the split is the same. An asset's own
  TEXCOORD_1 that the unwrap replaced moves up to TEXCOORD_2 (and TEXCOORD_n to n + 1), and the
  material textures that read them follow;
- EXT_mesh_gpu_instancing instances become child nodes (each needs charts of its own);
- the light, in one of two forms (`form`):
  "lightmap": the lightmap as an RGBE8 PNG (`baker.lightmap_png`), linked from every baked
  material by MOZ_lightmap (index, texCoord 1, intensity 1), in extensionsUsed only, so a
  viewer without it still loads the asset;
  "basecolor": every baked material becomes unlit (KHR_materials_unlit) with a baseColor
  texture on TEXCOORD_1 of albedo x E / pi, tone-mapped (`baker.basecolor`);
- lights: with the lightmap's content "all", the punctual lights it baked are dropped
  (a viewer would light those surfaces twice) unless `keep_lights`; lights of a --lights file
  are added as KHR_lights_punctual nodes where they are kept;
- `extras.baker` at the root says what the light is, its encoding and decode, and which
  lights were dropped; meshes, accessors, buffer views, textures and images that nothing
  references any more are dropped (`baker.gltf_compact`).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from dataclasses import dataclass, field

import numpy as np

from .gltf_compact import compact
from .gltf_write import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GlbBuilder
from .lightmap_png import DECODE, DECODE_SHORT, ENCODING
from .scene import Scene, primitive_attributes
from .transforms import frame_around
from .unwrap import Atlas

_IMAGE_MIME = {b"\x89PNG": "image/png", b"\xff\xd8\xff": "image/jpeg", b"RIFF": "image/webp"}
_NEAREST, _LINEAR, _CLAMP_TO_EDGE = 9728, 9729, 33071
_LIGHTS = "KHR_lights_punctual"
_UNLIT = "KHR_materials_unlit"
_LIGHTMAP = "MOZ_lightmap"
# Declared for the whole file rather than in an "extensions" object; kept where the input had it.
_DECLARATION_ONLY = ("KHR_mesh_quantization",)
# Vertex attributes glTF allows as float32 (JOINTS_n are integers and keep their type).
_FLOAT_SEMANTICS = ("POSITION", "NORMAL", "TANGENT", "TEXCOORD_", "COLOR_", "WEIGHTS_")

STORES = "irradiance E (linear RGB, W/m^2; not multiplied by albedo); outgoing radiance = albedo / pi * E"
CONTENTS = {"all": "direct + indirect irradiance (two bounces)",
            "indirect": "indirect irradiance alone (the second bounce): draw direct light and shadows in real time"}


@dataclass(frozen=True)
class BakedLight:
    """What the baked asset carries of the light, besides the scene and its atlas."""

    form: str  # "lightmap" | "basecolor"
    content: str  # "all" | "indirect": what the lightmap holds
    master: str  # the lightmap EXR's path relative to the asset
    exposure: float  # the basecolor form's exposure, and the viewer's starting one
    keep_lights: bool  # content "all" only: keep the baked lights
    lightmap_png: bytes | None = None  # form "lightmap": the RGBE8 PNG
    basecolor_png: bytes | None = None  # form "basecolor": the sRGB atlas of albedo x E / pi
    encoding_error: dict = field(default_factory=dict)  # the PNG's decoded error against the EXR


def baked_gltf(scene: Scene, atlas: Atlas, light: BakedLight) -> tuple[GlbBuilder, dict]:
    """The baked GLB (not yet written) for `scene` laid out by `atlas`, and what it did, for
    the report: the lights dropped, the materials baked, warnings."""
    doc = scene.document
    gltf = copy.deepcopy(doc.gltf)
    builder = GlbBuilder(gltf)
    _copy_buffers(doc, gltf, builder)
    _embed_images(doc, gltf, builder)
    declared = list(gltf.get("extensionsUsed", []))
    required = list(gltf.get("extensionsRequired", []))

    shift_uv = atlas.source == "xatlas" and _shift_own_uv1(gltf)
    baked_prims = _remesh(scene, atlas, gltf, builder, shift_uv)
    materials_baked, warnings = _bake_materials(gltf, builder, baked_prims, light)
    lights_info = _place_lights(scene, gltf, light)
    _extras(gltf)["baker"] = _root_extras(light, lights_info)
    gltf.setdefault("asset", {})["generator"] = "baker"
    compacted, data = compact(gltf, builder.data)
    _declare_extensions(compacted, declared, required)
    builder.gltf, builder.data = compacted, data
    summary = {"form": light.form, "materials_baked": materials_baked, "primitives_baked": len(baked_prims),
               **lights_info, "warnings": warnings}
    return builder, summary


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


def _shift_own_uv1(gltf: dict) -> bool:
    """Make room for the lightmap at TEXCOORD_1 where the asset has its own: materials that
    read TEXCOORD_n, n >= 1, read n + 1 (the primitives' sets move alike in `_remesh`)."""
    has_uv1 = any("TEXCOORD_1" in prim.get("attributes", {})
                  for mesh in gltf.get("meshes", []) for prim in mesh.get("primitives", []))
    if not has_uv1:
        return False

    def retarget(value):
        if isinstance(value, dict):
            if isinstance(value.get("index"), int) and value.get("texCoord", 0) >= 1:
                value["texCoord"] += 1
            for key, child in value.items():
                if key != "extras":
                    retarget(child)
        elif isinstance(value, list):
            for child in value:
                retarget(child)

    retarget(gltf.get("materials", []))
    return True


def _remesh(scene: Scene, atlas: Atlas, gltf: dict, builder: GlbBuilder, shift_uv: bool) -> list[dict]:
    """Give every placed node its own mesh of re-indexed primitives; return the baked ones."""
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
            new = writer.primitive(prim, scene.instances[i], splits[i], shift_uv)
            mesh["primitives"].append(new)
            baked.append(new)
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

    def primitive(self, prim: dict, inst, split: SharedSplit, shift_uv: bool) -> dict:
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
        out["indices"] = self._accessor(split.triangles.reshape(-1).astype(index_type), target=ELEMENT_ARRAY_BUFFER)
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


def _bake_materials(gltf: dict, builder: GlbBuilder, baked_prims: list[dict],
                    light: BakedLight) -> tuple[int, list[str]]:
    """Point every baked primitive at a material that carries the light; return how many
    materials carry it, and warnings.

    A material also used by primitives that were not baked (points, lines, meshes outside the
    default scene) is copied, so those keep the original; baked primitives with no material
    get one white diffuse material, as baker lit them."""
    materials = gltf.setdefault("materials", [])
    baked_ids = {id(p) for p in baked_prims}
    unbaked_use = {prim.get("material") for mesh_index in _referenced_meshes(gltf)
                   for prim in gltf["meshes"][mesh_index].get("primitives", []) if id(prim) not in baked_ids}
    target: dict = {}
    for prim in baked_prims:
        source = prim.get("material")
        if source not in target:
            if source is None:
                materials.append({"name": "baker_default", "pbrMetallicRoughness": {"metallicFactor": 0.0}})
                target[source] = len(materials) - 1
            elif source in unbaked_use:
                materials.append(copy.deepcopy(materials[source]))
                target[source] = len(materials) - 1
            else:
                target[source] = source
        prim["material"] = target[source]
    texture = _add_texture(gltf, builder, light)
    warnings = []
    for index in sorted(set(target.values())):
        if light.form == "lightmap":
            materials[index].setdefault("extensions", {})[_LIGHTMAP] = {
                "index": texture, "texCoord": 1, "intensity": 1.0,
                "extras": {"encoding": ENCODING, "decode": DECODE_SHORT, "content": light.content}}
        else:
            warnings += _unlit_material(materials, index, texture)
    return len(set(target.values())), warnings


def _referenced_meshes(gltf: dict) -> set[int]:
    return {node["mesh"] for node in gltf.get("nodes", []) if "mesh" in node}


def _extras(obj: dict) -> dict:
    """obj's extras as a dict (glTF allows any JSON there; anything else moves under "value")."""
    if not isinstance(obj.get("extras", {}), dict):
        obj["extras"] = {"value": obj["extras"]}
    return obj.setdefault("extras", {})


def _add_texture(gltf: dict, builder: GlbBuilder, light: BakedLight) -> int:
    """The light's image, sampler and texture; returns the texture's index."""
    if light.form == "lightmap":
        blob, name = light.lightmap_png, f"lightmap ({ENCODING}: decode before filtering)"
        # Encoded texels must not be filtered: a shader that decodes samples them as they are.
        sampler = {"magFilter": _NEAREST, "minFilter": _NEAREST, "wrapS": _CLAMP_TO_EDGE, "wrapT": _CLAMP_TO_EDGE}
    else:
        blob, name = light.basecolor_png, "baked basecolor (albedo x E / pi, sRGB)"
        # No mip-maps: the charts of the atlas are a few texels apart.
        sampler = {"magFilter": _LINEAR, "minFilter": _LINEAR, "wrapS": _CLAMP_TO_EDGE, "wrapT": _CLAMP_TO_EDGE}
    images = gltf.setdefault("images", [])
    images.append({"name": name, "mimeType": "image/png", "bufferView": builder.add_view(blob)})
    samplers = gltf.setdefault("samplers", [])
    samplers.append({"name": name, **sampler})
    textures = gltf.setdefault("textures", [])
    textures.append({"name": name, "source": len(images) - 1, "sampler": len(samplers) - 1})
    return len(textures) - 1


def _unlit_material(materials: list, index: int, texture: int) -> list[str]:
    """Turn material `index` into KHR_materials_unlit with the baked texture; return warnings."""
    old = materials[index]
    name = old.get("name", f"material{index}")
    pbr = old.get("pbrMetallicRoughness", {})
    alpha = float(pbr.get("baseColorFactor", [1, 1, 1, 1])[3])
    warnings = []
    if old.get("alphaMode", "OPAQUE") != "OPAQUE" and "baseColorTexture" in pbr:
        warnings.append(f"material {name}: --bake-into basecolor keeps its alphaMode and baseColorFactor "
                        "alpha, not its texture's alpha")
    if any(old.get("emissiveFactor", [0, 0, 0])) or "emissiveTexture" in old:
        warnings.append(f"material {name}: its emission is not in the baked basecolor (baker does not bake emitters)")
    new = {"name": name,
           "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, alpha],
                                    "baseColorTexture": {"index": texture, "texCoord": 1},
                                    # The unlit extension's fallback for viewers without it.
                                    "metallicFactor": 0.0, "roughnessFactor": 1.0},
           "extensions": {_UNLIT: {}},
           "extras": dict(_extras(old), baker="basecolor: albedo x E / pi, exposed, sRGB")}
    for key in ("alphaMode", "alphaCutoff", "doubleSided"):
        if key in old:
            new[key] = old[key]
    materials[index] = new
    return warnings


def _place_lights(scene: Scene, gltf: dict, light: BakedLight) -> dict:
    """Drop the baked punctual lights, or keep them and add the --lights ones; say which."""
    drop = light.content == "all" and not light.keep_lights
    lights = gltf.get("extensions", {}).get(_LIGHTS, {}).get("lights", [])
    dropped = []
    if drop and lights:
        for index in _default_scene_nodes(gltf):
            node = gltf["nodes"][index]
            ref = node.get("extensions", {}).pop(_LIGHTS, None)
            if ref is not None:
                spec = lights[ref["light"]]
                dropped.append(spec.get("name") or node.get("name") or f"light{ref['light']}")
            if "extensions" in node and not node["extensions"]:
                del node["extensions"]
        _drop_unreferenced_lights(gltf)
    if drop:
        dropped += [added.name for added in scene.added_lights]
    elif scene.added_lights:
        _add_lights(gltf, scene.added_lights)
    if drop:
        return {"lights_dropped": dropped, "lights_dropped_why": (
            "the lightmap holds their light (--lightmap-content all): a viewer would light those "
            "surfaces twice; --keep-lights keeps them")}
    return {"lights_dropped": [], "lights_kept_why": (
        "--lightmap-content indirect: the engine draws their direct light" if light.content == "indirect"
        else "--keep-lights")}


def _default_scene_nodes(gltf: dict) -> list[int]:
    """Every node of the default scene (the ones baker baked), in the document's order."""
    nodes = gltf.get("nodes", [])
    if gltf.get("scenes"):
        stack = list(gltf["scenes"][gltf.get("scene", 0)].get("nodes", []))
    else:
        children = {c for n in nodes for c in n.get("children", [])}
        stack = [i for i in range(len(nodes)) if i not in children]
    seen = set()
    while stack:
        index = stack.pop()
        if index not in seen:
            seen.add(index)
            stack.extend(nodes[index].get("children", []))
    return sorted(seen)


def _drop_unreferenced_lights(gltf: dict) -> None:
    """Remove the KHR_lights_punctual lights no node references, renumbering the rest."""
    khr = gltf["extensions"][_LIGHTS]
    refs = [node["extensions"][_LIGHTS] for node in gltf.get("nodes", []) if _LIGHTS in node.get("extensions", {})]
    kept = sorted({ref["light"] for ref in refs})
    for ref in refs:
        ref["light"] = kept.index(ref["light"])
    khr["lights"] = [khr["lights"][i] for i in kept]
    if not khr["lights"]:
        del gltf["extensions"][_LIGHTS]
        if not gltf["extensions"]:
            del gltf["extensions"]


def _add_lights(gltf: dict, lights) -> None:
    khr = gltf.setdefault("extensions", {}).setdefault(_LIGHTS, {"lights": []})
    khr.setdefault("lights", [])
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
        gltf.setdefault("nodes", []).append({"name": light.name, "matrix": matrix.T.reshape(-1).tolist(),
                                             "extensions": {_LIGHTS: {"light": len(khr["lights"]) - 1}}})
        scene_nodes.append(len(gltf["nodes"]) - 1)


def _root_extras(light: BakedLight, lights_info: dict) -> dict:
    extras = {
        "form": light.form,
        "lightmap": light.master,
        "content": light.content,
        "content_means": CONTENTS[light.content],
        "stores": STORES,
        "texCoord": 1,
        "exposure": light.exposure,
        **lights_info,
    }
    if light.form == "lightmap":
        extras.update(encoding=ENCODING, decode=DECODE, extension=_LIGHTMAP, encoding_error=light.encoding_error)
    else:
        extras["basecolor"] = ("KHR_materials_unlit baseColor on TEXCOORD_1: sRGB(clip(albedo x E / pi x "
                               "exposure, 0, 1)); the EXR named by 'lightmap' holds E")
    return extras


def _declare_extensions(gltf: dict, declared: list[str], required: list[str]) -> None:
    """extensionsUsed: exactly the extensions the document uses (in the input's order, then the
    new ones); extensionsRequired: the input's that are still used. MOZ_lightmap and
    KHR_materials_unlit are never required: viewers without them still show the asset."""
    used = set(_extension_names(gltf)) | {e for e in declared if e in _DECLARATION_ONLY}
    ordered = [e for e in declared if e in used] + sorted(used - set(declared))
    still_required = [e for e in required if e in used and e not in (_LIGHTMAP, _UNLIT)]
    for key, names in (("extensionsUsed", ordered), ("extensionsRequired", still_required)):
        if names:
            gltf[key] = names
        else:
            gltf.pop(key, None)


def _extension_names(value):
    if isinstance(value, dict):
        for key, child in value.items():
            if key == "extensions" and isinstance(child, dict):
                yield from child
            if key != "extras":
                yield from _extension_names(child)
    elif isinstance(value, list):
        for child in value:
            yield from _extension_names(child)
