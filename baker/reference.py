"""A converged reference: irradiance at covered texels by Monte Carlo with Embree, over as many
bounces as the bake baked, emitting surfaces included.

Independent of the bake's method on purpose (it shares only the scene, the triangle soup and
the texels' sample points). The direct term is exact for punctual lights: each light with one
shadow ray. The one-bounce term is the integral over surface points y seen from the texel x

    E_ind(x) = ∫ albedo(y) / pi · E_direct(y) · cos θx cos θy / d² · V(x, y) dA(y),

estimated with two strategies combined by multiple importance sampling (balance heuristic),
one sample of each per texel and round:

- hemisphere: a cosine-weighted direction from x, its first hit y lit again by every light
  with shadow rays (area density p_A = cos θx cos θy / (pi d²)); good near x, in corners;
- photon: a light chosen by power, a direction from it, its first hit y (so lit by it, no
  shadow ray), connected to x by one ray (density q_l = P(l) · p(direction) · cos θ / d_l²);
  good where y is bright, such as a ceiling right above a light, which hemisphere samples
  find too rarely (its heavy tail left 9% noise at 256 samples on the Cornell box).

Each strategy's sample of light l counts albedo(y) E_l(y) · p_A / (p_A + q_l), so each term is
bounded where either density is large.

The sky (BakeResult.sky: its radiance L(ω), not the bake's views of it) is light that arrives
from directions, so it is sampled where it arrives. Its direct light at a point,
∫ L(ω) cos θ V(ω) dω: a cosine-weighted direction (density cos θ / pi) that escapes the scene
picks up L(ω); for an environment image, whose light may come from a small sun that such
directions rarely find, a direction drawn from the sky's own distribution (density p_s: its
luminance over the image's pixels, mixed with a little uniform sphere) is tested with a
shadow ray too, and both are combined by the balance heuristic, each counting
L cos θ V / (cos θ / pi + p_s). (A uniform or gradient sky gains nothing from p_s, which
would only add noise: there p_s = 0.) At a texel x the cosine sample is the hemisphere
strategy's ray, which escapes or finds y; at y the sky's light is estimated the same way (one
or two more rays) and bounced by albedo(y).

Emitting surfaces (where the bake baked them): each emitting triangle is a one-sided
Lambertian emitter of radiance L_e (geometry.emission_at), facing its geometric normal. The
light they send a point z, ∫ L_e cos θz cos θe / d² V dA, is estimated by two strategies and
the balance heuristic: a point drawn on the emitters (area density p_e: triangles in
proportion to area x their factor's largest channel, a point uniform on one) and its shadow
ray, counting L_e π p_A / (p_e + p_A); and z's cosine-weighted ray, where it hits an emitter,
counting π L_e p_A / (p_A + p_e) (p_A the cosine strategy's area density).

More bounces: the light of bounce 3 and on is a path. At its hit y, the hemisphere sample
estimates what reaches y as it does at the texel (the second bounce at y by both strategies,
with a photon of its own, the sky's light and the emitted light by both of their own), times
albedo(y), and so on from each vertex to the bake's last bounce: the photons keep a hot spot
under a light bounded at every depth, not only the first. Rounds run until the 95th
percentile of the texels' relative standard error is under `noise`, or `max_samples`; the
standard error per texel is returned beside the estimate. Physical falloff only (seed mode has
no radiometry).
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .geometry import albedo_at, emission_at
from .kernels import reference_paths as paths

_EPSILON = 1e-5  # ray offsets, of the scene's size
_BATCH_RAYS = 1 << 17
_BATCH_SAMPLES = 1 << 18  # texel samples per batch of rays
_MIN_ROUNDS = 4  # before the standard error (from round means) is trusted to stop
_DISK_RADIUS = 0.5 * 1.001  # directional photons start on a disk over the scene's bounding sphere (local units)


@dataclass(frozen=True)
class Reference:
    rows: np.ndarray  # (N,) the result's texels estimated (all, or a random subset)
    irradiance: np.ndarray  # (N, 3) every bounce the bake baked (`bounces`), the sky's and emitted light included
    direct: np.ndarray  # (N, 3): the punctual lights' (exact) and the sky's (estimated)
    standard_error: np.ndarray  # (N,) of the channel sum (the punctual lights' direct part is exact: 0 there)
    samples: int  # samples per texel (each one of both strategies)
    rounds: int  # of stratified samples, independent of each other
    rays: int
    seconds: float
    history: list  # per round: samples, seconds, rays, median and RMS relative standard error (compared texels)
    bounces: int = 2  # the bounces it estimates (1: the light straight from the lights and emitters)


def reference(result, noise: float = 0.005, max_samples: int = 1024, round_samples: int = 16, seed: int = 0,
              texels: int | None = None, strategies: tuple = ("hemisphere", "photon"), bounces: int | None = None,
              emission: bool | None = None) -> Reference:
    """Monte Carlo irradiance of a BakeResult's texels (see the module). `texels` estimates a
    random subset of that many (their error statistics estimate the whole lightmap's);
    `strategies` drops one of the two for tests of the weighting (of the punctual lights'
    second bounce). bounces (default: as many as the bake baked) and emission (default: where
    the bake baked the emitting surfaces' light) say what to estimate."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    from .geometry import build_soup

    began = time.perf_counter()
    soup = build_soup(result.scene, result.atlas)
    centre = 0.5 * (result.scene.bounds[0] + result.scene.bounds[1])
    size = max(result.scene.extent, 1e-300)
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray((soup.positions - centre) / size, dtype=np.float32))
    tracer = _Tracer(scene, soup, centre, size)
    rng = np.random.default_rng(seed)
    count = result.texels.count
    rows = np.arange(count) if texels is None or texels >= count else np.sort(rng.choice(count, texels, replace=False))
    t = result.texels
    x = _Points(t.position[rows], t.normal[rows], t.geometric_normal[rows], t.texel_triangle[rows])
    lights = [light for light in result.scene.lights if light.radiant.sum() > 0]
    emitters = _Emitters(lights, size)
    sky = _SkyLight(result.sky.sky) if getattr(result, "sky", None) is not None else None
    bounces = _baked_bounces(result) if bounces is None else bounces
    emission = "emitters" in result.report.get("bounces", {}) if emission is None else emission
    surfaces = _EmittingSurfaces(soup) if emission else None
    paths_of = _Paths(tracer, emitters, surfaces, sky, bounces)
    direct = _direct(tracer, emitters, x)
    lit = direct.sum(1)
    total = np.zeros((len(rows), 3))
    round_sq = np.zeros(len(rows))
    samples, rounds, history = 0, 0, []
    sky_direct = np.zeros((len(rows), 3))  # the sky's direct light, summed over the samples
    error = np.zeros(len(rows))
    grid = math.isqrt(round_samples)
    step = min(round_samples, max(1, _BATCH_SAMPLES // max(len(rows), 1)))  # samples traced together
    tiled = x.take(np.tile(np.arange(len(rows)), step))  # numpy's overhead is per call: batch them
    while samples < max_samples and ((lights and bounces >= 2) or surfaces is not None or sky is not None):
        this_round, this_sky = _sample_round(paths_of, tiled, len(rows), round_samples, step, grid, strategies, rng)
        sky_direct += this_sky
        samples += round_samples
        rounds += 1
        total += this_round
        round_sq += (this_round.sum(1) / round_samples) ** 2
        mean = total.sum(1) / samples
        error = np.sqrt(np.maximum(round_sq / rounds - mean**2, 0.0) / max(rounds - 1, 1))
        value = lit + mean
        compared = _compared(value)
        relative = error[compared] / value[compared]
        history.append({"samples": samples, "seconds": time.perf_counter() - began, "rays": tracer.rays,
                        "noise_median": float(np.median(relative)) if len(relative) else 0.0,
                        "noise_rms": float(np.sqrt(np.mean(relative**2))) if len(relative) else 0.0})
        if rounds >= _MIN_ROUNDS and (len(relative) == 0 or np.quantile(relative, 0.95) <= noise):
            break
    return Reference(rows, direct + total / max(samples, 1), direct + sky_direct / max(samples, 1), error, samples,
                     rounds, tracer.rays, time.perf_counter() - began, history, bounces)


def _baked_bounces(result) -> int:
    """How many bounces a BakeResult baked."""
    return max((light.bounce for light in getattr(result, "bounces", ())), default=2)


def _sample_round(paths_of, tiled, n, round_samples, step, grid, strategies, rng):
    """The sums (n, 3) of one round's samples per texel: all of it (every bounce, the sky's
    direct light and the emitted light included), and the sky's direct light alone. A round's
    samples are stratified over a grid x grid of the unit square (each texel jittered on its own), so the round's mean is the
    unit of independence: the standard error comes from the spread of the round means.
    `tiled` holds the texels `step` times over: that many samples are traced together."""
    cells = rng.permutation(grid * grid) if grid * grid == round_samples else None
    flipped = None if cells is None else cells[::-1]
    total, sky_total = np.zeros((n, 3)), np.zeros((n, 3))
    for first in range(0, round_samples, step):
        ks = range(first, min(first + step, round_samples))
        points = tiled if len(ks) == step else tiled.take(np.s_[:n * len(ks)])
        u = (_unit_square(rng, n, cells, ks, grid), _unit_square(rng, n, flipped, ks, grid))
        sample, sky_sample = paths_of.arriving(points, paths_of.bounces, rng, u, strategies, first=True)
        if paths_of.sky is not None:
            sky_sample = sky_sample + paths_of.sky.drawn(paths_of.tracer, points,
                                                         rng.random((len(points.position), 2)), rng)
        total += (sample + sky_sample).reshape(len(ks), n, 3).sum(axis=0)
        sky_total += sky_sample.reshape(len(ks), n, 3).sum(axis=0)
    return total, sky_total


def _unit_square(rng, n, cells, ks, grid):
    """(len(ks) * n, 2) uniform points, n for each sample k of ks: in cell cells[k] of a
    grid x grid over the unit square when `cells` is given, jittered per texel."""
    u = rng.random((len(ks) * n, 2))
    if cells is None:
        return u
    cell = np.repeat(np.asarray(cells)[list(ks)], n)
    return (np.stack([cell // grid, cell % grid], axis=1) + u) / grid


@dataclass(frozen=True)
class _Points:
    position: np.ndarray  # (n, 3) world
    normal: np.ndarray  # (n, 3) shading
    geometric: np.ndarray  # (n, 3)
    triangle: np.ndarray  # (n,) soup index

    def take(self, rows):
        return _Points(self.position[rows], self.normal[rows], self.geometric[rows], self.triangle[rows])


class _Tracer:
    """Embree queries in the scene's local frame (centred, divided by its size), and the
    soup's arrays the kernels read."""

    def __init__(self, scene, soup, centre, size):
        self.scene, self.soup, self.centre, self.size, self.rays = scene, soup, centre, size, 0
        self.centroids = ((soup.positions - centre) / size).mean(axis=1)

    def occluded(self, start, direction, length) -> np.ndarray:
        out = np.zeros(len(start), dtype=bool)

        def run(a, b):
            hit = self.scene.run(start[a:b], direction[a:b], dists=length[a:b], query="OCCLUDED")
            out[a:b] = np.asarray(hit) != -1

        self._batches(len(start), run)
        return out

    def closest(self, start, direction):
        """(triangle (n,) with -1 for a miss, barycentrics (n, 2), distance (n,) in world units)."""
        n = len(start)
        triangle, bary, distance = np.full(n, -1, dtype=np.int64), np.zeros((n, 2)), np.zeros(n)

        def run(a, b):
            hit = self.scene.run(start[a:b], direction[a:b], output=1)
            triangle[a:b] = hit["primID"]
            bary[a:b, 0], bary[a:b, 1] = hit["u"], hit["v"]
            distance[a:b] = np.asarray(hit["tfar"], dtype=np.float64) * self.size

        self._batches(n, run)
        return triangle, bary, distance

    def surface(self, triangle, bary) -> tuple[_Points, np.ndarray]:
        """Surface points (and their albedo) where rays hit (triangle >= 0)."""
        n = len(triangle)
        position, normal, geometric = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        paths.hit_points(triangle, bary, self.soup.positions, self.soup.normals, self.soup.geometric_normals,
                         position, normal, geometric)
        b = np.concatenate([1.0 - bary.sum(1, keepdims=True), bary], axis=1)
        albedo = albedo_at(self.soup, np.maximum(triangle, 0), b)
        return _Points(position, normal, geometric, triangle), albedo

    def _batches(self, n, run):
        # embreex lets go of the GIL while it traces: batches on threads use every core.
        self.rays += n
        starts = list(range(0, n, _BATCH_RAYS))
        if len(starts) > 1:
            with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
                list(pool.map(lambda a: run(a, min(a + _BATCH_RAYS, n)), starts))
        elif n:
            run(0, n)


def _rays(n):
    return np.zeros((n, 3), dtype=np.float32), np.zeros((n, 3), dtype=np.float32), np.zeros(n, dtype=np.float32)


class _Emitters:
    """Photon emission: a light chosen in proportion to its power, then a direction uniform
    over its sphere, its spot cone, or (directional) a start uniform over a disk covering the
    scene; and each light's terms at surface points: its irradiance before shadowing, the
    area density of its photons there, and the shadow ray."""

    def __init__(self, lights, size):
        self.lights = lights
        self.disk_area = math.pi * (_DISK_RADIUS * size) ** 2
        self.kind = np.array([_KIND[light.kind] for light in lights], dtype=np.int64)
        self.lowest_cos = np.array([-1.0 if light.kind == "point" else math.cos(light.outer_cone) for light in lights])
        solid_angle = 2 * math.pi * (1 - self.lowest_cos)
        measure = np.where(self.kind == paths.DIRECTIONAL, self.disk_area, solid_angle)
        power = np.array([light.radiant.sum() for light in lights]) * measure
        self.chance = power / power.sum() if len(power) and power.sum() > 0 else power
        self.density_scale = np.divide(self.chance, measure, out=np.zeros_like(self.chance), where=measure > 0)
        self.position = np.array([light.position for light in lights], dtype=np.float64).reshape(-1, 3)
        self.direction = np.array([light.direction for light in lights], dtype=np.float64).reshape(-1, 3)

    def emit(self, u, rng, tracer):
        """(light index (n,), ray start (n, 3) and unit direction (n, 3), local) from uniform u (n, 2)."""
        light = np.minimum(np.searchsorted(np.cumsum(self.chance), rng.random(len(u)) * self.chance.sum()),
                           len(self.lights) - 1)
        start, direction, _ = _rays(len(u))
        paths.photon_rays(u, light, self.kind, self.position, self.direction, self.lowest_cos, _DISK_RADIUS,
                          tracer.centre, tracer.size, start, direction)
        return light, start, direction

    def terms(self, index, points: _Points, tracer):
        """Light `index` at the points: (irradiance before shadowing (n, 3), photon density (n,),
        shadow rays (start, unit, length))."""
        light = self.lights[index]
        n = len(points.position)
        irradiance, density = np.zeros((n, 3)), np.zeros(n)
        start, unit, length = _rays(n)
        paths.light_terms(self.kind[index], light.position, light.direction, light.radiant, light.range,
                          light.spot_scale, light.spot_offset, math.cos(light.outer_cone), self.density_scale[index],
                          points.position, points.normal, points.geometric, points.triangle, tracer.centroids,
                          tracer.centre, tracer.size, _EPSILON, irradiance, density, start, unit, length)
        return irradiance, density, (start, unit, length)

    def shadowed(self, index, points: _Points, tracer) -> np.ndarray:
        """Light `index`'s direct irradiance at the points (n, 3), one shadow ray per lit point."""
        irradiance, _, rays = self.terms(index, points, tracer)
        rows = np.flatnonzero(irradiance.sum(1) > 0)
        irradiance[rows[tracer.occluded(*(a[rows] for a in rays))]] = 0.0
        return irradiance


_KIND = {"point": paths.POINT, "spot": paths.SPOT, "directional": paths.DIRECTIONAL}
_SKY_UNIFORM_SHARE = 0.05  # of the sky's samples drawn uniformly over the sphere


class _SkyLight:
    """The sky as the reference sees it (see the module): its radiance (Sky.radiance: the
    formula, or the environment's pixels) and, for an environment, a density p_s over
    directions to draw from, piecewise constant over its pixels in proportion to luminance
    times solid angle, mixed with a uniform sphere."""

    def __init__(self, sky):
        from .lights.sky import luminance, row_solid_angles

        self.sky = sky
        self.draws = sky.image is not None
        grid = luminance(sky.image) if self.draws else np.zeros((2, 4))
        self.height, self.width = grid.shape
        self.pixel_solid_angle = row_solid_angles(self.height, self.width)
        power = (grid * self.pixel_solid_angle[:, None]).reshape(-1)
        self.power_total = float(power.sum())
        self.cdf = np.cumsum(power) / self.power_total if self.power_total > 0 else None
        self.grid_density = (grid / self.power_total if self.power_total > 0 else np.zeros_like(grid))

    def density(self, direction) -> np.ndarray:
        """(n,) p_s of unit world directions (n, 3), per steradian (0: nothing is drawn)."""
        if not self.draws:
            return np.zeros(len(direction))
        local = direction @ self.sky.world_from_sky
        theta = np.arccos(np.clip(local[:, 1], -1.0, 1.0))
        row = np.minimum((theta / math.pi * self.height).astype(np.int64), self.height - 1)
        col = np.floor((np.arctan2(local[:, 2], local[:, 0]) / (2 * math.pi) + 0.5) * self.width).astype(np.int64)
        grid = self.grid_density[row, col % self.width]
        return (1 - _SKY_UNIFORM_SHARE) * grid + _SKY_UNIFORM_SHARE / (4 * math.pi)

    def draw(self, u, rng) -> np.ndarray:
        """(n, 3) unit world directions drawn from p_s, from uniform u (n, 2)."""
        n = len(u)
        z, phi = 1 - 2 * u[:, 0], 2 * math.pi * u[:, 1]  # the uniform share
        if self.cdf is not None:
            from_grid = rng.random(n) >= _SKY_UNIFORM_SHARE
            pixel = np.minimum(np.searchsorted(self.cdf, rng.random(int(from_grid.sum())), side="right"),
                               len(self.cdf) - 1)
            row, col = pixel // self.width, pixel % self.width
            top, bottom = np.cos(row * math.pi / self.height), np.cos((row + 1) * math.pi / self.height)
            z[from_grid] = top + (bottom - top) * u[from_grid, 0]
            phi[from_grid] = 2 * math.pi * ((col + u[from_grid, 1]) / self.width - 0.5)
        r = np.sqrt(np.maximum(1 - z * z, 0.0))
        local = np.stack([r * np.cos(phi), z, r * np.sin(phi)], axis=1)
        return local @ self.sky.world_from_sky.T

    def _weighted(self, points: _Points, direction, open_) -> np.ndarray:
        """L cos θ / (cos θ / pi + p_s) where open_ (the ray reaches the sky) and the direction
        is above both the shading and the facet's horizon; 0 elsewhere. (n, 3)"""
        cos = np.einsum("nc,nc->n", points.normal, direction)
        ok = open_ & (cos > 0) & (np.einsum("nc,nc->n", points.geometric, direction) > 0)
        out = np.zeros((len(direction), 3))
        rows = np.flatnonzero(ok)
        if len(rows):
            c = cos[rows]
            out[rows] = self.sky.radiance(direction[rows]) * (c / (c / math.pi + self.density(direction[rows])))[:, None]
        return out

    def escaped(self, points: _Points, direction, missed) -> np.ndarray:
        """The cosine half of the sky's direct light at points whose cosine-weighted rays
        (direction (n, 3)) missed every triangle (missed (n,))."""
        return self._weighted(points, direction, missed)

    def drawn(self, tracer, points: _Points, u, rng) -> np.ndarray:
        """The sky's half of its direct light at the points: a direction from p_s each, and its
        shadow ray (nothing where nothing is drawn)."""
        if not self.draws:
            return np.zeros((len(points.position), 3))
        direction = self.draw(u, rng)
        return self._weighted(points, direction, ~self._blocked(tracer, points, direction))

    def estimate(self, tracer, points: _Points, rng) -> np.ndarray:
        """The sky's direct light at surface points, both halves: (n, 3), one or two rays each."""
        n = len(points.position)
        start, direction, _ = _rays(n)
        paths.hemisphere_rays(rng.random((n, 2)), points.position, points.normal, points.geometric, points.triangle,
                              tracer.centroids, tracer.centre, tracer.size, _EPSILON, start, direction)
        direction = direction.astype(np.float64)
        cosine_half = self._weighted(points, direction, ~self._blocked(tracer, points, direction))
        return cosine_half + self.drawn(tracer, points, rng.random((n, 2)), rng)

    def _blocked(self, tracer, points: _Points, direction) -> np.ndarray:
        start, unit, length = _rays(len(direction))
        paths.escape_rays(points.position, points.geometric, points.triangle, np.ascontiguousarray(direction),
                          tracer.centroids, tracer.centre, tracer.size, _EPSILON, start, unit, length)
        return tracer.occluded(start, unit, length)


def _direct(tracer, emitters, points: _Points) -> np.ndarray:
    return sum((emitters.shadowed(i, points, tracer) for i in range(len(emitters.lights))),
               np.zeros((len(points.position), 3)))


def _lit(emitters, tracer, y: _Points, albedo, p_area, weighted) -> np.ndarray:
    """The hemisphere strategy's half of the second bounce (n, 3): points y that cosine-weighted
    rays found (with area density p_area (n,)) lit by every light, times their albedo, each
    light's share weighed against its photons' density (balance heuristic) where `weighted`."""
    out = np.zeros((len(y.position), 3))
    for index in range(len(emitters.lights)):
        irradiance, density, rays = emitters.terms(index, y, tracer)
        lit = np.flatnonzero(irradiance.sum(1) > 0)
        lit = lit[~tracer.occluded(*(a[lit] for a in rays))]
        weight = p_area[lit] / (p_area[lit] + density[lit]) if weighted else 1.0
        out[lit] += albedo[lit] * irradiance[lit] * np.reshape(weight, (-1, 1))
    return out


def _photon_sample(tracer, emitters, x: _Points, u, rng, weighted) -> np.ndarray:
    """A photon per row: its first hit y, lit by its light, connected to the texel."""
    n = len(x.position)
    light, start, direction = emitters.emit(u, rng, tracer)
    triangle, bary, _ = tracer.closest(start, direction)
    rows = np.flatnonzero(triangle >= 0)
    y, albedo = tracer.surface(triangle[rows], bary[rows])
    lit, density = np.zeros((len(rows), 3)), np.zeros(len(rows))
    for index in range(len(emitters.lights)):
        mine = np.flatnonzero(light[rows] == index)
        lit[mine], density[mine], _ = emitters.terms(index, y.take(mine), tracer)
    keep = np.flatnonzero((lit.sum(1) > 0) & (density > 0))
    rows, y, lit, density, albedo = rows[keep], y.take(keep), lit[keep], density[keep], albedo[keep]
    x = x.take(rows)
    start, unit, length = _rays(len(rows))
    p_area = np.zeros(len(rows))
    paths.connections(x.position, x.normal, x.geometric, x.triangle, y.position, y.geometric, y.triangle,
                      tracer.centroids, tracer.centre, tracer.size, _EPSILON, start, unit, length, p_area)
    seen = np.flatnonzero(p_area > 0)
    seen = seen[~tracer.occluded(start[seen], unit[seen], length[seen])]
    # f / (p_A + q) with f = albedo / pi · E · cos θx cos θy / d² = albedo · E · p_A.
    p = p_area[seen]
    out = np.zeros((n, 3))
    out[rows[seen]] = albedo[seen] * lit[seen] * (p / (p + density[seen] if weighted else density[seen]))[:, None]
    return out


def _compared(value: np.ndarray) -> np.ndarray:
    """Texels whose relative error counts: light above 1e-3 of the mean (a relative error of
    nothing means nothing; the mean, not the brightest, so that texels lit only by the bounce
    count). The others are compared by how much light the bake puts where there is none."""
    return value > 1e-3 * value.mean() if len(value) and value.mean() > 0 else np.zeros(len(value), dtype=bool)


def compare(result, ref: Reference, irradiance: np.ndarray | None = None) -> dict:
    """The bake's lightmap (or `irradiance` (N, 3) per texel of the result) against the
    reference: relative RMSE and 95th-percentile relative error over its texels with light
    (above 1e-3 of the mean), the reference's own noise there, and the most light the bake
    puts on a texel the reference finds dark (relative to the mean: a leak through a wall). The RMSE's square holds the
    reference's noise too (their errors are independent): `relative_rmse_noise_removed`
    subtracts its mean square, an estimate of the bake's error against the truth."""
    baked = (result.direct + result.indirect if irradiance is None else irradiance)[ref.rows].sum(axis=1)
    truth = ref.irradiance.sum(axis=1)
    lit = _compared(truth)
    mean = float(truth.mean()) if len(truth) else 0.0
    out = {"bounces": ref.bounces, "texels_compared": int(lit.sum()), "texels_dark": int((~lit).sum()),
           "texels_in_lightmap": int(result.texels.count), "samples_per_texel": ref.samples, "rays": ref.rays,
           "seconds": round(ref.seconds, 3),
           # Light the bake puts where the reference finds (almost) none, relative to the mean.
           "dark_texels_light_max": float(baked[~lit].max() / mean) if (~lit).any() and mean > 0 else 0.0}
    if not lit.any():
        return {**out, "relative_rmse": 0.0, "relative_rmse_noise_removed": 0.0, "relative_error_p95": 0.0,
                "reference_noise_median": 0.0, "reference_noise_rms": 0.0, "reference_noise_p95": 0.0}
    relative = np.abs(baked[lit] - truth[lit]) / truth[lit]
    noise = ref.standard_error[lit] / truth[lit]
    mean_square = float(np.mean(relative**2))
    return {
        **out,
        "relative_rmse": math.sqrt(mean_square),
        "relative_rmse_noise_removed": math.sqrt(max(mean_square - float(np.mean(noise**2)), 0.0)),
        "relative_error_p95": float(np.quantile(relative, 0.95)),
        "reference_noise_median": float(np.median(noise)),
        "reference_noise_rms": float(np.sqrt(np.mean(noise**2))),
        "reference_noise_p95": float(np.quantile(noise, 0.95)),
    }


class _EmittingSurfaces:
    """The emitting triangles as the reference sees them (see the module): one-sided emitters
    of radiance L_e facing their geometric normal, drawn in proportion to area x their
    factor's largest channel (a bound of L_e over a texture, so the estimate is unbiased
    whatever the texture), a point uniform on one: area density p_e = P(t) / A_t."""

    def __init__(self, soup):
        corners = soup.positions
        area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
        factor = np.array([m.emissive_factor.max() for m in soup.materials]).reshape(-1)[soup.material]
        power = np.where(soup.emissive & (area > 0), area * factor, 0.0)
        self.soup = soup
        self.triangles = np.flatnonzero(power > 0)
        total = float(power.sum())
        self.cdf = np.cumsum(power[self.triangles]) / total if total > 0 else np.zeros(0)
        self.density = np.divide(power / total if total > 0 else power, area, out=np.zeros_like(area),
                                 where=power > 0)  # (T,) p_e on each triangle

    def sampled(self, tracer, points: _Points, rng) -> np.ndarray:
        """The emitter-drawn half of the emitted light arriving at the points (n, 3): a point on
        an emitter each and its shadow ray, L_e π p_A / (p_e + p_A)."""
        n = len(points.position)
        out = np.zeros((n, 3))
        if not len(self.triangles) or not n:
            return out
        pick = self.triangles[np.minimum(np.searchsorted(self.cdf, rng.random(n) * self.cdf[-1]),
                                         len(self.triangles) - 1)]
        u = rng.random((n, 2))
        root = np.sqrt(u[:, 0])
        bary = np.stack([root * (1 - u[:, 1]), root * u[:, 1]], axis=1)  # uniform on the triangle
        y, _ = tracer.surface(pick, bary)
        start, unit, length = _rays(n)
        p_area = np.zeros(n)
        paths.connections(points.position, points.normal, points.geometric, points.triangle, y.position, y.geometric,
                          y.triangle, tracer.centroids, tracer.centre, tracer.size, _EPSILON, start, unit, length,
                          p_area)
        seen = np.flatnonzero(p_area > 0)
        seen = seen[~tracer.occluded(start[seen], unit[seen], length[seen])]
        p_e, p = self.density[pick[seen]], p_area[seen]
        out[seen] = emission_at(self.soup, pick[seen], bary[seen]) * (math.pi * p / (p_e + p))[:, None]
        return out

    def hit(self, triangle, bary, p_area) -> np.ndarray:
        """The cosine-ray half (n, 3): rays that hit triangle (n,) (-1: none) at barycentrics
        (n, 2) with area density p_area (n,) (0: a miss or a back face) see π L_e p_A / (p_A + p_e)."""
        out = np.zeros((len(triangle), 3))
        rows = np.flatnonzero(p_area > 0)
        rows = rows[self.density[triangle[rows]] > 0]
        if len(rows):
            p, p_e = p_area[rows], self.density[triangle[rows]]
            out[rows] = math.pi * emission_at(self.soup, triangle[rows], bary[rows]) * (p / (p + p_e))[:, None]
        return out


class _Paths:
    """What the reference traces from a surface point (see the module): the scene's tracer, its
    punctual lights, emitting surfaces and sky, and how many bounces the estimate holds."""

    def __init__(self, tracer, emitters, surfaces, sky, bounces):
        self.tracer, self.emitters, self.surfaces, self.sky, self.bounces = tracer, emitters, surfaces, sky, bounces

    def arriving(self, points: _Points, bounces: int, rng, u=None, strategies=("hemisphere", "photon"),
                 first: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """((n, 3) the light that reaches surface points within `bounces` bounces (1: straight
        from its source), (n, 3) the cosine half of the sky's direct light there where `first`,
        else zeros). The first leaves out the punctual lights' direct light at the points (the
        caller's: exact at a texel, the vertex before's second bounce deeper) and the sky's
        (the cosine half returned apart, its drawn half the caller's; the vertex before's
        deeper); it holds the emitted light (both halves); the second bounce, the
        cosine-weighted ray's hit y lit by every light and the sky, and a photon's hit connected
        (both `strategies`, weighed by the balance heuristic); and the same again from y, one
        bounce fewer, times y's albedo. u: the two strategies' uniform (n, 2) samples (drawn
        here where not given)."""
        n = len(points.position)
        out, escaped = np.zeros((n, 3)), np.zeros((n, 3))
        if bounces < 1 or not n:
            return out, escaped
        tracer, emitters, surfaces, sky = self.tracer, self.emitters, self.surfaces, self.sky
        u_hemisphere, u_photon = (rng.random((n, 2)), rng.random((n, 2))) if u is None else u
        hemisphere, photon = "hemisphere" in strategies, "photon" in strategies
        if surfaces is not None:
            out += surfaces.sampled(tracer, points, rng)
        if (surfaces is not None or bounces >= 3 or (bounces >= 2 and (hemisphere or sky is not None))
                or (first and sky is not None)):
            start, direction, _ = _rays(n)
            paths.hemisphere_rays(u_hemisphere, points.position, points.normal, points.geometric, points.triangle,
                                  tracer.centroids, tracer.centre, tracer.size, _EPSILON, start, direction)
            triangle, bary, distance = tracer.closest(start, direction)
            if first and sky is not None:
                escaped = sky.escaped(points, direction.astype(np.float64), triangle < 0)
            p_area = np.zeros(n)
            paths.hemisphere_hits(triangle, distance, direction.astype(np.float64), points.normal,
                                  tracer.soup.geometric_normals[np.maximum(triangle, 0)], p_area)
            if surfaces is not None:
                out += surfaces.hit(triangle, bary, p_area)
            if bounces >= 2:
                rows = np.flatnonzero(p_area > 0)
                y, albedo = tracer.surface(triangle[rows], bary[rows])
                if hemisphere:
                    out[rows] += _lit(emitters, tracer, y, albedo, p_area[rows], weighted=photon)
                if sky is not None and len(rows):
                    out[rows] += albedo * sky.estimate(tracer, y, rng)
                if bounces >= 3 or surfaces is not None:
                    out[rows] += albedo * self.arriving(y, bounces - 1, rng)[0]
        if bounces >= 2 and photon and emitters.lights:
            out += _photon_sample(tracer, emitters, points, u_photon, rng, weighted=hemisphere)
        return out, escaped
