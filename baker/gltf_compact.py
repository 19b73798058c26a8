"""Dropping what nothing references from a one-buffer glTF, and renumbering the rest.

After re-meshing, the input's meshes, their accessors and buffer views, and the images and
samplers of textures no material reads any more are dead weight. `compact` keeps every node,
scene, material, skin, animation, camera and light, follows their references to meshes,
textures, images, samplers, accessors and buffer views, and keeps exactly those it reaches, in
their order, with the binary rebuilt from the kept views alone.
"""

from __future__ import annotations

from collections.abc import Iterator

# The kinds this pass drops when unreferenced; every other top-level array is kept whole.
COMPACTED = ("meshes", "textures", "images", "samplers", "accessors", "bufferViews")
# Kinds that are always kept, so their references are always followed.
_ROOTS = ("nodes", "materials", "animations", "skins")
_ALIGN = 4  # a kept view starts on a 4-byte boundary, so every accessor stays aligned


def compact(gltf: dict, data: bytes) -> tuple[dict, bytearray]:
    """(gltf, binary) of a glTF whose bufferViews all lie in `data` (buffer 0), without the
    meshes, textures, images, samplers, accessors and bufferViews nothing kept references."""
    live = {kind: set() for kind in COMPACTED}
    work = [(kind, i) for kind in _ROOTS for i in range(len(gltf.get(kind, [])))]
    while work:
        kind, index = work.pop()
        for _, _, target, value in _references(kind, gltf[kind][index]):
            if value in live[target]:
                continue
            if not isinstance(value, int) or not 0 <= value < len(gltf.get(target, [])):
                raise ValueError(f"{kind} {index} references {target} {value}, which does not exist")
            live[target].add(value)
            work.append((target, value))
    renumber = {kind: {old: new for new, old in enumerate(sorted(live[kind]))} for kind in COMPACTED}
    rewritten = set()  # (id(container), key): a container reached twice is renumbered once
    for kind in _ROOTS + COMPACTED:
        for index, obj in enumerate(gltf.get(kind, [])):
            if kind in COMPACTED and index not in live[kind]:
                continue
            for container, key, target, value in _references(kind, obj):
                if (id(container), key) not in rewritten:
                    rewritten.add((id(container), key))
                    container[key] = renumber[target][value]
    for kind in COMPACTED:
        if kind in gltf:
            gltf[kind] = [obj for i, obj in enumerate(gltf[kind]) if i in live[kind]]
            if not gltf[kind]:
                del gltf[kind]
    binary = bytearray()
    for view in gltf.get("bufferViews", []):
        start, length = view.get("byteOffset", 0), view["byteLength"]
        binary.extend(b"\0" * (-len(binary) % _ALIGN))
        view["byteOffset"] = len(binary)
        view["buffer"] = 0
        binary.extend(data[start:start + length])
    return gltf, binary


def _references(kind: str, obj: dict) -> Iterator[tuple[dict, str, str, int]]:
    """(container, key, target kind, index) for each reference of `obj` (of `kind`) to a
    compacted kind: container[key] holds the index."""
    if kind == "nodes":
        if "mesh" in obj:
            yield obj, "mesh", "meshes", obj["mesh"]
        instancing = obj.get("extensions", {}).get("EXT_mesh_gpu_instancing", {})
        yield from _all_values(instancing.get("attributes", {}), "accessors")
    elif kind == "meshes":
        for prim in obj.get("primitives", []):
            yield from _all_values(prim.get("attributes", {}), "accessors")
            if "indices" in prim:
                yield prim, "indices", "accessors", prim["indices"]
            for target in prim.get("targets", []):
                yield from _all_values(target, "accessors")
            draco = prim.get("extensions", {}).get("KHR_draco_mesh_compression")
            if draco is not None and "bufferView" in draco:
                yield draco, "bufferView", "bufferViews", draco["bufferView"]
    elif kind == "animations":
        for sampler in obj.get("samplers", []):
            for key in ("input", "output"):
                if key in sampler:
                    yield sampler, key, "accessors", sampler[key]
    elif kind == "skins":
        if "inverseBindMatrices" in obj:
            yield obj, "inverseBindMatrices", "accessors", obj["inverseBindMatrices"]
    elif kind == "materials":
        yield from _texture_infos(obj)
    elif kind == "textures":
        if "source" in obj:
            yield obj, "source", "images", obj["source"]
        if "sampler" in obj:
            yield obj, "sampler", "samplers", obj["sampler"]
        for extension in obj.get("extensions", {}).values():  # EXT_texture_webp, KHR_texture_basisu, ...
            if isinstance(extension, dict) and "source" in extension:
                yield extension, "source", "images", extension["source"]
    elif kind == "images":
        if "bufferView" in obj:
            yield obj, "bufferView", "bufferViews", obj["bufferView"]
    elif kind == "accessors":
        if "bufferView" in obj:
            yield obj, "bufferView", "bufferViews", obj["bufferView"]
        sparse = obj.get("sparse")
        if sparse is not None:
            for part in ("indices", "values"):
                if "bufferView" in sparse.get(part, {}):
                    yield sparse[part], "bufferView", "bufferViews", sparse[part]["bufferView"]


def _all_values(mapping: dict, target: str):
    for key, value in mapping.items():
        yield mapping, key, target, value


def _texture_infos(value):
    """Every textureInfo ({"index": texture, ...}) anywhere inside a material, extensions included."""
    if isinstance(value, dict):
        if isinstance(value.get("index"), int):
            yield value, "index", "textures", value["index"]
        for key, child in value.items():
            if key != "extras":
                yield from _texture_infos(child)
    elif isinstance(value, list):
        for child in value:
            yield from _texture_infos(child)
