"""Ray-traced visibility through Embree (the embreex package): occlusion rays for the second
bounce and for exact direct shadows.

The Embree scene is built in the gather's local frame (centred on the scene, divided by its
size) in float32, so one relative ray offset serves every scene scale: RAY_OFFSET of the
scene's size is far above float32's rounding there (~6e-8) and far below the thinnest wall
worth baking (the stability suite's walls are 1e-3 of the scene).
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .kernels.rays import carries as carries_light
from .kernels.rays import (REACH_NONE, REACH_QUANTILE, lift_points, node_ray_masks, node_rays, probe_rays, ray_shares,
                           segments)
from .see_through import SeeThrough

RAY_OFFSET = 1e-5  # of the scene's size, along the surface normal at both ends of a ray
_BATCH_RAYS = 1 << 18
_CHUNK_PAIRS = 1 << 19  # texel-node pairs whose rays are set up and cast together


def _rays(n):
    """Room for n segments as Embree takes them: start, unit direction (n, 3), length (n,)."""
    return np.empty((n, 3), dtype=np.float32), np.empty((n, 3), dtype=np.float32), np.empty(n, dtype=np.float32)


class RayTargets(NamedTuple):
    """Where visibility rays between texels and light-tree nodes end (tree order for VPLs)."""

    texel_end: np.ndarray  # (N, 3) float32 local frame: each texel's ray end, lifted (Occluder.lifted)
    vpl_position: np.ndarray  # (K, 3) float64 world
    vpl_normal: np.ndarray  # (K, 3) float64 unit
    vpl_end: np.ndarray  # (K, 3) float32 local frame: each VPL's ray end, lifted
    vpl_area: np.ndarray  # (K,) float64 patch area A, world units²
    representatives: np.ndarray  # (M, 2) int64 each node's brightest and central VPL
    extremes: np.ndarray  # (M, 6) int64 each node's VPLs farthest along -x +x -y +y -z +z
    nodes: "NodeReach"  # what proves a node lights a texel not at all


class NodeReach(NamedTuple):
    """The light tree's nodes as kernels.rays.any_carries takes them, in world units: enough
    to prove that no VPL of a node carries light to a point (M nodes, tree order for VPLs)."""

    vpl_start: np.ndarray  # (M,) int64 each node's first VPL
    vpl_stop: np.ndarray  # (M,) int64 one past its last
    child_start: np.ndarray  # (M,) int64 first child node
    child_count: np.ndarray  # (M,) int64, 0 for a leaf
    parent: np.ndarray  # (M,) int64, -1 for a root
    box: np.ndarray  # (M, 2, 3) float64 world: the box of its VPLs (lowest, highest corner)
    cone_axis: np.ndarray  # (M, 3) float64 unit: its VPLs' normals lie within
    cone_lean: np.ndarray  # (M,) float64 |normal - axis| of them at most (inf: any normal)


def embree_missing() -> str | None:
    """None when embreex imports, else why not (for the warning and the report)."""
    try:
        import embreex.mesh_construction
        import embreex.rtcore_scene  # noqa: F401
    except Exception as error:  # an ImportError, or a broken binary wheel
        return f"embreex cannot be imported ({type(error).__name__}: {error})"
    return None


@dataclass
class Occluder:
    """Every triangle of the scene in an Embree scene, and counts of the rays it has cast.

    Pickled, it is its triangles: unpickled (in another process), it builds its Embree scene
    again, with its counts at zero."""

    centre: np.ndarray
    size: float
    _scene: object = field(repr=False)
    _centroids: np.ndarray = field(repr=False)  # (T, 3) local triangle centroids
    _triangles: np.ndarray = field(repr=False)  # (T, 3, 3) world, as built from
    rays: int = 0
    seconds: float = 0.0
    _see_through: SeeThrough | None = field(default=None, repr=False)  # triangles rays pass at 1 - opacity
    _see_through_data: tuple = field(default=(), repr=False)  # (see_through, opacity), as built from

    def __reduce__(self):
        return Occluder.build, (self._triangles, self.centre, self.size, *self._see_through_data)

    @staticmethod
    def build(triangles: np.ndarray, centre: np.ndarray, size: float, see_through: np.ndarray | None = None,
              opacity=None) -> Occluder:
        """triangles (T, 3, 3) world positions; see_through (T,) bool, where given, the triangles
        whose opacity (kernels.opacity.OpacityArrays) rays read: they are left out of the
        occlusion scene and crossed by see_through.SeeThrough."""
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        scene = rtcore_scene.EmbreeScene()
        local = (triangles - centre) / size
        solid = local if see_through is None else local[~see_through]
        if len(solid):
            TriangleMesh(scene, np.ascontiguousarray(solid, dtype=np.float32))
        crossed = None
        if see_through is not None and see_through.any():
            crossed = SeeThrough(local[see_through], np.flatnonzero(see_through), opacity)
        return Occluder(np.asarray(centre, dtype=np.float64), float(size), scene, local.mean(axis=1), triangles,
                        _see_through=crossed, _see_through_data=() if crossed is None else (see_through, opacity))

    def blocked(self, origin, origin_normal, target, target_normal, origin_triangle=None,
                target_triangle=None) -> np.ndarray:
        """(n,) bool: does anything on the segment between two surface points stop some of its
        light? (transmittance's arguments.)"""
        return self.transmittance(origin, origin_normal, target, target_normal, origin_triangle,
                                  target_triangle) < 1.0

    def transmittance(self, origin, origin_normal, target, target_normal, origin_triangle=None,
                      target_triangle=None) -> np.ndarray:
        """(n,) float32: the share of light the segment between two surface points carries, 0
        where an opaque triangle blocks it, else what the see-through surfaces it crosses let
        through. World positions and unit normals (n, 3) (a zero normal for a point light), soup
        triangles (n,) where known.
        Each end is lifted RAY_OFFSET along its normal and pulled as far towards its triangle's
        centroid: a point on an edge or in a corner (conservative rasterization puts texels
        there) must not start its ray in the plane of the neighbouring wall, where it would
        slip through the seam."""
        n = len(origin)
        none = np.full(n, -1, dtype=np.int64)
        start, unit, length = _rays(n)
        segments(*(np.ascontiguousarray(a, dtype=np.float64) for a in (origin, origin_normal)),
                 none if origin_triangle is None else np.asarray(origin_triangle, dtype=np.int64),
                 *(np.ascontiguousarray(a, dtype=np.float64) for a in (target, target_normal)),
                 none if target_triangle is None else np.asarray(target_triangle, dtype=np.int64),
                 self._centroids, self.centre, self.size, RAY_OFFSET, start, unit, length)
        return self._passes(start, unit, length)

    def visible_share(self, texel, node, texels, targets, quantile_vpl, column=None, rays=None, unlit=None,
                      aimed=None) -> np.ndarray:
        """(n,) float32: the share of light-tree node node[i]'s light texel[i] sees, estimated by
        rays to its VPLs at weight quantiles (quantile_vpl (M, S)): visible ones over those
        that carry light, or one ray to its first target's answer where none does
        (kernels.rays.node_ray_masks), or no ray and 1 where none of the node's VPLs carries
        light to the texel (nothing it sends can be blocked). With column, one ray to quantile
        column[i] alone (or to the first target where that carries none), so the share is 0 or
        1; with `unlit` (a value) too, a pair no VPL of whose node lights the texel casts no ray
        and gets that value; aimed, if given (n,) bool, gets whether the ray went to the
        quantile VPL itself. targets: RayTargets. rays, if given (n,) int64, gets how many rays
        each share is of. Each ray to a quantile VPL counts with its geometric term
        (kernels.rays.node_rays)."""
        share = np.empty(len(texel), dtype=np.float32)
        for a in range(0, len(texel), _CHUNK_PAIRS):  # a chunk's rays fit in memory at any cut size
            pair = slice(a, min(a + _CHUNK_PAIRS, len(texel)))
            t, m = texel[pair], node[pair]
            if column is not None:
                start, unit, length = _rays(len(t))
                reach = np.empty(len(t), dtype=np.uint8)
                probe_rays(t, m, column[pair], quantile_vpl, texels.position, texels.normal, targets,
                           unlit is not None, start, unit, length, reach)
                lit = reach != REACH_NONE
                if lit.all():
                    share[pair] = self._passes(start, unit, length)
                else:
                    cast = np.flatnonzero(lit)
                    answers = np.full(len(t), unlit, dtype=np.float32)
                    answers[cast] = self._passes(start[cast], unit[cast], length[cast])
                    share[pair] = answers
                if rays is not None:
                    rays[pair] = lit
                if aimed is not None:
                    aimed[pair] = reach == REACH_QUANTILE
                continue
            mask, count = np.empty(len(t), dtype=np.int64), np.empty(len(t), dtype=np.int64)
            node_ray_masks(t, m, quantile_vpl, texels.position, texels.normal, targets, mask, count)
            first_ray = np.zeros(len(t) + 1, dtype=np.int64)
            np.cumsum(count, out=first_ray[1:])
            start, unit, length = _rays(int(first_ray[-1]))
            weight = np.empty(len(length))
            node_rays(t, m, mask, first_ray, quantile_vpl, texels.position, texels.normal, targets, start, unit,
                      length, weight)
            ray_shares(first_ray, self._passes(start, unit, length), weight, share[pair])
            if rays is not None:
                rays[pair] = count
        return share

    def lifted(self, position, normal, triangle) -> np.ndarray:
        """(n, 3) float32 ray ends at surface points in the local frame, lifted as `blocked` lifts
        them: float32, as Embree takes them (a 4096² lightmap's texel ends in half the memory)."""
        out = np.empty((len(position), 3), dtype=np.float32)
        lift_points(np.ascontiguousarray(position, dtype=np.float64), np.ascontiguousarray(normal, dtype=np.float64),
                    np.asarray(triangle, dtype=np.int64), self._centroids, self.centre, self.size, RAY_OFFSET, out)
        return out

    def blocked_towards(self, origin, origin_normal, direction, origin_triangle=None) -> np.ndarray:
        """(n,) bool: does anything lie along the unit `direction` (n, 3) from each point?
        (A segment twice the scene's size long: beyond every triangle.)"""
        return self.transmittance_towards(origin, origin_normal, direction, origin_triangle) < 1.0

    def transmittance_towards(self, origin, origin_normal, direction, origin_triangle=None) -> np.ndarray:
        """(n,) float32: the share of light that comes from the unit `direction` (n, 3) to each point."""
        far = np.asarray(origin, dtype=np.float64) + 2.0 * self.size * np.asarray(direction, dtype=np.float64)
        return self.transmittance(origin, origin_normal, far, np.zeros_like(far), origin_triangle)

    def _passes(self, start, unit, length) -> np.ndarray:
        """(n,) float32 share of light each segment carries: 0 where an opaque triangle blocks
        it, else (through see_through.SeeThrough) what the see-through ones let pass."""
        passed = (~self._cast(start, unit, length)).astype(np.float32)
        if self._see_through is not None:
            clear = np.flatnonzero(passed > 0)
            began = time.perf_counter()
            rays_before = self._see_through.rays
            passed[clear] = self._see_through.transmittance(start[clear], unit[clear], length[clear])
            self.rays += self._see_through.rays - rays_before
            self.seconds += time.perf_counter() - began
        return passed

    def _cast(self, start, unit, length) -> np.ndarray:
        began = time.perf_counter()
        out = np.zeros(len(start), dtype=bool)

        def batch(a):
            b = min(a + _BATCH_RAYS, len(start))
            hit = self._scene.run(np.ascontiguousarray(start[a:b], dtype=np.float32),
                                  np.ascontiguousarray(unit[a:b], dtype=np.float32),
                                  dists=np.ascontiguousarray(length[a:b], dtype=np.float32), query="OCCLUDED")
            out[a:b] = np.asarray(hit) != -1

        # embreex lets go of the GIL while it traces: batches on threads use every core.
        starts = range(0, len(start), _BATCH_RAYS)
        if len(starts) > 1:
            with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
                list(pool.map(batch, starts))
        elif len(start):
            batch(0)
        self.rays += len(start)
        self.seconds += time.perf_counter() - began
        return out


_SAMPLED_PATHS = 16384


def decide_indirect_visibility(options, occluder, missing, texel_points, vpl_points, vpl_weight) -> tuple[bool, dict]:
    """Whether the second bounce casts rays, and why. With `auto`, sampled texel-VPL paths
    that carry light (both cosines positive; VPLs drawn by weight) are tested: rays are worth
    casting only where some are blocked (never for one convex object over a plane). The
    points are (position, normal, soup triangle) arrays; vpl_weight (K, 3) the VPLs' weights."""
    asked = options.indirect_visibility
    if asked == "none":
        return False, {"mode": "none", "why": "--indirect-visibility none: light passes through walls"}
    if occluder is None:
        return False, {"mode": "none", "why": missing or "no occluder"}
    if options.gather not in ("tree", "auto"):
        return False, {"mode": "none", "why": f"--gather {options.gather} has no cut to cast rays along"}
    if asked == "embree":
        return True, {"mode": "embree", "why": "--indirect-visibility embree"}
    texel_position, texel_normal, texel_triangle = texel_points
    vpl_position, vpl_normal, vpl_triangle = vpl_points
    rng = np.random.default_rng(0)
    texel = rng.integers(0, len(texel_position), _SAMPLED_PATHS)
    scalar = vpl_weight.sum(axis=1)
    vpl = rng.choice(len(scalar), size=_SAMPLED_PATHS, p=scalar / scalar.sum())
    offset = vpl_position[vpl] - texel_position[texel]
    carries = np.empty(_SAMPLED_PATHS, dtype=np.bool_)
    carries_light(texel_position[texel], texel_normal[texel], vpl_position[vpl], vpl_normal[vpl], carries)
    cos_texel = np.einsum("nc,nc->n", texel_normal[texel], offset)
    cos_vpl = -np.einsum("nc,nc->n", vpl_normal[vpl], offset)
    d2 = np.einsum("nc,nc->n", offset, offset)[carries]  # > 0: a path that carries light has length
    light = (cos_texel * cos_vpl)[carries] / np.maximum(d2 * d2, 1e-300)
    texel, vpl = texel[carries], vpl[carries]
    blocked = occluder.blocked(texel_position[texel], texel_normal[texel], vpl_position[vpl], vpl_normal[vpl],
                               texel_triangle[texel], vpl_triangle[vpl])
    share = float(light[blocked].sum() / light.sum()) if light.sum() > 0 else 0.0
    sampled = {"sampled_paths": int(carries.sum()), "blocked_paths": int(blocked.sum()), "blocked_light_share": share}
    if blocked.any():
        return True, {"mode": "embree", "why": f"auto: {int(blocked.sum())} of {int(carries.sum())} sampled texel-VPL "
                      f"paths that carry light are blocked ({share:.1%} of their light)", **sampled}
    return False, {"mode": "none", "why": f"auto: none of {int(carries.sum())} sampled texel-VPL paths that carry "
                   "light is blocked: the scene has nothing to occlude them", **sampled}
