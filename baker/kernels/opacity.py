"""Opacity of the scene's surfaces at points on their triangles (numba), one function for every
stage: the light raster (which passes cut-out texels), the texel G-buffer (cut-out texels are
no receivers), the VPLs (which reflect opacity x albedo) and the Embree rays (which pass
1 - opacity at each see-through surface they cross).

opacity = coverage x (1 - transmission) (materials.py): coverage is 1 (OPAQUE), alpha >= cutoff
(MASK) or alpha (BLEND), alpha = factor x baseColor texture alpha x COLOR_0 alpha;
transmission = factor x transmission texture red. Textures are sampled bilinearly at glTF uv
(texel centres at (i + 0.5) / W), as geometry.sample_srgb_texture does, with the sampler's wrap.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

MODE_OPAQUE, MODE_MASK, MODE_BLEND = 0, 1, 2
WRAP_CLAMP, WRAP_MIRROR = 33071, 33648


class OpacityArrays(NamedTuple):
    """What opacity_at reads. M materials, T triangles, K textures (one channel each)."""

    mode: np.ndarray  # (M,) int64 MODE_OPAQUE | MODE_MASK | MODE_BLEND
    alpha: np.ndarray  # (M,) float64 baseColorFactor alpha
    cutoff: np.ndarray  # (M,) float64 alphaCutoff
    transmission: np.ndarray  # (M,) float64 transmissionFactor
    alpha_texture: np.ndarray  # (M,) int64 texture of the alpha channel, -1: none
    transmission_texture: np.ndarray  # (M,) int64 texture of the transmission (red) channel, -1: none
    triangle_material: np.ndarray  # (T,) int64
    alpha_uv: np.ndarray  # (T, 3, 2) float64 corners' uv in the alpha texture (transformed)
    transmission_uv: np.ndarray  # (T, 3, 2) float64 corners' uv in the transmission texture
    color_alpha: np.ndarray  # (T, 3) float64 corners' COLOR_0 alpha (1 without)
    texels: np.ndarray  # (sum of W x H,) float64 every texture's channel in [0, 1], row-major, one after another
    texture_start: np.ndarray  # (K,) int64 where each texture starts in texels
    texture_size: np.ndarray  # (K, 2) int64 width, height
    texture_wrap: np.ndarray  # (K, 2) int64 wrapS, wrapT


@njit(cache=True, inline="always")
def _wrap(i, n, mode):
    if mode == WRAP_CLAMP:
        return min(max(i, 0), n - 1)
    if mode == WRAP_MIRROR:
        period = i % (2 * n)
        return period if period < n else 2 * n - 1 - period
    return i % n


@njit(cache=True)
def _sample(k, u, v, texels, texture_start, texture_size, texture_wrap):
    """Bilinear sample of texture k at uv (u, v)."""
    w, h = texture_size[k, 0], texture_size[k, 1]
    x = u * w - 0.5
    y = v * h - 0.5
    x0 = math.floor(x)
    y0 = math.floor(y)
    fx, fy = x - x0, y - y0
    ix0, iy0 = int(x0), int(y0)
    start = texture_start[k]
    value = 0.0
    for dy in range(2):
        iy = _wrap(iy0 + dy, h, texture_wrap[k, 1])
        wy = fy if dy else 1.0 - fy
        for dx in range(2):
            ix = _wrap(ix0 + dx, w, texture_wrap[k, 0])
            wx = fx if dx else 1.0 - fx
            value += wx * wy * texels[start + iy * w + ix]
    return value


@njit(cache=True)
def opacity_at(t, b1, b2, o):
    """Opacity of triangle t at barycentrics (b1, b2) of its corners 1 and 2; o: OpacityArrays."""
    mode, alpha, cutoff, transmission = o.mode, o.alpha, o.cutoff, o.transmission
    alpha_texture, transmission_texture, alpha_uv, transmission_uv = (o.alpha_texture, o.transmission_texture,
                                                                      o.alpha_uv, o.transmission_uv)
    color_alpha, texels, texture_start, texture_size, texture_wrap = (o.color_alpha, o.texels, o.texture_start,
                                                                      o.texture_size, o.texture_wrap)
    m = o.triangle_material[t]
    b0 = 1.0 - b1 - b2
    coverage = 1.0
    if mode[m] != MODE_OPAQUE:
        a = alpha[m] * (b0 * color_alpha[t, 0] + b1 * color_alpha[t, 1] + b2 * color_alpha[t, 2])
        k = alpha_texture[m]
        if k >= 0:
            u = b0 * alpha_uv[t, 0, 0] + b1 * alpha_uv[t, 1, 0] + b2 * alpha_uv[t, 2, 0]
            v = b0 * alpha_uv[t, 0, 1] + b1 * alpha_uv[t, 1, 1] + b2 * alpha_uv[t, 2, 1]
            a *= _sample(k, u, v, texels, texture_start, texture_size, texture_wrap)
        if mode[m] == MODE_MASK:
            coverage = 1.0 if a >= cutoff[m] else 0.0
        else:
            coverage = min(max(a, 0.0), 1.0)
    through = transmission[m]
    if through > 0.0:
        k = transmission_texture[m]
        if k >= 0:
            u = b0 * transmission_uv[t, 0, 0] + b1 * transmission_uv[t, 1, 0] + b2 * transmission_uv[t, 2, 0]
            v = b0 * transmission_uv[t, 0, 1] + b1 * transmission_uv[t, 1, 1] + b2 * transmission_uv[t, 2, 1]
            through *= _sample(k, u, v, texels, texture_start, texture_size, texture_wrap)
    return coverage * (1.0 - min(max(through, 0.0), 1.0))


@njit(parallel=True, cache=True)
def opacity_points(triangle, bary, o, out):
    """out[i]: opacity at triangle[i] (n,), barycentrics bary[i] (n, 2) of corners 1 and 2; o: OpacityArrays."""
    for i in prange(triangle.shape[0]):
        out[i] = opacity_at(triangle[i], bary[i, 0], bary[i, 1], o)


@njit(cache=True)
def opacity_points_serial(triangle, bary, o, out):
    """opacity_points on one thread, for callers that run on several threads of their own
    (numba's parallel kernels must not be entered from several threads at once)."""
    for i in range(triangle.shape[0]):
        out[i] = opacity_at(triangle[i], bary[i, 0], bary[i, 1], o)
