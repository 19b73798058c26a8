"""How a point or spot light's intensity falls off (DESIGN.md, KHR_lights_punctual): the one
definition every stage uses (direct light, the VPLs' flux, seed mode, the reference).

    spot cone:     a = clamp(cos_axis * scale + offset, 0, 1), attenuation a²,
                   scale = 1 / max(0.001, cos(inner) - cos(outer)), offset = -cos(outer) * scale
                   (lights.Light.spot_scale, spot_offset; cos_axis = dot(spot direction, -L))
    range window:  clamp(1 - (d / range)^4, 0, 1)², 1 where the light has no range
    distance law:  INVERSE_SQUARE  1 / d², times the window: irradiance per unit intensity
                   PER_STERADIAN   1, times the window: flux per steradian (a VPL's Φk = I ... Ωk)
                   SEED            the report's 1 / (1 + d^exp), no window (its equation 1.1)

A directional light has no falloff (1): callers handle it before asking.
"""

import math

from numba import njit, prange

INVERSE_SQUARE = 0
PER_STERADIAN = 1
SEED = 2


@njit(cache=True, inline="always")
def spot_cone(cos_axis, spot_scale, spot_offset):
    """The extension's cone attenuation a²."""
    a = min(1.0, max(0.0, cos_axis * spot_scale + spot_offset))
    return a * a


@njit(cache=True, inline="always")
def range_window(d, light_range):
    """clamp(1 - (d / range)^4, 0, 1)², 1 for an infinite range."""
    if not math.isfinite(light_range):
        return 1.0
    ratio = d / light_range
    window = min(1.0, max(0.0, 1.0 - ratio * ratio * ratio * ratio))
    return window * window


@njit(cache=True, inline="always")
def falloff(is_spot, d, cos_axis, light_range, spot_scale, spot_offset, law, seed_exponent):
    """The factor on a point or spot light's intensity at distance d and cos_axis off its axis."""
    if law == SEED:
        value = 1.0 / (1.0 + d**seed_exponent)
    else:
        value = range_window(d, light_range)
        if law == INVERSE_SQUARE:
            value /= d * d
    if is_spot:
        value *= spot_cone(cos_axis, spot_scale, spot_offset)
    return value


@njit(parallel=True, cache=True)
def falloffs(is_spot, d, cos_axis, light_range, spot_scale, spot_offset, law, seed_exponent, out):
    """`falloff` for one light at many points: d, cos_axis (n,) float64 into out (n,)."""
    for i in prange(d.shape[0]):
        out[i] = falloff(is_spot, d[i], cos_axis[i], light_range, spot_scale, spot_offset, law, seed_exponent)
