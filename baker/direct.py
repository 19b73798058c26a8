"""Stage 5, direct light: every texel projected into the light G-buffers (report step 3).

E = I * spot(ω) * window(d) * max(0, cos θp) / d² for point and spot lights, E0 * max(0, cos θp)
for directional ones (DESIGN.md), times a percentage-closer-filtered shadow-map visibility;
in seed mode the report's equation 1.1, falloff 1 / (1 + d^exp).
The irradiance itself is evaluated at the texel's exact position, so only the visibility
carries the light image's discretization.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .gbuffer import TexelGBuffer
from .kernels.direct_light import KIND_DIRECTIONAL, KIND_POINT, KIND_SPOT, direct_irradiance
from .light_gbuffer import LightGBuffers
from .options import BakeOptions

_KIND_CODES = {"point": KIND_POINT, "spot": KIND_SPOT, "directional": KIND_DIRECTIONAL}
_CUBE_ORDER = ("+x", "-x", "+y", "-y", "+z", "-z")


def direct_light(texels: TexelGBuffer, lights, light_gbuffers: LightGBuffers, options: BakeOptions,
                 scene_extent: float, occluder=None) -> np.ndarray:
    """(N, 3) float64 direct irradiance of every covered texel, W/m² (or lux).

    With --direct-shadows embree or auto (and an occluder) visibility is one ray per texel and
    light instead of the shadow maps: exact."""
    if options.direct_shadows != "shadowmap" and occluder is not None:
        return _ray_traced(texels, lights, light_gbuffers, options, scene_extent, occluder)
    return _shadow_mapped(texels, lights, light_gbuffers, options, scene_extent)


def _ray_traced(texels, lights, light_gbuffers, options, scene_extent, occluder) -> np.ndarray:
    out = np.zeros((texels.count, 3))
    unshadowed = dataclasses.replace(light_gbuffers, views=())  # no views: the kernel tests no shadow
    triangle = texels.texel_triangle
    for light in lights:
        lit = _shadow_mapped(texels, [light], unshadowed, options, scene_extent)
        rows = np.flatnonzero(lit.max(axis=1) > 0)
        if light.kind == "directional":
            passed = occluder.transmittance_towards(texels.position[rows], texels.geometric_normal[rows],
                                                    np.broadcast_to(-light.direction, (len(rows), 3)), triangle[rows])
        else:
            passed = occluder.transmittance(texels.position[rows], texels.geometric_normal[rows],
                                            np.broadcast_to(light.position, (len(rows), 3)), np.zeros((len(rows), 3)),
                                            triangle[rows])
        lit[rows] *= passed[:, None]
        out += lit
    return out


def _shadow_mapped(texels, lights, light_gbuffers, options, scene_extent) -> np.ndarray:
    n_lights = len(lights)
    light_views = np.full((n_lights, 6), -1, dtype=np.int64)
    view_count = np.zeros(n_lights, dtype=np.int64)
    for vi, view in enumerate(light_gbuffers.views):
        if view.layer:  # the surfaces behind see-through ones: reached through next_layer
            continue
        if view.face in _CUBE_ORDER:
            light_views[view.light, _CUBE_ORDER.index(view.face)] = vi
            view_count[view.light] = 6
        else:
            light_views[view.light, 0] = vi
            view_count[view.light] = 1
    radiant = np.array([light.radiant for light in lights]).reshape(-1, 3)
    # Lights skipped for zero intensity have no views and contribute exactly zero.
    scale = np.array([light.spot_scale for light in lights], dtype=np.float64)
    offset = np.array([light.spot_offset for light in lights], dtype=np.float64)
    out = np.zeros((texels.count, 3))
    direct_irradiance(
        texels.position,
        texels.normal,
        texels.geometric_normal,
        np.array([_KIND_CODES[l.kind] for l in lights], dtype=np.int64),
        np.array([l.position for l in lights]).reshape(-1, 3),
        np.array([l.direction for l in lights]).reshape(-1, 3),
        radiant,
        np.array([l.range for l in lights], dtype=np.float64),
        scale,
        offset,
        light_views,
        view_count,
        *light_gbuffers.view_arrays(),
        light_gbuffers.distance,
        light_gbuffers.triangle,
        light_gbuffers.planes,
        options.pcf_radius,
        options.shadow_normal_offset,
        options.shadow_bias,
        # A receiver touching a point light: irradiance there is I/d² with d -> 0; floor d at
        # 1e-9 of the scene so the value stays finite (it is inside one texel of the light).
        (1e-9 * scene_extent) ** 2,
        float(options.exp) if options.falloff == "seed" else 0.0,
        *_layers(light_gbuffers),
        out,
    )
    return out


def _layers(light_gbuffers: LightGBuffers) -> tuple[np.ndarray, np.ndarray]:
    """(opacity (V, R, R), next_layer (V,)) of the light G-buffers, as the kernel takes them."""
    if light_gbuffers.opacity is None:  # every surface opaque, one layer
        count, res = max(len(light_gbuffers.distance), 1), light_gbuffers.resolution
        return np.ones((count, res, res)), np.full(count, -1, dtype=np.int64)
    return light_gbuffers.opacity, light_gbuffers.next_layer
