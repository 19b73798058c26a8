"""Bookkeeping between the tree's cut and the visibility rays (numba): which (texel, node)
pairs cast rays, and what their answers mean for the cut. Plain loops over what numpy did
with a dozen temporary arrays per group of tiles (0.8 s of a 4 s bake at 512²)."""

import numpy as np
from numba import njit, prange


@njit(cache=True)
def _offsets(counts):
    out = np.zeros(counts.shape[0] + 1, np.int64)
    for i in range(counts.shape[0]):
        out[i + 1] = out[i] + counts[i]
    return out


# visible[g, k] of a cut node that lights none of its tile's probe texels (NO_PROBE_LIT):
# evaluated as blocked, its whole light in the visibility estimate. Such nodes light almost no
# texel at all (the milk truck: 76% of its probed cut nodes, and 0.03% of their tiles'
# texels), and the paths to those they light are mostly blocked (traced: 89% on the truck,
# 76% on Wall_1; taken as seen they brightened 412 of Wall_1's texels by more than 10%).
NO_PROBE_LIT = 2.0


@njit(cache=True)
def probe_verdicts(share, cut_count, visible):
    """From the probes' answers (cut nodes x probes, row g's nodes in cut order; NaN where the
    node lights no probe texel): visible[g, k] = the share all of tile g's probes that it
    lights agree on for its cut node k, -1 where they differ, NO_PROBE_LIT where it lights
    none. Returns (the pairs that differ, numbered as the cut nodes in that order; the row of
    each; the first of each row's in that list, (G + 1,); how many agree on 0; (G,) how many of
    each row's light no probe)."""
    n_probes = share.shape[1]
    mixed, mixed_row = np.empty(share.shape[0], np.int64), np.empty(share.shape[0], np.int64)
    mixed_start = np.zeros(cut_count.shape[0] + 1, np.int64)
    n_mixed = 0
    blocked = 0
    dark = np.zeros(cut_count.shape[0], np.int64)
    pair = 0
    for g in range(cut_count.shape[0]):
        mixed_start[g] = n_mixed
        for k in range(cut_count[g]):
            agree = True
            first = np.nan
            for p in range(n_probes):
                value = share[pair, p]
                if np.isnan(value):
                    continue
                if np.isnan(first):
                    first = value
                elif value != first:
                    agree = False
            if np.isnan(first):
                visible[g, k] = NO_PROBE_LIT
                dark[g] += 1
            elif agree:
                visible[g, k] = first
                blocked += first == 0.0
            else:
                visible[g, k] = -1.0
                mixed[n_mixed], mixed_row[n_mixed] = pair, g
                n_mixed += 1
            pair += 1
    mixed_start[cut_count.shape[0]] = n_mixed
    return mixed[:n_mixed], mixed_row[:n_mixed], mixed_start, blocked, dark


@njit(parallel=True, cache=True)
def mixed_pairs(tiles, nodes, texel_order, tile_start):
    """Every texel of every tile in `tiles` with the node paired with it: (texel, node, entry,
    slot), entry the pair's index, slot the texel's place in its tile."""
    counts = np.empty(tiles.shape[0], np.int64)
    for e in range(tiles.shape[0]):
        counts[e] = tile_start[tiles[e] + 1] - tile_start[tiles[e]]
    first = _offsets(counts)
    n = first[-1]
    texel, node, entry, slot = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
    for e in prange(tiles.shape[0]):
        for j in range(counts[e]):
            i = first[e] + j
            texel[i] = texel_order[tile_start[tiles[e]] + j]
            node[i] = nodes[e]
            entry[i] = e
            slot[i] = j
    return texel, node, entry, slot


@njit(parallel=True, cache=True)
def probe_texels(position, order, tile_start, centre, axis):
    """(T, 9) texels each tile casts its probe rays from: the one nearest its centre (first
    of equals in tile order), then for each of four directions across the tile (u, v, u + v,
    u - v, perpendicular to its normal cone axis) the one lowest (first of equals) and the
    one highest (last of equals) along it. Values are rounded to 1e-6 of the scene first, so
    that ties (texels on a regular grid) break the same way at every scene scale."""
    n_tiles = tile_start.shape[0] - 1
    out = np.empty((n_tiles, 9), np.int64)
    for t in prange(n_tiles):
        ax, ay, az = axis[t, 0], axis[t, 1], axis[t, 2]
        hx, hy = (1.0, 0.0) if abs(ax) < 0.9 else (0.0, 1.0)
        ux, uy, uz = -az * hy, az * hx, ax * hy - ay * hx  # axis x helper (helper z = 0)
        norm = max(np.sqrt(ux * ux + uy * uy + uz * uz), 1e-300)
        ux, uy, uz = ux / norm, uy / norm, uz / norm
        vx, vy, vz = ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux
        best = np.empty(9)
        for j in range(tile_start[t], tile_start[t + 1]):
            i = order[j]
            px, py, pz = position[i, 0] - centre[t, 0], position[i, 1] - centre[t, 1], position[i, 2] - centre[t, 2]
            pu, pv = px * ux + py * uy + pz * uz, px * vx + py * vy + pz * vz
            r = np.rint(np.sqrt(px * px + py * py + pz * pz) * 1e6)
            if j == tile_start[t] or r < best[0]:
                best[0], out[t, 0] = r, i
            for d in range(4):
                value = pu if d == 0 else pv if d == 1 else pu + pv if d == 2 else pu - pv
                value = np.rint(value * 1e6)
                if j == tile_start[t] or value < best[1 + 2 * d]:
                    best[1 + 2 * d], out[t, 1 + 2 * d] = value, i
                if j == tile_start[t] or value >= best[2 + 2 * d]:
                    best[2 + 2 * d], out[t, 2 + 2 * d] = value, i
    return out


@njit(parallel=True, cache=True)
def visibility_ancestors(pair_tile, pair_node, tile_centre, tile_radius, parent, sphere_centre, sphere_radius,
                         tan_angle, out):
    """out[i]: the highest ancestor of node pair_node[i] (itself, if none qualifies) that tile
    pair_tile[i] (its bounding sphere) sees under an angular radius of at most atan(tan_angle):
    probes resolve visibility on these coarser nodes first (parents of the illumination cut,
    as Lightcuts' clusters), the cut's own nodes only where they disagree."""
    for i in prange(pair_node.shape[0]):
        t, m = pair_tile[i], pair_node[i]
        while parent[m] >= 0 and seen_within(parent[m], sphere_centre, sphere_radius, tile_centre[t], tile_radius[t],
                                             tan_angle):
            m = parent[m]
        out[i] = m


@njit(cache=True, inline="always")
def seen_within(m, sphere_centre, sphere_radius, centre, radius, tan_angle):
    """Does a tile (bounding sphere centre, radius) see node m's sphere under an angular radius
    of at most atan(tan_angle)? (The rule of visibility_ancestors, and of the first pass of
    kernels.tree_gather.tree_cut, which must agree: a node pruned there is its own ancestor.)"""
    dx = sphere_centre[m, 0] - centre[0]
    dy = sphere_centre[m, 1] - centre[1]
    dz = sphere_centre[m, 2] - centre[2]
    gap = np.sqrt(dx * dx + dy * dy + dz * dz) - radius - sphere_radius[m]
    return gap > 0.0 and sphere_radius[m] <= tan_angle * gap


@njit(cache=True)
def share_models(entry, slot, share, rays, light, least, fallback, pair_tile, n_tiles, samples, masks, square_error):
    """Fill masks[entry, slot] with the shares of the mixed pairs' texels and square_error
    alike with the model's expected squared error of each (traversal._texel_masks says which
    model); pair_tile[e] is pair e's tile (0..n_tiles-1), light[e] whether it cast one ray per
    texel (then least[e] is the least its model gives), rays[i] how many rays texel i's share
    is of. A texel of a pair with rays of its own that cast none (none of the node's VPLs
    lights it, kernels.rays.node_ray_masks) takes the mean share of its pair's texels that
    did, or fallback[e] (the probes') where none did: what it sees of the node weighs nothing,
    but a node's representative may still give it light, and traversal._varied_nodes counts
    the nodes whose texels see them in different shares; it counts in no tile's share of
    partly blocked pairs, and its model is 0. Returns (n,) the model of each texel."""
    n = entry.shape[0]
    pairs = np.zeros(n_tiles)
    disagreeing = np.zeros(n_tiles)
    rows = masks.shape[0]
    arriving = np.zeros(rows)
    texels = np.zeros(rows)
    for i in range(n):
        e = entry[i]
        if light[e] or rays[i] > 0:
            arriving[e] += share[i]
            texels[e] += 1.0
        if not light[e] and rays[i] > 0:
            pairs[pair_tile[e]] += 1.0
            if share[i] != 0.0 and share[i] != 1.0:
                disagreeing[pair_tile[e]] += 1.0
    for i in range(n):
        e = entry[i]
        if not light[e] and rays[i] == 0:
            share[i] = arriving[e] / texels[e] if texels[e] > 0 else fallback[e]
        masks[e, slot[i]] = share[i]
    # A pair whose node is partly blocked has rays that disagree but 2 / (S + 1) of the time
    # (never, for one ray: then every pair may be partly blocked).
    partial = np.ones(n_tiles)
    if samples > 1:
        for t in range(n_tiles):
            partial[t] = min(1.0, disagreeing[t] / max(pairs[t], 1.0) / (1.0 - 2.0 / (samples + 1)))
    model = np.empty(n)
    for i in range(n):
        e = entry[i]
        s = share[i]
        if light[e]:
            p = arriving[e] / max(texels[e], 1.0)
            value = max(p * (1.0 - p), least[e])
        elif rays[i] == 0:  # no VPL of the node lights the texel: no light to err on
            value = 0.0
        elif s == 0.0 or s == 1.0:
            r = float(rays[i])
            q = partial[pair_tile[e]]
            chance = (q / (r + 1.0)) / ((1.0 - q) / 2.0 + q / (r + 1.0))
            value = chance * 2.0 / ((r + 2.0) * (r + 3.0))
        else:
            r = float(rays[i])
            p = (s * r + 1.0) / (r + 2.0)
            value = (s - p) * (s - p) + p * (1.0 - p) / (r + 3.0)
        square_error[e, slot[i]] = value
        model[i] = value
    return model


@njit(parallel=True, cache=True)
def cut_node_light(pair_tile, pair_node, tiles, tree, out):
    """out[i]: the light cut node pair_node[i] carries to tile pair_tile[i]: its weight times
    the gather's term from the tile's centre and axis to its representative (cosines clipped
    at 0, the representative's disk in the falloff). tiles, tree: kernels.tree_gather's
    TileArrays and TreeArrays."""
    tile_centre, tile_axis = tiles.centre, tiles.axis
    rep_position, cone_axis, weight_sum, rep_disk = tree.rep_position, tree.cone_axis, tree.weight_sum, tree.rep_disk
    for i in prange(pair_node.shape[0]):
        t, m = pair_tile[i], pair_node[i]
        dx = rep_position[m, 0] - tile_centre[t, 0]
        dy = rep_position[m, 1] - tile_centre[t, 1]
        dz = rep_position[m, 2] - tile_centre[t, 2]
        d2 = dx * dx + dy * dy + dz * dz
        length = np.sqrt(max(d2, 1e-300))
        cos_p = max((tile_axis[t, 0] * dx + tile_axis[t, 1] * dy + tile_axis[t, 2] * dz) / length, 0.0)
        cos_c = max(-(cone_axis[m, 0] * dx + cone_axis[m, 1] * dy + cone_axis[m, 2] * dz) / length, 0.0)
        weight = weight_sum[m, 0] + weight_sum[m, 1] + weight_sum[m, 2]
        out[i] = weight * cos_p * cos_c / (np.pi * (d2 + rep_disk[m]))


@njit(cache=True)
def coarse_verdicts(answers, agree, dark):
    """Per probed node (row of answers (C, 9), NaN where the probe is unlit): do the lit
    probes agree (or is none lit), and is none lit?"""
    for c in range(answers.shape[0]):
        low, high = np.inf, -np.inf
        for p in range(answers.shape[1]):
            a = answers[c, p]
            if not np.isnan(a):
                low, high = min(low, a), max(high, a)
        dark[c] = low > high
        agree[c] = dark[c] or low == high


@njit(parallel=True, cache=True)
def sampled_by_ancestor(member, ancestor, pair_node, reached, quantile_vpl, vpl_start, vpl_stop, out):
    """out[i]: did one of the rays of pair i's coarse ancestor (probed as row member[i] of
    reached (C, 9): did probe p's ray go to its quantile VPL quantile_vpl[ancestor[i], p]) go
    to one of node pair_node[i]'s own VPLs?"""
    for i in prange(pair_node.shape[0]):
        c, a = member[i], ancestor[i]
        low, high = vpl_start[pair_node[i]], vpl_stop[pair_node[i]]
        hit = False
        for p in range(reached.shape[1]):
            v = quantile_vpl[a, p]
            if reached[c, p] and low <= v < high:
                hit = True
                break
        out[i] = hit
