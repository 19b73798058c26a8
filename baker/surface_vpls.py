"""Light that sits on surfaces, as VPLs for the gather: emitting surfaces, and the light the
texels reflect after a bounce (DESIGN.md, "Light that is not a punctual light").

- Emitter VPLs: a lightmap texel of emitted radiance L_e (W/m²/sr, geometry.emission_at) and
  area A (the surface inside its square, TexelGBuffer.area) is a cosine emitter of flux
  Φ = pi L_e A along its normal, which the gather reads as Φr = pi L_e A:
  E_p += L_e A cos θe cos θp / (d² + A / pi). A double-sided emitter emits from both faces.
  An emitting triangle with no texel of its own (zero area in the lightmap) is sampled
  instead: 4^m equal parts of it (about one texel's area each, at most 64), a VPL at the
  centroid of each.
- Texel VPLs: texel t after bounce k, of irradiance E_t, reflectance ρ_t (albedo x opacity)
  and area A_t, is a Lambertian patch reflecting Φr = ρ_t E_t A_t (the light images' VPLs
  reflect albedo x Φ alike). A texel stores the light on its front face: a double-sided
  surface's back does not bounce on from here.

A VPL's place in the light tree (VplSet.view, pixel) is its texel's in the lightmap, so that a
tree node holds texels of one stretch of a chart; views are counted from `view_base`, after
the light images' views where both go in one tree.
"""

from __future__ import annotations

import math

import numpy as np

from .gather import VplSet
from .gbuffer import TexelGBuffer
from .geometry import TriangleSoup, emission_at, surface_at

MAX_TRIANGLE_SAMPLES = 64  # VPLs of an emitting triangle with no texel of its own, at most
_ROWS_PER_VIEW = 1 << 16  # lightmap rows per tree view (the tree's pixel codes hold 20 bits)


def emits(scene) -> bool:
    """Does a material the scene's meshes use emit light?"""
    return any(scene.materials[inst.material].emissive for inst in scene.instances)


def emission_left_out(scene, options) -> str | None:
    """Why a bake with these options (BakeOptions) leaves the emitting materials' light out,
    or None where it bakes it (or nothing emits)."""
    if not emits(scene):
        return None
    if options.emissive == "off":
        return "--emissive off"
    if options.falloff != "physical":
        return "--falloff seed has no radiometry to read emission in"
    return None


def texel_vpls(texels: TexelGBuffer, irradiance: np.ndarray, view_base: int = 0) -> VplSet:
    """Every covered texel as a VPL reflecting Φr = ρ E A of its irradiance (N, 3) (see the module)."""
    weight = texels.reflectance * irradiance * texels.area[:, None]
    return _at_texels(texels, np.arange(texels.count), texels.normal, weight, view_base)


def emitter_vpls(soup: TriangleSoup, texels: TexelGBuffer, view_base: int = 0) -> tuple[VplSet | None, dict]:
    """(the emitter VPLs of every emitting surface, or None where nothing emits; the report's
    counts): emitting texels, and samples of emitting triangles that have no texel."""
    if texels.emission is None:
        return None, {"emitting_texels": 0}
    rows = np.flatnonzero(texels.emission.max(axis=1) > 0)
    flux = math.pi * texels.emission[rows] * texels.area[rows, None]
    parts = [_at_texels(texels, rows, texels.normal[rows], flux, view_base)]
    sides = soup.double_sided[texels.texel_triangle[rows]]
    if sides.any():  # a double-sided emitter emits from its back face too
        back = rows[sides]
        parts.append(_at_texels(texels, back, -texels.normal[back], flux[sides], view_base))
    samples, sampled_triangles = _untexelled_emitters(soup, texels, view_base + _views(texels))
    if samples is not None:
        parts.append(samples)
    vpls = parts[0]
    for more in parts[1:]:
        vpls = vpls.joined(more)
    counts = {"emitting_texels": int(len(rows)), "double_sided_emitting_texels": int(sides.sum()),
              "triangles_without_texels_sampled": sampled_triangles, "vpls": len(vpls),
              "flux_w": [float(v) for v in vpls.weight.sum(axis=0)]}
    return (vpls if len(vpls) else None), counts


def _views(texels: TexelGBuffer) -> int:
    """Tree views the texels of a lightmap take (one per _ROWS_PER_VIEW rows)."""
    return int(texels.height - 1) // _ROWS_PER_VIEW + 1


def _at_texels(texels: TexelGBuffer, rows: np.ndarray, normal: np.ndarray, weight: np.ndarray,
               view_base: int) -> VplSet:
    """VPLs at texels `rows` with these normals and weights, placed in the tree by their texel."""
    row, col = texels.texel_index[rows, 0], texels.texel_index[rows, 1]
    return VplSet(position=texels.position[rows], normal=np.asarray(normal, dtype=np.float64),
                  weight=np.asarray(weight, dtype=np.float64), area=texels.area[rows],
                  view=(view_base + row // _ROWS_PER_VIEW).astype(np.int64),
                  pixel=np.stack([row % _ROWS_PER_VIEW, col], axis=1).astype(np.int64),
                  triangle=texels.texel_triangle[rows].astype(np.int64))


def _untexelled_emitters(soup: TriangleSoup, texels: TexelGBuffer, view: int) -> tuple[VplSet | None, int]:
    """VPLs sampling the emitting triangles whose lightmap uv has no area (the texel raster
    skips them, so no texel carries their light): (VplSet or None, triangles sampled)."""
    uv = soup.lightmap_uv * np.array([texels.width, texels.height], dtype=np.float64)
    uv_area = 0.5 * np.abs((uv[:, 1, 0] - uv[:, 0, 0]) * (uv[:, 2, 1] - uv[:, 0, 1])
                           - (uv[:, 2, 0] - uv[:, 0, 0]) * (uv[:, 1, 1] - uv[:, 0, 1]))
    triangles = np.flatnonzero(soup.emissive & (uv_area < 0.5e-12))  # texel_raster's _degenerate
    if not len(triangles):
        return None, 0
    corners = soup.positions[triangles]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    texel_area = float(np.median(texels.area)) if texels.count else 1.0
    levels = np.clip(np.ceil(np.log(np.maximum(area / max(texel_area, 1e-300), 1.0)) / np.log(4.0)), 0,
                     round(math.log(MAX_TRIANGLE_SAMPLES, 4))).astype(np.int64)
    tri, bary, patch = [], [], []
    for level in np.unique(levels):
        picked = levels == level
        points = subdivision_centroids(int(level))
        tri.append(np.repeat(triangles[picked], len(points)))
        bary.append(np.tile(points, (int(picked.sum()), 1)))
        patch.append(np.repeat(area[picked] / len(points), len(points)))
    tri, bary, patch = np.concatenate(tri), np.concatenate(bary), np.concatenate(patch)
    surface = surface_at(soup, tri, bary)
    flux = math.pi * emission_at(soup, tri, bary) * patch[:, None]
    index = np.arange(len(tri))
    vpls = VplSet(surface.position, surface.normal, flux, patch, np.full(len(tri), view, dtype=np.int64),
                  np.stack([index // 1024, index % 1024], axis=1).astype(np.int64), tri.astype(np.int64))
    double = soup.double_sided[tri]
    if double.any():
        back = vpls.take(np.flatnonzero(double))
        vpls = vpls.joined(VplSet(back.position, -back.normal, back.weight, back.area, back.view, back.pixel,
                                  back.triangle))
    return vpls, int(len(triangles))


def subdivision_centroids(level: int) -> np.ndarray:
    """(4^level, 2) barycentrics (of corners 1, 2) of the centroids of a triangle cut into
    4^level equal triangles (each edge in 2^level)."""
    n = 1 << level
    points = []
    for i in range(n):
        for j in range(n - i):  # upright cells, then the inverted ones between them
            points.append(((i + 1 / 3) / n, (j + 1 / 3) / n))
            if i + j < n - 1:
                points.append(((i + 2 / 3) / n, (j + 2 / 3) / n))
    return np.array(points)
