"""Stage 4, light G-buffers: the scene seen from every light, shadow-map style (report §1.2.1).

Views per light:
- point: six cube faces;
- spot: one perspective view over its outer cone, or cube faces (those the cone misses are
  skipped) when the cone is wider than 60° and one view would stretch its pixels;
- directional: one orthographic view fitted to the scene's bounding sphere (the sky's views
  too: each a directional light, lights/sky_views.py).
Every view has a guard band of a few pixels beyond its own domain, so shadow filtering near a
view's edge reads real depths; guard pixels are no VPLs (they belong to another face).

Per pixel that sees a surface (a VPL): position, normal, albedo, patch area and the flux that
reaches it (DESIGN.md): point or spot light `Φk = I spot(ωk) window(dk) Ωk` with the pinhole
pixel solid angle `Ωk = du dv f / (f² + u² + v²)^(3/2)`; directional `Φk = E0 a⊥`.
The patch area is `Ak = Ωk dk² / cos θk` (or `a⊥ / cos θk`), cos θk clamped at 1e-3.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .geometry import TriangleSoup, no_opacity, opacity_at, surface_at
from .kernels.light_raster import ORTHOGRAPHIC, PERSPECTIVE, bands_per_view, rasterize_views
from .kernels.falloff import PER_STERADIAN
from .lights import Light
from .options import BakeOptions
from .sky_vpls import sampled_sky_views
from .transforms import frame_around

# Cube faces: (name, forward, up). Right = forward x up would flip handedness per face;
# the projection only needs an orthonormal frame, so right = up x forward throughout.
_CUBE_FACES = (
    ("+x", (1, 0, 0), (0, 1, 0)),
    ("-x", (-1, 0, 0), (0, 1, 0)),
    ("+y", (0, 1, 0), (0, 0, -1)),
    ("-y", (0, -1, 0), (0, 0, 1)),
    ("+z", (0, 0, 1), (0, 1, 0)),
    ("-z", (0, 0, -1), (0, 1, 0)),
)
SINGLE_SPOT_VIEW_MAX_CONE = math.radians(60.0)
_MIN_COS_VPL = 1e-3


@dataclass(frozen=True)
class LightView:
    light: int  # index into Scene.lights
    face: str  # "+x" ... "-z", "spot" or "sun"
    projection: int  # PERSPECTIVE or ORTHOGRAPHIC
    origin: np.ndarray  # (3,) light position, or the centre of the orthographic image plane
    right: np.ndarray  # (3,) unit, image +x
    up: np.ndarray  # (3,) unit, image +y (rows grow downwards)
    forward: np.ndarray  # (3,) unit, viewing direction
    half: float  # tan of the half field of view, or half width in world units (guard included)
    domain: float  # |u|, |v| at most this (plane units) for a pixel to count as a VPL
    near: float  # perspective near plane, world units
    vpl_stride: int = 1  # one pixel in stride² is a VPL, standing for all of them (the sky's views)
    vpl_phase: tuple = (0, 0)  # (row, col) offset of the pixels that are
    layer: int = 0  # 0: the nearest surfaces; k: the surfaces behind layer k - 1 where that lets light through


@dataclass(frozen=True)
class VPLs:
    """The surface patches one view sees, lit by its light: the second bounce's emitters."""

    view: np.ndarray  # (K,) int32 index into LightGBuffers.views
    pixel: np.ndarray  # (K, 2) int32 (row, col)
    position: np.ndarray  # (K, 3) float64 world
    normal: np.ndarray  # (K, 3) float64 unit shading normal
    albedo: np.ndarray  # (K, 3) float64 albedo x opacity: the share of the flux it reflects
    flux: np.ndarray  # (K, 3) float64 W reaching the patch (not yet reflected), through what lies in front
    area: np.ndarray  # (K,) float64 patch area, world units²
    transmitted: np.ndarray | None = None  # (K,) float64 share of the light's flux the surfaces in front let
    #                                        through (1 on the nearest layer); None: 1 everywhere


@dataclass(frozen=True)
class LightGBuffers:
    resolution: int  # every view is resolution x resolution
    views: tuple[LightView, ...]
    distance: np.ndarray  # (V, R, R) float64 distance to the nearest surface (inf: none)
    triangle: np.ndarray  # (V, R, R) int32 soup triangle of that surface (-1: none)
    planes: np.ndarray  # (T, 4) float64 per soup triangle: unit geometric normal g, dot(g, corner)
    vpls: VPLs | None  # None where the bake needs no second bounce
    per_light: tuple[dict, ...]  # per light: views made, skipped and why, VPL counts
    opacity: np.ndarray | None = None  # (V, R, R) float64 opacity of the surface each pixel sees (1: none)
    next_layer: np.ndarray | None = None  # (V,) int64 the view of the surfaces behind each view's, -1: none

    def view_arrays(self) -> tuple[np.ndarray, ...]:
        """The views as kernels take them: projection (V,) int64, origin, right, up,
        forward (V, 3) float64 and half (V,) float64."""
        views = self.views
        return (np.array([v.projection for v in views], dtype=np.int64),
                np.array([v.origin for v in views], dtype=np.float64).reshape(-1, 3),
                np.array([v.right for v in views], dtype=np.float64).reshape(-1, 3),
                np.array([v.up for v in views], dtype=np.float64).reshape(-1, 3),
                np.array([v.forward for v in views], dtype=np.float64).reshape(-1, 3),
                np.array([v.half for v in views], dtype=np.float64))


def build_light_gbuffers(lights, soup: TriangleSoup, bounds: np.ndarray, options: BakeOptions,
                         with_vpls: bool = True) -> LightGBuffers:
    """Rasterize `soup` from every light in `lights` at options.light_resolution.

    The VPLs (position, normal, albedo, flux and area of every lit pixel) are only built
    `with_vpls`: the direct light needs no more than the depth and triangle images.
    """
    res = options.light_resolution
    guard_pixels = options.pcf_radius + 2
    centre = 0.5 * (bounds[0] + bounds[1])
    radius = max(0.5 * float(np.linalg.norm(bounds[1] - bounds[0])), 1e-300)
    views: list[LightView] = []
    per_light = []
    for index, light in enumerate(lights):
        info = {"name": light.name, "kind": light.kind, "views": [], "skipped_views": {}, "pixels_hit": 0, "vpls": 0,
                "pixels_not_vpls": {}}
        per_light.append(info)
        if not np.any(light.radiant > 0):
            info["skipped"] = "zero intensity or black colour"
            continue
        for view in _views_for(index, light, centre, radius, res, guard_pixels):
            reason = _view_skip_reason(view, light, res)
            if reason:
                info["skipped_views"][view.face] = reason
            else:
                views.append(view)
                info["views"].append(view.face)

    views, distance, triangle, bary, opacity, next_layer = _rasterize_layers(views, soup, res)
    # A view that sees no triangle holds no VPL and no occluder, and no receiver can lie in
    # its frustum: drop it (a shadow lookup into a missing view finds the receiver unshadowed).
    seen = (triangle >= 0).reshape(len(views), res * res).any(axis=1)
    for view, was_seen in zip(views, seen):
        if not was_seen and view.layer == 0:
            info = per_light[view.light]
            info["views"].remove(view.face)
            info["skipped_views"][view.face] = "sees no geometry"
        elif was_seen and view.layer > 0:
            per_light[view.light]["views"].append(f"{view.face} layer {view.layer}")
    kept = np.flatnonzero(seen)
    renumber = np.full(len(views) + 1, -1, dtype=np.int64)
    renumber[kept] = np.arange(len(kept))
    next_layer = renumber[next_layer[kept]]  # -1 (none) maps to renumber[-1] = -1
    views = [views[i] for i in kept]
    distance, triangle, bary, opacity = distance[seen], triangle[seen], bary[seen], opacity[seen]
    transmitted = _transmitted(opacity, next_layer)

    for vi, view in enumerate(views):
        per_light[view.light]["pixels_hit"] += int((triangle[vi] >= 0).sum())
    vpls = None
    if with_vpls:
        # The sky's many views see the same surfaces: each keeps one pixel in stride² as a VPL,
        # and the gather merges them per cell (sky_vpls.py).
        views = sampled_sky_views(views, lights, distance, triangle, soup.geometric_normals)
        parts = [_view_vpls(vi, view, lights[view.light], res, distance[vi], triangle[vi], bary[vi], soup,
                            transmitted[vi], opacity[vi]) for vi, view in enumerate(views)]
        for view, (not_vpls, _) in zip(views, parts):
            skipped = per_light[view.light]["pixels_not_vpls"]
            for reason, n in not_vpls.items():
                skipped[reason] = skipped.get(reason, 0) + n
        columns = [arrays for _, arrays in parts] or [_NO_VPLS]
        view_ids, pixels, tris, barys, flux, area, back, through, stops = (np.concatenate(col) for col in zip(*columns))
        surface = surface_at(soup, tris, barys)
        # A double-sided surface the light sees from behind reflects from its back face; a
        # see-through one reflects the share it stops (opacity x albedo).
        normal = np.where(back[:, None], -surface.normal, surface.normal)
        vpls = VPLs(view=view_ids, pixel=pixels, position=surface.position, normal=normal,
                    albedo=surface.albedo * stops[:, None], flux=flux, area=area,
                    transmitted=through if soup.opacity is not None else None)
        for vi, view in enumerate(views):
            per_light[view.light]["vpls"] += int((view_ids == vi).sum())
    return LightGBuffers(
        resolution=res,
        views=tuple(views),
        distance=distance,
        triangle=triangle,
        planes=triangle_planes(soup),
        vpls=vpls,
        per_light=tuple(per_light),
        opacity=opacity,
        next_layer=next_layer,
    )


def triangle_planes(soup: TriangleSoup) -> np.ndarray:
    """(T, 4) float64: each triangle's unit geometric normal g and dot(g, corner 0)."""
    g = soup.geometric_normals
    return np.concatenate([g, np.einsum("tc,tc->t", g, soup.positions[:, 0])[:, None]], axis=1)


def _views_for(index: int, light: Light, centre, radius, res, guard_pixels):
    near = radius * 1e-9
    # The domain spans res - 2 * guard_pixels whole pixels, so its border is a pixel border
    # and cube faces tile the sphere of directions without overlap.
    guard = res / (res - 2.0 * guard_pixels)
    if light.kind == "directional":
        forward = light.direction
        up, right = frame_around(forward)
        half = radius * guard
        yield LightView(index, "sky" if light.part_of == "sky" else "sun", ORTHOGRAPHIC,
                        centre - forward * radius * 1.01, right, up, forward, half, half, near)
        return
    if light.kind == "spot" and light.outer_cone <= SINGLE_SPOT_VIEW_MAX_CONE:
        forward = light.direction
        up, right = frame_around(forward)
        domain = math.tan(light.outer_cone)
        yield LightView(index, "spot", PERSPECTIVE, light.position, right, up, forward,
                        domain * guard, domain, near)
        return
    for name, forward, up in _CUBE_FACES:
        forward, up = np.array(forward, float), np.array(up, float)
        yield LightView(index, name, PERSPECTIVE, light.position, np.cross(up, forward), up,
                        forward, guard, 1.0, near)


def _view_skip_reason(view: LightView, light: Light, res: int) -> str | None:
    """Why a view can be left out before rasterizing it, or None."""
    if light.kind != "spot" or view.face == "spot":
        return None
    a, b = _plane_coords(view, res)
    dirs = view.forward + a[..., None] * view.right + b[..., None] * view.up
    cos_axis = (dirs @ light.direction) / np.linalg.norm(dirs, axis=-1)
    if not np.any(cos_axis > math.cos(light.outer_cone)):  # the cone's attenuation is 0 on every pixel
        return "outside the spot cone"
    return None


def _plane_coords(view: LightView, res: int):
    """(R, R) image-plane coordinates (a right, b up) of every pixel centre."""
    centres = (np.arange(res) + 0.5) * (2.0 * view.half / res) - view.half
    return centres[None, :], -centres[:, None] * np.ones((1, res))


_NO_VPLS = (np.zeros(0, np.int32), np.zeros((0, 2), np.int32), np.zeros(0, np.int32),
            np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, bool), np.zeros(0), np.zeros(0))


@lru_cache(maxsize=4)
def _morton_pixels(res: int) -> tuple[np.ndarray, np.ndarray]:
    """Every (row, col) of a res x res image in Morton order (row in the even bits): a view's
    VPLs are listed so, so that every square block of pixels a quad-tree node covers is one
    run of them and the tree's build reads them in order, not a row of the image apart."""
    bits = max(1, (res - 1).bit_length())
    code = np.arange(1 << (2 * bits), dtype=np.int64)
    rows = np.zeros_like(code)
    cols = np.zeros_like(code)
    for bit in range(bits):
        rows |= ((code >> (2 * bit)) & 1) << bit
        cols |= ((code >> (2 * bit + 1)) & 1) << bit
    inside = (rows < res) & (cols < res)
    rows, cols = rows[inside], cols[inside]
    rows.flags.writeable = cols.flags.writeable = False  # shared by every call (cached)
    return rows, cols


def _view_vpls(vi, view: LightView, light: Light, res, distance, triangle, bary, soup: TriangleSoup,
               transmitted, opacity):
    """The VPLs of one view: ({why: count} of hit pixels that are no VPL, ((K,) view ids,
    (K, 2) pixels, triangles, barycentrics, (K, 3) flux reaching each patch, (K,) patch areas,
    (K,) bool seen from behind, (K,) share transmitted to it, (K,) its opacity)) for the K hit
    pixels that are VPLs: inside the view's own domain, facing the light (or double-sided),
    with non-zero flux. transmitted and opacity (R, R): the view's."""
    rows, cols = _morton_pixels(res)
    hit = triangle[rows, cols] >= 0
    rows, cols = rows[hit], cols[hit]
    tri = triangle[rows, cols]
    d = distance[rows, cols]
    stride = view.vpl_stride
    sampled = ((rows + view.vpl_phase[0]) % stride == 0) & ((cols + view.vpl_phase[1]) % stride == 0)
    pixel = 2.0 * view.half / res
    a = (cols + 0.5) * pixel - view.half
    b = view.half - (rows + 0.5) * pixel
    inside = (np.abs(a) <= view.domain) & (np.abs(b) <= view.domain) & sampled
    geo = soup.geometric_normals[tri]
    if view.projection == ORTHOGRAPHIC:
        cos_patch = -(geo @ view.forward)
        weight = np.ones(len(rows))
        omega_d2 = np.full(len(rows), pixel * pixel * stride * stride)  # the pixels' area across the beam
        base = light.radiant[None, :] * (pixel * pixel * stride * stride)
    else:
        ray = view.forward[None, :] + a[:, None] * view.right + b[:, None] * view.up
        to_patch = ray / np.linalg.norm(ray, axis=1, keepdims=True)
        omega = pixel * pixel / (1.0 + a * a + b * b) ** 1.5
        weight = omega * light.falloff(d, to_patch @ light.direction, PER_STERADIAN)
        cos_patch = -np.einsum("nc,nc->n", geo, to_patch)
        omega_d2 = omega * d * d
        base = weight[:, None] * light.radiant[None, :]
    back = (cos_patch < 0.0) & soup.double_sided[tri]  # seen from behind, reflecting from its back face
    cos_patch = np.where(back, -cos_patch, cos_patch)
    facing = cos_patch > 0.0  # a one-sided back face casts shadow but reflects nothing forward
    through = transmitted[rows, cols]
    weight = weight * through
    ok = inside & facing & (weight > 0)
    not_vpls = {
        "guard band (another view's directions)": int((~inside & sampled).sum()),
        "not one of the sky view's sampled pixels": int((~sampled).sum()),
        "back face seen by the light": int((inside & ~facing).sum()),
        "no flux (outside the spot cone or range, or behind what stops it)":
            int((inside & facing & ~(weight > 0)).sum()),
    }
    flux = (np.broadcast_to(base, (len(rows), 3)) * through[:, None])[ok]
    area = omega_d2[ok] / np.maximum(cos_patch[ok], _MIN_COS_VPL)
    pixels = np.stack([rows[ok], cols[ok]], axis=1).astype(np.int32)
    return not_vpls, (np.full(int(ok.sum()), vi, dtype=np.int32), pixels, tri[ok],
                       bary[rows[ok], cols[ok]], np.ascontiguousarray(flux), area, back[ok], through[ok],
                       opacity[rows[ok], cols[ok]])


# At most this many surfaces are seen one behind the other through see-through ones, and a
# surface behind others that let through less than MIN_TRANSMITTED of the light is left out.
MAX_LAYERS = 4
MIN_TRANSMITTED = 1e-3


def _rasterize_layers(views, soup: TriangleSoup, res: int):
    """Rasterize `views`, then, where a pixel's surface lets light through (opacity < 1), the
    surfaces behind it, as views of their own (LightView.layer): (views, distance, triangle,
    bary, opacity (V, R, R), next_layer (V,)). Cut-out texels (opacity 0) are passed
    through by the raster itself."""
    see_through = soup.see_through
    arrays = soup.opacity if soup.opacity is not None else no_opacity()
    positions = np.ascontiguousarray(soup.positions)
    all_views, images, next_layer = [], [], []
    layer_views, beyond = list(views), np.full((len(views), res, res), -np.inf)
    shown = np.ones((len(views), res, res))  # the share of the light that reaches each layer's pixels
    for layer in range(MAX_LAYERS):
        if not layer_views:
            break
        count = len(layer_views)
        distance = np.full((count, res, res), np.inf)
        triangle = np.full((count, res, res), -1, dtype=np.int32)
        bary = np.zeros((count, res, res, 2))
        rasterize_views(positions, *_view_fields(layer_views), beyond, see_through, arrays, distance, triangle, bary,
                        bands_per_view(count))
        opacity = np.ones((count, res, res))
        hit = triangle >= 0
        if see_through.any():
            partial_hit = hit & see_through[np.maximum(triangle, 0)]
            opacity[partial_hit] = opacity_at(soup, triangle[partial_hit], bary[partial_hit])
        first = len(all_views)
        all_views += layer_views
        images.append((distance, triangle, bary, opacity))
        next_layer += [-1] * count
        # What the surfaces of this layer let through, for the next one behind them.
        shown = shown * np.where(hit, 1.0 - opacity, 0.0)
        behind = shown >= MIN_TRANSMITTED
        deeper = [i for i in range(count) if behind[i].any()]
        for i in deeper:
            next_layer[first + i] = len(all_views) + deeper.index(i)
        layer_views = [dataclasses.replace(layer_views[i], layer=layer + 1) for i in deeper]
        d = distance[deeper]
        beyond = np.where(behind[deeper], d + 1e-7 * np.abs(d), np.inf)
        shown = shown[deeper]
    distance, triangle, bary, opacity = (np.concatenate(parts) for parts in zip(*images)) if images else (
        np.zeros((0, res, res)), np.zeros((0, res, res), np.int32), np.zeros((0, res, res, 2)), np.zeros((0, res, res)))
    return all_views, distance, triangle, bary, opacity, np.array(next_layer, dtype=np.int64)


def _view_fields(views):
    """The views' projection, origin, right, up, forward, half and near as rasterize_views takes them."""
    return (np.array([v.projection for v in views], dtype=np.int64),
            np.array([v.origin for v in views], dtype=np.float64).reshape(-1, 3),
            np.array([v.right for v in views], dtype=np.float64).reshape(-1, 3),
            np.array([v.up for v in views], dtype=np.float64).reshape(-1, 3),
            np.array([v.forward for v in views], dtype=np.float64).reshape(-1, 3),
            np.array([v.half for v in views], dtype=np.float64),
            np.array([v.near for v in views], dtype=np.float64))


def _transmitted(opacity: np.ndarray, next_layer: np.ndarray) -> np.ndarray:
    """(V, R, R) share of the light that reaches each view's surfaces through the layers in
    front of them (1 on the nearest layer)."""
    out = np.ones_like(opacity)
    for v in range(len(next_layer)):  # a layer's view comes after the one in front of it
        u = next_layer[v]
        if u >= 0:
            out[u] = out[v] * (1.0 - opacity[v])
    return out
