"""Shared test helpers: scenes written through baker's own glTF writer, and slow references."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
REAL_ASSETS = ROOT.parent / "shared" / "assets" / "real"

sys.path.insert(0, str(ROOT))

# Small sizes keep the suite fast; the physics does not depend on them.
FAST = dict(resolution=128, light_resolution=128)


def real_asset(relative: str) -> Path:
    path = REAL_ASSETS / relative
    if not path.exists():
        pytest.skip(f"shared real asset {relative} is not beside this checkout")
    return path


@pytest.fixture
def sun_file(tmp_path):
    """A --lights file with one directional light, for assets that carry none."""
    import json

    path = tmp_path / "sun.json"
    path.write_text(json.dumps({"lights": [{"type": "directional", "intensity": 1, "direction": [-0.3, -0.8, -0.5]}]}))
    return path


def ray_visible(positions: np.ndarray, triangles_world: np.ndarray, targets: np.ndarray,
                offset: float) -> np.ndarray:
    """Slow reference: is the segment from each position (pushed by `offset` towards its target)
    to its target free of every triangle? positions, targets (N, 3); triangles (T, 3, 3)."""
    v0, v1, v2 = triangles_world[:, 0], triangles_world[:, 1], triangles_world[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    visible = np.ones(len(positions), dtype=bool)
    for i, (p, q) in enumerate(zip(positions, targets)):
        d = q - p
        length = np.linalg.norm(d)
        d = d / length
        o = p + d * offset
        pv = np.cross(d, e2)
        det = np.einsum("tc,tc->t", e1, pv)
        ok = np.abs(det) > 1e-300
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = o - v0
        u = np.einsum("tc,tc->t", s, pv) * inv
        qv = np.cross(s, e1)
        v = (qv @ d) * inv
        t = np.einsum("tc,tc->t", e2, qv) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < length - 2 * offset)
        visible[i] = not hit.any()
    return visible


def unshadowed_direct(light, position: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """DESIGN.md's direct irradiance without visibility, written out plainly in NumPy. (N, 3)."""
    if light.kind == "directional":
        cos = np.clip(normal @ -light.direction, 0, None)
        return cos[:, None] * light.radiant[None]
    v = light.position - position
    d = np.linalg.norm(v, axis=1)
    to_light = v / d[:, None]
    cos = np.clip(np.einsum("nc,nc->n", normal, to_light), 0, None)
    window = np.clip(1 - (d / light.range) ** 4, 0, 1) ** 2 if np.isfinite(light.range) else 1.0
    falloff = window / d**2
    if light.kind == "spot":  # KHR_lights_punctual's cone
        scale = 1 / max(0.001, np.cos(light.inner_cone) - np.cos(light.outer_cone))
        a = np.clip((-to_light @ light.direction) * scale - np.cos(light.outer_cone) * scale, 0, 1)
        falloff = falloff * a * a
    return (cos * falloff)[:, None] * light.radiant[None]


def direct_against_rays(result, samples: int = 600, seed: int = 1):
    """(baked, reference) direct irradiance (n, 3) on random covered texels of a BakeResult;
    the reference is the analytic formula times exact ray visibility."""
    rng = np.random.default_rng(seed)
    pick = rng.choice(result.texels.count, size=min(samples, result.texels.count), replace=False)
    position, normal = result.texels.position[pick], result.texels.normal[pick]
    triangles = np.concatenate([inst.positions[inst.triangles] for inst in result.scene.instances])
    expected = np.zeros((len(pick), 3))
    for light in result.scene.lights:
        target = (position - light.direction * 10 * result.scene.extent if light.kind == "directional"
                  else np.broadcast_to(light.position, position.shape))
        visible = ray_visible(position, triangles, target, offset=1e-6 * result.scene.extent)
        expected += unshadowed_direct(light, position, normal) * visible[:, None]
    return result.direct[pick], expected


def scaled_asset(source: Path, target: Path, scale: float, intensity_factor: float) -> Path:
    """Write `source` again with every root placed under a node scaled by `scale`, and every
    light's intensity multiplied by `intensity_factor`."""
    import copy

    from baker.gltf_document import read_gltf
    from baker.gltf_export import _copy_buffers
    from baker.gltf_write import GlbBuilder

    doc = read_gltf(source)
    gltf = copy.deepcopy(doc.gltf)
    builder = GlbBuilder(gltf)
    _copy_buffers(doc, gltf, builder)
    scene = gltf["scenes"][gltf.get("scene", 0)]
    gltf["nodes"].append({"name": "scaled_root", "scale": [scale] * 3, "children": scene["nodes"]})
    scene["nodes"] = [len(gltf["nodes"]) - 1]
    for light in gltf.get("extensions", {}).get("KHR_lights_punctual", {}).get("lights", []):
        light["intensity"] = light.get("intensity", 1.0) * intensity_factor
        if "range" in light:
            light["range"] *= scale
    builder.write(target)
    return target


# Every bundled asset, and every shared real asset but the one that cannot bake, baked once for
# the tests of the baked glTF (tests/test_gltf_output.py, tests/test_viewer.py) in both forms.
NOT_BAKING = {"assimp_BadBoxes/BoxWithInfinites.glb": "every vertex at x = +-inf: nothing finite to bake"}
# Assets whose charts need more room than the 128² the others bake at.
LARGER = {"khronos_SimpleInstancing/SimpleInstancing.gltf": 256, "quaternius_modular_scifi/Props_Crate.glb": 256}
FORMS = ("lightmap", "basecolor")


class BakedAsset:
    """One asset baked once, its outputs written in both forms beside one EXR."""

    def __init__(self, name: str, source: Path, result, exr: Path, meshes: dict, reports: dict):
        self.name, self.source, self.result, self.exr = name, source, result, exr
        self.meshes = meshes  # form -> baked .glb
        self.reports = reports  # form -> write_outputs' report

    def __repr__(self):
        return self.name


def asset_sources() -> list[tuple[str, Path]]:
    """(name, path) of every asset the baked-glTF tests bake: bundled, then shared real ones."""
    sources = [(f"assets/{p.name}", p) for p in sorted(ASSETS.glob("*.glb"))]
    if REAL_ASSETS.is_dir():
        for path in sorted(REAL_ASSETS.rglob("*")):
            name = path.relative_to(REAL_ASSETS).as_posix()
            if path.suffix in (".glb", ".gltf") and name not in NOT_BAKING:
                sources.append((name, path))
    return sources


@pytest.fixture(scope="session")
def baked_assets(tmp_path_factory) -> list[BakedAsset]:
    """Every asset of asset_sources() baked at small sizes, those without a light under the
    default sky (tests/test_sky.py looks at them)."""
    import dataclasses
    import warnings

    import baker
    from baker.options import OutputOptions

    folder = tmp_path_factory.mktemp("baked")
    baked = []
    for index, (name, source) in enumerate(asset_sources()):
        stem = f"{index:02d}_{source.stem.replace(' ', '_')}"
        options = baker.BakeOptions(resolution=LARGER.get(name, 128), light_resolution=64)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the assets' own quirks (tests/test_assets.py), the default sky's notice
            result = baker.bake(source, options)
            if not result.lightmap.any():  # lit by its own emission alone, which reaches nothing: the sky too
                result = baker.bake(source, dataclasses.replace(options, sky="uniform"))
            exr = folder / f"{stem}.exr"
            meshes = {form: folder / f"{stem}.{form}.glb" for form in FORMS}
            reports = {form: baker.write_outputs(result, exr, out_mesh=meshes[form],
                                                 output=OutputOptions(bake_into=form)) for form in FORMS}
        baked.append(BakedAsset(name, source, result, exr, meshes, reports))
    return baked



def _checker_png(colour_a, colour_b, size=8) -> bytes:
    from baker.export import png_bytes

    ij = np.add.outer(np.arange(size), np.arange(size)) % 2
    return png_bytes(np.where(ij[..., None] == 0, colour_a, colour_b).astype(np.uint8))


def write_structured_asset(path: Path) -> Path:
    """A small level with what an artist's file has: several materials (two sharing one
    texture, one with a normal map), a mesh of two primitives, nested nodes, one mesh placed
    three times (once mirrored), two animations and a point light."""
    from baker.gltf_write import ELEMENT_ARRAY_BUFFER, GlbBuilder
    from baker.scene_builder import box, quad

    gltf = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"name": "level", "nodes": [0]}],
            "extensionsUsed": ["KHR_lights_punctual"]}
    builder = GlbBuilder(gltf)

    def primitive(geometry, material):
        positions, triangles, normals = geometry
        uv = (positions[:, [0, 2]] - positions[:, [0, 2]].min(0)) / 2.0 + positions[:, [1]] * 0.25
        return {"attributes": {"POSITION": builder.add_accessor(positions.astype(np.float32), with_bounds=True),
                               "NORMAL": builder.add_accessor(normals.astype(np.float32)),
                               "TEXCOORD_0": builder.add_accessor(uv.astype(np.float32))},
                "indices": builder.add_accessor(triangles.reshape(-1).astype(np.uint16), target=ELEMENT_ARRAY_BUFFER),
                "material": material}

    images = [_checker_png((200, 60, 40), (230, 220, 200)), _checker_png((128, 128, 255), (140, 140, 255))]
    gltf["images"] = [{"name": f"image{i}", "mimeType": "image/png", "bufferView": builder.add_view(blob)}
                      for i, blob in enumerate(images)]
    gltf["samplers"] = [{"magFilter": 9729, "minFilter": 9729}]
    gltf["textures"] = [{"name": "checker", "source": 0, "sampler": 0}, {"name": "bumps", "source": 1, "sampler": 0}]
    gltf["materials"] = [
        {"name": "brick", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0}},
        {"name": "metal", "pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.6, 1], "metallicFactor": 0.2},
         "normalTexture": {"index": 1}},
        {"name": "paint", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0},
                                                   "baseColorFactor": [0.4, 0.8, 0.4, 1], "metallicFactor": 0}},
    ]
    gltf["meshes"] = [
        {"name": "ground", "primitives": [primitive(quad((-3, 0, 3), (6, 0, 0), (0, 0, -6)), 0)]},
        {"name": "crate", "primitives": [primitive(box((-0.4, 0, -0.4), (0.4, 0.8, 0.4)), 1),
                                         primitive(quad((-0.4, 0.81, 0.4), (0.8, 0, 0), (0, 0, -0.8)), 2)]},
        {"name": "pillar", "primitives": [primitive(box((-0.2, 0, -0.2), (0.2, 2, 0.2)), 2)]},
    ]
    gltf["nodes"] = [
        {"name": "level", "children": [1, 2, 7]},
        {"name": "ground", "mesh": 0},
        {"name": "props", "translation": [0, 0, 0.5], "children": [3, 4, 5, 6]},
        {"name": "crate_a", "mesh": 1, "translation": [-1.5, 0, 0]},
        {"name": "crate_b", "mesh": 1, "translation": [0, 0, -1], "rotation": [0, 0.3826834, 0, 0.9238795]},
        {"name": "crate_mirrored", "mesh": 1, "translation": [1.5, 0, 0], "scale": [-1, 1, 1]},
        {"name": "stack", "translation": [0, 0, 1.2], "children": [8]},
        {"name": "lamp", "translation": [0, 2.5, 0], "extensions": {"KHR_lights_punctual": {"light": 0}}},
        {"name": "pillar", "mesh": 2, "translation": [0.6, 0, 0]},
    ]
    gltf["extensions"] = {"KHR_lights_punctual": {"lights": [{"name": "lamp", "type": "point", "intensity": 8}]}}
    times = builder.add_accessor(np.array([0, 1, 2], np.float32), target=None, with_bounds=True)
    spins = builder.add_accessor(np.array([[0, 0, 0, 1], [0, 0.7071068, 0, 0.7071068], [0, 1, 0, 0]], np.float32),
                                 target=None)
    bobs = builder.add_accessor(np.array([[0, 0, 1.2], [0, 0.3, 1.2], [0, 0, 1.2]], np.float32), target=None)
    gltf["animations"] = [
        {"name": "spin", "samplers": [{"input": times, "output": spins, "interpolation": "LINEAR"}],
         "channels": [{"sampler": 0, "target": {"node": 4, "path": "rotation"}}]},
        {"name": "bob", "samplers": [{"input": times, "output": bobs, "interpolation": "STEP"}],
         "channels": [{"sampler": 0, "target": {"node": 6, "path": "translation"}}]},
    ]
    builder.write(path)
    return path


@pytest.fixture(scope="session")
def structured_asset(tmp_path_factory) -> BakedAsset:
    import baker
    from baker.options import OutputOptions

    folder = tmp_path_factory.mktemp("structured")
    source = write_structured_asset(folder / "level.glb")
    result = baker.bake(source, baker.BakeOptions(resolution=128, light_resolution=64))
    exr = folder / "level.exr"
    meshes = {form: folder / f"level.{form}.glb" for form in FORMS}
    reports = {form: baker.write_outputs(result, exr, out_mesh=meshes[form], output=OutputOptions(bake_into=form))
               for form in FORMS}
    return BakedAsset("level.glb (tests/conftest.py)", source, result, exr, meshes, reports)
