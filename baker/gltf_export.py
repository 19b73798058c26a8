"""The baked asset: the input glTF as a self-contained, lean GLB that carries its light.

Everything the input had is kept (nodes, materials, textures, animations, skins, extensions),
its images embedded so the file stands alone. What changes:
- the meshes: every placed primitive re-indexed with the lightmap's TEXCOORD_1
  (`baker.gltf_remesh`);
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
  lights were dropped; meshes, accessors, buffer views, textures, samplers and images that
  nothing references any more are dropped (`baker.gltf_compact`).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from .gltf_compact import compact
from .gltf_remesh import remesh, shift_own_uv1
from .gltf_write import GlbBuilder
from .lightmap_png import DECODE, DECODE_SHORT, ENCODING
from .scene import Scene
from .transforms import frame_around
from .unwrap import Atlas

_IMAGE_MIME = {b"\x89PNG": "image/png", b"\xff\xd8\xff": "image/jpeg", b"RIFF": "image/webp"}
_NEAREST, _LINEAR, _CLAMP_TO_EDGE = 9728, 9729, 33071
_LIGHTS = "KHR_lights_punctual"
_UNLIT = "KHR_materials_unlit"
_LIGHTMAP = "MOZ_lightmap"
_MESHOPT = "EXT_meshopt_compression"
# Declared for the whole file rather than in an "extensions" object; kept where the input had it.
_DECLARATION_ONLY = ("KHR_mesh_quantization",)

STORES = "irradiance E (linear RGB, W/m^2; not multiplied by albedo); outgoing radiance = albedo / pi * E"
CONTENTS = {"all": "direct + indirect irradiance (every bounce baked, emitting surfaces' light included)",
            "indirect": "indirect irradiance alone (every bounce after the lights' direct light, and the light "
                        "emitting surfaces send): draw direct light and shadows in real time"}


@dataclass(frozen=True)
class BakedLight:
    """What the baked asset carries of the light, besides the scene and its atlas."""

    form: str  # "lightmap" | "basecolor"
    content: str  # "all" | "indirect": what the lightmap holds
    masters: tuple[str, ...]  # each atlas page's lightmap EXR, its path relative to the asset
    exposure: float  # the basecolor form's exposure, and the viewer's starting one
    keep_lights: bool  # content "all" only: keep the baked lights
    page_names: tuple[str, ...] = ("lightmap",)  # the atlas pages (Atlas.page_list), parallel to masters
    pngs: tuple[bytes, ...] = ()  # per page: the RGBE8 PNG (form "lightmap") or the sRGB atlas of albedo x E / pi
    encoding_error: dict = field(default_factory=dict)  # the PNGs' decoded error against the EXRs
    emission: bool = False  # form "basecolor": its atlas holds the emitting materials' own radiance too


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

    shift_uv = atlas.source == "xatlas" and shift_own_uv1(gltf)
    baked_prims = remesh(scene, atlas, gltf, builder, shift_uv)
    materials_baked, warnings = _bake_materials(gltf, builder, baked_prims, light)
    for prim, page in baked_prims:  # which lightmap each primitive reads, by the page's name
        _extras(prim)["baker"] = {"lightmap": light.page_names[page]}
    lights_info = _place_lights(scene, gltf, light)
    _extras(gltf)["baker"] = _root_extras(light, lights_info)
    gltf.setdefault("asset", {})["generator"] = "baker"
    compacted, data = compact(gltf, builder.data)
    _declare_extensions(compacted, declared, required)
    builder.gltf, builder.data = compacted, data
    summary = {"form": light.form, "materials_baked": materials_baked, "primitives_baked": len(baked_prims),
               **lights_info, "warnings": warnings}
    if len(light.page_names) > 1:
        summary["primitives_by_lightmap"] = {name: sum(1 for _, page in baked_prims if page == k)
                                             for k, name in enumerate(light.page_names)}
    return builder, summary


def _copy_buffers(doc, gltf: dict, builder: GlbBuilder) -> None:
    """Put every input buffer into the one GLB buffer and re-point the bufferViews; a
    meshopt-compressed view becomes a plain one of its decoded bytes."""
    starts = []
    for blob in doc.buffers:
        builder.data.extend(b"\0" * (-len(builder.data) % 8))
        starts.append(len(builder.data))
        builder.data.extend(blob)
    for index, view in enumerate(gltf.get("bufferViews", [])):
        if _MESHOPT in view.get("extensions", {}):
            decoded = bytes(doc.view_bytes(index))
            builder.data.extend(b"\0" * (-len(builder.data) % 8))
            view["extensions"].pop(_MESHOPT)
            if not view["extensions"]:
                del view["extensions"]
            view.update(buffer=0, byteOffset=len(builder.data), byteLength=len(decoded))
            builder.data.extend(decoded)
            continue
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


def _bake_materials(gltf: dict, builder: GlbBuilder, baked_prims: list[tuple[dict, int]],
                    light: BakedLight) -> tuple[int, list[str]]:
    """Point every baked primitive at a material that carries the light of its atlas page;
    return how many materials carry it, and warnings.

    A material also used by primitives that were not baked (points, lines, meshes outside the
    default scene), or by primitives on another page, is copied, so each keeps its own; baked
    primitives with no material get one white diffuse material, as baker lit them."""
    materials = gltf.setdefault("materials", [])
    baked_ids = {id(p) for p, _ in baked_prims}
    unbaked_use = {prim.get("material") for mesh_index in _referenced_meshes(gltf)
                   for prim in gltf["meshes"][mesh_index].get("primitives", []) if id(prim) not in baked_ids}
    pages_of = {}
    for prim, page in baked_prims:
        pages_of.setdefault(prim.get("material"), set()).add(page)
    target: dict = {}
    page_of_material: dict[int, int] = {}
    for prim, page in baked_prims:
        source = prim.get("material")
        key = (source, page)
        if key not in target:
            first_page = min(pages_of[source])
            if source is None:
                materials.append({"name": "baker_default", "pbrMetallicRoughness": {"metallicFactor": 0.0}})
                target[key] = len(materials) - 1
            elif source in unbaked_use or page != first_page:
                copy_of = copy.deepcopy(materials[source])
                if page != first_page:
                    copy_of["name"] = f"{copy_of.get('name', f'material{source}')} ({light.page_names[page]})"
                materials.append(copy_of)
                target[key] = len(materials) - 1
            else:
                target[key] = source
            page_of_material[target[key]] = page
        prim["material"] = target[key]
    textures = [_add_texture(gltf, builder, light, page) for page in range(len(light.page_names))]
    warnings = []
    for index in sorted(set(target.values())):
        texture = textures[page_of_material[index]]
        if light.form == "lightmap":
            materials[index].setdefault("extensions", {})[_LIGHTMAP] = {
                "index": texture, "texCoord": 1, "intensity": 1.0,
                "extras": {"encoding": ENCODING, "decode": DECODE_SHORT, "content": light.content,
                           "lightmap": light.page_names[page_of_material[index]]}}
        else:
            warnings += _unlit_material(materials, index, texture, light.emission)
    return len(set(target.values())), warnings


def _referenced_meshes(gltf: dict) -> set[int]:
    return {node["mesh"] for node in gltf.get("nodes", []) if "mesh" in node}


def _extras(obj: dict) -> dict:
    """obj's extras as a dict (glTF allows any JSON there; anything else moves under "value")."""
    if not isinstance(obj.get("extras", {}), dict):
        obj["extras"] = {"value": obj["extras"]}
    return obj.setdefault("extras", {})


def _add_texture(gltf: dict, builder: GlbBuilder, light: BakedLight, page: int) -> int:
    """The light's image of atlas page `page`, its sampler and texture; returns the texture's index."""
    blob = light.pngs[page]
    where = f" '{light.page_names[page]}'" if len(light.page_names) > 1 else ""
    if light.form == "lightmap":
        name = f"lightmap{where} ({ENCODING}: decode before filtering)"
        # Encoded texels must not be filtered: a shader that decodes samples them as they are.
        sampler = {"magFilter": _NEAREST, "minFilter": _NEAREST, "wrapS": _CLAMP_TO_EDGE, "wrapT": _CLAMP_TO_EDGE}
    else:
        name = f"baked basecolor{where} (albedo x E / pi, sRGB)"
        # No mip-maps: the charts of the atlas are a few texels apart.
        sampler = {"magFilter": _LINEAR, "minFilter": _LINEAR, "wrapS": _CLAMP_TO_EDGE, "wrapT": _CLAMP_TO_EDGE}
    images = gltf.setdefault("images", [])
    images.append({"name": name, "mimeType": "image/png", "bufferView": builder.add_view(blob)})
    samplers = gltf.setdefault("samplers", [])
    samplers.append({"name": name, **sampler})
    textures = gltf.setdefault("textures", [])
    textures.append({"name": name, "source": len(images) - 1, "sampler": len(samplers) - 1})
    return len(textures) - 1


def _unlit_material(materials: list, index: int, texture: int, emission: bool) -> list[str]:
    """Turn material `index` into KHR_materials_unlit with the baked texture (which holds its
    emission where `emission`); return warnings."""
    old = materials[index]
    name = old.get("name", f"material{index}")
    pbr = old.get("pbrMetallicRoughness", {})
    alpha = float(pbr.get("baseColorFactor", [1, 1, 1, 1])[3])
    warnings = []
    if old.get("alphaMode", "OPAQUE") != "OPAQUE" and "baseColorTexture" in pbr:
        warnings.append(f"material {name}: --bake-into basecolor keeps its alphaMode and baseColorFactor "
                        "alpha, not its texture's alpha")
    if any(old.get("emissiveFactor", [0, 0, 0])) and not emission:
        warnings.append(f"material {name}: its emission is not in the baked basecolor (the bake left emission out)")
    new = {"name": name,
           "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, alpha],
                                    "baseColorTexture": {"index": texture, "texCoord": 1},
                                    # The unlit extension's fallback for viewers without it.
                                    "metallicFactor": 0.0, "roughnessFactor": 1.0},
           "extensions": {_UNLIT: {}},
           "extras": dict(_extras(old), baker="basecolor: albedo x E / pi" + (" + emitted radiance" if emission else "")
                          + ", exposed, sRGB")}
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
        "lightmap": light.masters[0],
        "content": light.content,
        "content_means": CONTENTS[light.content],
        "stores": STORES,
        "texCoord": 1,
        "exposure": light.exposure,
        **lights_info,
    }
    if len(light.masters) > 1:  # one lightmap per atlas page, each its own texture
        extras["lightmaps"] = [{"name": name, "lightmap": master} for name, master in zip(light.page_names,
                                                                                          light.masters)]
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
