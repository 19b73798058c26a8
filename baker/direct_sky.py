"""Direct light of the sky's views, ray traced: every texel and view in a few large batches.

Each view j is a directional light (lights/sky_views.py) of illuminance E_j from the direction
d_j: E = Σ_j E_j max(0, cos θp) V(p, d_j), one Embree ray per texel and view above its horizon
(its shading and its facet normal both facing d_j, as direct.py has it for a directional
light); V is the share of light the ray carries, 0 behind an opaque surface and 1 - opacity
through see-through ones, as direct.py's rays. direct.py casts a light's rays at a time; a sky's tens or hundreds of views are better
cast together (at 256 views, one call per view spent 5 ms each in launching kernels).
"""

from __future__ import annotations

import numpy as np

_CHUNK_PAIRS = 1 << 21  # texel-view pairs set up and cast at once


def sky_direct(position, normal, geometric_normal, triangle, direction, illuminance, occluder) -> np.ndarray:
    """(N, 3) float64 direct irradiance from the views at N receivers (position, shading and
    facet normals (N, 3), soup triangles (N,)); direction (V, 3) unit, towards the sky;
    illuminance (V, 3) W/m²; occluder: visibility.Occluder."""
    count = len(position)
    out = np.zeros((count, 3))
    if count == 0 or len(direction) == 0:
        return out
    rows = max(1, _CHUNK_PAIRS // len(direction))
    for a in range(0, count, rows):
        b = min(a + rows, count)
        cos = normal[a:b] @ direction.T
        lit = (cos > 0.0) & (geometric_normal[a:b] @ direction.T > 0.0)
        texel, view = np.nonzero(lit)
        if len(texel) == 0:
            continue
        passed = occluder.transmittance_towards(position[a + texel], geometric_normal[a + texel], direction[view],
                                                triangle[a + texel])  # 1 - opacity of what lies in between
        weight = passed * cos[texel, view]
        for c in range(3):
            out[a:b, c] = np.bincount(texel, weight * illuminance[view, c], b - a)
    return out


MEASURED_TEXELS = 256  # texels on which the views' error is measured
FINE_VIEWS = 4096  # the sky the K views are measured against: this many views, or 4 K


def view_error(views, fine_views, texels, occluder, seed: int = 0) -> dict:
    """What K views leave of the sky's direct light, measured against `fine_views` (the same
    sky in many more views): on MEASURED_TEXELS random texels that the sky lights, both ray
    traced (relative error of the channel sum); and without shadows, over 1000 normals spread
    evenly over the sphere (what the directions alone cost, on tilted surfaces)."""
    coarse, fine = views.directions_and_illuminance(), fine_views.directions_and_illuminance()
    out = {"against": f"the same sky in {len(fine_views.views)} views"}
    normals = _spread_normals(1000)
    exact = (np.maximum(normals @ fine[0].T, 0.0) @ fine[1]).sum(axis=1)
    approx = (np.maximum(normals @ coarse[0].T, 0.0) @ coarse[1]).sum(axis=1)
    lit = exact > 1e-9 * exact.max() if exact.max() > 0 else exact > 0
    relative = np.abs(approx[lit] - exact[lit]) / exact[lit]
    out["unshadowed_normals"] = {"normals": int(lit.sum()), **_statistics(relative)}
    if occluder is None:
        out["texels"] = "not measured: no Embree occluder to trace the sky's rays"
        return out
    rng = np.random.default_rng(seed)
    rows = np.sort(rng.choice(texels.count, min(MEASURED_TEXELS, texels.count), replace=False))
    points = (texels.position[rows], texels.normal[rows], texels.geometric_normal[rows], texels.texel_triangle[rows])
    exact = sky_direct(*points, *fine, occluder).sum(axis=1)
    approx = sky_direct(*points, *coarse, occluder).sum(axis=1)
    lit = exact > 1e-3 * exact.mean() if exact.max() > 0 else exact > 0  # as the reference compares texels
    relative = np.abs(approx[lit] - exact[lit]) / exact[lit]
    out["texels"] = {"texels": int(lit.sum()), "of": "direct sky light, ray traced, on texels above 1e-3 of the "
                     "mean", **_statistics(relative)}
    return out


def _statistics(relative: np.ndarray) -> dict:
    if not relative.size:
        return {"rmse_relative": 0.0, "p95_relative": 0.0, "max_relative": 0.0}
    return {"rmse_relative": float(np.sqrt(np.mean(relative**2))), "p95_relative": float(np.quantile(relative, 0.95)),
            "max_relative": float(relative.max())}


def _spread_normals(count: int) -> np.ndarray:
    """(count, 3) unit vectors spread evenly over the sphere (a Fibonacci lattice)."""
    k = np.arange(count) + 0.5
    y = 1 - 2 * k / count
    r = np.sqrt(1 - y * y)
    phi = np.pi * (1 + 5**0.5) * k
    return np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=1)
