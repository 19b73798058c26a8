"""Quad-trees over the light images (report chapter 2), and tiles of texels to traverse them with.

One quad-tree per light view and facing (the axis direction closest to the normal), over
its VPLs: a leaf holds the VPLs of a LEAF_PIXELS x
LEAF_PIXELS block of pixels (the report's several-pixel leaves), a node the 2 x 2 blocks below
it. Every node keeps what the discards and the error bounds need, computed from its children:
- the sum and the maximum of its VPLs' weights (intensity discard, report 2.1.1);
- a bounding box and a bounding sphere of their positions (distance discard, 2.1.2);
- a cone holding their normals (normal discard, 2.1.3);
- the range of their patch areas, and a representative VPL (weighted mean position, the cone
  axis, the mean area), which stands for the whole node where it is approximated.
VPLs are sorted by view and Morton code of their leaf, so every node's VPLs are one contiguous
range of the sorted arrays.

Texel tiles group up to TILE_TEXELS texels that are close in space and in normal, with a
bounding sphere and a normal cone, so that one traversal serves a whole tile.
Coordinates are the gather's: centred on the scene and divided by its size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEAF_PIXELS = 2
TILE_TEXELS = 32
# arccos near 1 resolves angles only to ~1.5e-8 rad: cones are widened by this much to stay
# conservative.
_ANGLE_MARGIN = 1e-7


@dataclass(frozen=True)
class LightTree:
    """A forest of quad-trees, one per view and facing, flattened. M nodes, K VPLs (sorted)."""

    position: np.ndarray  # (K, 3) float64 VPL positions, sorted
    normal: np.ndarray  # (K, 3) float64
    weight: np.ndarray  # (K, 3) float64 reflected flux (or seed weight)
    area: np.ndarray  # (K,) float64 a = A / pi
    order: np.ndarray  # (K,) int64: sorted VPL i is input VPL order[i]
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
    area_min: np.ndarray  # (M,)
    area_max: np.ndarray  # (M,)
    rep_position: np.ndarray  # (M, 3) weight-averaged position
    rep_area: np.ndarray  # (M,) weight-averaged a
    rep_vpl: np.ndarray | None  # (M,) int64 the node's brightest VPL (sorted index), ray_targets only
    central_vpl: np.ndarray | None  # (M,) int64 the VPL nearest the node's mean position (ray_targets)
    extreme_vpl: np.ndarray | None  # (M, 6) int64 the VPLs farthest along -x, +x, -y, +y, -z, +z (ray_targets)
    roots: np.ndarray  # (R,) int64 the root node of every (view, facing) with VPLs
    depth: int  # levels above the leaves


def build_light_tree(position, normal, weight, area, view, pixel, ray_targets: bool = False) -> LightTree:
    """Build the forest from VPL arrays (positions already normalized, area = A / pi).
    ray_targets: also find each node's brightest, central and extreme VPLs (visibility rays' ends)."""
    leaf = pixel // LEAF_PIXELS
    code = _morton(leaf[:, 0], leaf[:, 1])
    # One tree per view and facing: a node never spans a crease (a wall and the floor beside
    # it), so its representative, which has one normal, fits all of its VPLs.
    forest = view.astype(np.int64) * _FACINGS + _facing(normal)
    order = np.lexsort((code, forest))
    forest, code = forest[order], code[order]
    position, normal, weight, area = position[order], normal[order], weight[order], area[order]
    scalar = weight.sum(axis=1)

    # Level 0: the leaves, groups of equal (tree, code).
    key = forest * (1 << 40) + code
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    stops = np.r_[starts[1:], len(key)]
    levels = [_leaf_level(starts, stops, position, normal, weight, scalar, area)]
    level_keys = [key[starts]]
    trees = len(np.unique(forest))
    mask = (1 << 40) - 1
    # Parents: nodes whose codes agree above their lowest 2 bits, per tree, until one per tree.
    while len(level_keys[-1]) > trees:
        child_keys = level_keys[-1]
        parent_keys = (child_keys >> 40 << 40) | ((child_keys & mask) >> 2)
        first = np.flatnonzero(np.r_[True, parent_keys[1:] != parent_keys[:-1]])
        levels.append(_parent_level(first, levels[-1]))
        level_keys.append(parent_keys[first])

    for below, lvl in zip([None, *levels], levels) if ray_targets else ():
        _add_ray_targets(lvl, below, position, scalar)
    # Flatten: top level first, so roots come first and children after their parents.
    offsets, total = [], 0
    for lvl in reversed(levels):
        offsets.append(total)
        total += len(lvl["vpl_start"])
    offsets = offsets[::-1]  # offsets[l] is where level l starts
    flat = {name: np.concatenate([lvl[name] for lvl in reversed(levels)]) for name in levels[0]}
    child_start = np.zeros(total, dtype=np.int64)
    child_count = np.zeros(total, dtype=np.int64)
    for l in range(1, len(levels)):
        lvl = levels[l]
        base = offsets[l]
        child_start[base:base + len(lvl["vpl_start"])] = lvl["first_child"] + offsets[l - 1]
        child_count[base:base + len(lvl["vpl_start"])] = lvl["children"]
    top = levels[-1]
    return LightTree(
        position=position, normal=normal, weight=weight, area=area, order=order,
        vpl_start=flat["vpl_start"], vpl_stop=flat["vpl_stop"],
        child_start=child_start, child_count=child_count,
        weight_sum=flat["weight_sum"], weight_max=flat["weight_max"],
        box_min=flat["box_min"], box_max=flat["box_max"],
        sphere_centre=flat["sphere_centre"], sphere_radius=flat["sphere_radius"],
        cone_axis=flat["cone_axis"], cone_angle=flat["cone_angle"],
        area_min=flat["area_min"], area_max=flat["area_max"],
        rep_position=flat["rep_position"], rep_area=flat["rep_area"],
        rep_vpl=flat["rep_vpl"].astype(np.int64) if ray_targets else None,
        central_vpl=flat["central_vpl"].astype(np.int64) if ray_targets else None,
        extreme_vpl=flat["extreme_vpl"].astype(np.int64) if ray_targets else None,
        roots=np.arange(len(top["vpl_start"]), dtype=np.int64) + offsets[-1],
        depth=len(levels) - 1,
    )


def _leaf_level(starts, stops, position, normal, weight, scalar, area) -> dict:
    groups = np.repeat(np.arange(len(starts)), stops - starts)
    n = len(starts)

    def reduce(values, ufunc):
        return _grouped(values, starts, ufunc)

    weight_sum = reduce(weight, np.add)
    scalar_sum = weight_sum.sum(axis=1)
    box_min = reduce(position, np.minimum)
    box_max = reduce(position, np.maximum)
    centre = 0.5 * (box_min + box_max)
    radius = reduce(np.linalg.norm(position - centre[groups], axis=1), np.maximum)
    axis, angle = _cone_of(reduce(normal * scalar[:, None], np.add), normal, groups, starts)
    return {
        "vpl_start": starts.astype(np.int64), "vpl_stop": stops.astype(np.int64),
        "weight_sum": weight_sum, "weight_max": reduce(weight.max(axis=1), np.maximum),
        "box_min": box_min, "box_max": box_max, "sphere_centre": centre, "sphere_radius": radius,
        "cone_axis": axis, "cone_angle": angle,
        "area_min": reduce(area, np.minimum), "area_max": reduce(area, np.maximum),
        "rep_position": reduce(position * scalar[:, None], np.add) / scalar_sum[:, None],
        "rep_area": reduce(area * scalar, np.add) / scalar_sum,
        "first_child": np.zeros(n, dtype=np.int64), "children": np.zeros(n, dtype=np.int64),
    }


def _parent_level(first, child: dict) -> dict:
    """Aggregate consecutive child nodes [first[i], first[i+1]) into parent i, from their bounds."""
    n = len(first)
    counts = np.diff(np.r_[first, len(child["vpl_start"])])
    groups = np.repeat(np.arange(n), counts)

    def reduce(values, ufunc):
        return _grouped(values, first, ufunc)

    weight_sum = reduce(child["weight_sum"], np.add)
    scalar_child = child["weight_sum"].sum(axis=1)
    scalar_sum = weight_sum.sum(axis=1)
    box_min = reduce(child["box_min"], np.minimum)
    box_max = reduce(child["box_max"], np.maximum)
    centre = 0.5 * (box_min + box_max)
    # A sphere around the children's spheres, from their centres and radii (not from the VPLs).
    radius = reduce(np.linalg.norm(child["sphere_centre"] - centre[groups], axis=1) + child["sphere_radius"],
                    np.maximum)
    # The cone around the children's cones: axis along their weighted axes, angle wide enough
    # to hold each child cone.
    axis_sum = reduce(child["cone_axis"] * scalar_child[:, None], np.add)
    length = np.linalg.norm(axis_sum, axis=1, keepdims=True)
    axis = np.where(length > 1e-12, axis_sum / np.where(length > 1e-12, length, 1.0), 0.0)
    cos_to_child = np.clip(np.einsum("nc,nc->n", axis[groups], child["cone_axis"]), -1.0, 1.0)
    spread = np.arccos(cos_to_child) + child["cone_angle"]
    spread = np.where(np.linalg.norm(child["cone_axis"], axis=1) > 0, spread, np.pi)
    angle = np.minimum(reduce(spread, np.maximum) + _ANGLE_MARGIN, np.pi)
    angle = np.where(length[:, 0] > 1e-12, angle, np.pi)
    return {
        "vpl_start": child["vpl_start"][first], "vpl_stop": child["vpl_stop"][np.r_[first[1:], len(child["vpl_start"])] - 1],
        "weight_sum": weight_sum, "weight_max": reduce(child["weight_max"], np.maximum),
        "box_min": box_min, "box_max": box_max, "sphere_centre": centre, "sphere_radius": radius,
        "cone_axis": axis, "cone_angle": angle,
        "area_min": reduce(child["area_min"], np.minimum),
        "area_max": reduce(child["area_max"], np.maximum),
        "rep_position": reduce(child["rep_position"] * scalar_child[:, None], np.add) / scalar_sum[:, None],
        "rep_area": reduce(child["rep_area"] * scalar_child, np.add) / scalar_sum,
        "first_child": first.astype(np.int64), "children": counts.astype(np.int64),
    }


_FACINGS = 6  # +-x, +-y, +-z


def _facing(normal: np.ndarray) -> np.ndarray:
    """Which of the six axis directions each normal is closest to (0..5)."""
    axis = np.argmax(np.abs(normal), axis=1)
    return axis * 2 + (normal[np.arange(len(normal)), axis] > 0)


def _grouped(values, starts, ufunc):
    """Reduce consecutive runs of rows of `values`, run i starting at starts[i] (none empty)."""
    return ufunc.reduceat(np.asarray(values, dtype=np.float64), starts, axis=0)


def _add_ray_targets(level: dict, below: dict | None, position: np.ndarray, scalar: np.ndarray) -> None:
    """The level's brightest VPL, central VPL (nearest its mean) and six extreme VPLs (farthest
    along -x +x -y +y -z +z): over its VPLs for the leaves, over the children's picks above (so
    a parent's central VPL is the nearest of its children's, its brightest the brightest
    child's)."""
    n = len(level["vpl_start"])
    if below is None:
        candidates = np.arange(len(position))[:, None].repeat(7, axis=1)
        groups = np.repeat(np.arange(n), level["vpl_stop"] - level["vpl_start"])
        starts = level["vpl_start"]
        level["rep_vpl"] = _brightest(scalar, groups, starts)
    else:
        candidates = np.concatenate([below["central_vpl"][:, None], below["extreme_vpl"]], axis=1)
        groups = np.repeat(np.arange(n), level["children"])
        starts = level["first_child"]
        level["rep_vpl"] = below["rep_vpl"][_brightest(below["weight_max"], groups, starts)]
    central = candidates[:, 0]
    pick = _brightest(-np.linalg.norm(position[central] - level["rep_position"][groups], axis=1), groups, starts)
    level["central_vpl"] = central[pick]
    extremes = []
    for j, (axis, sign) in enumerate((a, s) for a in range(3) for s in (-1.0, 1.0)):
        column = candidates[:, 1 + j]
        extremes.append(column[_brightest(sign * position[column, axis], groups, starts)])
    level["extreme_vpl"] = np.stack(extremes, axis=1)


def _brightest(values, groups, starts):
    """Index of the largest value in each consecutive run (runs start at `starts`)."""
    return np.lexsort((-values, groups))[starts]


def _cone_of(weighted_sum, normal, groups, starts):
    """Unit axis and half-angle of the cone holding each group's normals."""
    length = np.linalg.norm(weighted_sum, axis=1, keepdims=True)
    ok = length[:, 0] > 1e-12
    axis = np.where(ok[:, None], weighted_sum / np.where(ok[:, None], length, 1.0), 0.0)
    cos = np.clip(np.einsum("nc,nc->n", axis[groups], normal), -1.0, 1.0)
    angle = _grouped(np.arccos(cos), starts, np.maximum)
    return axis, np.where(ok, np.minimum(angle + _ANGLE_MARGIN, np.pi), np.pi)


def _morton(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Interleave the bits of x and y (< 2^20): nodes of a quad-tree become code ranges."""
    def spread(v):
        v = v.astype(np.int64) & 0xFFFFF
        out = np.zeros_like(v)
        for bit in range(20):
            out |= ((v >> bit) & 1) << (2 * bit)
        return out
    return spread(x) | (spread(y) << 1)


@dataclass(frozen=True)
class TexelTiles:
    """Covered texels grouped into tiles; texel_order lists texels tile by tile."""

    texel_order: np.ndarray  # (N,) int64 texel indices, tile by tile
    tile_start: np.ndarray  # (T + 1,) int64 offsets into texel_order
    centre: np.ndarray  # (T, 3) bounding-sphere centres
    radius: np.ndarray  # (T,)
    cone_axis: np.ndarray  # (T, 3)
    cone_angle: np.ndarray  # (T,)
    thickness: np.ndarray  # (T,) largest |axis . (p - centre)|: how far the tile is from flat


def build_texel_tiles(position: np.ndarray, normal: np.ndarray, instance: np.ndarray | None = None,
                      tile_texels: int = TILE_TEXELS) -> TexelTiles:
    """Tiles of texels close in space (Morton order), in normal (one of six axis buckets) and
    on one mesh instance (so a tile does not reach across a wall to a separate room, where one
    occlusion ray for the whole tile would be wrong)."""
    dominant = _facing(normal) + _FACINGS * (0 if instance is None else instance.astype(np.int64))
    lo, hi = position.min(0), position.max(0)
    cells = np.clip(((position - lo) / np.maximum(hi - lo, 1e-300) * 1023).astype(np.int64), 0, 1023)
    code = _morton3(cells)
    order = np.lexsort((code, dominant))
    bucket = dominant[order]
    # A new tile every tile_texels texels, and wherever the normal bucket changes.
    index = np.arange(len(order))
    run_start = np.maximum.accumulate(np.where(np.r_[True, bucket[1:] != bucket[:-1]], index, 0))
    starts = np.flatnonzero((index - run_start) % tile_texels == 0)
    tile_start = np.r_[starts, len(order)].astype(np.int64)
    groups = np.repeat(np.arange(len(starts)), np.diff(tile_start))
    p, n = position[order], normal[order]
    box_min = _grouped(p, starts, np.minimum)
    box_max = _grouped(p, starts, np.maximum)
    centre = 0.5 * (box_min + box_max)
    radius = _grouped(np.linalg.norm(p - centre[groups], axis=1), starts, np.maximum)
    axis, angle = _cone_of(_grouped(n, starts, np.add), n, groups, starts)
    thickness = _grouped(np.abs(np.einsum("nc,nc->n", p - centre[groups], axis[groups])), starts, np.maximum)
    return TexelTiles(order, tile_start, centre, radius * (1 + 1e-9) + 1e-15, axis, angle,
                      thickness * (1 + 1e-9) + 1e-12)


def _morton3(cells: np.ndarray) -> np.ndarray:
    out = np.zeros(len(cells), dtype=np.int64)
    for bit in range(10):
        for axis in range(3):
            out |= ((cells[:, axis] >> bit) & 1) << (3 * bit + axis)
    return out
