"""Ray set-up for Embree (numba): which VPL a ray aims at, and the lifted segment ends.

Coordinates: world positions in, the occluder's local frame (centred, divided by the scene's
size) out, in float32 as Embree takes them.
"""

import math

from numba import njit, prange

# The cosine above which a path carries light (leaves one surface, reaches the other's front):
# 1e-6, not 0, so that a coplanar pair is not in front at one scene scale and behind at
# another by rounding.
CARRIES = 1e-6


@njit(cache=True, inline="always")
def _carries(px, py, pz, nx, ny, nz, qx, qy, qz, mx, my, mz):
    dx, dy, dz = qx - px, qy - py, qz - pz
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d == 0.0:
        return False
    return (nx * dx + ny * dy + nz * dz) > CARRIES * d and (mx * dx + my * dy + mz * dz) < -CARRIES * d


@njit(cache=True, inline="always")
def _carries_vpl(px, py, pz, nx, ny, nz, k, vpl_position, vpl_normal):
    """_carries from the point p (normal n) to VPL k."""
    return _carries(px, py, pz, nx, ny, nz, vpl_position[k, 0], vpl_position[k, 1], vpl_position[k, 2],
                    vpl_normal[k, 0], vpl_normal[k, 1], vpl_normal[k, 2])


@njit(parallel=True, cache=True)
def carries(position, normal, other_position, other_normal, out):
    """out[i]: does the path from point i (position, normal) to other point i carry light?"""
    for i in prange(position.shape[0]):
        out[i] = _carries(position[i, 0], position[i, 1], position[i, 2], normal[i, 0], normal[i, 1], normal[i, 2],
                          other_position[i, 0], other_position[i, 1], other_position[i, 2], other_normal[i, 0],
                          other_normal[i, 1], other_normal[i, 2])


@njit(cache=True, inline="always")
def _first_target(t, m, texel_position, texel_normal, representatives, extremes, vpl_position, vpl_normal):
    """The VPL of node m a ray from texel t aims at first: the first of the node's
    representatives (M, 2) and its extreme VPL on the texel's side (extremes (M, 6), along
    -x +x -y +y -z +z) that carries light to the texel, or the first representative where
    none does."""
    px, py, pz = texel_position[t, 0], texel_position[t, 1], texel_position[t, 2]
    nx, ny, nz = texel_normal[t, 0], texel_normal[t, 1], texel_normal[t, 2]
    axis = 0
    if abs(ny) > abs(nx) and abs(ny) >= abs(nz):
        axis = 1
    elif abs(nz) > abs(nx) and abs(nz) > abs(ny):
        axis = 2
    side = texel_normal[t, axis] > 0.0
    for c in range(3):
        q = representatives[m, c] if c < 2 else extremes[m, 2 * axis + (1 if side else 0)]
        if _carries_vpl(px, py, pz, nx, ny, nz, q, vpl_position, vpl_normal):
            return q
    return representatives[m, 0]


# Nodes any_carries visits before it gives up and calls the node lit (its rays then decide).
_REACH_VISITS = 64


@njit(cache=True)
def any_carries(px, py, pz, nx, ny, nz, m, vpl_position, vpl_normal, nodes):
    """Could any VPL of node m carry light to the point p with normal n (visibility.NodeReach)?
    False only where that is proved: down the node's subtree, a node is passed over whose box
    lies behind p's plane, or in front of every VPL's plane (its normal cone narrow: each
    normal within cone_lean of the axis), or whose normals are all n's; a leaf's VPLs are
    tested one by one. True where some VPL does, or after _REACH_VISITS nodes (a big node
    spread around p: its rays decide)."""
    box, axis, lean = nodes.box, nodes.cone_axis, nodes.cone_lean
    node = m
    visits = 0
    while True:
        visits += 1
        if visits > _REACH_VISITS:
            return True
        # the box's corners: highest above p's plane; lowest above the node's (lean-widened) plane
        highest, facing, farthest = -math.inf, math.inf, 0.0
        for k in range(8):
            x = box[node, k & 1, 0] - px
            y = box[node, (k >> 1) & 1, 1] - py
            z = box[node, (k >> 2) & 1, 2] - pz
            highest = max(highest, nx * x + ny * y + nz * z)
            facing = min(facing, axis[node, 0] * x + axis[node, 1] * y + axis[node, 2] * z)
            farthest = max(farthest, x * x + y * y + z * z)
        # p lies in front of a VPL q (normal m) only if m . (q - p) < 0, and m . (q - p) >=
        # axis . (q - p) - lean |q - p|; and both carry light only if (n - m) . (q - p) > 2
        # CARRIES |q - p|, so not where |n - m| <= |n - axis| + lean is at most 2 CARRIES (a
        # plane and the VPLs on it, which the box cannot tell: p lies in it)
        ex, ey, ez = nx - axis[node, 0], ny - axis[node, 1], nz - axis[node, 2]
        passed = (highest <= 0.0 or facing >= lean[node] * math.sqrt(farthest)
                  or math.sqrt(ex * ex + ey * ey + ez * ez) + lean[node] <= 2.0 * CARRIES)
        if not passed:
            if nodes.child_count[node] == 0:
                for k in range(nodes.vpl_start[node], nodes.vpl_stop[node]):
                    if _carries_vpl(px, py, pz, nx, ny, nz, k, vpl_position, vpl_normal):
                        return True
            else:
                node = nodes.child_start[node]
                continue
        # the next node of m's subtree: a later sibling of the node or of an ancestor below m
        while node != m:
            up = nodes.parent[node]
            if node + 1 < nodes.child_start[up] + nodes.child_count[up]:
                node += 1
                break
            node = up
        if node == m:
            return False


@njit(cache=True, inline="always")
def _may_light(px, py, pz, nx, ny, nz, target, m, vpl_position, vpl_normal, nodes):
    """Could node m light the point p (normal n)? Yes where its VPL `target` (its first target,
    _first_target) does, which spares the subtree's walk; else as any_carries proves."""
    return (_carries_vpl(px, py, pz, nx, ny, nz, target, vpl_position, vpl_normal)
            or any_carries(px, py, pz, nx, ny, nz, m, vpl_position, vpl_normal, nodes))


@njit(cache=True)
def node_ray_masks(texel, node, quantile_vpl, texel_position, texel_normal, targets, mask, count):
    """_node_ray_masks with the node's targets (visibility.RayTargets) by name."""
    _node_ray_masks(texel, node, quantile_vpl, texel_position, texel_normal, targets.representatives,
                    targets.extremes, targets.vpl_position, targets.vpl_normal, targets.nodes, mask, count)


@njit(parallel=True, cache=True)
def _node_ray_masks(texel, node, quantile_vpl, texel_position, texel_normal, representatives, extremes, vpl_position,
                    vpl_normal, nodes, mask, count):
    """Which rays pair i (texel[i], node[i]) casts, as bits of mask[i]: bit s (1..S) for the
    VPL at the node's weight quantile (s - 0.5) / S (quantile_vpl (M, S)) where it carries
    light to the texel, so the share of the node's light that is blocked can be estimated, not
    only whether one VPL is; bit 0 alone where none does but another of its VPLs may
    (_may_light, nodes: visibility.NodeReach), then one ray to the node's first target decides
    (a path that carries no light says nothing about the others); none (mask 0) where no VPL of the
    node carries light to the texel, which is most texel-node pairs the probes disagree on
    (the node lies behind the texel's plane: measured on the milk truck, 93% of them, 56% of
    all its rays). count[i]: how many bits are set."""
    samples = quantile_vpl.shape[1]
    for i in prange(texel.shape[0]):
        t, m = texel[i], node[i]
        px, py, pz = texel_position[t, 0], texel_position[t, 1], texel_position[t, 2]
        nx, ny, nz = texel_normal[t, 0], texel_normal[t, 1], texel_normal[t, 2]
        bits = 0
        n = 0
        for s in range(samples):
            k = quantile_vpl[m, s]
            if _carries_vpl(px, py, pz, nx, ny, nz, k, vpl_position, vpl_normal):
                bits |= 1 << (s + 1)
                n += 1
        if bits == 0 and _may_light(px, py, pz, nx, ny, nz, _first_target(t, m, texel_position, texel_normal,
                                                                          representatives, extremes, vpl_position,
                                                                          vpl_normal), m, vpl_position, vpl_normal,
                                    nodes):
            bits, n = 1, 1
        mask[i] = bits
        count[i] = n


@njit(parallel=True, cache=True)
def lift_points(position, normal, triangle, centroids, centre, size, offset, out):
    """Ray ends (n, 3) in the local frame, lifted as in `segments` (done once per VPL, not per ray)."""
    for i in prange(position.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _lift(position[i, 0], position[i, 1], position[i, 2], normal[i, 0],
                                                normal[i, 1], normal[i, 2], triangle[i], centroids, centre, size,
                                                offset)


@njit(cache=True)
def node_rays(texel, node, mask, first_ray, quantile_vpl, texel_position, texel_normal, targets, start, unit, length,
              weight):
    """_node_rays with the node's targets (visibility.RayTargets) by name."""
    _node_rays(texel, node, mask, first_ray, quantile_vpl, texel_position, texel_normal, targets.texel_end,
               targets.representatives, targets.extremes, targets.vpl_position, targets.vpl_normal, targets.vpl_end,
               targets.vpl_area, start, unit, length, weight)


@njit(parallel=True, cache=True)
def _node_rays(texel, node, mask, first_ray, quantile_vpl, texel_position, texel_normal, texel_end, representatives,
               extremes, vpl_position, vpl_normal, vpl_end, vpl_area, start, unit, length, weight):
    """The segments node_ray_masks chose, pair i's from row first_ray[i] on, in bit order,
    between ends already lifted (texel_end, vpl_end, from lift_points); weight[row] the
    geometric term cos θp cos θc / (d² + A / pi) of the texel and the ray's quantile VPL (1 for
    the first-target ray). Quantile VPLs are drawn by their flux, so weighing each arriving
    ray by its geometric term estimates the share of the node's light that arrives, not the
    share of its flux: a node seen at a grazing angle, its near half visible and its far half
    blocked, gives most of its light through the near half."""
    samples = quantile_vpl.shape[1]
    for i in prange(texel.shape[0]):
        t, m = texel[i], node[i]
        row = first_ray[i]
        for s in range(samples + 1):
            if not (mask[i] >> s) & 1:
                continue
            if s == 0:
                k = _first_target(t, m, texel_position, texel_normal, representatives, extremes, vpl_position,
                                  vpl_normal)
                weight[row] = 1.0
            else:
                k = quantile_vpl[m, s - 1]
                dx, dy, dz = (vpl_position[k, 0] - texel_position[t, 0], vpl_position[k, 1] - texel_position[t, 1],
                              vpl_position[k, 2] - texel_position[t, 2])
                d2 = dx * dx + dy * dy + dz * dz
                cp = texel_normal[t, 0] * dx + texel_normal[t, 1] * dy + texel_normal[t, 2] * dz
                cc = -(vpl_normal[k, 0] * dx + vpl_normal[k, 1] * dy + vpl_normal[k, 2] * dz)
                weight[row] = max(cp, 0.0) * max(cc, 0.0) / max(d2 * (d2 + vpl_area[k] / math.pi), 1e-300)
            _store(row, texel_end[t, 0], texel_end[t, 1], texel_end[t, 2], vpl_end[k, 0], vpl_end[k, 1],
                   vpl_end[k, 2], start, unit, length)
            row += 1


# What probe_rays says of a pair's ray (its `reach`).
REACH_NONE, REACH_QUANTILE, REACH_OTHER = 0, 1, 2


@njit(cache=True)
def probe_rays(texel, node, column, quantile_vpl, texel_position, texel_normal, targets, prove, start, unit, length,
               reach):
    """_probe_rays with the node's targets (visibility.RayTargets) by name."""
    _probe_rays(texel, node, column, quantile_vpl, texel_position, texel_normal, targets.texel_end,
                targets.representatives, targets.extremes, targets.vpl_position, targets.vpl_normal, targets.vpl_end,
                targets.nodes, prove, start, unit, length, reach)


@njit(parallel=True, cache=True)
def _probe_rays(texel, node, column, quantile_vpl, texel_position, texel_normal, texel_end, representatives,
                extremes, vpl_position, vpl_normal, vpl_end, nodes, prove, start, unit, length, reach):
    """One segment per pair (node_ray_masks and node_rays for one quantile, fused): from
    texel[i] to node[i]'s VPL at quantile column[i] where that carries light to the texel
    (reach[i] REACH_QUANTILE), else to the node's first target (REACH_OTHER), or, with
    `prove`, REACH_NONE where _may_light proves no VPL of the node lights the texel."""
    for i in prange(texel.shape[0]):
        t, m = texel[i], node[i]
        k = quantile_vpl[m, column[i]]
        px, py, pz = texel_position[t, 0], texel_position[t, 1], texel_position[t, 2]
        nx, ny, nz = texel_normal[t, 0], texel_normal[t, 1], texel_normal[t, 2]
        reach[i] = REACH_QUANTILE
        if not _carries_vpl(px, py, pz, nx, ny, nz, k, vpl_position, vpl_normal):
            k = _first_target(t, m, texel_position, texel_normal, representatives, extremes, vpl_position, vpl_normal)
            reach[i] = REACH_OTHER
            if prove and not _may_light(px, py, pz, nx, ny, nz, k, m, vpl_position, vpl_normal, nodes):
                reach[i] = REACH_NONE
        _store(i, texel_end[t, 0], texel_end[t, 1], texel_end[t, 2], vpl_end[k, 0], vpl_end[k, 1], vpl_end[k, 2],
               start, unit, length)


@njit(parallel=True, cache=True)
def ray_shares(first_ray, passed, weight, share):
    """share[i]: the weighted fraction of pair i's rays (rows first_ray[i] to first_ray[i + 1])
    that arrive, each weighing weight[row] (all alike where those add up to 0; 1 where there is
    none), each ray
    arriving with the share of its light passed[row] (0 blocked, 1 clear, between: through
    see-through surfaces)."""
    for i in prange(share.shape[0]):
        a, b = first_ray[i], first_ray[i + 1]
        if a == b:  # no ray: no VPL of the node carries light to the texel, so nothing is blocked
            share[i] = 1.0
            continue
        total, seen, arrived = 0.0, 0.0, 0.0
        for r in range(a, b):
            total += weight[r]
            seen += weight[r] * passed[r]
            arrived += passed[r]
        share[i] = seen / total if total > 0.0 else arrived / (b - a)


@njit(cache=True, inline="always")
def _store(i, ax, ay, az, bx, by, bz, start, unit, length):
    dx, dy, dz = bx - ax, by - ay, bz - az
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    inv = 1.0 / d if d > 0.0 else 0.0
    start[i, 0], start[i, 1], start[i, 2] = ax, ay, az
    unit[i, 0], unit[i, 1], unit[i, 2] = dx * inv, dy * inv, dz * inv
    length[i] = d


@njit(cache=True, inline="always")
def _lift(x, y, z, nx, ny, nz, tri, centroids, centre, size, offset):
    lx = (x - centre[0]) / size + offset * nx
    ly = (y - centre[1]) / size + offset * ny
    lz = (z - centre[2]) / size + offset * nz
    if tri >= 0:  # pulled as far towards the triangle's centroid (see visibility.Occluder)
        ix, iy, iz = centroids[tri, 0] - lx, centroids[tri, 1] - ly, centroids[tri, 2] - lz
        length = math.sqrt(ix * ix + iy * iy + iz * iz)
        if length > 0.0:
            f = min(0.5, offset / length)
            lx, ly, lz = lx + f * ix, ly + f * iy, lz + f * iz
    return lx, ly, lz


@njit(parallel=True, cache=True)
def segments(origin, origin_normal, origin_triangle, target, target_normal, target_triangle, centroids, centre,
             size, offset, start, unit, length):
    """Fill start, unit (n, 3) float32 and length (n,) float32 of the segments between lifted
    ends (triangle -1: no pull towards a centroid; target_normal zero: a point light)."""
    for i in prange(origin.shape[0]):
        ax, ay, az = _lift(origin[i, 0], origin[i, 1], origin[i, 2], origin_normal[i, 0], origin_normal[i, 1],
                           origin_normal[i, 2], origin_triangle[i], centroids, centre, size, offset)
        bx, by, bz = _lift(target[i, 0], target[i, 1], target[i, 2], target_normal[i, 0], target_normal[i, 1],
                           target_normal[i, 2], target_triangle[i], centroids, centre, size, offset)
        _store(i, ax, ay, az, bx, by, bz, start, unit, length)
