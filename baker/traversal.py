"""The tree gather's orchestration: kernel inputs from the light trees and texel tiles, the
traversal with or without Embree visibility, and the cost model `auto` uses.

Visibility runs the traversal in two passes over groups of tiles: the cut of every tile
(nodes to evaluate exactly, nodes to approximate) is recorded; from each of the tile's nine
probe texels one ray goes to every cut node, each probe's to its own weight quantile of the
node (see kernels/rays.py); where all arrive (or none) the tile sees the whole node (or none
of it), and where they differ every texel casts --visibility-samples rays to the node's
quantiles and the share of the node's light that arrives (each ray weighed by its geometric
term) scales the node's light. Rays are therefore bounded by the cut, not by texels x VPLs;
visibility is resolved per tile and node except at its borders. Nine probes resolve what five
did not (one ray to one chosen VPL from five probes erred by 48% beside the Cornell box's
blocks).

The visibility error is estimated, not certified, per texel from two parts:
- nodes whose probes agree: the share of each one's light the probes misjudge, expected from
  how many of the tile's nodes its texels see in different shares (agreed_error_share);
- mixed nodes: each texel's share of rays has an expected squared error (_texel_masks);
  these add over the nodes, and VISIBILITY_Z times their root is the estimate.
Both models are calibrated on the bake itself: a random sample of the pairs they judged is
traced again with CHECK_RAYS rays each, and each model is scaled to what that sample measured
(_Calibration).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .kernels.cut_pairs import mixed_pairs, probe_pairs, probe_texels, probe_verdicts
from .kernels.tree_gather import (
    MODE_DISTANCE,
    MODE_INTENSITY,
    MODE_TREE,
    TileArrays,
    TraversalParams,
    TreeArrays,
    evaluate_cut,
    tree_cut,
    tree_gather,
)
from .visibility import RayTargets

_MODES = {"tree": MODE_TREE, "intensity": MODE_INTENSITY, "distance": MODE_DISTANCE}
_LEAF_PAIR_COST, _BOUND_COST, _APPROX_COST = 1.0, 600.0, 1.0
# auto: below this many texels the exact sum is cheaper whatever the VPLs (measured: 845
# texels of the Cornell box x 7.8e4 VPLs, exact 35 ms, tree 45 ms; 1997 texels, 66 vs 45 ms).
_MIN_TEXELS = 1024
# The visibility estimate (see the module): nine probes agree on a node that a share f of the
# tile's paths reach with chance f^9 + (1 - f)^9; with f, over a tile's nodes, 0 or 1 but for
# a part `partial` of them spread evenly over (0, 1), probes disagree on 0.8 partial of the
# nodes (1 - 2 / 10); where they agree the share they misjudge is the minority one, in
# expectation partial / 110 / ((1 - partial) + partial / 10) (∫ f (1 - f)^9 = 1 / 110).
_MIXED_GIVEN_PARTIAL = 0.8
_AGREED_GIVEN_PARTIAL = 0.1
_MINORITY_GIVEN_AGREED = 1.0 / 110.0
# The mixed nodes' expected squared errors are added (the nodes' shares err independently)
# and their root scaled by this much (measured against one ray per VPL on the bundled assets:
# see tests/test_visibility.py).
VISIBILITY_Z = 2.0
# The model's calibration: pairs sampled per group of tiles, of mixed nodes and of agreed ones
# each, and the rays that trace each sampled pair again.
_CHECKS_PER_GROUP = 256
CHECK_RAYS = 16
_GROUP_TILES = 512  # tiles whose cuts are held (and rays cast) at once, with visibility
_CUT_CAPACITY = 4096  # cut nodes a tile's row holds at first; longer cuts run again


def traverse(texels, position, tree, tiles, frame, options, method, out, error_bound, unoccluded=None,
             visibility_error=None, tile_subset=None, occluder=None, vpl_triangle=None) -> dict:
    """Run the tree gather over all tiles (or `tile_subset`), adding to out (N, 3), error_bound
    (N,) (the certified bound) and, where given, unoccluded (N,) (the unoccluded sum the bound
    is about, channels added) and visibility_error (N,) (its estimate, with an occluder);
    position: the texels' in the frame's coordinates. With an occluder, nodes blocked from a
    tile are left out (see the module); vpl_triangle (K,) gives the soup triangle of every
    tree VPL, for the rays' ends."""
    tolerance = {"tree": options.tolerance, "distance": options.discard_threshold, "intensity": 0.0}[method]
    seed = float(options.exp) if options.falloff == "seed" else 0.0
    tile_start, centre, radius, axis, angle, thickness = (tiles.tile_start, tiles.centre, tiles.radius,
                                                          tiles.cone_axis, tiles.cone_angle, tiles.thickness)
    if tile_subset is not None:
        counts = np.diff(tiles.tile_start)[tile_subset]
        order = np.concatenate([tiles.texel_order[tiles.tile_start[t]:tiles.tile_start[t + 1]] for t in tile_subset])
        tile_start = np.r_[0, np.cumsum(counts)].astype(np.int64)
        centre, radius, axis = centre[tile_subset], radius[tile_subset], axis[tile_subset]
        angle, thickness = angle[tile_subset], thickness[tile_subset]
    else:
        order = tiles.texel_order
    stats = np.zeros((len(radius), 5), dtype=np.int64)
    local_out = np.zeros_like(out)
    local_bound = np.zeros_like(error_bound)
    local_estimates = np.zeros((len(out), 3))  # unoccluded, agreed error, mixed variance (with an occluder)
    tile_arrays = TileArrays(position, texels.normal, order, tile_start, centre, radius, axis, angle, thickness)
    tree_arrays = _tree_arrays(tree)
    params = TraversalParams(np.int64(_MODES[method]), float(tolerance), _floor(tree, options), seed)
    info = {}
    if occluder is None:
        tree_gather(tile_arrays, tree_arrays, params, _chunks(len(radius)), local_out, local_bound, stats)
        local_estimates[:, 0] = local_out.sum(axis=1)
    else:
        info["visibility"] = _traverse_visible(texels, tree, frame, tile_arrays, tree_arrays, params, occluder,
                                               vpl_triangle, options, local_out, local_bound, local_estimates, stats)
    scale = 1.0 / frame.size**2
    out += local_out * scale
    error_bound += local_bound * scale
    if unoccluded is not None:
        unoccluded += local_estimates[:, 0] * scale
    if visibility_error is not None and occluder is not None:
        factors = info["visibility"]["estimate_calibration"]
        visibility_error += (factors["agreed_factor"] * local_estimates[:, 1]
                             + VISIBILITY_Z * np.sqrt(factors["mixed_factor"] * local_estimates[:, 2])) * scale
    texel_count = int(np.diff(tile_start).sum())
    return {
        "nodes_bounded": int(stats[:, 0].sum()),
        "nodes_discarded": int(stats[:, 1].sum()),
        "nodes_approximated": int(stats[:, 2].sum()),
        "pairs_evaluated": int(stats[:, 4].sum()),
        "texels_approximated": int(np.repeat(stats[:, 2] > 0, np.diff(tile_start)).sum()),
        "texels": texel_count,
        # Texels darker than this are held to --tolerance of it, absolutely (the bake's units).
        "tolerance_floor_irradiance": params.floor * scale if method == "tree" else 0.0,
        # Work in units of one pair of the exact kernel (~0.5 ns on two cores): a pair in the
        # tree's batched loop (leaf VPL or representative) costs about the same, a node bounded
        # for a tile (with its heap work) ~600 (tools/error_vs_time.py timings, Cornell 512²).
        "cost_pairs": float(_LEAF_PAIR_COST * stats[:, 4].sum() + _BOUND_COST * stats[:, 0].sum()
                            + _APPROX_COST * (stats[:, 2] * np.diff(tile_start)).sum()),
        **info,
    }


def _tree_arrays(tree) -> TreeArrays:
    return TreeArrays(
        vpl_position=tree.source.position, vpl_normal=tree.source.normal, vpl_weight=tree.source.weight,
        vpl_area=tree.source.area,
        vpl_start=tree.vpl_start, vpl_stop=tree.vpl_stop, child_start=tree.child_start, child_count=tree.child_count,
        weight_sum=tree.weight_sum, weight_max=tree.weight_max, box_min=tree.box_min, box_max=tree.box_max,
        sphere_centre=tree.sphere_centre, sphere_radius=tree.sphere_radius, cone_axis=tree.cone_axis,
        cone_angle=tree.cone_angle, cone_cos=np.cos(tree.cone_angle), cone_sin=np.sin(tree.cone_angle),
        disk_min=tree.disk_min, disk_max=tree.disk_max, rep_position=tree.rep_position, rep_disk=tree.rep_disk,
        roots=tree.roots, vpl_order=tree.order, vpl_centre=tree.frame.centre, vpl_size=tree.frame.size,
        vpl_disk_scale=tree.frame.disk_scale)


def _traverse_visible(texels, tree, frame, tile_arrays, tree_arrays, params, occluder, vpl_triangle, options, out,
                      bound, estimates, stats) -> dict:
    """Both passes of the visible gather (see the module), group of tiles by group."""
    position, order, tile_start = tile_arrays.texel_position, tile_arrays.texel_order, tile_arrays.tile_start
    n_tiles = len(tile_start) - 1
    probes = probe_texels(position, order, tile_start, tile_arrays.centre, tile_arrays.axis)  # (T, 9)
    probe_quantiles = _quantile_vpls(tree, probes.shape[1])  # each probe aims at its own part of the node
    # Each node's ray targets, real surface points: its brightest VPL, the VPL nearest its mean,
    # and its six VPLs farthest along the axes (the texel's side of a node that straddles it):
    # the first that carries light to the texel (a path that carries none says nothing about
    # the node's other VPLs), or the brightest where none does.
    world = tree.world_position
    texel_triangle = texels.texel_triangle
    targets = RayTargets(texel_end=occluder.lifted(texels.position, texels.geometric_normal, texel_triangle),
                         vpl_position=world, vpl_normal=tree.normal,
                         vpl_end=occluder.lifted(world, tree.normal, vpl_triangle),
                         vpl_area=tree.source.area[tree.order],
                         representatives=np.stack([tree.rep_vpl, tree.central_vpl], axis=1),
                         extremes=tree.extreme_vpl)
    samples = options.visibility_samples
    texel_quantiles = _quantile_vpls(tree, samples)
    longest = int(np.diff(tile_start).max())
    counts = {"cut_nodes": 0, "blocked": 0, "mixed": 0}
    capacity = _CUT_CAPACITY
    calibration = _Calibration()
    for first in range(0, n_tiles, _GROUP_TILES):
        group = np.arange(first, min(first + _GROUP_TILES, n_tiles), dtype=np.int64)
        while True:  # the row length that held the last group's cuts, longer where one did not fit
            cut_nodes = np.empty((len(group), capacity), dtype=np.int32)  # tree_cut fills each row's cut
            cut_exact = np.empty((len(group), capacity), dtype=np.uint8)
            cut_count = np.zeros(len(group), dtype=np.int64)
            tile_error = np.zeros(len(group))
            tree_cut(tile_arrays, tree_arrays, params, group, _chunks(len(group)), cut_nodes, cut_exact, cut_count,
                     tile_error, stats)
            if cut_count.max(initial=0) <= capacity:
                break
            capacity = int(cut_count.max())
        # One ray from each probe texel of the tile (its centre and its extremes), each to a
        # VPL at its own weight quantile of the node: where all arrive, or none, the whole tile
        # sees all of the node, or none of it.
        texel, node, column = probe_pairs(cut_nodes, cut_count, group, probes)
        share = occluder.visible_share(texel, node, texels, targets, probe_quantiles, column)
        # Where they differ (-1, mixed), every texel of the tile finds its own share with
        # --visibility-samples rays.
        visible = np.empty((len(group), capacity), dtype=np.float32)
        mixed, mixed_row, mixed_start, blocked = probe_verdicts(share.reshape(-1, probes.shape[1]), cut_count,
                                                                visible)
        texel_masks, texel_square_error, mixed_pairs_of_group = _texel_masks(
            texels, order, tile_start, group, mixed_row, node[mixed * probes.shape[1]], targets, texel_quantiles,
            occluder, longest)
        agreed_share = agreed_error_share(_varied_nodes(texel_masks, mixed_start, group, tile_start), cut_count)
        evaluate_cut(tile_arrays, tree_arrays, params, group, _chunks(len(group)), cut_nodes, cut_exact, cut_count,
                     visible, mixed_start, texel_masks, texel_square_error, agreed_share, tile_error, out, bound,
                     estimates)
        calibration.add_mixed(*mixed_pairs_of_group)
        calibration.add_agreed(group, cut_nodes, cut_count, visible, agreed_share, order, tile_start)
        counts["cut_nodes"] += int(cut_count.sum())
        counts["blocked"] += int(blocked)
        counts["mixed"] += len(mixed)
    factors = calibration.factors(occluder, texels, targets, tree)
    return {**counts, "probes_per_tile": int(probes.shape[1]), "rays_per_texel_where_mixed": samples,
            "estimate_calibration": factors}


def _texel_masks(texels, order, tile_start, group, mixed_row, nodes, targets, quantiles, occluder, longest):
    """For each mixed (tile, node) pair (tile group[mixed_row], node `nodes`): (longest,)
    float32 the share of the node each texel of the tile sees, and (alike, float64) the
    model's expected squared error of that share (see the module): where its rays disagree,
    k of n arriving, f ~ Beta(k + 1, n - k + 1); where they agree, the chance that the node is
    partly blocked all the same times the squared error it then has
    (`_agreeing_rays_square_error`), under a prior from how many of the tile's pairs have rays
    that disagree. Also the pairs themselves, for the estimate's calibration: (texel, node,
    share, model squared error) per texel and node."""
    masks = np.zeros((len(mixed_row), longest), dtype=np.float32)
    square_error = np.zeros((len(mixed_row), longest))
    if len(mixed_row) == 0:
        return masks, square_error, (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
    texel, node, entry, slot = mixed_pairs(group[mixed_row], nodes, order, tile_start)
    rays = np.empty(len(texel), dtype=np.int64)
    share = occluder.visible_share(texel, node, texels, targets, quantiles, rays=rays)
    masks[entry, slot] = share
    agree = (share == 0.0) | (share == 1.0)
    tile_of_pair = mixed_row[entry]
    pairs = np.bincount(tile_of_pair, minlength=len(group))
    disagreeing = np.bincount(tile_of_pair, weights=~agree, minlength=len(group))
    # A pair whose node is partly blocked has rays that disagree but 2 / (S + 1) of the time
    # (never, for one ray: then every pair may be partly blocked).
    samples = quantiles.shape[1]
    partial = (np.minimum(1.0, disagreeing / np.maximum(pairs, 1) / (1.0 - 2.0 / (samples + 1))) if samples > 1
               else np.ones(len(group)))
    n = rays.astype(np.float64)
    p = (share * n + 1) / (n + 2)
    posterior = (share - p) ** 2 + p * (1 - p) / (n + 3)
    model = np.where(agree, _agreeing_rays_square_error(partial[tile_of_pair], rays), posterior)
    square_error[entry, slot] = model
    return masks, square_error, (texel, node, share.astype(np.float64), model)


def _agreeing_rays_square_error(partial, rays):
    """E[(share - f)²] where all of n rays agree, f the texel's true share: with a share
    `partial` of pairs spread evenly over (0, 1) and the rest at 0 or 1 alike, f is partial
    with chance (partial / (n + 1)) / ((1 - partial) / 2 + partial / (n + 1)), and then off
    by 2 / ((n + 2) (n + 3)) squared in expectation (f ~ Beta(n + 1, 1))."""
    n = rays.astype(np.float64)
    chance = (partial / (n + 1)) / ((1 - partial) / 2 + partial / (n + 1))
    return chance * 2 / ((n + 2) * (n + 3))


class _Calibration:
    """The visibility estimate's model, measured on the bake itself: a random sample of the
    (texel, node) pairs whose share it gave (mixed nodes: the texel's own rays; agreed nodes: the
    probes' verdict), each traced again with CHECK_RAYS rays at fresh quantiles of the node. The
    model's squared errors (mixed) and expected misjudged shares (agreed) are scaled so that
    they add up to what the sample measured."""

    def __init__(self):
        self.rng = np.random.default_rng(0)
        self.texel, self.node, self.share, self.model, self.kind = [], [], [], [], []

    def _keep(self, texel, node, share, model, kind):
        pick = self.rng.permutation(len(texel))[:_CHECKS_PER_GROUP]
        for store, values in zip((self.texel, self.node, self.share, self.model), (texel, node, share, model)):
            store.append(np.asarray(values)[pick])
        self.kind.append(np.full(len(pick), kind))

    def add_mixed(self, texel, node, share, square_error):
        self._keep(texel, node, share, square_error, 0)

    def add_agreed(self, group, cut_nodes, cut_count, visible, agreed_share, order, tile_start):
        rows = np.repeat(np.arange(len(group)), cut_count)
        columns = np.arange(len(rows)) - np.repeat(np.cumsum(cut_count) - cut_count, cut_count)
        agreed = visible[rows, columns] >= 0
        rows, columns = rows[agreed], columns[agreed]
        tile = group[rows]
        count = tile_start[tile + 1] - tile_start[tile]
        texel = order[tile_start[tile] + (self.rng.random(len(tile)) * count).astype(np.int64)]
        self._keep(texel, cut_nodes[rows, columns], visible[rows, columns].astype(np.float64), agreed_share[rows], 1)

    def factors(self, occluder, texels, targets, tree) -> dict:
        kind = np.concatenate(self.kind) if self.kind else np.zeros(0)
        texel, node, share, model = (np.concatenate(v) if v else np.zeros(0) for v in
                                     (self.texel, self.node, self.share, self.model))
        truth = np.zeros(len(texel))
        if len(texel):
            truth = occluder.visible_share(texel.astype(np.int64), node.astype(np.int64), texels, targets,
                                           _quantile_vpls(tree, CHECK_RAYS, offset=self.rng.random()))
        mixed, agreed = kind == 0, kind == 1
        measured_square = float(((share - truth) ** 2)[mixed].sum())
        measured_misjudged = float(np.abs(share - truth)[agreed].sum())
        return {"pairs_checked": int(len(texel)), "rays_per_pair": CHECK_RAYS,
                "mixed_factor": measured_square / float(model[mixed].sum()) if model[mixed].sum() > 0 else 1.0,
                "agreed_factor": measured_misjudged / float(model[agreed].sum()) if model[agreed].sum() > 0 else 1.0}


def _varied_nodes(masks, mixed_start, group, tile_start) -> np.ndarray:
    """(G,) per tile: how many of its mixed nodes its texels see in different shares (the rest
    were called mixed by probes whose rays carry no light, and are seen alike)."""
    counts = np.repeat(np.diff(tile_start)[group], np.diff(mixed_start))
    inside = np.arange(masks.shape[1])[None, :] < counts[:, None]
    low = np.where(inside, masks, np.inf).min(axis=1, initial=np.inf)
    high = np.where(inside, masks, -np.inf).max(axis=1, initial=-np.inf)
    row_tile = np.repeat(np.arange(len(group)), np.diff(mixed_start))
    return np.bincount(row_tile, weights=(high > low), minlength=len(group))


def agreed_error_share(mixed: np.ndarray, cut_nodes: np.ndarray) -> np.ndarray:
    """(G,) per tile: the expected share of a node's light its probes misjudge when all nine
    agree, from how many of the tile's cut nodes they disagree on (see the module)."""
    mixed_fraction = mixed / np.maximum(cut_nodes, 1)
    partial = np.minimum(1.0, mixed_fraction / _MIXED_GIVEN_PARTIAL)
    return partial * _MINORITY_GIVEN_AGREED / ((1.0 - partial) + partial * _AGREED_GIVEN_PARTIAL)


def _quantile_vpls(tree, samples, offset=0.5) -> np.ndarray:
    """(M, samples) int64: each node's VPLs at the weight quantiles (s + offset) / samples of its
    own range (the tree's VPLs are sorted so that every node's are contiguous)."""
    cumulative = np.cumsum(tree.weight.sum(axis=1))
    low = np.where(tree.vpl_start > 0, cumulative[np.maximum(tree.vpl_start - 1, 0)], 0.0)
    span = cumulative[tree.vpl_stop - 1] - low
    goal = low[:, None] + span[:, None] * (np.arange(samples) + offset)[None, :] / samples
    index = np.searchsorted(cumulative, goal)  # the first VPL whose running sum reaches the goal
    return np.clip(index, tree.vpl_start[:, None], tree.vpl_stop[:, None] - 1).astype(np.int64)


def _floor(tree, options) -> float:
    """The tree's absolute error floor, in the traversal's units: --tolerance-floor of the
    irradiance all reflected flux W would give a receiver facing it one scene diagonal L away
    (physical: W / (pi L²), L = 1 in local units; seed: W / (1 + L^exp)). Without it a texel
    that receives almost nothing (a face resting on the ground) refines every node down to its
    leaves, chasing a relative error of a value near zero."""
    total = float(tree.weight_sum[tree.roots].sum())
    if options.falloff == "physical":
        return options.tolerance_floor * total / math.pi
    extent = float(np.linalg.norm(tree.box_max[tree.roots].max(0) - tree.box_min[tree.roots].min(0)))
    return options.tolerance_floor * total / (1.0 + extent**options.exp)


def _chunks(tiles: int) -> int:
    """Runs of tiles the traversal hands to threads: enough to balance, few enough to reuse
    each run's scratch."""
    return max(1, min(tiles, 64 * numba.get_num_threads()))


def choose_method(texels, position, tree, tiles, frame, options, vpl_count) -> tuple[str, dict]:
    """Cost model: run the tree on a sample of tiles and compare its work with the exact sum's."""
    n_tiles = len(tiles.radius)
    if texels.count < _MIN_TEXELS:
        why = f"only {texels.count} texels: too few to repay the tree's traversal (a small lightmap): exact"
        return "exact", {"chosen": "exact", "why": why, "sampled_tiles": 0}
    rng = np.random.default_rng(0)
    # A 2% sample, at least 16 tiles, and never more than there are (a lightmap of a few
    # thousand texels can hold fewer than 16 tiles of 128).
    sample = np.sort(rng.choice(n_tiles, size=min(n_tiles, max(16, n_tiles // 50)), replace=False))
    scratch_out = np.zeros((texels.count, 3))
    scratch_bound = np.zeros(texels.count)
    stats = traverse(texels, position, tree, tiles, frame, options, "tree", scratch_out, scratch_bound,
                     tile_subset=sample)
    tree_cost = stats["cost_pairs"] / max(stats["texels"], 1)
    exact_cost = float(vpl_count)
    choice = "tree" if tree_cost < 0.5 * exact_cost else "exact"
    why = (f"a sample of {len(sample)} tiles costs {tree_cost:.3g} pair-equivalents per texel with the tree "
           f"against {exact_cost:.3g} exact: {choice}")
    return choice, {"chosen": choice, "why": why, "sampled_tiles": len(sample),
                    "tree_cost_per_texel": tree_cost, "exact_cost_per_texel": exact_cost}


