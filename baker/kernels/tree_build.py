"""The light quad-trees' per-node reductions (numba): one pass over each node's VPLs for the
leaves, one over each node's children above them. The VPL count grows with the square of the
light images' size, so this pass must cost little beside the traversal (numpy's grouped
reductions took as long as the whole traversal at 6 x 512² VPLs). The VPLs stay where the
caller has them: the tree holds their order, and the leaves read them through it.

Every level (and the whole tree) is one `Level` of arrays (see light_tree.py for what each
holds). The ray targets (brightest, central and six extreme VPLs) are found only when rays
will be cast.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange


class Level(NamedTuple):
    """Nodes of the tree, one row each (tree units: positions (p - centre) / size)."""

    vpl_start: np.ndarray  # (M,) int64 first VPL in tree order
    vpl_stop: np.ndarray  # (M,) int64 one past the last
    weight_sum: np.ndarray  # (M, 3) float64
    weight_max: np.ndarray  # (M,) float64 largest channel weight of any of its VPLs
    box_min: np.ndarray  # (M, 3) float64
    box_max: np.ndarray  # (M, 3) float64
    sphere_centre: np.ndarray  # (M, 3) float64 (the box's centre)
    sphere_radius: np.ndarray  # (M,) float64
    cone_axis: np.ndarray  # (M, 3) float64 unit, zero where the normals cancel
    cone_angle: np.ndarray  # (M,) float64 half-angle, radians
    disk_min: np.ndarray  # (M,) float64 smallest disk term a = A / pi of its VPLs (A the patch area), tree units
    disk_max: np.ndarray  # (M,) float64 largest
    rep_position: np.ndarray  # (M, 3) float64 weight-averaged position
    rep_disk: np.ndarray  # (M,) float64 weight-averaged disk term
    rep_vpl: np.ndarray  # (M,) int64 brightest VPL (ray target)
    central_vpl: np.ndarray  # (M,) int64 VPL nearest the mean position (ray target)
    extreme_vpl: np.ndarray  # (M, 6) int64 VPLs farthest along -x +x -y +y -z +z (ray targets)
    first_child: np.ndarray  # (M,) int64 index of the first child in the level below
    children: np.ndarray  # (M,) int64 child count, 0 for a leaf
    # For the parents: their children's ray targets' values, read in order rather than at
    # random from the VPL arrays.
    extreme_value: np.ndarray  # (M, 6) float64 coordinate of each extreme VPL along its axis
    brightest: np.ndarray  # (M,) float64 channel sum of rep_vpl's weight
    central_position: np.ndarray  # (M, 3) float64 position of central_vpl


class VplArrays(NamedTuple):
    """The caller's VPLs, read where they lie (world units)."""

    position: np.ndarray  # (K, 3) float64
    normal: np.ndarray  # (K, 3) float64 unit
    weight: np.ndarray  # (K, 3) float64
    area: np.ndarray  # (K,) float64 patch area A


class TreeFrame(NamedTuple):
    """World to tree units: p -> (p - centre) / size, patch area A -> disk term a = A * disk_scale
    (disk_scale = 1 / (pi size²))."""

    centre: np.ndarray  # (3,) float64
    size: float
    disk_scale: float


_VECTOR_WIDTHS = {"weight_sum": 3, "box_min": 3, "box_max": 3, "sphere_centre": 3, "cone_axis": 3, "rep_position": 3,
                  "extreme_vpl": 6, "extreme_value": 6, "central_position": 3}
_INTEGER_FIELDS = {"vpl_start", "vpl_stop", "rep_vpl", "central_vpl", "extreme_vpl", "first_child", "children"}


def empty_levels(n) -> Level:
    """Zeroed arrays for n nodes: all levels at once, each level a slice of them, so the flat
    tree needs no copy. Allocated by numpy, which asks for huge pages: faulting in 4 KiB pages
    cost more than filling them (this and every array the build fills)."""
    return Level(*(np.zeros((n, _VECTOR_WIDTHS[f]) if f in _VECTOR_WIDTHS else n,
                            np.int64 if f in _INTEGER_FIELDS else np.float64) for f in Level._fields))


def level_slice(level: Level, start: int, count: int) -> Level:
    """Rows start:start + count of every array of `level` (views, not copies)."""
    return Level(*(field[start:start + count] for field in level))


@njit(cache=True, inline="always")
def _open_node(i, level):
    """Node i's box and disk range start empty (every other sum starts at empty_levels' 0)."""
    level.disk_min[i], level.disk_max[i] = math.inf, -math.inf
    for c in range(3):
        level.box_min[i, c], level.box_max[i, c] = math.inf, -math.inf


@njit(cache=True, inline="always")
def _absorb(i, level, j, weight, weight_max, low, high, point, direction, mean_disk, disk_low, disk_high, frame):
    """Add member j to node i's sums: a VPL (its weight, its position as box and point, its
    normal, its patch area: the input's, taken into the tree's frame (positions, and the area to
    a disk term) on the way) or a child node (its weight sum, box, mean position, cone axis,
    mean disk term and their range; frame (0, 1, 1)). Means and the axis are weighted by the member's channel sum,
    which is returned; _close_node divides them out."""
    weight_sum, node_weight_max, box_min, box_max = level.weight_sum, level.weight_max, level.box_min, level.box_max
    axis, disk_min, disk_max, rep_position, rep_disk = (level.cone_axis, level.disk_min, level.disk_max,
                                                        level.rep_position, level.rep_disk)
    shift, size, disk_scale = frame.centre, frame.size, frame.disk_scale
    scalar = weight[j, 0] + weight[j, 1] + weight[j, 2]
    node_weight_max[i] = max(node_weight_max[i], weight_max)
    for c in range(3):
        weight_sum[i, c] += weight[j, c]
        box_min[i, c] = min(box_min[i, c], (low[j, c] - shift[c]) / size)
        box_max[i, c] = max(box_max[i, c], (high[j, c] - shift[c]) / size)
        rep_position[i, c] += (point[j, c] - shift[c]) / size * scalar
        axis[i, c] += direction[j, c] * scalar
    rep_disk[i] += mean_disk[j] * disk_scale * scalar
    disk_min[i] = min(disk_min[i], disk_low[j] * disk_scale)
    disk_max[i] = max(disk_max[i], disk_high[j] * disk_scale)
    return scalar


@njit(cache=True, error_model="numpy")
def _close_node(i, scalar_sum, level):
    """After node i's sums: its means, its box's centre, and its cone's unit axis from the
    weighted sum of directions (zero when they cancel). Returns (axis, whether it has one)."""
    box_min, box_max, centre, axis = level.box_min, level.box_max, level.sphere_centre, level.cone_axis
    rep_position, rep_disk = level.rep_position, level.rep_disk
    for c in range(3):
        rep_position[i, c] /= scalar_sum
        centre[i, c] = 0.5 * (box_min[i, c] + box_max[i, c])
    rep_disk[i] /= scalar_sum
    ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
    length = math.sqrt(ax * ax + ay * ay + az * az)
    if length <= 1e-12:
        axis[i, 0], axis[i, 1], axis[i, 2] = 0.0, 0.0, 0.0
        return 0.0, 0.0, 0.0, False
    axis[i, 0], axis[i, 1], axis[i, 2] = ax / length, ay / length, az / length
    return ax / length, ay / length, az / length, True


@njit(cache=True, inline="always")
def _extend_extreme(i, d, k, value, first, level):
    """VPL k, whose coordinate along direction d (-x +x -y +y -z +z) is `value`, as node i's
    farthest that way: the first of equals along -, the first along + too."""
    extreme_vpl, extreme_value = level.extreme_vpl, level.extreme_value
    if first or (value < extreme_value[i, d] if d % 2 == 0 else value > extreme_value[i, d]):
        extreme_vpl[i, d] = k
        extreme_value[i, d] = value


@njit(cache=True, inline="always")
def _nearer(i, k, px, py, pz, nearest, level):
    """VPL k, at (px, py, pz), as node i's central VPL if it is nearer its mean than
    `nearest` (squared); the new nearest."""
    rep_position, central_vpl, central_position = level.rep_position, level.central_vpl, level.central_position
    dx, dy, dz = px - rep_position[i, 0], py - rep_position[i, 1], pz - rep_position[i, 2]
    d2 = dx * dx + dy * dy + dz * dz
    if d2 < nearest:
        central_vpl[i] = k
        central_position[i, 0], central_position[i, 1], central_position[i, 2] = px, py, pz
        return d2
    return nearest


@njit(parallel=True, cache=True)
def leaf_level(starts, stops, order, vpls, frame, targets, margin, level):
    """Fill `level` (empty_levels' arrays, or slices of them) with the leaves: node i holds
    the VPLs starts[i]:stops[i] in tree order, VPL k of which is input VPL order[k]. vpls
    (VplArrays) are read where they lie (a copy in tree order cost more than the rest of the
    build), taken into the tree's units by frame (TreeFrame). targets: whether to find the
    rays' targets (brightest, central, extreme VPLs)."""
    # Each loop body is a function of its own: written inline, numba's parallel loop
    # mis-compiled it (every cone angle came out 0).
    for i in prange(starts.shape[0]):
        _leaf(i, starts[i], stops[i], order, vpls, frame, targets, margin, level)


@njit(cache=True, error_model="numpy")
def _leaf(i, s, e, order, vpls, frame, targets, margin, level):
    position, normal, weight, area = vpls.position, vpls.normal, vpls.weight, vpls.area
    shift, size = frame.centre, frame.size
    vpl_start, vpl_stop, centre, radius, angle = (level.vpl_start, level.vpl_stop, level.sphere_centre,
                                                  level.sphere_radius, level.cone_angle)
    rep_vpl, node_brightest = level.rep_vpl, level.brightest
    vpl_start[i], vpl_stop[i] = s, e
    _open_node(i, level)
    scalar_sum, brightest = 0.0, -1.0
    for k in range(s, e):
        j = order[k]
        scalar = _absorb(i, level, j, weight, max(weight[j, 0], weight[j, 1], weight[j, 2]), position, position,
                         position, normal, area, area, area, frame)
        scalar_sum += scalar
        if targets:
            if scalar > brightest:
                brightest, rep_vpl[i] = scalar, k
            for d in range(6):
                _extend_extreme(i, d, k, (position[j, d // 2] - shift[d // 2]) / size, k == s, level)
    node_brightest[i] = brightest
    ux, uy, uz, ok = _close_node(i, scalar_sum, level)
    lowest_cos, nearest = 1.0, math.inf
    for k in range(s, e):
        j = order[k]
        px, py, pz = ((position[j, 0] - shift[0]) / size, (position[j, 1] - shift[1]) / size,
                      (position[j, 2] - shift[2]) / size)
        dx, dy, dz = px - centre[i, 0], py - centre[i, 1], pz - centre[i, 2]
        radius[i] = max(radius[i], math.sqrt(dx * dx + dy * dy + dz * dz))
        lowest_cos = min(lowest_cos, ux * normal[j, 0] + uy * normal[j, 1] + uz * normal[j, 2])
        if targets:
            nearest = _nearer(i, k, px, py, pz, nearest, level)
    angle[i] = min(math.acos(max(-1.0, lowest_cos)) + margin, math.pi) if ok else math.pi  # the widest normal


@njit(parallel=True, cache=True)
def parent_level(first, counts, child, targets, margin, level):
    """Fill `level` with parents: node i aggregates children first[i]:first[i] + counts[i] of
    the level `child` below, from their bounds, not from their VPLs."""
    same = TreeFrame(np.zeros(3), 1.0, 1.0)  # the children's values are in the tree's frame already
    for i in prange(first.shape[0]):
        _parent(i, first[i], first[i] + counts[i], child, targets, margin, same, level)


@njit(cache=True, error_model="numpy")
def _parent(i, s, e, child, targets, margin, same, level):
    vpl_start, vpl_stop, centre, radius, angle = (level.vpl_start, level.vpl_stop, level.sphere_centre,
                                                  level.sphere_radius, level.cone_angle)
    rep_vpl, first_child, children, node_brightest = level.rep_vpl, level.first_child, level.children, level.brightest
    first_child[i], children[i] = s, e - s
    vpl_start[i], vpl_stop[i] = child.vpl_start[s], child.vpl_stop[e - 1]
    _open_node(i, level)
    scalar_sum, brightest = 0.0, -1.0
    for j in range(s, e):
        scalar_sum += _absorb(i, level, j, child.weight_sum, child.weight_max[j], child.box_min, child.box_max,
                              child.rep_position, child.cone_axis, child.rep_disk, child.disk_min, child.disk_max,
                              same)
        if targets:
            if child.brightest[j] > brightest:
                brightest, rep_vpl[i] = child.brightest[j], child.rep_vpl[j]
            for d in range(6):
                _extend_extreme(i, d, child.extreme_vpl[j, d], child.extreme_value[j, d], j == s, level)
    node_brightest[i] = brightest
    ux, uy, uz, ok = _close_node(i, scalar_sum, level)
    widest, nearest = 0.0, math.inf
    c_centre, c_axis, c_central_position = child.sphere_centre, child.cone_axis, child.central_position
    for j in range(s, e):
        dx, dy, dz = c_centre[j, 0] - centre[i, 0], c_centre[j, 1] - centre[i, 1], c_centre[j, 2] - centre[i, 2]
        radius[i] = max(radius[i], math.sqrt(dx * dx + dy * dy + dz * dz) + child.sphere_radius[j])
        # The cone around the children's cones: wide enough to hold each one.
        if c_axis[j, 0] == 0.0 and c_axis[j, 1] == 0.0 and c_axis[j, 2] == 0.0:
            widest = math.pi
        else:
            cos = min(1.0, max(-1.0, ux * c_axis[j, 0] + uy * c_axis[j, 1] + uz * c_axis[j, 2]))
            widest = max(widest, math.acos(cos) + child.cone_angle[j])
        if targets:
            nearest = _nearer(i, child.central_vpl[j], c_central_position[j, 0], c_central_position[j, 1],
                              c_central_position[j, 2], nearest, level)
    angle[i] = min(widest + margin, math.pi) if ok else math.pi


@njit(cache=True, inline="always")
def facing(normal, i):
    """Which of the six axis directions (0..5: -x +x -y +y -z +z) normal i is closest to."""
    axis = 0
    for c in range(1, 3):
        if abs(normal[i, c]) > abs(normal[i, axis]):
            axis = c
    return axis * 2 + (1 if normal[i, axis] > 0.0 else 0)


@njit(parallel=True, cache=True)
def sort_keys(view, normal, pixel, leaf_pixels, facings, out):
    """Fill out (K,) int64 with each VPL's tree (view x facing, the axis direction nearest its
    normal) above bit 40, and below it the Morton code of its leaf (pixel // leaf_pixels) in
    that tree's image."""
    for i in prange(view.shape[0]):
        towards = facing(normal, i)
        code = _spread_bits(np.int64(pixel[i, 0] // leaf_pixels)) | _spread_bits(np.int64(pixel[i, 1] // leaf_pixels)) << 1
        out[i] = (np.int64(view[i]) * facings + towards) << 40 | code


@njit(cache=True, inline="always")
def _spread_bits(x):
    """The low 20 bits of x moved to the even bits 0, 2, ..., 38 (a Morton code's half)."""
    x &= 0xFFFFF
    x = (x | (x << 16)) & 0x0000FFFF0000FFFF
    x = (x | (x << 8)) & 0x00FF00FF00FF00FF
    x = (x | (x << 4)) & 0x0F0F0F0F0F0F0F0F
    x = (x | (x << 2)) & 0x3333333333333333
    return (x | (x << 1)) & 0x5555555555555555
