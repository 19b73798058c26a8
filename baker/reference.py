"""A converged reference: two-bounce irradiance at every covered texel by Monte Carlo with Embree.

Independent of the bake's method on purpose (it shares only the scene, the triangle soup and
the texels' sample points): direct light from every punctual light with one shadow ray, plus
one bounce by cosine-weighted hemisphere sampling, each hit point lit again by the lights
with shadow rays. With pdf cos θ / pi the estimator of the indirect irradiance is
albedo(x) E_direct(x) per sample (x the hit point, lit on its front side), so

    E(p) = E_direct(p) + mean over samples of albedo(x) E_direct(x).

No emission (punctual lights only) and nothing beyond the second bounce, as in the bake. It
runs in rounds of samples until every texel's standard error is under `noise` of its value,
or `max_samples` per texel; the standard error per texel is returned beside the estimate.
Physical falloff only (the report's seed mode has no radiometry to converge to).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .geometry import surface_at
from .lights import range_window, spot_attenuation

_EPSILON = 1e-5  # ray offsets, of the scene's size


@dataclass(frozen=True)
class Reference:
    irradiance: np.ndarray  # (N, 3) direct + one bounce per covered texel
    direct: np.ndarray  # (N, 3)
    standard_error: np.ndarray  # (N,) of the channel sum (the direct part is exact: 0 there)
    samples: int  # hemisphere samples per texel
    rays: int
    seconds: float
    history: list  # (samples, seconds, median relative standard error) after every round


def reference(result, noise: float = 0.005, max_samples: int = 1024, round_samples: int = 16,
              seed: int = 0) -> Reference:
    """Monte Carlo irradiance of a BakeResult's texels (see the module)."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    from .geometry import build_soup

    began = time.perf_counter()
    soup = build_soup(result.scene, result.atlas)
    centre = 0.5 * (result.scene.bounds[0] + result.scene.bounds[1])
    size = max(result.scene.extent, 1e-300)
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray((soup.positions - centre) / size, dtype=np.float32))
    tracer = _Tracer(scene, centre, size, ((soup.positions - centre) / size).mean(axis=1))
    texels = result.texels
    position, normal, geometric = texels.position, texels.normal, texels.geometric_normal
    triangle = texels.texel_triangle
    direct = _direct(tracer, result.scene.lights, position, normal, geometric, triangle)
    rng = np.random.default_rng(seed)
    total = np.zeros((texels.count, 3))
    total_sq = np.zeros(texels.count)
    samples = 0
    history = []
    lit = direct.sum(1)
    while samples < max_samples:
        for _ in range(round_samples):
            sample = _bounce(tracer, soup, result.scene.lights, position, normal, geometric, triangle, rng)
            total += sample
            total_sq += sample.sum(1) ** 2
        samples += round_samples
        mean = total / samples
        variance = np.maximum(total_sq / samples - mean.sum(1) ** 2, 0.0)
        error = np.sqrt(variance / max(samples - 1, 1))
        value = lit + mean.sum(1)
        relative = error[value > 0] / value[value > 0]
        history.append((samples, time.perf_counter() - began, float(np.median(relative)) if len(relative) else 0.0))
        if len(relative) == 0 or np.quantile(relative, 0.95) <= noise:
            break
    return Reference(direct + total / samples, direct, error, samples, tracer.rays, time.perf_counter() - began,
                     history)


class _Tracer:
    """Embree queries in the scene's local frame (centred, divided by its size)."""

    def __init__(self, scene, centre, size, centroids):
        self.scene, self.centre, self.size, self.centroids, self.rays = scene, centre, size, centroids, 0

    def start(self, position, geometric, triangle):
        """Ray origins off a surface: _EPSILON along the normal and as far into the triangle (a
        point on an edge must not start in the plane of the neighbouring face)."""
        local = (position - self.centre) / self.size + _EPSILON * geometric
        inward = self.centroids[triangle] - local
        length = np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-300)
        return local + inward * np.minimum(0.5, _EPSILON / length)

    def occluded(self, start, direction, length) -> np.ndarray:
        self.rays += len(start)
        if len(start) == 0:
            return np.zeros(0, dtype=bool)
        hit = self.scene.run(np.ascontiguousarray(start, dtype=np.float32), np.ascontiguousarray(direction, np.float32),
                             dists=np.ascontiguousarray(length, dtype=np.float32), query="OCCLUDED")
        return np.asarray(hit) != -1

    def closest(self, start, direction):
        self.rays += len(start)
        hit = self.scene.run(np.ascontiguousarray(start, dtype=np.float32), np.ascontiguousarray(direction, np.float32),
                             output=1)
        return (np.asarray(hit["primID"]).astype(np.int64), np.stack([hit["u"], hit["v"]], axis=1).astype(np.float64),
                np.asarray(hit["tfar"], dtype=np.float64))


def _direct(tracer, lights, position, normal, geometric, triangle) -> np.ndarray:
    """DESIGN.md's direct irradiance, each light's visibility by one shadow ray."""
    out = np.zeros((len(position), 3))
    start = tracer.start(position, geometric, triangle)
    for light in lights:
        if light.kind == "directional":
            to_light = np.broadcast_to(-light.direction, position.shape)
            falloff = np.ones(len(position))
            length = np.full(len(position), 4.0)  # beyond the scene (local units)
        else:
            offset = light.position - position
            d = np.maximum(np.linalg.norm(offset, axis=1), 1e-300)
            to_light = offset / d[:, None]
            falloff = range_window(d, light.range) / d**2
            if light.kind == "spot":
                falloff = falloff * spot_attenuation(-to_light @ light.direction, light.inner_cone, light.outer_cone)
            length = np.maximum(d / tracer.size - _EPSILON, 0.0)
        cos = np.einsum("nc,nc->n", normal, to_light)
        faces = (cos > 0) & (np.einsum("nc,nc->n", geometric, to_light) > 0) & (falloff > 0)
        rows = np.flatnonzero(faces)
        visible = ~tracer.occluded(start[rows], to_light[rows], length[rows])
        rows = rows[visible]
        out[rows] += (cos[rows] * falloff[rows])[:, None] * light.radiant[None, :]
    return out


def _bounce(tracer, soup, lights, position, normal, geometric, triangle, rng) -> np.ndarray:
    """One cosine-weighted sample per texel (about the shading normal): albedo(x) E_direct(x)
    at the hit point x. A direction below the facet (where shading and facet normals differ)
    lands on the facet itself, as a smooth surface would be seen there."""
    n = len(position)
    u1, u2 = rng.random(n), rng.random(n)
    r, phi = np.sqrt(u1), 2 * math.pi * u2
    tangent = np.cross(normal, np.where(np.abs(normal[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    bitangent = np.cross(normal, tangent)
    direction = ((r * np.cos(phi))[:, None] * tangent + (r * np.sin(phi))[:, None] * bitangent
                 + np.sqrt(np.maximum(1 - u1, 0.0))[:, None] * normal)
    out = np.zeros((n, 3))
    start = tracer.start(position, geometric, triangle)
    hit_triangle, bary, _ = tracer.closest(start, direction)
    rows = np.flatnonzero(hit_triangle >= 0)
    hit_triangle, bary = hit_triangle[rows], bary[rows]
    surface = surface_at(soup, hit_triangle, bary)
    front = np.einsum("nc,nc->n", surface.geometric_normal, direction[rows]) < 0  # seen from its front
    rows = rows[front]
    surface_rows = np.flatnonzero(front)
    lit = _direct(tracer, lights, surface.position[surface_rows], surface.normal[surface_rows],
                  surface.geometric_normal[surface_rows], hit_triangle[surface_rows])
    out[rows] = surface.albedo[surface_rows] * lit
    return out


def compare(result, ref: Reference) -> dict:
    """The bake's lightmap against the reference, over texels with light (above 1e-3 of the
    brightest): relative RMSE, 95th-percentile relative error, and the reference's own noise."""
    baked = (result.direct + result.indirect).sum(axis=1)
    truth = ref.irradiance.sum(axis=1)
    lit = truth > 1e-3 * truth.max() if truth.max() > 0 else np.zeros(len(truth), dtype=bool)
    relative = np.abs(baked[lit] - truth[lit]) / truth[lit]
    noise = ref.standard_error[lit] / truth[lit]
    return {
        "texels_compared": int(lit.sum()),
        "relative_rmse": float(np.sqrt(np.mean(relative**2))) if lit.any() else 0.0,
        "relative_error_p95": float(np.quantile(relative, 0.95)) if lit.any() else 0.0,
        "reference_noise_median": float(np.median(noise)) if lit.any() else 0.0,
        "reference_noise_p95": float(np.quantile(noise, 0.95)) if lit.any() else 0.0,
        "samples_per_texel": ref.samples,
        "rays": ref.rays,
        "seconds": round(ref.seconds, 3),
    }
