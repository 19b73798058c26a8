"""Small glTF scenes from code: quads, boxes and lights, written as GLB.

`tools/make_assets.py` builds the bundled sample assets with it, and the tests build their
analytic scenes with it, so both exercise the same loader a user's file goes through.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .gltf_write import ELEMENT_ARRAY_BUFFER, GlbBuilder
from .lights import rotation_to_direction


@dataclass
class Part:
    """One mesh placed by one node. Positions are in the node's frame."""

    name: str
    positions: np.ndarray  # (V, 3)
    triangles: np.ndarray  # (F, 3), counter-clockwise seen from the front
    normals: np.ndarray | None = None  # (V, 3)
    color: tuple = (0.8, 0.8, 0.8)  # linear baseColorFactor RGB
    node: dict = field(default_factory=dict)  # extra node fields: translation, rotation, scale, matrix
    material: dict | None = None  # a glTF material instead of the plain colour (textureInfo {"image": name})
    attributes: dict = field(default_factory=dict)  # more vertex attributes: name -> array, or (array, normalized)


def quad(corner, edge_u, edge_v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A parallelogram corner + s edge_u + t edge_v; its front faces along edge_u x edge_v."""
    corner, edge_u, edge_v = (np.asarray(a, dtype=np.float64) for a in (corner, edge_u, edge_v))
    positions = np.array([corner, corner + edge_u, corner + edge_u + edge_v, corner + edge_v])
    normal = np.cross(edge_u, edge_v)
    normal /= np.linalg.norm(normal)
    return positions, np.array([[0, 1, 2], [0, 2, 3]]), np.repeat(normal[None], 4, axis=0)


def box(lo, hi, inward: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An axis-aligned box of six quads, facing out (or in, for a room)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    size = hi - lo
    ex, ey, ez = np.diag(size)
    faces = [
        (lo, ez, ey), (lo + ex, ey, ez),  # -x, +x
        (lo, ex, ez), (lo + ey, ez, ex),  # -y, +y
        (lo, ey, ex), (lo + ez, ex, ey),  # -z, +z
    ]
    return merge([quad(c, v, u) if inward else quad(c, u, v) for c, u, v in faces])


def room_with_roof_hole(size: float = 2.0, hole: float = 1.2, roof: float = 0.1):
    """A closed cubic room from (0, 0, 0) to (size, size, size), walls and floor facing in, under
    a roof slab `roof` thick with a square hole `hole` wide in its middle: (room, roof) geometry.
    The slab, not a plane, so that from the top of the walls no sliver of sky shows at a
    grazing angle past the hole's edge (a real roof's thickness blocks it)."""
    s, a, b = size, (size - hole) / 2, (size + hole) / 2
    facing_in = [((0, 0, 0), (0, s, 0), (0, 0, s)), ((s, 0, s), (0, s, 0), (0, 0, -s)),
                 ((s, 0, 0), (0, s, 0), (-s, 0, 0)), ((0, 0, s), (0, s, 0), (s, 0, 0)), ((0, 0, 0), (0, 0, s), (s, 0, 0))]
    top = s + roof
    slab = [box((0, s, 0), (a, top, s)), box((b, s, 0), (s, top, s)), box((a, s, 0), (b, top, a)),
            box((a, s, b), (b, top, s))]
    return merge([quad(*q) for q in facing_in]), merge(slab)


def icosphere(radius: float, subdivisions: int = 3, inward: bool = False):
    """A sphere of 20 * 4^subdivisions triangles, vertex normals radial (inward for a room)."""
    t = (1 + 5**0.5) / 2
    vertices = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
                (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    points = [np.array(v, float) / np.linalg.norm(v) for v in vertices]
    for _ in range(subdivisions):
        midpoints: dict = {}

        def middle(a, b):
            key = (min(a, b), max(a, b))
            if key not in midpoints:
                m = points[a] + points[b]
                points.append(m / np.linalg.norm(m))
                midpoints[key] = len(points) - 1
            return midpoints[key]

        faces = [f for a, b, c in faces for f in (
            (a, middle(a, b), middle(c, a)), (b, middle(b, c), middle(a, b)),
            (c, middle(c, a), middle(b, c)), (middle(a, b), middle(b, c), middle(c, a)))]
    unit = np.array(points)
    triangles = np.array(faces)
    if inward:
        triangles = triangles[:, [0, 2, 1]]
    return unit * radius, triangles, -unit if inward else unit


def merge(pieces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate (positions, triangles, normals) triples into one."""
    positions, triangles, normals, offset = [], [], [], 0
    for p, t, n in pieces:
        positions.append(p)
        triangles.append(t + offset)
        normals.append(n)
        offset += len(p)
    return np.concatenate(positions), np.concatenate(triangles), np.concatenate(normals)


def part(name, geometry, color=(0.8, 0.8, 0.8), material: dict | None = None, attributes: dict | None = None,
         **node) -> Part:
    """A Part of (positions, triangles, normals). `material`, where given, is the glTF material
    (its textureInfos name an image of scene_gltf's `images` by "image", and may give a
    "sampler"); `attributes` adds vertex attributes (TEXCOORD_n, COLOR_0, ...), each an array
    stored in its own dtype, or (array, True) for normalized integers."""
    positions, triangles, normals = geometry
    return Part(name, positions, triangles, normals, tuple(color), node, material, dict(attributes or {}))


def point_light(position, color=(1, 1, 1), intensity=1.0, **extra) -> dict:
    return {"type": "point", "color": list(color), "intensity": intensity, "translation": list(position), **extra}


def spot_light(position, direction, inner, outer, color=(1, 1, 1), intensity=1.0, **extra) -> dict:
    return {"type": "spot", "color": list(color), "intensity": intensity, "translation": list(position),
            "direction": list(direction), "spot": {"innerConeAngle": inner, "outerConeAngle": outer}, **extra}


def directional_light(direction, color=(1, 1, 1), intensity=1.0, **extra) -> dict:
    return {"type": "directional", "color": list(color), "intensity": intensity, "direction": list(direction), **extra}


def scene_gltf(parts: list[Part], lights: list[dict] = (), images: dict | None = None) -> GlbBuilder:
    """A GLB document of `parts` (one node, mesh and material each) and KHR lights; `images`
    maps names to PNG bytes for the parts' materials.

    A light dict is a KHR_lights_punctual light plus `translation` and, for spot and
    directional lights, `direction` (world), which becomes the node's rotation.
    """
    gltf: dict = {"asset": {"version": "2.0", "generator": "baker scene_builder"},
                  "scene": 0, "scenes": [{"nodes": []}], "nodes": [], "meshes": [], "materials": []}
    builder = GlbBuilder(gltf)
    textures = _Textures(gltf, builder, images or {})
    for p in parts:
        attributes = {"POSITION": builder.add_accessor(np.asarray(p.positions, np.float32), with_bounds=True)}
        if p.normals is not None:
            attributes["NORMAL"] = builder.add_accessor(np.asarray(p.normals, np.float32))
        for name, values in p.attributes.items():
            values, normalized = values if isinstance(values, tuple) else (values, False)
            values = np.asarray(values)
            attributes[name] = builder.add_accessor(values.astype(np.float32) if values.dtype == np.float64 else values,
                                                    normalized=normalized)
        indices = builder.add_accessor(np.asarray(p.triangles, np.uint32).reshape(-1), target=ELEMENT_ARRAY_BUFFER)
        material = p.material if p.material is not None else {"pbrMetallicRoughness": {
            "baseColorFactor": [*map(float, p.color), 1.0], "metallicFactor": 0.0}}
        gltf["materials"].append({"name": p.name, **textures.linked(material)})
        gltf["meshes"].append({"name": p.name, "primitives": [
            {"attributes": attributes, "indices": indices, "material": len(gltf["materials"]) - 1}]})
        gltf["nodes"].append({"name": p.name, "mesh": len(gltf["meshes"]) - 1, **p.node})
        gltf["scenes"][0]["nodes"].append(len(gltf["nodes"]) - 1)
    if lights:
        gltf["extensionsUsed"] = ["KHR_lights_punctual"]
        specs = []
        for i, light in enumerate(lights):
            light = dict(light)
            node = {"name": light.get("name", f"light{i}"), "translation": light.pop("translation", [0, 0, 0]),
                    "extensions": {"KHR_lights_punctual": {"light": i}}}
            if "direction" in light:
                node["rotation"] = [float(c) for c in rotation_to_direction(np.asarray(light.pop("direction"), float), "light")]
            specs.append(light)
            gltf["nodes"].append(node)
            gltf["scenes"][0]["nodes"].append(len(gltf["nodes"]) - 1)
        gltf["extensions"] = {"KHR_lights_punctual": {"lights": specs}}
    return builder


class _Textures:
    """The textures, images and samplers a document's materials name by image."""

    def __init__(self, gltf: dict, builder: GlbBuilder, images: dict):
        self.gltf, self.builder, self.images, self.made = gltf, builder, images, {}

    def linked(self, value):
        """`value` (a material, or part of one) with every {"image": name, "sampler"?: {...}}
        textureInfo pointing at a texture of that image instead."""
        if isinstance(value, list):
            return [self.linked(v) for v in value]
        if not isinstance(value, dict):
            return value
        if isinstance(value.get("image"), str):
            info = {k: self.linked(v) for k, v in value.items() if k not in ("image", "sampler")}
            return {"index": self._texture(value["image"], value.get("sampler")), **info}
        return {k: self.linked(v) for k, v in value.items()}

    def _texture(self, image: str, sampler: dict | None) -> int:
        key = (image, repr(sorted((sampler or {}).items())))
        if key not in self.made:
            images = self.gltf.setdefault("images", [])
            view = self.builder.add_view(self.images[image])
            images.append({"name": image, "mimeType": "image/png", "bufferView": view})
            texture = {"source": len(images) - 1}
            if sampler:
                samplers = self.gltf.setdefault("samplers", [])
                samplers.append(dict(sampler))
                texture["sampler"] = len(samplers) - 1
            self.gltf.setdefault("textures", []).append(texture)
            self.made[key] = len(self.gltf["textures"]) - 1
        return self.made[key]


def write_scene(path: str | Path, parts: list[Part], lights: list[dict] = (), images: dict | None = None,
                extensions_used: tuple[str, ...] = ()) -> Path:
    """Write the scene as GLB; extensions_used are declared beside the lights'."""
    builder = scene_gltf(parts, lights, images)
    if extensions_used:
        used = builder.gltf.setdefault("extensionsUsed", [])
        used.extend(e for e in extensions_used if e not in used)
    builder.write(path)
    return Path(path)
