"""The light baked into the base colour: albedo x E / pi, exposed, clipped, sRGB-encoded.

For `--bake-into basecolor`: a viewer with no lightmap support shows an unlit texture as it is,
so the texture holds the outgoing radiance of the Lambertian surface, L = albedo E / pi, tone-
mapped as three.js's LinearToneMapping does (L times the exposure, clipped to [0, 1]) and
encoded with the sRGB transfer function. The viewer shows the lightmap form the same way, so
the two forms of one bake look alike at one exposure. An emitting surface whose emission the
bake baked adds its own radiance L_e (an unlit material shows no emissive of its own).
"""

from __future__ import annotations

import numpy as np

from .dilate import dilate
from .gbuffer import TexelGBuffer

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 / sRGB primaries
# The automatic exposure puts this percentile of the lit texels' luminance at white.
WHITE_PERCENTILE = 99.0


def outgoing_radiance(albedo: np.ndarray, irradiance: np.ndarray) -> np.ndarray:
    """L = albedo E / pi (W/m²/sr) of a Lambertian surface; (..., 3) each."""
    return albedo * irradiance / np.pi


def auto_exposure(radiance: np.ndarray) -> float:
    """The exposure that puts the WHITE_PERCENTILE of the (N, 3) radiances' luminance at 1."""
    luminance = np.asarray(radiance, dtype=np.float64).reshape(-1, 3) @ LUMINANCE
    lit = luminance[luminance > 0]
    white = float(np.percentile(lit, WHITE_PERCENTILE)) if lit.size else 0.0
    return 1.0 / white if white > 0 else 1.0


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer function: linear values in [0, 1] to encoded values in [0, 1]."""
    c = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def tone_map_srgb8(radiance: np.ndarray, exposure: float) -> np.ndarray:
    """uint8 sRGB of radiance (..., 3) times `exposure`, clipped to [0, 1] (LinearToneMapping)."""
    return np.rint(linear_to_srgb(np.asarray(radiance) * exposure) * 255.0).astype(np.uint8)


def baked_basecolor(texels: TexelGBuffer, lightmap: np.ndarray, exposure: float, emission: bool = False) -> np.ndarray:
    """(H, W, 3) uint8 sRGB atlas on the lightmap's layout: each covered texel's tone-mapped
    albedo x E / pi (plus its emitted radiance L_e with `emission`), dilated into the
    uncovered texels like the lightmap."""
    rows, cols = texels.texel_index.T
    radiance = outgoing_radiance(texels.albedo, lightmap[rows, cols, :3])
    if emission and texels.emission is not None:
        radiance = radiance + texels.emission
    image, _ = dilate(texels.to_image(radiance), texels.covered)
    return tone_map_srgb8(image, exposure)
