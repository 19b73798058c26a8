"""Quad-trees over the light images (report chapter 2), and tiles of texels to traverse them with.

One quad-tree per light view and facing (the axis direction closest to the normal), over
its VPLs: a leaf holds the VPLs of a block of leaf_pixels x leaf_pixels pixels (the report's
several-pixel leaves), a node the 2 x 2 blocks below it. Every node keeps what the discards
and the error bounds need, computed from its children (kernels/tree_build.py):
- the sum and the maximum of its VPLs' weights (intensity discard, report 2.1.1);
- a bounding box and a bounding sphere of their positions (distance discard, 2.1.2);
- a cone holding their normals (normal discard, 2.1.3);
- the range of their disk terms a = A / pi (A a VPL's patch area: a is the squared radius of a
  disk of that area, the form factor's d² + a), and a representative VPL (weighted mean
  position, the cone axis, the mean disk term), which stands for the whole node where it is
  approximated.
VPLs are ordered by view and Morton code of their leaf, so every node's VPLs are one
contiguous range of that order; the tree keeps the order, not a copy of the VPLs in it.

Texel tiles group up to TILE_TEXELS texels that are close in space
and in normal, with a bounding sphere and a normal cone, so that one traversal serves a
whole tile.
Coordinates are the gather's: centred on the scene and divided by its size.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .kernels.tree_build import (
    TreeFrame,
    VplArrays,
    empty_levels,
    leaf_level,
    level_slice,
    parent_level,
    sort_keys,
)
from .kernels.texel_tiles import ordered_steps, texel_keys, tile_shapes, tile_starts

# Measured on the Cornell box at 512² texels and 6 x 256² VPLs, tree at 1%: leaves of 4 x 4
# pixels and tiles of 128 texels took 0.59 s against 1.36 s for 2 x 2 and 32, at the same
# error (0.5% RMSE). With visibility too (tools/error_vs_time.py; Cornell box 256², 6 x 128²,
# against one ray per texel and VPL): 1.07% RMSE at 103 rays per texel with 4 x 4 and 128,
# 1.27% at 243 with 2 x 2 and 32.
LEAF_PIXELS = 4
TILE_TEXELS = 128
CELL_SPACINGS = 8  # octree cells that bound a tile's extent, in texel spacings
# arccos near 1 resolves angles only to ~1.5e-8 rad: cones are widened by this much to stay
# conservative.
_ANGLE_MARGIN = 1e-7


@dataclass(frozen=True)
class LightTree:
    """A forest of quad-trees, one per view and facing, flattened. M nodes, K VPLs, which it
    numbers in tree order (VPL k of the tree is the caller's VPL order[k])."""

    source: VplArrays  # the caller's VPLs (position, normal, weight, area), float64, world units
    frame: TreeFrame  # world to tree units: p -> (p - centre) / size, patch area A -> a = A * disk_scale
    order: np.ndarray  # (K,) int64
    vpl_start: np.ndarray  # (M,) int64 first VPL of the node
    vpl_stop: np.ndarray  # (M,) int64 one past its last
    child_start: np.ndarray  # (M,) int64 first child node (children are contiguous)
    child_count: np.ndarray  # (M,) int64, 0 for a leaf
    weight_sum: np.ndarray  # (M, 3) float64
    weight_max: np.ndarray  # (M,) float64 largest channel weight of any VPL in the node
    box_min: np.ndarray  # (M, 3)
    box_max: np.ndarray  # (M, 3)
    sphere_centre: np.ndarray  # (M, 3)
    sphere_radius: np.ndarray  # (M,)
    cone_axis: np.ndarray  # (M, 3) unit (zero where the cone is the whole sphere)
    cone_angle: np.ndarray  # (M,) half-angle in radians, at most pi
    disk_min: np.ndarray  # (M,) smallest disk term a = A / pi of its VPLs, tree units
    disk_max: np.ndarray  # (M,) largest
    rep_position: np.ndarray  # (M, 3) weight-averaged position
    rep_disk: np.ndarray  # (M,) weight-averaged a
    # Visibility rays' ends (VPLs in tree order; zeros for a tree built without ray targets):
    rep_vpl: np.ndarray  # (M,) int64 the node's brightest VPL (largest channel sum)
    central_vpl: np.ndarray  # (M,) int64 the VPL nearest the node's mean position (of its children's)
    extreme_vpl: np.ndarray  # (M, 6) int64 the VPLs farthest along -x, +x, -y, +y, -z, +z
    roots: np.ndarray  # (R,) int64 the root node of every (view, facing) with VPLs
    depth: int  # levels above the leaves

    # The VPLs in tree order and units, for those who want them so (visibility, tests): the
    # gather's kernels read `source` through `order`.
    @cached_property
    def position(self) -> np.ndarray:
        return (self.world_position - self.frame.centre) / self.frame.size

    @cached_property
    def world_position(self) -> np.ndarray:
        return self.source.position[self.order]

    @cached_property
    def normal(self) -> np.ndarray:
        return self.source.normal[self.order]

    @cached_property
    def weight(self) -> np.ndarray:
        return self.source.weight[self.order]

    @cached_property
    def parent(self) -> np.ndarray:
        """(M,) int64 each node's parent, -1 for a root."""
        parent = np.full(len(self.vpl_start), -1, dtype=np.int64)
        nodes = np.flatnonzero(self.child_count > 0)
        count = self.child_count[nodes].astype(np.int64)
        first = np.repeat(np.cumsum(count) - count, count)
        children = np.repeat(self.child_start[nodes].astype(np.int64), count) + np.arange(int(count.sum())) - first
        parent[children] = np.repeat(nodes, count)
        return parent

    def quantile_vpls(self, samples: int, offset: float = 0.5) -> np.ndarray:
        """(M, samples) int64: each node's VPLs at the weight quantiles (s + offset) / samples
        of its own range (a node's VPLs are contiguous in tree order). Kept once made: the
        visibility rays of every level of receivers aim at the same ones."""
        key = (samples, offset)
        if key not in self._quantiles:
            cumulative = np.cumsum(self.weight.sum(axis=1))
            low = np.where(self.vpl_start > 0, cumulative[np.maximum(self.vpl_start - 1, 0)], 0.0)
            span = cumulative[self.vpl_stop - 1] - low
            goal = low[:, None] + span[:, None] * (np.arange(samples) + offset)[None, :] / samples
            index = np.searchsorted(cumulative, goal)  # the first VPL whose running sum reaches the goal
            self._quantiles[key] = np.clip(index, self.vpl_start[:, None], self.vpl_stop[:, None] - 1).astype(np.int64)
        return self._quantiles[key]

    @cached_property
    def _quantiles(self) -> dict:
        return {}

    @cached_property
    def disk(self) -> np.ndarray:
        """(K,) disk terms a = A / pi, tree units."""
        return self.source.area[self.order] * self.frame.disk_scale


def build_light_tree(position, normal, weight, area, view, pixel, frame=None, leaf_pixels=LEAF_PIXELS,
                     ray_targets=True) -> LightTree:
    """Build the forest from VPL arrays: world positions and patch areas A, which the tree's
    nodes hold in the gather's frame (gather._Frame: local positions, disk terms a = A / pi in
    local units), or already in those units when frame is None. ray_targets: find each node's VPLs to aim
    visibility rays at (a pass over every VPL that a bake without rays does not need)."""
    # One tree per view and facing: a node never spans a crease (a wall and the floor beside
    # it), so its representative, which has one normal, fits all of its VPLs.
    key = np.empty(len(view), np.int64)
    sort_keys(view, np.asarray(normal, dtype=np.float64), pixel, leaf_pixels, _FACINGS, key)
    order = np.argsort(key, kind="stable")
    key = key[order]
    tree_frame = (TreeFrame(np.zeros(3), 1.0, 1.0) if frame is None else
                  TreeFrame(np.asarray(frame.centre, dtype=np.float64), float(frame.size), float(frame.disk(1.0))))
    vpls = VplArrays(*(np.ascontiguousarray(a, dtype=np.float64) for a in (position, normal, weight, area)))

    # Level 0: the leaves, groups of equal (tree, code); parents: nodes whose codes agree
    # above their lowest 2 bits, per tree, until one per tree. The levels' sizes first, so
    # that every level is a slice of one set of arrays, top level first (roots first,
    # children after their parents).
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    groups = [(starts, np.r_[starts[1:], len(key)])]  # (leaf starts, stops), then (first child, count)
    level_key = key[starts]
    trees = int(np.count_nonzero(np.diff(level_key >> 40))) + 1  # keys are sorted
    mask = (1 << 40) - 1
    while len(level_key) > trees:
        parent_key = (level_key >> 40 << 40) | ((level_key & mask) >> 2)
        first = np.flatnonzero(np.r_[True, parent_key[1:] != parent_key[:-1]])
        groups.append((first, np.diff(np.r_[first, len(level_key)])))
        level_key = parent_key[first]
    sizes = [len(g[0]) for g in groups]
    offsets = np.cumsum([0] + sizes[::-1])[::-1][1:]  # offsets[l] is where level l starts
    flat = empty_levels(int(sum(sizes)))
    levels = [level_slice(flat, o, n) for o, n in zip(offsets, sizes)]
    leaf_level(*groups[0], order, vpls, tree_frame, ray_targets, _ANGLE_MARGIN, levels[0])
    for l in range(1, len(levels)):
        parent_level(*groups[l], levels[l - 1], ray_targets, _ANGLE_MARGIN, levels[l])
        levels[l].first_child[:] += offsets[l - 1]  # an index into the flat arrays
    return LightTree(
        source=vpls, frame=tree_frame, order=order,
        vpl_start=flat.vpl_start, vpl_stop=flat.vpl_stop,
        child_start=flat.first_child, child_count=flat.children,
        weight_sum=flat.weight_sum, weight_max=flat.weight_max,
        box_min=flat.box_min, box_max=flat.box_max,
        sphere_centre=flat.sphere_centre, sphere_radius=flat.sphere_radius,
        cone_axis=flat.cone_axis, cone_angle=flat.cone_angle,
        disk_min=flat.disk_min, disk_max=flat.disk_max,
        rep_position=flat.rep_position, rep_disk=flat.rep_disk,
        rep_vpl=flat.rep_vpl, central_vpl=flat.central_vpl, extreme_vpl=flat.extreme_vpl,
        roots=np.arange(sizes[-1], dtype=np.int64),
        depth=len(levels) - 1,
    )


_FACINGS = 6  # +-x, +-y, +-z


@dataclass(frozen=True)
class TexelTiles:
    """Covered texels grouped into tiles; texel_order lists texels tile by tile."""

    texel_order: np.ndarray  # (N,) int32 texel indices, tile by tile
    tile_start: np.ndarray  # (T + 1,) int64 offsets into texel_order
    centre: np.ndarray  # (T, 3) bounding-sphere centres
    radius: np.ndarray  # (T,)
    cone_axis: np.ndarray  # (T, 3)
    cone_angle: np.ndarray  # (T,)
    thickness: np.ndarray  # (T,) largest |axis . (p - centre)|: how far the tile is from flat

    def texels_of(self, tiles) -> np.ndarray:
        """The texels of `tiles` (tile indices, or None for all), tile by tile (texel_order's dtype)."""
        if tiles is None:
            return self.texel_order
        return np.concatenate([self.texel_order[self.tile_start[t]:self.tile_start[t + 1]] for t in tiles])


def build_texel_tiles(position: np.ndarray, normal: np.ndarray, instance: np.ndarray | None = None,
                      tile_texels: int = TILE_TEXELS) -> TexelTiles:
    """Tiles of texels close in space (Morton order), in normal (one of six axis buckets) and
    on one mesh instance (so a tile does not reach across a wall to a separate room, where one
    occlusion ray for the whole tile would be wrong)."""
    lo = position.min(0)
    extent = max(float((position.max(0) - lo).max()), 1e-300)
    offset = np.zeros(len(position), np.int64) if instance is None else instance.astype(np.int64) * _FACINGS
    key = texel_keys(position, normal, offset, lo, extent, _FACINGS)
    order = np.argsort(key, kind="stable")
    key = key[order]
    # A run of the Morton order can leap across the scene where texels are sparse (a tile
    # spanning half the ceiling cost as much as 1% of all tiles together): tiles also break at
    # the borders of octree cells about CELL_SPACINGS texel spacings wide (the spacing is the
    # median step between neighbours in that order).
    step = ordered_steps(position, order)
    spacing = float(np.median(step)) if len(step) else 0.0
    del step
    level = int(np.clip(np.ceil(np.log2(max(CELL_SPACINGS * spacing * 1024 / extent, 1.0))), 0, 10))
    # A new tile every tile_texels texels, and wherever the normal bucket or the cell changes:
    # the key without its 3 level lowest Morton bits is the bucket and the cell at once.
    key >>= 3 * level
    starts = tile_starts(key, tile_texels)
    del key
    tile_start = np.r_[starts, len(order)].astype(np.int64)
    tiles = len(starts)
    centre, radius, axis = np.empty((tiles, 3)), np.empty(tiles), np.empty((tiles, 3))
    angle, thickness = np.empty(tiles), np.empty(tiles)
    order = order.astype(np.int32)
    tile_shapes(position, normal, order, tile_start, centre, radius, axis, angle, thickness)
    return TexelTiles(order, tile_start, centre, radius * (1 + 1e-9) + 1e-15, axis,
                      np.minimum(angle + _ANGLE_MARGIN, np.pi), thickness * (1 + 1e-9) + 1e-12)
