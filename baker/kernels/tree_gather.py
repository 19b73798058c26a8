"""Traversal of the light quad-trees by tiles of texels, with certified error bounds (numba).

For a tile (bounding sphere, normal cone) and a node (box, sphere, normal cone, disk range),
every factor of a VPL's contribution G to any texel of the tile has an interval:
  d in [d_min, d_max]                       (box against the tile's sphere)
  cos θp, cos θc from the angle between each normal cone and the cone of directions between
  the two spheres (half-angle asin((r + s) / distance)), clamped at 0, and their product
  at most sin²(ψ / 2), ψ the widest angle between a texel's and a VPL's normal (a surface
  and the VPLs on it exchange nothing, however close)
so the node's contribution to every texel lies in [W lo, W hi], W its weight sum, and
  physical: G = cos θp cos θc / (pi (d² + a)),    seed: G = cos θp cos θc / (1 + d^exp).
A node with hi = 0 contributes exactly nothing to the tile (normal discard: lossless).

Modes:
  MODE_TREE       refine the node of largest error bound W (hi - lo) until no node's bound
                  is above tolerance x the running estimate (every cut node's representative
                  seen from the tile's centre, or the tile's certified lower bound, or the
                  absolute floor, whichever is largest) plus the light every texel of the tile
                  stores besides (TileArrays.known_light, --tolerance-of): Lightcuts' per-node
                  rule, the issue's "a node may stand for its VPLs when the bound of the error it
                  introduces is below the tolerance". An approximated node adds
                  W G(texel, representative), which lies in [W lo, W hi], so every texel's
                  error is at most the sum of its nodes' bounds, which is reported per texel
                  (certified; it may exceed the tolerance, the measured error is far smaller).
                  Requiring the sum itself under the tolerance (DESIGN.md's sketch) made the
                  cut cover almost every VPL: slower than exact.
  MODE_INTENSITY  the report's intensity discard: skip nodes whose largest weight is 0,
                  evaluate every other VPL exactly (lossless);
  MODE_DISTANCE   the report's distance discard, certified: skip nodes whose upper bounds
                  sum to at most `tolerance` x the tile's lower bound, and the normal
                  discard; evaluate the rest exactly.
With visibility (traversal.py) the cut is recorded (tree_cut) in two passes: the first stops at
the nodes the tile sees under the visibility angle, the probes ask of those, and the second
goes on from it without the ones they found blocked (CUT_PRUNED), whose light is then in
neither the running estimate, the bound, nor the unoccluded sum: the tolerance is of the light
of the nodes kept.
Nodes are evaluated exactly at leaves, or when the heap is full. The cut (representatives of
approximated nodes, VPLs of exact ones) is queued in batches that one branch-free loop adds
to every texel of the tile, so the compiler vectorizes the evaluation; the traversal itself
(bounds, heap) is the scalar part.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .cut_pairs import NO_PROBE_LIT, seen_within
from .gather import BLOCK, physical_term, seed_term

MODE_TREE = 0
MODE_INTENSITY = 1
MODE_DISTANCE = 2
# What a recorded cut (tree_cut) does with each of its nodes.
CUT_APPROXIMATED = 0  # its representative
CUT_EXACT = 1  # its VPLs, one by one
CUT_PRUNED = 2  # a node the tile's probes found blocked (or lighting none of them): not refined, and
#                 in neither the unoccluded sum nor the bound, only in the visibility estimate
CUT_COARSE = 3  # the first pass: a node the tile sees under the visibility angle, not refined yet
HEAP_CAPACITY = 1 << 16
_HALF_PI = 0.5 * math.pi
_FLAT = 1e-6  # a normal cone this narrow (radians) is a plane


@njit(cache=True, error_model="numpy")
def _cos_range(cos_b, cos_w, sin_w):
    """(lowest, highest) of max(0, cos θ) for θ in [max(0, β - ω), β + ω], from cos β (β in
    [0, pi]) and cos ω, sin ω (ω in [0, 1.5 pi)): angle sums by their cosines and sines,
    which costs no inverse trigonometry."""
    sin_b = math.sqrt(max(0.0, 1.0 - cos_b * cos_b))
    if sin_w < 0.0 or cos_b >= cos_w:  # ω > pi, or ω >= β (both in [0, pi])
        hi = 1.0
    else:
        hi = max(0.0, cos_b * cos_w + sin_b * sin_w)  # cos(β - ω), β - ω in (0, pi]
    if cos_b > 0.0 and cos_w > 0.0:  # β and ω below pi / 2, so β + ω below pi
        lo = max(0.0, cos_b * cos_w - sin_b * sin_w)
    else:
        lo = 0.0
    return lo, hi


@njit(cache=True, error_model="numpy")
def _box_cos_bound(lx, ly, lz, hx, hy, hz, ax, ay, az, cos_spread, sin_spread):
    """Upper bound of axis . v / |v| over the vectors v of the box [l, h], for unit vectors
    within a spread angle of the axis (Lightcuts' bound: the box in a frame whose z is the axis)."""
    if ax * ax + ay * ay + az * az == 0.0 or cos_spread <= 0.0:
        return 1.0
    if abs(ay) < 0.9:
        e1x, e1y, e1z = az, 0.0, -ax  # cross((0,1,0), axis)
    else:
        e1x, e1y, e1z = 0.0, -az, ay  # cross((1,0,0), axis)
    norm = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
    e1x, e1y, e1z = e1x / norm, e1y / norm, e1z / norm
    e2x, e2y, e2z = ay * e1z - az * e1y, az * e1x - ax * e1z, ax * e1y - ay * e1x
    x0, x1, y0, y1, z0, z1 = math.inf, -math.inf, math.inf, -math.inf, math.inf, -math.inf
    for k in range(8):
        vx = hx if k & 1 else lx
        vy = hy if k & 2 else ly
        vz = hz if k & 4 else lz
        x = e1x * vx + e1y * vy + e1z * vz
        y = e2x * vx + e2y * vy + e2z * vz
        z = ax * vx + ay * vy + az * vz
        x0, x1, y0, y1, z0, z1 = min(x0, x), max(x1, x), min(y0, y), max(y1, y), min(z0, z), max(z1, z)
    if z1 <= 0.0:
        return min(1.0, sin_spread)
    xm = 0.0 if x0 <= 0.0 <= x1 else min(abs(x0), abs(x1))
    ym = 0.0 if y0 <= 0.0 <= y1 else min(abs(y0), abs(y1))
    return min(1.0, z1 / math.sqrt(xm * xm + ym * ym + z1 * z1) + sin_spread)


@njit(cache=True, error_model="numpy")
def _bounds(m, tree, tc, ts, ta, tangle, tile_cos, tile_sin, tthick, seed_exponent):
    """(lo, hi) of G over every (texel of the tile, VPL of node m): the tile's centre tc,
    radius ts, normal cone (axis ta, half-angle tangle, its cosine and sine) and thickness."""
    box_min, box_max, sphere_centre, sphere_radius = tree.box_min, tree.box_max, tree.sphere_centre, tree.sphere_radius
    cone_axis, cone_angle, cone_cos, cone_sin = tree.cone_axis, tree.cone_angle, tree.cone_cos, tree.cone_sin
    disk_min, disk_max = tree.disk_min, tree.disk_max
    d2_min = 0.0
    d2_max = 0.0
    for c in range(3):
        below = box_min[m, c] - tc[c]
        above = tc[c] - box_max[m, c]
        gap = max(0.0, below, above)
        d2_min += gap * gap
        far = max(abs(tc[c] - box_min[m, c]), abs(tc[c] - box_max[m, c]))
        d2_max += far * far
    d_min = max(0.0, math.sqrt(d2_min) - ts)
    d_max = math.sqrt(d2_max) + ts
    ux = sphere_centre[m, 0] - tc[0]
    uy = sphere_centre[m, 1] - tc[1]
    uz = sphere_centre[m, 2] - tc[2]
    dist = math.sqrt(ux * ux + uy * uy + uz * uz)
    reach = sphere_radius[m] + ts
    if dist <= reach or dist == 0.0:
        cp_lo, cp_hi, cc_lo, cc_hi = 0.0, 1.0, 0.0, 1.0
    else:
        # Directions between the spheres lie within α = asin(reach / dist) of u; the normals
        # within their cone angle γ of the axis: the cosines range over β ± (α + γ).
        sin_a = reach / dist
        cos_a = math.sqrt(1.0 - sin_a * sin_a)
        ux, uy, uz = ux / dist, uy / dist, uz / dist
        if tangle >= math.pi:
            cp_lo, cp_hi = 0.0, 1.0
        else:
            cos_b = min(1.0, max(-1.0, ta[0] * ux + ta[1] * uy + ta[2] * uz))
            cp_lo, cp_hi = _cos_range(cos_b, cos_a * tile_cos - sin_a * tile_sin, sin_a * tile_cos + cos_a * tile_sin)
        if cone_angle[m] >= math.pi:
            cc_lo, cc_hi = 0.0, 1.0
        else:
            cos_b = min(1.0, max(-1.0, -(cone_axis[m, 0] * ux + cone_axis[m, 1] * uy + cone_axis[m, 2] * uz)))
            cc_lo, cc_hi = _cos_range(cos_b, cos_a * cone_cos[m] - sin_a * cone_sin[m],
                                      sin_a * cone_cos[m] + cos_a * cone_sin[m])
    # Lightcuts' box bounds on both cosines, from the box of all texel-to-VPL vectors.
    lx, ly, lz = box_min[m, 0] - tc[0] - ts, box_min[m, 1] - tc[1] - ts, box_min[m, 2] - tc[2] - ts
    hx, hy, hz = box_max[m, 0] - tc[0] + ts, box_max[m, 1] - tc[1] + ts, box_max[m, 2] - tc[2] + ts
    cp_hi = min(cp_hi, _box_cos_bound(lx, ly, lz, hx, hy, hz, ta[0], ta[1], ta[2], tile_cos, tile_sin))
    if cone_angle[m] < math.pi:
        cc_hi = min(cc_hi, _box_cos_bound(-hx, -hy, -hz, -lx, -ly, -lz, cone_axis[m, 0], cone_axis[m, 1],
                                          cone_axis[m, 2], cone_cos[m], cone_sin[m]))
    # Heights above the planes, for flat tiles and flat nodes. A texel normal n lies within
    # |n - axis| <= 2 sin(angle / 2) of the tile's axis, so cos θp <= axis . (q - p) / d +
    # 2 sin(angle / 2), where axis . (q - p) <= h, the highest any VPL of the node rises above
    # the tile's plane (its thickness included), and h / d <= h / d_min for h >= 0, h / d_max
    # for h < 0. Alike for cos θc from the node's plane. This proves coplanar and
    # behind-the-plane nodes worthless, which the cones cannot.
    if tangle <= _FLAT:
        h = -math.inf
        for k in range(8):
            cx = box_max[m, 0] if k & 1 else box_min[m, 0]
            cy = box_max[m, 1] if k & 2 else box_min[m, 1]
            cz = box_max[m, 2] if k & 4 else box_min[m, 2]
            h = max(h, ta[0] * (cx - tc[0]) + ta[1] * (cy - tc[1]) + ta[2] * (cz - tc[2]))
        cp_hi = min(cp_hi, _height_cos_bound(h + tthick, d_min, d_max, 2.0 * math.sin(0.5 * tangle)))
    if cone_angle[m] <= _FLAT:
        lowest = math.inf
        for k in range(8):
            cx = box_max[m, 0] if k & 1 else box_min[m, 0]
            cy = box_max[m, 1] if k & 2 else box_min[m, 1]
            cz = box_max[m, 2] if k & 4 else box_min[m, 2]
            lowest = min(lowest, cone_axis[m, 0] * cx + cone_axis[m, 1] * cy + cone_axis[m, 2] * cz)
        h = cone_axis[m, 0] * tc[0] + cone_axis[m, 1] * tc[1] + cone_axis[m, 2] * tc[2] + ts - lowest
        cc_hi = min(cc_hi, _height_cos_bound(h, d_min, d_max, 2.0 * math.sin(0.5 * cone_angle[m])))
    if cp_hi <= 0.0 or cc_hi <= 0.0:
        return 0.0, 0.0
    both_hi = cp_hi * cc_hi
    if tangle < math.pi and cone_angle[m] < math.pi:
        both_hi = min(both_hi, _alike_bound(ta, cone_axis[m], tangle + cone_angle[m]))
    if seed_exponent > 0.0:
        hi = both_hi / (1.0 + d_min**seed_exponent)
        lo = cp_lo * cc_lo / (1.0 + d_max**seed_exponent)
    else:
        hi = both_hi / (math.pi * (d_min * d_min + disk_min[m]))
        lo = cp_lo * cc_lo / (math.pi * (d_max * d_max + disk_max[m]))
    return lo, hi


@njit(cache=True, error_model="numpy")
def _height_cos_bound(h, d_min, d_max, lean):
    """Upper bound of a cosine h' / d + lean for h' <= h and d in [d_min, d_max] (d_max > 0):
    h / d_min where h >= 0 (1 where d_min is 0), h / d_max where h < 0."""
    if h < 0.0:
        return h / d_max + lean
    if d_min > 0.0:
        return h / d_min + lean
    return 1.0


@njit(cache=True, error_model="numpy")
def _alike_bound(tile_axis, node_axis, spread):
    """Upper bound of cos θp cos θc for texel normals and VPL normals that lie within
    `spread` (both cones' half-angles added) of lying parallel: both cosines are positive only
    if the direction leaves the texel's normal by θp and the VPL's reversed normal by θc with
    θp + θc >= pi - ψ, ψ the largest angle between the normals, so the product is at most
    sin²(ψ / 2). A tile and a node of the same surface (a floor and the floor's VPLs under it)
    touch, so their distances bound nothing; this proves what they exchange negligible."""
    dot = tile_axis[0] * node_axis[0] + tile_axis[1] * node_axis[1] + tile_axis[2] * node_axis[2]
    if dot <= 0.0:
        return 1.0
    cx = tile_axis[1] * node_axis[2] - tile_axis[2] * node_axis[1]
    cy = tile_axis[2] * node_axis[0] - tile_axis[0] * node_axis[2]
    cz = tile_axis[0] * node_axis[1] - tile_axis[1] * node_axis[0]
    psi = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), dot) + spread  # atan2: exact for small angles
    if psi >= math.pi:
        return 1.0
    half = math.sin(0.5 * psi)
    return half * half


@njit(cache=True, error_model="numpy")
def _term(px, py, pz, nx, ny, nz, qx, qy, qz, mx, my, mz, a, seed_exponent):
    """G of one texel (p, n) and one VPL (q, m, a = A / pi): the exact gather's formula."""
    dx, dy, dz = qx - px, qy - py, qz - pz
    d2 = dx * dx + dy * dy + dz * dz
    if d2 == 0.0:
        return 0.0
    d = math.sqrt(d2)
    cp = (nx * dx + ny * dy + nz * dz) / d
    cc = -(mx * dx + my * dy + mz * dz) / d
    if cp <= 0.0 or cc <= 0.0:
        return 0.0
    if seed_exponent > 0.0:
        return cp * cc / (1.0 + d**seed_exponent)
    return cp * cc / (math.pi * (d2 + a))


@njit(cache=True, inline="always")
def _heap_swap(keys, items, lows, highs, a, b):
    keys[a], keys[b] = keys[b], keys[a]
    items[a], items[b] = items[b], items[a]
    lows[a], lows[b] = lows[b], lows[a]
    highs[a], highs[b] = highs[b], highs[a]


@njit(cache=True, error_model="numpy")
def _heap_push(keys, items, lows, highs, size, key, item, lo, hi):
    """Push onto a max-heap of `key`s, kept in four parallel arrays; return the new size."""
    i = size
    keys[i], items[i], lows[i], highs[i] = key, item, lo, hi
    while i > 0:
        parent = (i - 1) // 2
        if keys[parent] >= keys[i]:
            break
        _heap_swap(keys, items, lows, highs, parent, i)
        i = parent
    return size + 1


@njit(cache=True, error_model="numpy")
def _heap_pop(keys, items, lows, highs, size):
    """Pop the largest key: (item, lo, hi, new size)."""
    item, lo, hi = items[0], lows[0], highs[0]
    size -= 1
    keys[0], items[0], lows[0], highs[0] = keys[size], items[size], lows[size], highs[size]
    i = 0
    while True:
        left = 2 * i + 1
        largest = i
        if left < size and keys[left] > keys[largest]:
            largest = left
        if left + 1 < size and keys[left + 1] > keys[largest]:
            largest = left + 1
        if largest == i:
            break
        _heap_swap(keys, items, lows, highs, largest, i)
        i = largest
    return item, lo, hi, size


BATCH = 16 * BLOCK  # cut entries (representatives or single VPLs) evaluated together
# With visibility's estimates a batch entry also carries its unoccluded and error weights
# (rows 10, 11), and a texel's accumulator the unoccluded sum, the agreed nodes' expected
# error, the mixed nodes' variance, of S texel rays, of one and of one shared (columns 3 to 7),
# and the light of the nodes that light no probe (column 8).
ESTIMATE_ROWS = 12
ESTIMATE_COLUMNS = 9
_UNPROBED_COLUMN = 8


@njit(cache=True, fastmath=True, error_model="numpy")  # no zero-division checks: they stop vectorizing
def _flush(batch, n, texel_position, texel_normal, texel_order, first, count, centre, seed_exponent, acc):
    """Add the n batched entries (x, y, z, nx, ny, nz, w0, w1, w2, a per row of `batch`,
    float32, positions relative to the tile's centre) to every texel of the tile with the exact
    gather's terms, in its manner: float32 over blocks of BLOCK entries with a constant trip
    count (LLVM vectorizes it 16 wide), the block sums in float64. Offsets from the tile's
    centre keep float32's digits where they matter, for a texel and a VPL close together.

    With visibility's estimates (acc has ESTIMATE_COLUMNS columns, batch ESTIMATE_ROWS rows),
    the entries' unoccluded weight (row 10) and error weight (row 11) are summed into columns
    3 and 4 as well."""
    padded = -(-n // BLOCK) * BLOCK
    rows = batch.shape[0]
    for k in range(n, padded):  # pad the last block with entries that weigh nothing
        for row in range(rows):
            batch[row, k] = 1.0 if row == 9 else 0.0
    estimates = acc.shape[1] > 3
    bx, by, bz, bnx, bny, bnz = batch[0], batch[1], batch[2], batch[3], batch[4], batch[5]
    bw0, bw1, bw2, ba = batch[6], batch[7], batch[8], batch[9]
    bu, be = batch[rows - 2], batch[rows - 1]  # the unoccluded and error weights, with estimates
    zero = np.float32(0.0)
    physical = seed_exponent == 0.0
    half_exponent = np.float32(0.5 * seed_exponent)
    scale = 1.0 / math.pi if physical else 1.0
    for j in range(count):
        i = texel_order[first + j]
        px = np.float32(texel_position[i, 0] - centre[0])
        py = np.float32(texel_position[i, 1] - centre[1])
        pz = np.float32(texel_position[i, 2] - centre[2])
        nx, ny, nz = np.float32(texel_normal[i, 0]), np.float32(texel_normal[i, 1]), np.float32(texel_normal[i, 2])
        a0, a1, a2, a3, a4 = 0.0, 0.0, 0.0, 0.0, 0.0
        for block in range(padded // BLOCK):
            base = block * BLOCK
            s0, s1, s2, s3, s4 = zero, zero, zero, zero, zero
            if estimates:
                for jj in range(BLOCK):
                    k = base + jj
                    g = _entry_term(physical, px, py, pz, nx, ny, nz, bx[k], by[k], bz[k], bnx[k], bny[k], bnz[k],
                                    ba[k], half_exponent)
                    s0 += bw0[k] * g
                    s1 += bw1[k] * g
                    s2 += bw2[k] * g
                    s3 += bu[k] * g
                    s4 += be[k] * g
            else:
                for jj in range(BLOCK):
                    k = base + jj
                    g = _entry_term(physical, px, py, pz, nx, ny, nz, bx[k], by[k], bz[k], bnx[k], bny[k], bnz[k],
                                    ba[k], half_exponent)
                    s0 += bw0[k] * g
                    s1 += bw1[k] * g
                    s2 += bw2[k] * g
            a0 += s0
            a1 += s1
            a2 += s2
            a3 += s3
            a4 += s4
        acc[j, 0] += a0 * scale
        acc[j, 1] += a1 * scale
        acc[j, 2] += a2 * scale
        if estimates:
            acc[j, 3] += a3 * scale
            acc[j, 4] += a4 * scale


@njit(cache=True, fastmath=True, inline="always")
def _entry_term(physical, px, py, pz, nx, ny, nz, x, y, z, mx, my, mz, a, half_exponent):
    """The exact gather's term of a texel (p, n) and a batch entry (offsets from the tile centre)."""
    zero = np.float32(0.0)
    if physical:
        return physical_term(px, py, pz, zero, zero, zero, nx, ny, nz, x, y, z, zero, zero, zero, mx, my, mz, a)
    return seed_term(px, py, pz, zero, zero, zero, nx, ny, nz, x, y, z, zero, zero, zero, mx, my, mz, half_exponent)


@njit(cache=True, error_model="numpy")
def _add_entry(batch, n, x, y, z, nx, ny, nz, w0, w1, w2, a, u, e):
    """Queue one entry; u (unoccluded weight) and e (error weight) only where the batch has
    the estimates' rows."""
    batch[0, n], batch[1, n], batch[2, n], batch[3, n], batch[4, n] = x, y, z, nx, ny
    batch[5, n], batch[6, n], batch[7, n], batch[8, n], batch[9, n] = nz, w0, w1, w2, a
    if batch.shape[0] == ESTIMATE_ROWS:
        batch[10, n], batch[11, n] = u, e
    return n + 1


class TileArrays(NamedTuple):
    """The texel tiles as the kernels take them (light_tree.TexelTiles, in the gather's frame)."""

    texel_position: np.ndarray  # (N, 3) float64
    texel_normal: np.ndarray  # (N, 3) float64 unit
    texel_order: np.ndarray  # (N,) int32 texel indices, tile by tile
    tile_start: np.ndarray  # (T + 1,) int64 offsets into texel_order
    centre: np.ndarray  # (T, 3) float64 bounding-sphere centre
    radius: np.ndarray  # (T,) float64
    axis: np.ndarray  # (T, 3) float64 normal cone axis
    angle: np.ndarray  # (T,) float64 normal cone half-angle, radians
    thickness: np.ndarray  # (T,) float64 largest |axis . (p - centre)|
    known_light: np.ndarray  # (T,) float64 the least light besides the gather's a texel of the tile stores


class TreeArrays(NamedTuple):
    """The light trees as the kernels take them (light_tree.LightTree): M nodes over K VPLs.

    The VPLs are the caller's arrays, in the caller's order and world units: VPL k of the tree
    is row vpl_order[k], and vpl_centre, vpl_size and vpl_disk_scale take it into the
    tree's units (see _vpl)."""

    vpl_position: np.ndarray  # (K, 3) float64 world
    vpl_normal: np.ndarray  # (K, 3) float64 unit
    vpl_weight: np.ndarray  # (K, 3) float64 reflected flux (physical) or seed weight
    vpl_area: np.ndarray  # (K,) float64 patch area A, world units²
    vpl_start: np.ndarray  # (M,) int64 first VPL (tree order) of the node
    vpl_stop: np.ndarray  # (M,) int64 one past its last
    child_start: np.ndarray  # (M,) int64 first child node
    child_count: np.ndarray  # (M,) int64, 0 for a leaf
    weight_sum: np.ndarray  # (M, 3) float64
    weight_max: np.ndarray  # (M,) float64 largest channel weight of any of its VPLs
    box_min: np.ndarray  # (M, 3) float64, tree units
    box_max: np.ndarray  # (M, 3)
    sphere_centre: np.ndarray  # (M, 3)
    sphere_radius: np.ndarray  # (M,)
    cone_axis: np.ndarray  # (M, 3) unit, zero where the cone is the whole sphere
    cone_angle: np.ndarray  # (M,) half-angle, radians
    cone_cos: np.ndarray  # (M,) cos(cone_angle)
    cone_sin: np.ndarray  # (M,) sin(cone_angle)
    disk_min: np.ndarray  # (M,) smallest disk term a = A / pi of its VPLs, tree units
    disk_max: np.ndarray  # (M,) largest
    rep_position: np.ndarray  # (M, 3) weight-averaged position
    rep_disk: np.ndarray  # (M,) weight-averaged disk term
    roots: np.ndarray  # (R,) int64
    vpl_order: np.ndarray  # (K,) int64
    vpl_centre: np.ndarray  # (3,) float64: a VPL at p lies at (p - vpl_centre) / vpl_size in tree units
    vpl_size: float
    vpl_disk_scale: float  # and its patch area A the disk term a = A * vpl_disk_scale there


class TraversalParams(NamedTuple):
    mode: int  # MODE_TREE, MODE_INTENSITY or MODE_DISTANCE
    tolerance: float  # tree: of the running estimate; distance: of the tile's lower bound
    floor: float  # tree: the absolute error floor, traversal units
    seed_exponent: float  # seed mode's exp; 0 in physical mode


@njit(parallel=True, cache=True)
def tree_gather(tiles, tree, params, n_chunks, out, bound, stats):
    """Fill out (N, 3) irradiance, bound (N,) certified error bound of the channel sum, and
    stats (T, 5) per tile: nodes bounded, nodes discarded, nodes approximated, VPLs evaluated
    exactly, exact VPL-texel pairs. Coordinates as the caller chose (see the module).

    Tiles are split into n_chunks runs, each with its own scratch (heap, batch, accumulators)."""
    tile_start = tiles.tile_start
    n_tiles = tile_start.shape[0] - 1
    max_count = _max_tile(tile_start)
    for chunk in prange(n_chunks):
        keys, items, lows, highs = _heap_scratch()
        batch = np.empty((10, BATCH), dtype=np.float32)
        acc = np.empty((max_count, 3))
        cut, kind, no_pruned = np.empty(0, dtype=np.int32), np.empty(0, dtype=np.uint8), np.empty(0, dtype=np.int64)
        bounds = np.empty(0)
        for t in range(chunk * n_tiles // n_chunks, (chunk + 1) * n_tiles // n_chunks):
            count = tile_start[t + 1] - tile_start[t]
            acc[:count] = 0.0
            _, size, err, n_batch = _traverse_tile(t, tiles, tree, params, stats, keys, items, lows, highs,
                                                   cut, kind, bounds, bounds, False, batch, acc, 0.0, no_pruned, 0, 0,
                                                   cut, kind, bounds, bounds, -1)
            # What is left in the heap is approximated by its representatives.
            for h in range(size):
                n_batch = _add_representative(items[h], tiles, tree, params, t, batch, n_batch, acc)
            _finish_tile(t, tiles, params, batch, n_batch, acc, err, out, bound)


class CutRows(NamedTuple):
    """Recorded cuts, a row per tile (tree_cut fills them)."""

    nodes: np.ndarray  # (G, C) int32
    kind: np.ndarray  # (G, C) uint8 CUT_* of each
    lo: np.ndarray  # (G, C) float64 each node's lower bound of G over the tile (or (G, 0): not kept)
    hi: np.ndarray  # (G, C) float64 its upper bound (alike)
    count: np.ndarray  # (G,) int64 cut length (more than C: the row was too short)
    error: np.ndarray  # (G,) float64 the tile's certified bound (of a whole cut: not the first pass's)


@njit(parallel=True, cache=True)
def tree_cut(tiles, tree, params, group, n_chunks, cut_nodes, cut_kind, cut_lo, cut_hi, cut_count, tile_error, stats,
             coarse_tan, pruned, pruned_start, resume, resuming):
    """The traversal alone, for the tiles `group` (G,), into CutRows' arrays (cut_*: its
    fields, passed apart: numba's parallel loop loses writes to a tuple's arrays): row g gets tile
    group[g]'s cut and what becomes of each node (CUT_EXACT, CUT_PRUNED, CUT_COARSE, then
    CUT_APPROXIMATED: the heap's), its length, which exceeds C when the row was too short
    (then run again with a longer one), and its certified bound. For visibility between the
    passes:
    - coarse_tan > 0 (0: none), the first pass: a node the tile sees under an angular radius
      of at most atan(coarse_tan) (kernels.cut_pairs.visibility_ancestors' rule) is recorded
      CUT_COARSE and not refined, for the probes to ask of it (and every node's bounds kept);
    - the second pass, `resuming` (MODE_TREE), goes on from the first's cuts (`resume`, whose
      row g is tile group[g]'s) instead of the roots; the nodes
      pruned[pruned_start[g]:pruned_start[g + 1]] (ascending) of row g, which its probes found
      blocked, are recorded CUT_PRUNED, and neither refined nor counted in the running
      estimate or the bound (the tolerance is of the light the tile sees)."""
    n = group.shape[0]
    for chunk in prange(n_chunks):
        keys, items, lows, highs = _heap_scratch()
        batch = np.empty((10, 1), dtype=np.float32)
        acc = np.empty((1, 3))
        for g in range(chunk * n // n_chunks, (chunk + 1) * n // n_chunks):
            row, kind = cut_nodes[g], cut_kind[g]
            n_cut, size, err, _ = _traverse_tile(group[g], tiles, tree, params, stats, keys, items, lows, highs,
                                                 row, kind, cut_lo[g], cut_hi[g], True, batch, acc, coarse_tan,
                                                 pruned, pruned_start[g], pruned_start[g + 1], resume.nodes[g],
                                                 resume.kind[g], resume.lo[g], resume.hi[g],
                                                 resume.count[g] if resuming else -1)
            for h in range(size):
                n_cut = _record(items[h], CUT_APPROXIMATED, lows[h], highs[h], row, kind, cut_lo[g], cut_hi[g], n_cut)
            cut_count[g] = n_cut
            tile_error[g] = err


@njit(parallel=True, cache=True)
def evaluate_cut(tiles, tree, params, group, n_chunks, cut_nodes, cut_kind, cut_count, visible, mixed_start,
                 texel_masks, texel_square_error, mixed_kind, agreed_share, tile_error, out, bound, unoccluded,
                 error_terms):
    """Evaluate the cuts tree_cut found for `group` (cut_kind: each node's CUT_*; a pruned node
    by its representative, in the estimate alone): node k of tile g counts times visible[g, k]
    (the share of it the tile sees; NO_PROBE_LIT: none, and all of it in the estimate)
    for every texel, or, where that is -1, times each texel j's
    own share in its row of texel_masks (tile g's rows: mixed_start[g] on, in the order of k),
    whose squared error is texel_square_error[row, j] in expectation (mixed_kind[row] 0: the
    texel's own rays to S quantiles of the node; 1: one ray; 2: one ray shared with other nodes).

    Per texel, channels added: unoccluded (N,) float64 gets the unoccluded sum of the cut's
    nodes but the pruned ones;
    error_terms (N, 5) (float32: estimates, summed in float64 here, stored rounded) the expected
    visibility error of the nodes whose probes agreed, agreed_share[g] of each one's unoccluded
    light (tile g's), the mixed nodes' expected squared error, each one's light squared
    times that of its share, of each kind, and the light of the nodes that light no probe."""
    tile_start = tiles.tile_start
    n = group.shape[0]
    max_count = _max_tile(tile_start)
    for chunk in prange(n_chunks):
        batch = np.empty((ESTIMATE_ROWS, BATCH), dtype=np.float32)
        acc = np.empty((max_count, ESTIMATE_COLUMNS))
        texel_rows = np.empty((6, max_count), dtype=np.float32)  # a tile's texels, for _add_masked
        node_light = np.empty((3, max_count), dtype=np.float32)
        node_sums = np.empty((3, max_count))
        none, ones = np.zeros(max_count, dtype=np.float32), np.ones(max_count, dtype=np.float32)
        for g in range(chunk * n // n_chunks, (chunk + 1) * n // n_chunks):
            t = group[g]
            acc[:tile_start[t + 1] - tile_start[t]] = 0.0
            n_batch = 0
            row = mixed_start[g]
            rows_read = False
            for k in range(cut_count[g]):
                m = cut_nodes[g, k]
                share = visible[g, k]
                kind = cut_kind[g, k]
                exact = kind == CUT_EXACT
                seen = kind != CUT_PRUNED
                if (share < 0.0 or share == NO_PROBE_LIT) and not rows_read:
                    _tile_texel_rows(t, tiles, texel_rows)
                    rows_read = True
                if share < 0.0:
                    _add_masked(m, exact, texel_masks[row], texel_square_error[row], 5 + mixed_kind[row], True, seen,
                                tiles, tree, params, t, texel_rows, node_light, node_sums, acc)
                    row += 1
                elif share == NO_PROBE_LIT:  # blocked, its whole light in the estimate
                    _add_masked(m, exact, none, ones, _UNPROBED_COLUMN, False, seen, tiles, tree, params, t,
                                texel_rows, node_light, node_sums, acc)
                elif exact:  # blocked nodes too: their light is in the unoccluded sum
                    n_batch = _add_node_vpls(m, tiles, tree, params, t, batch, n_batch, acc, share, agreed_share[g])
                else:
                    n_batch = _add_representative(m, tiles, tree, params, t, batch, n_batch, acc, share,
                                                  agreed_share[g], seen)
            _finish_tile(t, tiles, params, batch, n_batch, acc, tile_error[g], out, bound)
            first = tile_start[t]
            for j in range(tile_start[t + 1] - first):
                i = tiles.texel_order[first + j]
                unoccluded[i] = acc[j, 3]
                for c in range(error_terms.shape[1]):
                    error_terms[i, c] = acc[j, 4 + c]


@njit(cache=True, error_model="numpy")
def _tile_texel_rows(t, tiles, rows):
    """Tile t's texels as rows (x, y, z, nx, ny, nz) float32, positions from the tile's centre
    (as _flush takes them): what _add_masked's loops over texels read."""
    first, c = tiles.tile_start[t], tiles.centre[t]
    for j in range(tiles.tile_start[t + 1] - first):
        i = tiles.texel_order[first + j]
        for axis in range(3):
            rows[axis, j] = tiles.texel_position[i, axis] - c[axis]
            rows[3 + axis, j] = tiles.texel_normal[i, axis]


@njit(cache=True, fastmath=True, error_model="numpy")  # no zero-division checks: they stop vectorizing
def _add_masked(m, exact, mask, square_error, column, squared, seen, tiles, tree, params, t, texel_rows, node_light,
                node_sums, acc):
    """Node m (its VPLs, or its representative) for the texels of tile t, times each one's
    share of it in `mask`, with the estimates (see evaluate_cut; the light squared times
    square_error goes to acc's `column`, or, not `squared`, the light times it; the light to
    the unoccluded sum where `seen`, not pruned). The node's
    light is summed per texel with the exact gather's terms, VPL by VPL in a loop over the
    tile's texels (texel_rows, from _tile_texel_rows), which LLVM vectorizes as _flush's loop
    over entries: in float32 over blocks of BLOCK VPLs (node_light), the block sums in float64
    (node_sums)."""
    count = tiles.tile_start[t + 1] - tiles.tile_start[t]
    c = tiles.centre[t]
    physical = params.seed_exponent == 0.0
    half_exponent = np.float32(0.5 * params.seed_exponent)
    px, py, pz, nx, ny, nz = texel_rows[0], texel_rows[1], texel_rows[2], texel_rows[3], texel_rows[4], texel_rows[5]
    s0, s1, s2 = node_light[0], node_light[1], node_light[2]
    for j in range(count):
        node_sums[0, j], node_sums[1, j], node_sums[2, j] = 0.0, 0.0, 0.0
    first, last = (tree.vpl_start[m], tree.vpl_stop[m]) if exact else (0, 1)
    for block in range(first, last, BLOCK):
        for j in range(count):
            s0[j], s1[j], s2[j] = 0.0, 0.0, 0.0
        for k in range(block, min(block + BLOCK, last)):
            if exact:
                x, y, z, mx, my, mz, w0, w1, w2, a = _vpl(tree, k)
            else:
                x, y, z = tree.rep_position[m, 0], tree.rep_position[m, 1], tree.rep_position[m, 2]
                mx, my, mz = tree.cone_axis[m, 0], tree.cone_axis[m, 1], tree.cone_axis[m, 2]
                w0, w1, w2, a = tree.weight_sum[m, 0], tree.weight_sum[m, 1], tree.weight_sum[m, 2], tree.rep_disk[m]
            qx, qy, qz = np.float32(x - c[0]), np.float32(y - c[1]), np.float32(z - c[2])
            qnx, qny, qnz, qa = np.float32(mx), np.float32(my), np.float32(mz), np.float32(a)
            v0, v1, v2 = np.float32(w0), np.float32(w1), np.float32(w2)
            for j in range(count):
                g = _entry_term(physical, px[j], py[j], pz[j], nx[j], ny[j], nz[j], qx, qy, qz, qnx, qny, qnz, qa,
                                half_exponent)
                s0[j] += v0 * g
                s1[j] += v1 * g
                s2[j] += v2 * g
        for j in range(count):
            node_sums[0, j] += s0[j]
            node_sums[1, j] += s1[j]
            node_sums[2, j] += s2[j]
    scale = 1.0 / math.pi if physical else 1.0
    for j in range(count):
        c0, c1, c2 = node_sums[0, j] * scale, node_sums[1, j] * scale, node_sums[2, j] * scale
        acc[j, 0] += mask[j] * c0
        acc[j, 1] += mask[j] * c1
        acc[j, 2] += mask[j] * c2
        light = c0 + c1 + c2
        if seen:
            acc[j, 3] += light
        acc[j, column] += (light * light if squared else light) * square_error[j]


class TreeVpls(NamedTuple):
    """The tree's VPLs in its order and units, a column each (exact_outside's loops run down them)."""

    x: np.ndarray  # (K,) float64
    y: np.ndarray
    z: np.ndarray
    nx: np.ndarray  # (K,) float64 unit normal
    ny: np.ndarray
    nz: np.ndarray
    light: np.ndarray  # (K,) float64 weight, channels added
    disk: np.ndarray  # (K,) float64 disk term a = A / pi


_RUN_VPLS = 2048  # VPLs exact_outside reads once for every texel (8 columns: 128 KB, in cache)


@njit(parallel=True, cache=True)
def exact_outside(texel, texel_position, texel_normal, vpls, seed_exponent, skip_start, skip_stop, skip_first, out):
    """out[i]: the channel sum of texel texel[i]'s exact sum, in float64, over every VPL of the
    tree (TreeVpls) but those in the tree-order ranges [skip_start[s], skip_stop[s]) for s from
    skip_first[i] to skip_first[i + 1] (ascending, disjoint): the light its tile's pruned
    nodes leave, for measuring the gather against (traversal units). Run by run of _RUN_VPLS
    VPLs, each run for every texel: one texel after the other down all the VPLs waits on
    memory."""
    n_vpls, n = vpls.x.shape[0], texel.shape[0]
    runs = (n_vpls + _RUN_VPLS - 1) // _RUN_VPLS
    partial = np.zeros((runs, n))
    for r in prange(runs):
        first, last = r * _RUN_VPLS, min(n_vpls, (r + 1) * _RUN_VPLS)
        for i in range(n):
            j = texel[i]
            p = (texel_position[j, 0], texel_position[j, 1], texel_position[j, 2])
            normal = (texel_normal[j, 0], texel_normal[j, 1], texel_normal[j, 2])
            a = first
            s0, s1 = skip_first[i], skip_first[i + 1]
            for s in range(s0 + np.searchsorted(skip_stop[s0:s1], first, side="right"), s1):
                if skip_start[s] >= last:
                    break
                if skip_start[s] > a:
                    partial[r, i] += _exact_run(vpls, a, skip_start[s], p, normal, seed_exponent)
                a = max(a, skip_stop[s])
            if a < last:
                partial[r, i] += _exact_run(vpls, a, last, p, normal, seed_exponent)
    for i in range(n):
        out[i] = partial[:, i].sum()


@njit(cache=True, fastmath=True)
def _exact_run(vpls, a, b, p, n, seed_exponent):
    """Σ over VPLs a..b-1 of light G(p, n; VPL), the gather's term (0 where they coincide), in
    the exact kernel's form (unnormalized cosines, no square root: kernels/gather.py)."""
    x, y, z, nx, ny, nz, light, disk = vpls
    px, py, pz, qx, qy, qz = p[0], p[1], p[2], n[0], n[1], n[2]
    total = 0.0
    if seed_exponent > 0.0:
        half = 0.5 * seed_exponent
        for k in range(a, b):
            dx, dy, dz = x[k] - px, y[k] - py, z[k] - pz
            d2 = dx * dx + dy * dy + dz * dz
            cos_p = max(0.0, qx * dx + qy * dy + qz * dz)
            cos_c = max(0.0, -(nx[k] * dx + ny[k] * dy + nz[k] * dz))
            total += light[k] * cos_p * cos_c / ((d2 + 1e-300) * (1.0 + d2**half))
        return total
    for k in range(a, b):
        dx, dy, dz = x[k] - px, y[k] - py, z[k] - pz
        d2 = dx * dx + dy * dy + dz * dz
        cos_p = max(0.0, qx * dx + qy * dy + qz * dz)
        cos_c = max(0.0, -(nx[k] * dx + ny[k] * dy + nz[k] * dz))
        total += light[k] * cos_p * cos_c / (d2 * (d2 + disk[k]) + 1e-300)
    return total / math.pi


@njit(cache=True)
def _max_tile(tile_start):
    longest = 1
    for t in range(tile_start.shape[0] - 1):
        longest = max(longest, tile_start[t + 1] - tile_start[t])
    return longest


@njit(cache=True)
def _heap_scratch():
    return (np.empty(HEAP_CAPACITY), np.empty(HEAP_CAPACITY, dtype=np.int64), np.empty(HEAP_CAPACITY),
            np.empty(HEAP_CAPACITY))


@njit(cache=True, error_model="numpy")
def _add_node_vpls(m, tiles, tree, params, t, batch, n, acc, share=1.0, error_share=0.0):
    """Queue node m's VPLs (times `share`, the part of them seen; and, with the estimates' rows,
    unoccluded and times error_share) for exact evaluation, flushing full batches; return the
    batch size."""
    c = tiles.centre[t]
    for k in range(tree.vpl_start[m], tree.vpl_stop[m]):
        if n == BATCH:
            _flush_tile(t, tiles, params, batch, n, acc)
            n = 0
        x, y, z, nx, ny, nz, w0, w1, w2, a = _vpl(tree, k)
        light = w0 + w1 + w2
        n = _add_entry(batch, n, x - c[0], y - c[1], z - c[2], nx, ny, nz, share * w0, share * w1, share * w2, a,
                       light, error_share * light)
    return n


@njit(cache=True, inline="always")
def _vpl(tree, k):
    """VPL k of the tree in its units: position, normal, weight, disk term a = A / pi (TreeArrays)."""
    position, normal, weight, area = tree.vpl_position, tree.vpl_normal, tree.vpl_weight, tree.vpl_area
    j = tree.vpl_order[k]
    centre, size = tree.vpl_centre, tree.vpl_size
    return ((position[j, 0] - centre[0]) / size, (position[j, 1] - centre[1]) / size,
            (position[j, 2] - centre[2]) / size, normal[j, 0], normal[j, 1], normal[j, 2],
            weight[j, 0], weight[j, 1], weight[j, 2], area[j] * tree.vpl_disk_scale)


@njit(cache=True, error_model="numpy")
def _add_representative(m, tiles, tree, params, t, batch, n, acc, share=1.0, error_share=0.0, seen=True):
    """Queue node m's representative (its weight sum times `share` at its mean position,
    normal the cone axis; with the estimates' rows, unoccluded where `seen`, not pruned, and
    times error_share)."""
    weight_sum, cone_axis, rep_position, rep_disk = tree.weight_sum, tree.cone_axis, tree.rep_position, tree.rep_disk
    c = tiles.centre[t]
    if n == BATCH:
        _flush_tile(t, tiles, params, batch, n, acc)
        n = 0
    light = weight_sum[m, 0] + weight_sum[m, 1] + weight_sum[m, 2]
    return _add_entry(batch, n, rep_position[m, 0] - c[0], rep_position[m, 1] - c[1], rep_position[m, 2] - c[2],
                      cone_axis[m, 0], cone_axis[m, 1], cone_axis[m, 2], share * weight_sum[m, 0],
                      share * weight_sum[m, 1], share * weight_sum[m, 2], rep_disk[m], light if seen else 0.0,
                      error_share * light)


@njit(cache=True, error_model="numpy")
def _flush_tile(t, tiles, params, batch, n, acc):
    first = tiles.tile_start[t]
    _flush(batch, n, tiles.texel_position, tiles.texel_normal, tiles.texel_order, first,
           tiles.tile_start[t + 1] - first, tiles.centre[t], params.seed_exponent, acc)


@njit(cache=True, error_model="numpy")
def _finish_tile(t, tiles, params, batch, n_batch, acc, err, out, bound):
    """Flush what is queued and write the tile's texels and their bound."""
    texel_order, tile_start = tiles.texel_order, tiles.tile_start
    _flush_tile(t, tiles, params, batch, n_batch, acc)
    first = tile_start[t]
    for j in range(tile_start[t + 1] - first):
        i = texel_order[first + j]
        out[i, 0] = acc[j, 0]
        out[i, 1] = acc[j, 1]
        out[i, 2] = acc[j, 2]
        bound[i] = err


@njit(cache=True, error_model="numpy")
def _exactly(m, lo, hi, defer, cut, kind, cut_lo, cut_hi, n_cut, tiles, tree, params, t, batch, n_batch, acc):
    """Node m (bounds lo, hi) is evaluated exactly: into the batch now, or (defer) into the cut
    as far as it has room, the count going on. Returns (cut length, batch size)."""
    if not defer:
        return n_cut, _add_node_vpls(m, tiles, tree, params, t, batch, n_batch, acc)
    return _record(m, CUT_EXACT, lo, hi, cut, kind, cut_lo, cut_hi, n_cut), n_batch


@njit(cache=True, inline="always")
def _record(m, what, lo, hi, cut, kind, cut_lo, cut_hi, n_cut):
    """Node m into the cut as `what` (CUT_*), with its bounds where cut_lo and cut_hi keep
    them, where it has room; the count goes on."""
    if n_cut < cut.shape[0]:
        cut[n_cut] = m
        kind[n_cut] = what
        if cut_lo.shape[0] > 0:
            cut_lo[n_cut], cut_hi[n_cut] = lo, hi
    return n_cut + 1


_FROM_ROOTS, _FROM_RESUMED, _NOTHING = -1, -3, -2  # _traverse_tile's `expand` that is not a node


@njit(cache=True, inline="always")
def _representative_term(m, tree, tc, ta, seed_exponent):
    """G from a tile's centre tc, facing its axis ta, to node m's representative: the running
    estimate's part of the node."""
    return _term(tc[0], tc[1], tc[2], ta[0], ta[1], ta[2], tree.rep_position[m, 0], tree.rep_position[m, 1],
                 tree.rep_position[m, 2], tree.cone_axis[m, 0], tree.cone_axis[m, 1], tree.cone_axis[m, 2],
                 tree.rep_disk[m], seed_exponent)


@njit(cache=True, inline="always")
def _is_pruned(m, pruned, first, last):
    """Is node m in the ascending pruned[first:last]?"""
    if last <= first:
        return False
    k = first + np.searchsorted(pruned[first:last], m)
    return k < last and pruned[k] == m


@njit(cache=True, error_model="numpy")
def _traverse_tile(t, tiles, tree, params, stats, keys, items, lows, highs, cut, kind, cut_lo, cut_hi, defer, batch,
                   acc, coarse_tan, pruned, pruned_first, pruned_last, resume_nodes, resume_kind, resume_lo,
                   resume_hi, resume_count):
    """Refine the light trees for tile t until the stopping rule holds (see the module).

    Nodes to evaluate exactly go into the batch at once, or, when `defer`, into `cut` (as many
    as fit, their CUT_* in `kind`, their bounds in cut_lo and cut_hi where those have room;
    the count goes on), and so do the coarse and pruned nodes of tree_cut's passes
    (coarse_tan, pruned[pruned_first:pruned_last]). resume_count >= 0: start from the first
    resume_count nodes of a cut recorded before (resume_*: nodes, CUT_* kinds, bounds), not
    from the roots. Returns (nodes recorded, approximated nodes left in the heap, the tile's
    certified error bound, batch size); fills stats[t] (adds to it, resuming)."""
    tile_start = tiles.tile_start
    vpl_start, vpl_stop, child_start, child_count = tree.vpl_start, tree.vpl_stop, tree.child_start, tree.child_count
    weight_sum, weight_max, cone_axis, rep_position, rep_disk, roots = (tree.weight_sum, tree.weight_max,
                                                                        tree.cone_axis, tree.rep_position,
                                                                        tree.rep_disk, tree.roots)
    mode, tolerance, floor, seed_exponent = params
    n_batch = 0
    n_cut = 0
    size = 0
    total_lo = 0.0  # a lower bound of every texel's sum (channels added)
    total_est = 0.0  # the running estimate: every cut node's representative seen from the tile centre
    discarded_hi = 0.0  # upper bounds of what the distance discard left out
    n_bounded = 0
    n_discarded = 0
    n_exact = 0
    tc, ts, ta, tangle, tthick = tiles.centre[t], tiles.radius[t], tiles.axis[t], tiles.angle[t], tiles.thickness[t]
    tile_cos, tile_sin = math.cos(tangle), math.sin(tangle)
    # What the next round of the loop pushes: node m >= 0's children, or one of these.
    expand = _FROM_ROOTS if resume_count < 0 else _FROM_RESUMED
    while True:
        if expand == _FROM_ROOTS:
            c0, c1 = 0, roots.shape[0]
        elif expand == _FROM_RESUMED:
            c0, c1 = 0, resume_count
        elif expand >= 0:
            c0, c1 = child_start[expand], child_start[expand] + child_count[expand]
        else:
            c0, c1 = 0, 0
        for ci in range(c0, c1):
            m = roots[ci] if expand == _FROM_ROOTS else resume_nodes[ci] if expand == _FROM_RESUMED else ci
            w = weight_sum[m, 0] + weight_sum[m, 1] + weight_sum[m, 2]
            lo, hi = 0.0, 0.0
            if expand == _FROM_RESUMED:  # its bounds known, it is taken as the first pass left it (MODE_TREE)
                lo, hi = resume_lo[ci], resume_hi[ci]
                if _is_pruned(m, pruned, pruned_first, pruned_last):
                    n_cut = _record(m, CUT_PRUNED, lo, hi, cut, kind, cut_lo, cut_hi, n_cut)
                    continue
                total_lo += w * lo
                total_est += w * _representative_term(m, tree, tc, ta, seed_exponent)
                if resume_kind[ci] == CUT_EXACT:  # a leaf (or a full heap's), its lower bound in total_lo
                    n_exact += vpl_stop[m] - vpl_start[m]
                    n_cut = _record(m, CUT_EXACT, lo, hi, cut, kind, cut_lo, cut_hi, n_cut)
                    continue
                key = w * (hi - lo)
            elif mode == MODE_INTENSITY:
                if weight_max[m] <= 0.0:
                    n_discarded += 1
                    continue
                key = float(vpl_stop[m] - vpl_start[m])
            else:
                lo, hi = _bounds(m, tree, tc, ts, ta, tangle, tile_cos, tile_sin, tthick, seed_exponent)
                n_bounded += 1
                if hi <= 0.0:  # faces away, or out of reach: contributes exactly nothing
                    n_discarded += 1
                    continue
                # (a pass resumed met every node it may prune in the cut it resumed: what it refines
                # lies under the others)
                if resume_count < 0 and _is_pruned(m, pruned, pruned_first, pruned_last):
                    n_cut = _record(m, CUT_PRUNED, lo, hi, cut, kind, cut_lo, cut_hi, n_cut)
                    continue
                if mode == MODE_DISTANCE and discarded_hi + w * hi <= tolerance * total_lo:
                    discarded_hi += w * hi
                    n_discarded += 1
                    continue
                key = w * (hi - lo)
                total_lo += w * lo
                if mode == MODE_TREE:
                    total_est += w * _representative_term(m, tree, tc, ta, seed_exponent)
                if coarse_tan > 0.0 and seen_within(m, tree.sphere_centre, tree.sphere_radius, tc, ts, coarse_tan):
                    n_cut = _record(m, CUT_COARSE, lo, hi, cut, kind, cut_lo, cut_hi, n_cut)
                    continue
            if size < HEAP_CAPACITY:
                size = _heap_push(keys, items, lows, highs, size, key, m, lo, hi)
                continue
            # No room left: evaluate it exactly, which is always allowed.
            n_exact += vpl_stop[m] - vpl_start[m]
            n_cut, n_batch = _exactly(m, lo, hi, defer, cut, kind, cut_lo, cut_hi, n_cut, tiles, tree, params, t,
                                      batch, n_batch, acc)
        if size == 0:
            break
        if mode == MODE_TREE and keys[0] <= tolerance * (max(total_lo, total_est, floor) + tiles.known_light[t]):
            break
        m, lo, hi, size = _heap_pop(keys, items, lows, highs, size)
        w = weight_sum[m, 0] + weight_sum[m, 1] + weight_sum[m, 2]
        if child_count[m] == 0:
            n_exact += vpl_stop[m] - vpl_start[m]
            n_cut, n_batch = _exactly(m, lo, hi, defer, cut, kind, cut_lo, cut_hi, n_cut, tiles, tree, params, t,
                                      batch, n_batch, acc)
            expand = _NOTHING  # its lower bound stays in total_lo: the exact sum is above it
        else:
            total_lo -= w * lo  # its children's lower bounds replace it
            if mode == MODE_TREE:
                total_est -= w * _representative_term(m, tree, tc, ta, seed_exponent)
            expand = m
    # The heap's nodes are approximated by their representatives: W G(texel, representative)
    # lies in [W lo, W hi], so each adds at most W (hi - lo) to the error of every texel.
    err = discarded_hi
    for h in range(size):
        m = items[h]
        err += (weight_sum[m, 0] + weight_sum[m, 1] + weight_sum[m, 2]) * (highs[h] - lows[h])
    count = tile_start[t + 1] - tile_start[t]
    if resume_count >= 0:  # the first pass's bounds and discards count too
        n_bounded += stats[t, 0]
        n_discarded += stats[t, 1]
    stats[t, 0] = n_bounded
    stats[t, 1] = n_discarded
    stats[t, 2] = size
    stats[t, 3] = n_exact
    stats[t, 4] = n_exact * count
    return n_cut, size, err, n_batch
