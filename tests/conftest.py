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
