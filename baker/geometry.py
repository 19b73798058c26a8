"""The scene as one triangle soup, and surface attributes at points on its triangles.

Both G-buffers (texel space and light space) rasterize the same soup and read position,
normal and albedo at their samples through `surface_at`, so the two can never disagree on
what a surface is.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .kernels.opacity import MODE_BLEND, MODE_MASK, MODE_OPAQUE, OpacityArrays, opacity_points
from .materials import BLEND, MASK, Material, TextureRef
from .scene import MeshInstance, Scene
from .unwrap import Atlas

_WRAP_CLAMP, _WRAP_MIRROR = 33071, 33648


@dataclass(frozen=True)
class TriangleSoup:
    positions: np.ndarray  # (T, 3, 3) float64 world corners, counter-clockwise seen from the front
    normals: np.ndarray  # (T, 3, 3) float64 unit corner normals (geometric where the asset's fail)
    geometric_normals: np.ndarray  # (T, 3) float64 unit
    texcoords: np.ndarray  # (T, 3, 2) float64 baseColor texture uv of each corner, transformed (zeros if none)
    lightmap_uv: np.ndarray  # (T, 3, 2) float64 TEXCOORD_1 of each corner, in the atlas's canvas of pages
    material: np.ndarray  # (T,) int32 index into Scene.materials
    instance: np.ndarray  # (T,) int32 index into Scene.instances
    materials: tuple[Material, ...]
    fallback_normal_corners: int  # corners whose asset normal was missing, zero or flipped
    color: np.ndarray | None = None  # (T, 3, 4) float64 COLOR_0 RGBA of each corner; None: no instance has one
    opacity: OpacityArrays | None = None  # None where every material is opaque (kernels/opacity.py)
    emissive_uv: np.ndarray | None = None  # (T, 3, 2) float64 emissiveTexture uv of each corner; None: nothing emits

    @property
    def emissive(self) -> np.ndarray:
        """(T,) bool: triangles whose material emits light."""
        flags = np.array([m.emissive for m in self.materials], dtype=bool)
        return flags[self.material] if len(flags) else np.zeros(len(self.material), bool)

    @property
    def see_through(self) -> np.ndarray:
        """(T,) bool: triangles whose material lets light through somewhere."""
        flags = np.array([m.see_through for m in self.materials], dtype=bool)
        return flags[self.material] if len(flags) else np.zeros(len(self.material), bool)

    @property
    def double_sided(self) -> np.ndarray:
        """(T,) bool: triangles whose material reflects from its back face too."""
        flags = np.array([m.double_sided for m in self.materials], dtype=bool)
        return flags[self.material] if len(flags) else np.zeros(len(self.material), bool)


def build_soup(scene: Scene, atlas: Atlas) -> TriangleSoup:
    """Flatten every charted instance of `scene` into world-space triangles."""
    parts = {k: [] for k in ("pos", "nrm", "geo", "tex", "trans", "emit", "color", "lm", "mat", "inst")}
    fallback = 0
    for index, (inst, chart) in enumerate(zip(scene.instances, atlas.instances)):
        src = chart.vertex_source[chart.triangles]  # (F, 3) instance vertex of each corner
        pos = inst.positions[src]
        geo = np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0])
        geo /= np.linalg.norm(geo, axis=1, keepdims=True)
        if inst.normals is None:
            nrm = np.repeat(geo[:, None, :], 3, axis=1)
            fallback += nrm.shape[0] * 3
        else:
            nrm = inst.normals[src]
            # Zero-length normals (rows zeroed by the loader) and normals on the back of
            # their own face are not usable for shading: fall back to the geometric normal.
            bad = np.einsum("fkc,fc->fk", nrm, geo) <= 1e-3
            fallback += int(bad.sum())
            nrm = np.where(bad[..., None], geo[:, None, :], nrm)
        material = scene.materials[inst.material]
        parts["pos"].append(pos)
        parts["nrm"].append(nrm)
        parts["geo"].append(geo)
        parts["tex"].append(_texture_uv(inst, material.base_color_texture, src))
        parts["trans"].append(_texture_uv(inst, material.transmission_texture, src))
        parts["emit"].append(_texture_uv(inst, material.emissive_texture, src))
        parts["color"].append(inst.color[src] if inst.color is not None else np.ones(src.shape + (4,)))
        parts["lm"].append(atlas.canvas_uv(index))
        parts["mat"].append(np.full(len(src), inst.material, dtype=np.int32))
        parts["inst"].append(np.full(len(src), index, dtype=np.int32))
    material = np.concatenate(parts["mat"])
    color = np.concatenate(parts["color"]) if any(inst.color is not None for inst in scene.instances) else None
    transmission_uv = np.concatenate(parts["trans"])
    return TriangleSoup(
        positions=np.concatenate(parts["pos"]),
        normals=np.concatenate(parts["nrm"]),
        geometric_normals=np.concatenate(parts["geo"]),
        texcoords=np.concatenate(parts["tex"]),
        lightmap_uv=np.concatenate(parts["lm"]),
        material=material,
        instance=np.concatenate(parts["inst"]),
        materials=scene.materials,
        fallback_normal_corners=fallback,
        color=color,
        opacity=_opacity_arrays(scene.materials, material, np.concatenate(parts["tex"]), transmission_uv, color),
        emissive_uv=np.concatenate(parts["emit"]) if any(m.emissive for m in scene.materials) else None,
    )


def _texture_uv(inst: MeshInstance, texture: TextureRef | None, src: np.ndarray) -> np.ndarray:
    """(F, 3, 2) the uv at which `texture` is sampled at each corner (zeros without it)."""
    uv = inst.texcoord(texture.texcoord) if texture is not None else None
    if uv is None:
        return np.zeros(src.shape + (2,))
    return texture.transformed(uv[src])


def _opacity_arrays(materials, material, alpha_uv, transmission_uv, color) -> OpacityArrays | None:
    """The OpacityArrays of the soup, or None where every material is opaque."""
    if not any(m.see_through for m in materials):
        return None
    channels, starts, sizes, wraps = [], [], [], []

    def add(texture: TextureRef | None, channel: int) -> int:
        if texture is None:
            return -1
        image = texture.image[:, :, channel].astype(np.float64) / 255.0
        starts.append(sum(c.size for c in channels))
        sizes.append((image.shape[1], image.shape[0]))
        wraps.append(texture.wrap)
        channels.append(image.reshape(-1))
        return len(channels) - 1

    modes = {MASK: MODE_MASK, BLEND: MODE_BLEND}
    alpha_texture = [add(m.base_color_texture, 3) if m.alpha_mode != "OPAQUE" else -1 for m in materials]
    transmission_texture = [add(m.transmission_texture, 0) for m in materials]
    return OpacityArrays(
        mode=np.array([modes.get(m.alpha_mode, MODE_OPAQUE) for m in materials], dtype=np.int64),
        alpha=np.array([m.base_color_factor[3] for m in materials], dtype=np.float64),
        cutoff=np.array([m.alpha_cutoff for m in materials], dtype=np.float64),
        transmission=np.array([m.transmission_factor for m in materials], dtype=np.float64),
        alpha_texture=np.array(alpha_texture, dtype=np.int64),
        transmission_texture=np.array(transmission_texture, dtype=np.int64),
        triangle_material=material.astype(np.int64),
        alpha_uv=np.ascontiguousarray(alpha_uv),
        transmission_uv=np.ascontiguousarray(transmission_uv),
        color_alpha=np.ascontiguousarray(color[:, :, 3]) if color is not None else np.ones((len(material), 3)),
        texels=np.concatenate(channels) if channels else np.zeros(1),
        texture_start=np.array(starts, dtype=np.int64).reshape(-1),
        texture_size=np.array(sizes, dtype=np.int64).reshape(-1, 2),
        texture_wrap=np.array(wraps, dtype=np.int64).reshape(-1, 2),
    )


def coverage_at(soup: TriangleSoup, triangle: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """(N,) float64 alpha coverage at points (opacity_at's arguments): the opacity without
    transmission, 0 where alpha cuts the surface away."""
    if soup.opacity is None:
        return np.ones(len(triangle))
    without = soup.opacity._replace(transmission=np.zeros_like(soup.opacity.transmission))
    return opacity_at(dataclasses.replace(soup, opacity=without), triangle, bary)


def no_opacity() -> OpacityArrays:
    """OpacityArrays for a scene of opaque materials (kernels take them, never read them)."""
    one = np.zeros(1, dtype=np.int64)
    return OpacityArrays(one, np.ones(1), np.zeros(1), np.zeros(1), one - 1, one - 1, one, np.zeros((1, 3, 2)),
                         np.zeros((1, 3, 2)), np.ones((1, 3)), np.zeros(1), one, np.ones((1, 2), np.int64),
                         np.zeros((1, 2), np.int64))


def opacity_at(soup: TriangleSoup, triangle: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """(N,) float64 opacity (the share of light the surface stops) at points given by triangle
    (N,) and barycentrics (N, 2) of corners 1, 2: 1 everywhere in a scene of opaque materials."""
    out = np.ones(len(triangle))
    if soup.opacity is None or len(triangle) == 0:
        return out
    opacity_points(np.asarray(triangle, dtype=np.int64), np.ascontiguousarray(bary, dtype=np.float64),
                   soup.opacity, out)
    return out


@dataclass(frozen=True)
class SurfacePoints:
    position: np.ndarray  # (N, 3) float64 world
    normal: np.ndarray  # (N, 3) float64 unit shading normal
    geometric_normal: np.ndarray  # (N, 3) float64 unit
    albedo: np.ndarray  # (N, 3) float64 linear RGB in [0, 1]


# Points surface_at interpolates at once: its gathers of corners are (n, 3, 3) each, 72 bytes a
# point, which for a 4096² lightmap's every texel at once would be a gigabyte.
_SURFACE_CHUNK = 1 << 20


def surface_at(soup: TriangleSoup, triangle: np.ndarray, bary: np.ndarray) -> SurfacePoints:
    """Attributes at points given by triangle index (N,) and barycentrics (N, 2) of corners 1, 2."""
    if len(triangle) <= _SURFACE_CHUNK:
        return _surface_at(soup, triangle, bary)
    out = SurfacePoints(*(np.empty((len(triangle), 3)) for _ in range(4)))
    for first in range(0, len(triangle), _SURFACE_CHUNK):
        rows = slice(first, first + _SURFACE_CHUNK)
        part = _surface_at(soup, triangle[rows], bary[rows])
        for name in ("position", "normal", "geometric_normal", "albedo"):
            getattr(out, name)[rows] = getattr(part, name)
    return out


def _surface_at(soup: TriangleSoup, triangle: np.ndarray, bary: np.ndarray) -> SurfacePoints:
    b = np.empty((len(triangle), 3))
    b[:, 1:] = bary
    b[:, 0] = 1.0 - bary[:, 0] - bary[:, 1]
    position = np.einsum("nk,nkc->nc", b, soup.positions[triangle])
    geo = soup.geometric_normals[triangle]
    normal = np.einsum("nk,nkc->nc", b, soup.normals[triangle])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    ok = length[:, 0] > 1e-6  # opposite corner normals can cancel: use the face's normal
    normal = np.where(ok[:, None], normal / np.where(ok, length[:, 0], 1.0)[:, None], geo)
    albedo = albedo_at(soup, triangle, b)
    return SurfacePoints(position=position, normal=normal, geometric_normal=geo, albedo=albedo)


def albedo_at(soup: TriangleSoup, triangle: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Linear albedo (N, 3) at points given by triangle (N,) and all three barycentrics (N, 3):
    baseColorFactor x baseColorTexture (sRGB-decoded, through its KHR_texture_transform) x COLOR_0."""
    materials = soup.material[triangle]
    albedo = np.array([m.base_color_factor[:3] for m in soup.materials], dtype=np.float64).reshape(-1, 3)[materials]
    for index, material in enumerate(soup.materials):
        texture = material.base_color_texture
        if texture is None:
            continue
        rows = np.flatnonzero(materials == index)
        texcoord = np.einsum("nk,nkc->nc", b[rows], soup.texcoords[triangle[rows]])
        albedo[rows] *= sample_srgb_texture(texture.image[:, :, :3], texcoord, texture.wrap)
    if soup.color is not None:  # COLOR_0 multiplies baseColor (linear, interpolated)
        albedo *= np.einsum("nk,nkc->nc", b, soup.color[triangle][:, :, :3])
    return albedo


def emission_at(soup: TriangleSoup, triangle: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """(N, 3) float64 emitted radiance L_e (W/m²/sr) at points given by triangle (N,) and
    barycentrics (N, 2) of corners 1, 2: emissiveFactor x strength x emissiveTexture
    (sRGB-decoded, through its KHR_texture_transform); zero where the material emits nothing."""
    out = np.zeros((len(triangle), 3))
    if soup.emissive_uv is None or len(triangle) == 0:
        return out
    b = np.empty((len(triangle), 3))
    b[:, 1:] = bary
    b[:, 0] = 1.0 - bary[:, 0] - bary[:, 1]
    materials = soup.material[triangle]
    for index, material in enumerate(soup.materials):
        if not material.emissive:
            continue
        rows = np.flatnonzero(materials == index)
        out[rows] = material.emissive_factor
        texture = material.emissive_texture
        if texture is not None and len(rows):
            texcoord = np.einsum("nk,nkc->nc", b[rows], soup.emissive_uv[triangle[rows]])
            out[rows] *= sample_srgb_texture(texture.image[:, :, :3], texcoord, texture.wrap)
    return out


def srgb_to_linear(encoded: np.ndarray) -> np.ndarray:
    """The sRGB transfer function, inverted: encoded values in [0, 1] to linear."""
    c = np.asarray(encoded, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


_SRGB_TABLE = srgb_to_linear(np.arange(256) / 255.0)


def sample_srgb_texture(image: np.ndarray, uv: np.ndarray, wrap: tuple[int, int]) -> np.ndarray:
    """Bilinear sample of an (H, W, 3) uint8 sRGB image at glTF uv (N, 2), blended in linear."""
    h, w = image.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    out = 0.0
    for dx, dy, weight in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        ix = _wrap_index(x0.astype(np.int64) + dx, w, wrap[0])
        iy = _wrap_index(y0.astype(np.int64) + dy, h, wrap[1])
        out = out + weight * _SRGB_TABLE[image[iy, ix]]
    return out


def _wrap_index(i: np.ndarray, n: int, mode: int) -> np.ndarray:
    if mode == _WRAP_CLAMP:
        return np.clip(i, 0, n - 1)
    if mode == _WRAP_MIRROR:
        period = np.mod(i, 2 * n)
        return np.where(period < n, period, 2 * n - 1 - period)
    return np.mod(i, n)
