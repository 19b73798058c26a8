"""The tree gather's orchestration: kernel inputs from the light trees and texel tiles, the
traversal with or without Embree visibility, and the cost model `auto` uses.

Visibility runs the traversal in passes over groups of tiles. With --prune-blocked (the
default) a first pass stops at the nodes each tile sees under --visibility-angle, and the
probes (below) ask of them: where all that a node lights find it blocked, or it lights none,
it is pruned, taken as blocked with its light in the visibility estimate alone, and the tree
is not refined under it for that tile (FloorTile_Basic at 1024²: 5.9M cut nodes to 1.6M, most
of them blocked ones refined for an unoccluded sum nobody sees). Then the cut of every tile
(nodes to evaluate exactly, nodes to approximate, nodes pruned) is recorded, --tolerance now
of the light the tile's nodes not pruned carry, and the certified bound of that light alone;
then rays decide what share of each cut node each texel sees:
- probes: from each of the tile's nine probe texels that the node lights one ray to the node,
  each probe's to its own weight quantile of it (see kernels/rays.py); where all of them
  arrive (or none), the tile sees the whole node (or none of it). They ask first of the node's
  highest ancestor that the tile sees under --visibility-angle (parents of the illumination
  cut, as Lightcuts' clusters): once for all the cut nodes under it, which take its answer
  where its probes agree and one of its rays went to one of their own VPLs, or where they
  agree and the node carries less than --own-probes-share of the tile's light; the others are
  probed themselves;
- where the probes disagree (a mixed node), every texel of the tile casts --visibility-samples
  rays to the node's quantiles and takes the share of the node's light that arrives, each ray
  weighed by its geometric term; a node carrying less than --texel-rays-share of the tile's
  light, one ray per texel, to its median VPL; light nodes under one ancestor the tile sees
  under --shared-ray-angle share that ray, to the median VPL of the one of them with the most
  VPLs (on a roof tile's beams at 512², one ray where there were 8.8, its error against one
  ray per VPL alike).
A probe or texel that no VPL of the node lights (kernels.rays.any_carries proves it) casts no
ray and has no say; a node that lights none of its tile's probes is taken as blocked
(kernels.cut_pairs.NO_PROBE_LIT). Rays are therefore bounded by the coarse cut and the mixed
nodes, not by texels x VPLs. Nine probes resolve what five did not (one ray to one chosen VPL
from five probes erred by 48% beside the Cornell box's blocks).

The visibility error is estimated, not certified, per texel from three parts:
- nodes whose probes agree: the share of each one's light the probes misjudge, expected from
  how many of the tile's nodes its texels see in different shares (agreed_error_share);
- mixed nodes: each texel's share of rays has an expected squared error (_texel_masks);
  these add over the nodes, and VISIBILITY_Z times their root is the estimate;
- nodes that light no probe: all of their light (they light almost no texel).
The first two models are calibrated on the bake itself: a random sample of the pairs they judged is
traced again with CHECK_RAYS rays each, and each model is scaled to what that sample measured
(_Calibration).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from .kernels.cut_pairs import (NO_PROBE_LIT, coarse_verdicts, cut_node_light, mixed_pairs, probe_texels,
                                probe_verdicts, sampled_by_ancestor, share_models, visibility_ancestors)
from .kernels.texel_tiles import tile_least_light
from .kernels.tree_gather import (
    CUT_COARSE,
    CUT_PRUNED,
    CutRows,
    MODE_DISTANCE,
    MODE_INTENSITY,
    MODE_TREE,
    TileArrays,
    TraversalParams,
    TreeArrays,
    TreeVpls,
    evaluate_cut,
    exact_outside,
    tree_cut,
    tree_gather,
)
from .visibility import NodeReach, RayTargets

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
# and their root scaled by this much (measured against one ray per VPL on the bundled assets,
# tests/test_visibility.py: with nodes that light no probe agreeing on nothing, 2.0 covered
# 89.8% of the Cornell box's texels, 2.25 covers 93-97% of every asset's at 1.9-2.6x the
# mean error).
VISIBILITY_Z = 2.25
# A shared ray's answer is another node's, so its errors have the longer tail: their expected
# squares count this many times (measured as above: at 1 the estimate covered under 90% of
# the Cornell box's texels; at 3 it covers 92-97% of every asset's, at 2.1-3.0x the mean error).
_SHARED_VARIANCE = 3.0
# The model's calibration: pairs sampled per run of tiles resolved at once, of mixed nodes and of agreed ones
# each, and the rays that trace each sampled pair again. Sampled agreed pairs that no VPL of
# their node lights count for nothing (about half of them on the bundled assets): at 256 the
# doghouse's estimate moved by 10% from one draw to the next, at 512 to 2048 by 1%.
_CHECKS_PER_GROUP = 512
CHECK_RAYS = 16
_CHECK_OFFSET = 0.25  # quantiles (s + 0.25) / 16: none of them the probes' or the texels' own
_GROUP_TILES = 512  # tiles whose cuts are held (and rays cast) at once, with visibility, at most
_GROUP_PAIRS = 1 << 16  # and about as many cut nodes of theirs as this
_FIRST_GROUP_TILES = 16  # before a group has told how long the cuts are
_CUT_CAPACITY = 4096  # cut nodes a tile's row holds at first; longer cuts run again
# a group's rows of cut nodes hold at most this many (9 bytes each; the pruning's first pass
# keeps their bounds as well, 25 bytes each, while the second pass fills its own rows)
_CUT_ENTRIES = 1 << 22
_MASK_ENTRIES = 1 << 20  # (texel, mixed node) pairs whose rays are cast at once


class TreeSums(NamedTuple):
    """What a tree gather brings every texel, in the bake's units (zero for texels outside the
    tiles traversed)."""

    light: np.ndarray  # (N, 3) float64, with visibility where rays were cast
    bound: np.ndarray  # (N,) float64 certified bound of the approximation (channel sum)
    unoccluded: np.ndarray  # (N,) float64 channel sum of the unoccluded light the bound is about
    visibility_error: np.ndarray  # (N,) float64 estimated visibility error (channel sum; 0 without rays)


def traverse(texels, position, tree, tiles, frame, options, method, tile_subset=None, occluder=None,
             vpl_triangle=None, into=None, prune=False, known_light=None) -> tuple[TreeSums, dict]:
    """Run the tree gather over all tiles (or `tile_subset`): its sums (TreeSums) and counts;
    position: the texels' in the frame's coordinates. With an occluder, nodes blocked from a
    tile are left out (see the module); vpl_triangle (K,) gives the soup triangle of every
    tree VPL, for the rays' ends. The kernels fill the sums in place, texel by texel, and they
    are scaled in place: a 4096² lightmap holds each per-texel array once. `into`, where given
    (TreeSums' arrays by name: gather.GatherSums), holds the sums of every texel already, and
    only the tiles' texels are written (a round of sparse receivers, receivers.py). prune:
    visibility prunes blocked nodes from the cuts (`prunes` decides; gather._prunes says which
    rounds do). known_light: (N, 3) float64 the light each texel stores besides the gather's, the
    bake's units (IndirectPlan.known_light): --tolerance is of the two together."""
    tile_arrays, tree_arrays, params = _kernel_inputs(texels, position, tree, tiles, options, method, tile_subset,
                                                      known_light, frame.size**2)
    order, tile_start, radius = tile_arrays.texel_order, tile_arrays.tile_start, tile_arrays.radius
    n = len(position)
    stats = np.zeros((len(radius), 5), dtype=np.int64)
    light, bound = (np.zeros((n, 3)), np.zeros(n)) if into is None else (into.light, into.bound)
    rows = slice(None) if into is None else order  # the texels written, scaled
    info = {}
    scale = 1.0 / frame.size**2
    if occluder is None:
        tree_gather(tile_arrays, tree_arrays, params, _chunks(len(radius)), light, bound, stats)
        light[rows] *= scale
        if into is None:
            unoccluded, visibility_error = light.sum(axis=1), np.zeros(n)
        else:
            unoccluded, visibility_error = into.unoccluded, into.visibility_error
            unoccluded[rows], visibility_error[rows] = light[rows].sum(axis=1), 0.0
    else:
        # agreed error, mixed nodes' variance with rays of their own per texel, with one, with one
        # shared, the light of nodes that light no probe
        unoccluded = np.zeros(n) if into is None else into.unoccluded
        error_terms = np.zeros((n, 5), dtype=np.float32)
        info["visibility"] = _traverse_visible(texels, tree, frame, tile_arrays, tree_arrays, params, occluder,
                                               vpl_triangle, options, light, bound, unoccluded, error_terms, stats,
                                               prune)
        light[rows] *= scale
        unoccluded[rows] *= scale
        terms = error_terms if into is None else error_terms[order]
        del error_terms
        factors = info["visibility"]["estimate_calibration"]
        variance = terms[:, 1].astype(np.float64)
        variance *= factors["mixed_factor"]
        variance += factors["single_ray_factor"] * terms[:, 2]
        variance += _SHARED_VARIANCE * factors["shared_ray_factor"] * terms[:, 3]
        estimate = np.sqrt(variance, out=variance)
        estimate *= VISIBILITY_Z
        estimate += factors["agreed_factor"] * terms[:, 0]
        estimate += terms[:, 4]  # all of it: its share seen is not measured
        estimate *= scale
        if into is None:
            visibility_error = estimate
        else:
            visibility_error = into.visibility_error
            visibility_error[rows] = estimate
    bound[rows] *= scale
    sums = TreeSums(light, bound, unoccluded, visibility_error)
    texel_count = int(np.diff(tile_start).sum())
    return sums, {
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


def _kernel_inputs(texels, position, tree, tiles, options, method, tile_subset=None, known_light=None, scale=1.0):
    """The kernels' TileArrays (of every tile, or of `tile_subset`'s, numbered from 0 in its
    order), TreeArrays and TraversalParams; known_light: traverse's, of which each tile takes
    its darkest texel's, times `scale` (frame.size²: the traversal's units)."""
    tolerance = {"tree": options.tolerance, "distance": options.discard_threshold, "intensity": 0.0}[method]
    seed = float(options.exp) if options.falloff == "seed" else 0.0
    tile_start, centre, radius, axis, angle, thickness = (tiles.tile_start, tiles.centre, tiles.radius,
                                                          tiles.cone_axis, tiles.cone_angle, tiles.thickness)
    order = tiles.texels_of(tile_subset)
    if tile_subset is not None:
        counts = np.diff(tiles.tile_start)[tile_subset]
        tile_start = np.r_[0, np.cumsum(counts)].astype(np.int64)
        centre, radius, axis = centre[tile_subset], radius[tile_subset], axis[tile_subset]
        angle, thickness = angle[tile_subset], thickness[tile_subset]
    tile_known = np.zeros(len(radius))
    if known_light is not None:
        tile_least_light(known_light, order, tile_start, tile_known)
        tile_known *= scale
    tile_arrays = TileArrays(position, texels.normal, order, tile_start, centre, radius, axis, angle, thickness,
                             tile_known)
    params = TraversalParams(np.int64(_MODES[method]), float(tolerance), _floor(tree, options), seed)
    return tile_arrays, _tree_arrays(tree), params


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


class _Probing(NamedTuple):
    """What the probe rays of a visible gather need: each tile's probe texels, the VPL each
    probe aims at in every node, the rays' ends (visibility.RayTargets), the Embree scene."""

    probes: np.ndarray  # (T, 9) int64 texel rows
    quantiles: np.ndarray  # (M, 9) int64 tree-order VPLs
    targets: RayTargets
    occluder: object  # visibility.Occluder
    texels: object  # gbuffer.TexelGBuffer


def _probing(texels, tree, tile_arrays, occluder, vpl_triangle, lift=None) -> _Probing:
    """lift: the texels whose rays are cast (their ends lifted off the surface; default every
    texel of the tiles)."""
    position, order, tile_start = tile_arrays.texel_position, tile_arrays.texel_order, tile_arrays.tile_start
    probes = probe_texels(position, order, tile_start, tile_arrays.centre, tile_arrays.axis)  # (T, 9)
    probe_quantiles = tree.quantile_vpls(probes.shape[1])  # each probe aims at its own part of the node
    # Each node's ray targets, real surface points: its brightest VPL, the VPL nearest its mean,
    # and its six VPLs farthest along the axes (the texel's side of a node that straddles it):
    # the first that carries light to the texel (a path that carries none says nothing about
    # the node's other VPLs), or the brightest where none does.
    world = tree.world_position
    targets = RayTargets(texel_end=_texel_ends(texels, order if lift is None else lift, occluder),
                         vpl_position=world, vpl_normal=tree.normal,
                         vpl_end=occluder.lifted(world, tree.normal, vpl_triangle),
                         vpl_area=tree.source.area[tree.order],
                         representatives=np.stack([tree.rep_vpl, tree.central_vpl], axis=1),
                         extremes=tree.extreme_vpl, nodes=_node_reach(tree))
    return _Probing(probes, probe_quantiles, targets, occluder, texels)


def _recorded_cuts(tile_arrays, tree_arrays, params, group, capacity, stats, coarse_tan=0.0, pruned=None,
                   pruned_start=None, resume=None, keep_bounds=False) -> CutRows:
    """tree_cut's cuts of the tiles `group` (kernels.tree_gather.tree_cut: its first pass with
    coarse_tan, its second with `pruned`, going on from the first's cuts `resume` where given,
    which kept their bounds), in rows as long as `capacity`, longer where one did not fit."""
    pruned = _NONE if pruned is None else pruned
    pruned_start = np.zeros(len(group) + 1, np.int64) if pruned_start is None else pruned_start
    before = stats[group].copy() if resume is not None else None  # a second pass adds to the first's
    while True:
        if before is not None:
            stats[group] = before
        bounds = capacity if keep_bounds else 0
        cut = CutRows(nodes=np.empty((len(group), capacity), dtype=np.int32),
                      kind=np.empty((len(group), capacity), dtype=np.uint8),
                      lo=np.empty((len(group), bounds)), hi=np.empty((len(group), bounds)),
                      count=np.zeros(len(group), dtype=np.int64), error=np.zeros(len(group)))
        tree_cut(tile_arrays, tree_arrays, params, group, _chunks(len(group)), cut.nodes, cut.kind, cut.lo, cut.hi,
                 cut.count, cut.error, stats, coarse_tan, pruned, pruned_start, cut if resume is None else resume,
                 resume is not None)
        if cut.count.max(initial=0) <= capacity:
            return cut
        capacity = int(cut.count.max())


def prunes(options, method: str) -> bool:
    """Does the visible gather prune blocked nodes from its cuts (--prune-blocked)? Not for
    the intensity discard, whose cut holds every VPL (nothing to stop at)."""
    return options.prune_blocked and options.visibility_angle > 0 and method != "intensity"


def _visible_cuts(group, capacity, tile_arrays, tree_arrays, params, stats, options, probing, n_nodes, counts,
                  prune):
    """The cuts of the tiles `group` that the visible gather evaluates (_recorded_cuts' tuple)
    and the probes' answers asked on the way (ProbedNodes, None without pruning): pruning
    (`prune`, prunes' decision), a first pass stops at the nodes each tile sees under
    --visibility-angle, the probes ask of them, and the second pass leaves out those they find
    blocked."""
    if not prune:
        return _recorded_cuts(tile_arrays, tree_arrays, params, group, capacity, stats), None
    # The tree's second pass goes on from the first's cut, whose bounds it keeps for that, and
    # adds to its stats; the distance discard's starts again (what it discarded is not kept).
    resumes = params.mode == MODE_TREE
    first_stats = stats if resumes else np.zeros_like(stats)
    coarse_cut = _recorded_cuts(tile_arrays, tree_arrays, params, group, capacity, first_stats,
                                math.tan(options.visibility_angle), keep_bounds=resumes)
    known, pruned, pruned_start = _prune(group, coarse_cut, probing, n_nodes, counts)
    return _recorded_cuts(tile_arrays, tree_arrays, params, group, max(capacity, coarse_cut.nodes.shape[1]), stats,
                          0.0, pruned, pruned_start, coarse_cut if resumes else None), known


def evaluated_cuts(texels, position, tree, tiles, options, method, occluder, vpl_triangle, group, known_light=None,
                   frame=None):
    """The cuts the visible gather evaluates for the tiles `group` (G,), as traverse finds them
    where it prunes (a tile's cut is its own alone): (G, C) nodes, (G, C) their CUT_* kinds,
    (G,) lengths. known_light as traverse's (with the plan's frame)."""
    inputs = _kernel_inputs(texels, position, tree, tiles, options, method, None, known_light,
                            1.0 if frame is None else frame.size**2)
    cut = _cuts_of(inputs, texels, tree, tiles, options, method, occluder, vpl_triangle, group)
    return cut.nodes, cut.kind, cut.count


def _cuts_of(inputs, texels, tree, tiles, options, method, occluder, vpl_triangle, group) -> CutRows:
    """evaluated_cuts' CutRows, from _kernel_inputs' (TileArrays, TreeArrays, TraversalParams)."""
    group = np.asarray(group, np.int64)
    tile_arrays, tree_arrays, params = inputs
    probing = _probing(texels, tree, tile_arrays, occluder, vpl_triangle, tiles.texels_of(np.unique(group)))
    counts = {"probed_coarse": 0, "pruned_blocked": 0, "pruned_lighting_no_probe": 0}
    stats = np.zeros((len(tiles.radius), 5), dtype=np.int64)
    cut, _ = _visible_cuts(group, _CUT_CAPACITY, tile_arrays, tree_arrays, params, stats, options, probing,
                           len(tree.parent), counts, prunes(options, method))
    return cut


def exact_kept(texels, position, tree, tiles, frame, options, method, occluder, vpl_triangle, rows,
               known_light=None):
    """(n,) float64 the exact unoccluded sum (channels added, the bake's units) of texels
    `rows` over every VPL but those of the nodes pruned from their tile's cut (evaluated_cuts;
    known_light as traverse's): what the visible gather's unoccluded sum and bound are about."""
    tile_of = np.empty(texels.count, dtype=np.int64)
    tile_of[tiles.texel_order] = np.repeat(np.arange(len(tiles.radius)), np.diff(tiles.tile_start))
    group, row_tile = np.unique(tile_of[rows], return_inverse=True)
    inputs = _kernel_inputs(texels, position, tree, tiles, options, method, None, known_light, frame.size**2)
    cut = _cuts_of(inputs, texels, tree, tiles, options, method, occluder, vpl_triangle, group)
    starts, stops = [], []
    for g in range(len(group)):
        pruned = cut.nodes[g, :cut.count[g]][cut.kind[g, :cut.count[g]] == CUT_PRUNED]
        starts.append(np.sort(tree.vpl_start[pruned]))
        stops.append(np.sort(tree.vpl_stop[pruned]))
    first = np.r_[0, np.cumsum([len(a) for a in starts])].astype(np.int64)
    skip_start, skip_stop = np.concatenate(starts + [_NONE]), np.concatenate(stops + [_NONE])
    per_row = [np.arange(first[t], first[t + 1]) for t in row_tile]  # each row its tile's ranges
    skip_first = np.r_[0, np.cumsum([len(r) for r in per_row])].astype(np.int64)
    taken = np.concatenate(per_row + [_NONE]).astype(np.int64)
    out = np.zeros(len(rows))
    _, _, params = inputs
    where, normal = tree.position, tree.normal
    vpls = TreeVpls(*(np.ascontiguousarray(c) for c in (*where.T, *normal.T, tree.weight.sum(axis=1), tree.disk)))
    exact_outside(np.asarray(rows, np.int64), position, texels.normal, vpls, params.seed_exponent,
                  skip_start[taken].astype(np.int64), skip_stop[taken].astype(np.int64), skip_first, out)
    return out / frame.size**2


def _traverse_visible(texels, tree, frame, tile_arrays, tree_arrays, params, occluder, vpl_triangle, options, out,
                      bound, unoccluded, error_terms, stats, prune) -> dict:
    """The passes of the visible gather (see the module), group of tiles by group; `prune`:
    blocked nodes pruned from the cuts (prunes)."""
    order, tile_start = tile_arrays.texel_order, tile_arrays.tile_start
    n_tiles = len(tile_start) - 1
    probing = _probing(texels, tree, tile_arrays, occluder, vpl_triangle)
    probes, probe_quantiles, targets = probing.probes, probing.quantiles, probing.targets
    samples = options.visibility_samples
    texel_quantiles = tree.quantile_vpls(samples)
    median_vpls = tree.quantile_vpls(1)
    longest = int(np.diff(tile_start).max())
    # (blocked and lighting_no_probe count the pruned nodes too: the cut's nodes, pruned or not)
    counts = {"cut_nodes": 0, "probed_coarse": 0, "probed_fine": 0, "blocked": 0, "lighting_no_probe": 0, "mixed": 0,
              "mixed_with_texel_rays": 0, "light_texel_pairs": 0, "light_texel_rays": 0,
              "light_pairs_in_too_heavy_groups": 0, "unsampled_light_nodes": 0, "pruned_blocked": 0,
              "pruned_lighting_no_probe": 0}
    parent = tree.parent
    node_size = tree.vpl_stop - tree.vpl_start
    capacity = _CUT_CAPACITY
    calibration = _Calibration()

    def resolve(group, cut_nodes, cut_kind, cut_count, tile_error, known):
        """Rays for these tiles' recorded cuts, then their evaluation with what the rays saw."""
        # One ray from each probe texel of the tile (its centre and its extremes), each to a
        # VPL at its own weight quantile of the node: where all arrive, or none, the whole tile
        # sees all of the node, or none of it. Asked of the nodes' coarse ancestors first.
        pair_row = np.repeat(np.arange(len(group)), cut_count)
        pair_column = np.arange(len(pair_row)) - np.repeat(np.cumsum(cut_count) - cut_count, cut_count)
        pair_node = cut_nodes[pair_row, pair_column].astype(np.int64)
        pair_light, tile_light = _pair_light(group, pair_row, pair_node, tile_arrays, tree_arrays)
        light_share = pair_light / np.maximum(tile_light, 1e-300)  # of its tile's light
        light_pair = pair_light < options.own_probes_share * tile_light
        share = _probe_shares(group, pair_row, pair_node, light_pair, probes, tile_arrays, tree, parent, options,
                              occluder, texels, targets, probe_quantiles, counts, known)
        visible = np.empty(cut_nodes.shape, dtype=np.float32)
        mixed, mixed_row, mixed_start, blocked, dark = probe_verdicts(share, cut_count, visible)
        # Where they differ (-1, mixed), every texel of the tile finds its own share with
        # --visibility-samples rays where the node carries --texel-rays-share of the tile's
        # light or more; with one ray, to the node's median VPL, where it carries less.
        heavy = pair_light[mixed] >= options.texel_rays_share * tile_light[mixed]
        ray_node = pair_node[mixed].copy()  # light nodes share their texels' ray by coarse ancestor
        if options.shared_ray_angle > 0 and (~heavy).any():
            light = np.flatnonzero(~heavy)
            ancestor = np.empty(len(light), dtype=np.int64)
            visibility_ancestors(group[mixed_row[light]], ray_node[light], tile_arrays.centre, tile_arrays.radius,
                                 parent, tree.sphere_centre, tree.sphere_radius, math.tan(options.shared_ray_angle),
                                 ancestor)
            chosen = _within_group_share(mixed_row[light], ancestor, ray_node[light], light_share[mixed][light],
                                         options.shared_ray_group_share)
            counts["light_pairs_in_too_heavy_groups"] += int(((ancestor != ray_node[light]) &
                                                             (chosen == ray_node[light])).sum())
            ray_node[light] = chosen
        texel_masks, texel_square_error, light_rays, shared = _texel_masks(
            texels, order, tile_start, group, mixed_row, mixed_start, pair_node[mixed], ray_node, node_size,
            np.nanmean(share[mixed], axis=1), targets, texel_quantiles, median_vpls, occluder, longest, heavy,
            calibration)
        counts["light_texel_pairs"] += int(np.diff(tile_start)[group[mixed_row[~heavy]]].sum())
        counts["light_texel_rays"] += light_rays
        # the estimate's column: rays of its own, one ray, one shared ray
        kind = np.where(heavy, 0, np.where(shared, 2, 1)).astype(np.uint8)
        # of the cut nodes that light some probe: the others agree on nothing
        agreed_share = agreed_error_share(_varied_nodes(texel_masks, mixed_start, group, tile_start), cut_count - dark)
        evaluate_cut(tile_arrays, tree_arrays, params, group, _chunks(len(group)), cut_nodes, cut_kind, cut_count,
                     visible, mixed_start, texel_masks, texel_square_error, kind, agreed_share, tile_error, out, bound,
                     unoccluded, error_terms)
        calibration.add_agreed(group, pair_row, pair_column, pair_node, visible, agreed_share, order, tile_start,
                               light_share)
        counts["mixed_with_texel_rays"] += int(heavy.sum())
        counts["cut_nodes"] += int(cut_count.sum())
        counts["blocked"] += int(blocked)
        counts["lighting_no_probe"] += int(dark.sum())
        counts["mixed"] += len(mixed)

    first, group_tiles = 0, _FIRST_GROUP_TILES
    while first < n_tiles:
        group = np.arange(first, min(first + group_tiles, n_tiles), dtype=np.int64)
        first += len(group)
        cut, known = _visible_cuts(group, capacity, tile_arrays, tree_arrays, params, stats, options, probing,
                                   len(parent), counts, prune)
        cut_nodes, cut_kind, cut_count, tile_error = cut.nodes, cut.kind, cut.count, cut.error
        # A group's rays and mixed texels grow with its cut nodes, not its tiles: its tiles are
        # resolved in runs of about _GROUP_PAIRS cut nodes (a run of tiles with long cuts, the
        # wheels of a truck after its flat sides, took a group of them to 3.2 GB).
        for a, b in _runs(cut_count, _GROUP_PAIRS):
            resolve(group[a:b], cut_nodes[a:b], cut_kind[a:b], cut_count[a:b], tile_error[a:b], known)
        # The next group: about _GROUP_PAIRS cut nodes, as this one's tiles had them, in rows as
        # long as its longest cut, and no more of them than _CUT_ENTRIES holds.
        capacity = max(_CUT_CAPACITY, int(cut_count.max(initial=0)))
        group_tiles = int(np.clip(min(_GROUP_PAIRS * len(group) / max(cut_count.sum(), 1), _CUT_ENTRIES / capacity),
                                  1, _GROUP_TILES))
    factors = calibration.factors(occluder, texels, targets, tree)
    return {**counts, "probes_per_tile": int(probes.shape[1]), "rays_per_texel_where_mixed": samples,
            "estimate_calibration": factors}


def _node_reach(tree) -> NodeReach:
    """The tree's nodes in world units, for proving a node lights a texel not at all."""
    narrow = tree.cone_angle < 0.5 * math.pi  # wider cones prove nothing (and may have no axis)
    return NodeReach(vpl_start=tree.vpl_start, vpl_stop=tree.vpl_stop, child_start=tree.child_start.astype(np.int64),
                     child_count=tree.child_count.astype(np.int64), parent=tree.parent,
                     box=np.stack([tree.box_min, tree.box_max], axis=1) * tree.frame.size + tree.frame.centre,
                     cone_axis=np.where(narrow[:, None], tree.cone_axis, 0.0),
                     cone_lean=np.where(narrow, 2.0 * np.sin(0.5 * np.minimum(tree.cone_angle, math.pi)), np.inf))


def _texel_ends(texels, order, occluder) -> np.ndarray:
    """(N, 3) float32 the lifted ray ends (Occluder.lifted) of the texels in `order`, every
    texel's row (a round of sparse receivers lifts its own texels alone; the other rows are
    never read)."""
    if len(order) == texels.count:
        return occluder.lifted(texels.position, texels.geometric_normal, texels.texel_triangle)
    ends = np.empty((texels.count, 3), dtype=np.float32)
    ends[order] = occluder.lifted(texels.position[order], texels.geometric_normal[order],
                                  texels.texel_triangle[order])
    return ends


def _runs(counts: np.ndarray, most: int) -> list[tuple[int, int]]:
    """Consecutive runs [a, b) of rows whose counts add up to at most `most` (a row of more, alone)."""
    runs, a, total = [], 0, 0
    for i, count in enumerate(counts.tolist()):
        if i > a and total + count > most:
            runs.append((a, i))
            a, total = i, 0
        total += count
    if a < len(counts):
        runs.append((a, len(counts)))
    return runs


class ProbedNodes(NamedTuple):
    """The probes' answers of (tile, node) pairs asked already: key tile x nodes + node,
    ascending, and _probe's arrays of each."""

    key: np.ndarray  # (C,) int64
    answers: np.ndarray  # (C, 9) float32
    reached: np.ndarray  # (C, 9) bool


_NONE = np.zeros(0, np.int64)


def _prune(group, coarse_cut, probing, n_nodes, counts):
    """The probes' answers of the coarse nodes of the first pass's cuts (CUT_COARSE: what each
    tile sees under --visibility-angle), and which of them to prune from the second pass's:
    where every probe that the node lights finds it blocked, or none is lit. Returns
    (ProbedNodes, the pruned nodes row by row, ascending, (G + 1,) the first of each row's)."""
    cut_nodes, cut_kind, cut_count = coarse_cut.nodes, coarse_cut.kind, coarse_cut.count
    inside = np.arange(cut_nodes.shape[1])[None, :] < cut_count[:, None]
    row, column = np.nonzero(inside & (cut_kind == CUT_COARSE))
    node = cut_nodes[row, column].astype(np.int64)
    order = np.lexsort((node, row))
    row, node = row[order], node[order]
    answers, reached = _probe(group[row], node, probing.probes, probing.occluder, probing.texels, probing.targets,
                              probing.quantiles)
    agree, dark = np.empty(len(node), dtype=bool), np.empty(len(node), dtype=bool)
    coarse_verdicts(answers, agree, dark)
    blocked = agree & ~dark & ~(np.nan_to_num(answers, nan=0.0) > 0).any(axis=1)
    pruned = blocked | dark
    counts["probed_coarse"] += len(node)
    counts["pruned_blocked"] += int(blocked.sum())
    counts["pruned_lighting_no_probe"] += int(dark.sum())
    pruned_start = np.r_[0, np.cumsum(np.bincount(row[pruned], minlength=len(group)))].astype(np.int64)
    key = group[row] * n_nodes + node
    by_key = np.argsort(key, kind="stable")
    return ProbedNodes(key[by_key], answers[by_key], reached[by_key]), node[pruned], pruned_start


def _probe_shares(group, pair_row, pair_node, light_pair, probes, tile_arrays, tree, parent, options, occluder,
                  texels, targets, probe_quantiles, counts, known=None) -> np.ndarray:
    """(P, 9) float32: the answers of each cut node's probes (one ray from each probe texel of
    its tile). Each node's coarse ancestor (kernels.cut_pairs.visibility_ancestors, within
    --visibility-angle of the tile) is probed first, once per tile; where all of the nine it
    lights agree, the node takes the ancestor's answers; where they differ, the node is probed
    itself. NaN where the node lights the probe texel not at all (_probe). light_pair (P,) bool:
    the nodes that carry less than --own-probes-share of their tile's light (_pair_light);
    known (ProbedNodes), where given, the answers of ancestors probed already."""
    tile = group[pair_row]
    ancestor = np.empty(len(pair_node), dtype=np.int64)
    visibility_ancestors(tile, pair_node, tile_arrays.centre, tile_arrays.radius, parent, tree.sphere_centre,
                         tree.sphere_radius, math.tan(options.visibility_angle), ancestor)
    key = tile * len(parent) + ancestor
    coarse, member = np.unique(key, return_inverse=True)
    coarse_node = coarse % len(parent)
    answers, reached = _asked(coarse, known, probes, occluder, texels, targets, probe_quantiles, len(parent), counts)
    share = answers[member]
    # A node takes its ancestor's answers where all those of the nine it lights agree and one
    # of the rays went to one of its own VPLs (a quantile VPL of the ancestor that lights its
    # probe, not a stand-in): a node none of them sampled may be the part they all missed.
    # Where the ancestor lights no probe, neither does the node (its VPLs are some of the
    # ancestor's).
    agree, dark = np.empty(len(coarse), dtype=bool), np.empty(len(coarse), dtype=bool)
    coarse_verdicts(answers, agree, dark)
    sampled = np.empty(len(pair_node), dtype=bool)
    sampled_by_ancestor(member, ancestor, pair_node, reached, probe_quantiles, tree.vpl_start, tree.vpl_stop, sampled)
    below = ancestor != pair_node
    # A node none of the rays went to but this light errs its tile by little even where they all
    # missed it, and probing it costs nine rays and their proofs (FloorTile_Basic, 1024²: 94% of
    # the nodes probed again were such, and 99.2% of those got the ancestor's answer).
    unsampled = agree[member] & ~(sampled | dark[member]) & below
    taken = unsampled & light_pair
    again = (~agree[member] & below) | (unsampled & ~taken)
    if again.any():
        share[again], _ = _probe(tile[again], pair_node[again], probes, occluder, texels, targets, probe_quantiles)
    counts["probed_fine"] += int(again.sum())
    counts["unsampled_light_nodes"] += int(taken.sum())
    return share


def _asked(key, known, probes, occluder, texels, targets, probe_quantiles, n_nodes, counts):
    """_probe's answers of the (tile, node) pairs `key` (tile x n_nodes + node): those `known`
    (ProbedNodes, or None) already has, the others probed now."""
    fresh = np.ones(len(key), dtype=bool)
    answers = np.empty((len(key), probes.shape[1]), dtype=np.float32)
    reached = np.empty((len(key), probes.shape[1]), dtype=bool)
    if known is not None and len(known.key):
        at = np.minimum(np.searchsorted(known.key, key), len(known.key) - 1)
        fresh = known.key[at] != key
        answers[~fresh], reached[~fresh] = known.answers[at[~fresh]], known.reached[at[~fresh]]
    if fresh.any():
        answers[fresh], reached[fresh] = _probe(key[fresh] // n_nodes, key[fresh] % n_nodes, probes, occluder, texels,
                                                targets, probe_quantiles)
    counts["probed_coarse"] += int(fresh.sum())
    return answers, reached


def _probe(tiles, nodes, probes, occluder, texels, targets, probe_quantiles) -> tuple[np.ndarray, np.ndarray]:
    """(n, 9) float32: one ray from each probe texel of tile tiles[i] to node nodes[i]; NaN,
    and no ray, where no VPL of the node lights the probe texel (it has nothing to tell). And
    (n, 9) bool: did the ray go to the probe's quantile VPL itself?"""
    n_probes = probes.shape[1]
    texel = probes[tiles].reshape(-1)
    node = np.repeat(nodes, n_probes)
    column = np.tile(np.arange(n_probes, dtype=np.int64), len(nodes))
    aimed = np.empty(len(texel), dtype=bool)
    share = occluder.visible_share(texel, node, texels, targets, probe_quantiles, column, unlit=np.nan, aimed=aimed)
    return share.reshape(-1, n_probes), aimed.reshape(-1, n_probes)


def _pair_light(group, pair_row, pair_node, tile_arrays, tree_arrays):
    """((P,), (P,)) float64: the light cut node pair_node[i] carries to its tile (tile
    group[pair_row[i]]), and the tile's whole light. A node's light is its weight times the
    gather's term from the tile's centre and axis to its representative; the tile's, all of
    its cut's."""
    light = np.empty(len(pair_node))
    cut_node_light(group[pair_row], pair_node, tile_arrays, tree_arrays, light)
    return light, np.bincount(pair_row, weights=light, minlength=len(group))[pair_row]


def _within_group_share(row, ancestor, own, share, most) -> np.ndarray:
    """The node each light pair's texels cast their ray to: the coarse `ancestor` it shares
    with the tile's (row's) other light pairs under it, while together they carry at most
    `most` of the tile's light; its `own` node where they carry more. One shared answer for
    many nodes errs all of them alike (no averaging over nodes), which shows on coarse
    lightmaps, whose tiles' cuts hold many light nodes. most >= 1: always the ancestor."""
    if len(row) == 0 or most >= 1.0:
        return ancestor
    key = row.astype(np.int64) * (int(ancestor.max()) + 1) + ancestor
    _, group_of = np.unique(key, return_inverse=True)
    together = np.bincount(group_of, weights=share)[group_of]
    return np.where(together <= most, ancestor, own)


def _texel_masks(texels, order, tile_start, group, mixed_row, mixed_start, nodes, ray_node, node_size, probe_arrival,
                 targets, quantiles, median, occluder, longest, heavy, calibration):
    """For each mixed (tile, node) pair (tile group[mixed_row], node `nodes`): (longest,)
    float32 the share of the node each texel of the tile sees, and (alike, float64) the
    model's expected squared error of that share (see the module). A heavy pair's texels cast
    S rays each, to the node's S quantile VPLs: where they disagree, k of n arriving,
    f ~ Beta(k + 1, n - k + 1), p = (k + 1) / (n + 2): (k / n - p)² + p (1 - p) / (n + 3);
    where they agree, the chance that the node is partly blocked all the same, under a prior
    that a share `partial` of the pairs (from how many of the tile's have rays that disagree)
    have f spread evenly over (0, 1) and the rest at 0 or 1 alike,
    (partial / (n + 1)) / ((1 - partial) / 2 + partial / (n + 1)), times the squared error it
    then has, 2 / ((n + 2) (n + 3)) (f ~ Beta(n + 1, 1)). A light pair's texels cast
    one ray each, to the node's median VPL (`median` (M, 1); one VPL for all, so that
    neighbouring texels agree where they see alike), or share one with the tile's other light
    pairs under the same coarse node (ray_node, _shared_rays): its answer misses the texel's
    share f by p (1 - p) squared in expectation, p the share of the tile's texels whose ray
    arrives (for a shared ray at least q (1 - q), q the share of the node's own probes that
    arrived: probe_arrival). Also
    the pairs themselves go to the estimate's calibration: (texel, node, share, model squared
    error, kind: 0 heavy, 2 light, 3 light with a shared ray) per texel and node."""
    masks = np.zeros((len(mixed_row), longest), dtype=np.float32)
    light_rays = 0
    shared = np.zeros(len(mixed_row), dtype=bool)
    square_error = np.zeros((len(mixed_row), longest))
    light = ~heavy
    # Whole tiles at a time (the model counts over a tile's pairs), about _MASK_ENTRIES texel
    # pairs each: their rays and indices take ~80 bytes a pair.
    entries = np.bincount(mixed_row, weights=np.diff(tile_start)[group[mixed_row]], minlength=len(group))
    for a, b in _runs(entries.astype(np.int64), _MASK_ENTRIES):
        pairs = slice(mixed_start[a], mixed_start[b])
        if pairs.start == pairs.stop:
            continue
        texel, node, entry, slot = mixed_pairs(group[mixed_row[pairs]], nodes[pairs], order, tile_start)
        rays = np.ones(len(texel), dtype=np.int64)
        share = np.empty(len(texel), dtype=np.float32)
        many = np.flatnonzero(heavy[pairs][entry])
        counted = np.empty(len(many), dtype=np.int64)
        share[many] = occluder.visible_share(texel[many], node[many], texels, targets, quantiles, rays=counted)
        rays[many] = counted
        one = np.flatnonzero(light[pairs][entry])
        share[one], cast, shared[pairs] = _shared_rays(
            group[mixed_row[pairs]], nodes[pairs], ray_node[pairs], light[pairs], node_size, entry[one], slot[one],
            order, tile_start, occluder, texels, targets, median)
        light_rays += cast
        # A shared ray's answer may be its aim's alone: where it is the same for every texel, the
        # node's own probes (which disagreed) still say how its texels differ.
        least = np.where(shared[pairs], probe_arrival[pairs] * (1.0 - probe_arrival[pairs]), 0.0)
        model = share_models(entry, slot, share, rays, light[pairs], least, probe_arrival[pairs], mixed_row[pairs],
                             len(group), quantiles.shape[1], masks[pairs], square_error[pairs])
        kind = np.where(light[pairs], np.where(shared[pairs], 3, 2), 0)
        calibration.add_mixed(texel, node, share, model, kind, entry, rays)
    return masks, square_error, light_rays, shared


def _shared_rays(entry_tile, entry_node, ray_node, light, size, entry, slot, order, tile_start, occluder, texels,
                 targets, median):
    """The shares of light pairs' texels (pair entry[i], the texel in its tile's place slot[i]):
    one ray per texel for all the light entries of a tile under one coarse node (ray_node,
    where entry_tile says whose tile), to the median VPL of the one of their nodes with the
    most VPLs (entry_node; size (M,) each node's count; the lowest index of equals), where
    the light the probes disagree on lies. (Counts, not weights: a bake with its lights
    scaled must aim alike, and scaled weights that round to a tie need not.)
    Returns (shares, rays cast, (E,) whether each entry's ray was aimed at another node's VPL)."""
    light_entries = np.flatnonzero(light)
    if len(light_entries) == 0:
        return np.zeros(len(entry), dtype=np.float32), 0, np.zeros(len(light), dtype=bool)
    key = entry_tile[light_entries] * np.int64(len(median)) + ray_node[light_entries]
    unique, inverse = np.unique(key, return_inverse=True)
    nodes = entry_node[light_entries]
    by_size = np.lexsort((-nodes, size[nodes], inverse))  # group by group, the largest last
    last = np.r_[np.flatnonzero(np.diff(inverse[by_size])), len(by_size) - 1]
    aim_tile, aim_node = unique // len(median), nodes[by_size[last]]
    shared = np.zeros(len(light), dtype=bool)
    shared[light_entries] = aim_node[inverse] != nodes
    texel, node, _, _ = mixed_pairs(aim_tile, aim_node, order, tile_start)
    answers = occluder.visible_share(texel, node, texels, targets, median, column=np.zeros(len(texel), dtype=np.int64))
    first = np.r_[0, np.cumsum(np.diff(tile_start)[aim_tile])[:-1]].astype(np.int64)
    aim_of_entry = np.full(len(light), -1, dtype=np.int64)
    aim_of_entry[light_entries] = inverse
    return answers[first[aim_of_entry[entry]] + slot], len(texel), shared


class _Calibration:
    """The visibility estimate's model, measured on the bake itself: a random sample of the
    (texel, node) pairs whose share it gave (mixed nodes: the texel's own rays, drawn alike;
    agreed nodes: the probes' verdict, drawn by light), each traced again with CHECK_RAYS rays
    at fresh quantiles of the node. The model's squared errors (mixed) and expected misjudged
    shares (agreed) are scaled so that they add up to what the sample measured."""

    def __init__(self):
        self.rng = np.random.default_rng(0)
        self.texel, self.node, self.share, self.model, self.kind, self.weight = [], [], [], [], [], []

    def _store(self, texel, node, share, model, kind, weight):
        """Pairs to check, each counting `weight` in the factor's sums."""
        for store, values in zip((self.texel, self.node, self.share, self.model), (texel, node, share, model)):
            store.append(np.asarray(values))
        self.kind.append(np.full(len(texel), kind))
        self.weight.append(np.full(len(texel), weight))

    def _keep(self, texel, node, share, model, kind):
        """A uniform draw of _CHECKS_PER_GROUP of these pairs, each counting alike."""
        pick = self.rng.choice(len(texel), min(len(texel), _CHECKS_PER_GROUP), replace=False)
        self._store(texel[pick], node[pick], share[pick], model[pick], kind, 1.0)

    def add_mixed(self, texel, node, share, square_error, entry_kind, entry, rays):
        """Pairs i (texel, node, share, square_error) of the mixed entries entry[i], of kind
        entry_kind[entry[i]]: a sample of each kind (rays of their own, one ray, one shared
        ray), drawn from 32x as many pairs drawn first (a pass over every pair cost more than
        the rest of the bookkeeping), of those that cast rays (rays[i] > 0: a texel no VPL of
        the node lights has nothing to err on)."""
        drawn = np.sort(self.rng.choice(len(texel), min(len(texel), 32 * _CHECKS_PER_GROUP), replace=False))
        drawn = drawn[rays[drawn] > 0]
        kind = entry_kind[entry[drawn]]
        for which in (0, 2, 3):
            rows = drawn[kind == which]
            self._keep(texel[rows], node[rows], share[rows].astype(np.float64), square_error[rows], which)

    def add_agreed(self, group, pair_row, pair_column, pair_node, visible, agreed_share, order, tile_start,
                   light_share):
        """The cut's pairs (row of group, place in the row's cut, node) that the probes agreed
        on: each with a random texel of its tile. A texel's agreed estimate is the factor times
        its nodes' light times the model, so the factor is Σ light |share - truth| / Σ light
        model: pairs are drawn in proportion to light_share (P,) (the node's share of its
        tile's light, _pair_light), each draw counting the group's agreed light over the draws.
        (Drawn alike, the many light nodes, whose misjudged shares weigh little in any texel,
        set the factor for the heavy ones.)"""
        share = visible[pair_row, pair_column]
        agreed = np.flatnonzero((share >= 0) & (share != NO_PROBE_LIT))
        weight = light_share[agreed]
        total = float(weight.sum())
        if not total > 0:  # none agreed, or none carries light
            return
        drawn = agreed[self.rng.choice(len(agreed), min(len(agreed), _CHECKS_PER_GROUP), p=weight / total)]
        rows = pair_row[drawn]
        tile = group[rows]
        count = tile_start[tile + 1] - tile_start[tile]
        texel = order[tile_start[tile] + (self.rng.random(len(tile)) * count).astype(np.int64)]
        self._store(texel, pair_node[drawn], share[drawn].astype(np.float64), agreed_share[rows], 1, total / len(drawn))

    def factors(self, occluder, texels, targets, tree) -> dict:
        kind = np.concatenate(self.kind) if self.kind else np.zeros(0)
        texel, node, share, model, weight = (np.concatenate(v) if v else np.zeros(0) for v in
                                             (self.texel, self.node, self.share, self.model, self.weight))
        truth, rays = np.zeros(len(texel)), np.zeros(len(texel), dtype=np.int64)
        if len(texel):
            truth = occluder.visible_share(texel.astype(np.int64), node.astype(np.int64), texels, targets,
                                           tree.quantile_vpls(CHECK_RAYS, offset=_CHECK_OFFSET), rays=rays)
        lit = rays > 0  # a pair no VPL of the node lights has no light to misjudge: neither sum counts it
        mixed, agreed, single, shared = (kind == 0) & lit, (kind == 1) & lit, (kind == 2) & lit, (kind == 3) & lit

        def factor(measured, which):
            expected = (weight * model)[which].sum()
            return float((weight * measured)[which].sum() / expected) if expected > 0 else 1.0

        return {"pairs_checked": int(lit.sum()), "rays_per_pair": CHECK_RAYS,
                "mixed_factor": factor((share - truth) ** 2, mixed),
                "single_ray_factor": factor((share - truth) ** 2, single),
                "shared_ray_factor": factor((share - truth) ** 2, shared),
                "agreed_factor": factor(np.abs(share - truth), agreed)}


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


def choose_method(texels, position, tree, tiles, frame, options, vpl_count, known_light=None) -> tuple[str, dict]:
    """Cost model: run the tree on a sample of tiles (known_light as traverse's) and compare its
    work with the exact sum's."""
    n_tiles = len(tiles.radius)
    if texels.count < _MIN_TEXELS:
        why = f"only {texels.count} texels: too few to repay the tree's traversal (a small lightmap): exact"
        return "exact", {"chosen": "exact", "why": why, "sampled_tiles": 0}
    rng = np.random.default_rng(0)
    # A 2% sample, at least 16 tiles, and never more than there are (a lightmap of a few
    # thousand texels can hold fewer than 16 tiles of 128).
    sample = np.sort(rng.choice(n_tiles, size=min(n_tiles, max(16, n_tiles // 50)), replace=False))
    _, stats = traverse(texels, position, tree, tiles, frame, options, "tree", tile_subset=sample,
                        known_light=known_light)
    tree_cost = stats["cost_pairs"] / max(stats["texels"], 1)
    exact_cost = float(vpl_count)
    choice = "tree" if tree_cost < 0.5 * exact_cost else "exact"
    why = (f"a sample of {len(sample)} tiles costs {tree_cost:.3g} pair-equivalents per texel with the tree "
           f"against {exact_cost:.3g} exact: {choice}")
    return choice, {"chosen": choice, "why": why, "sampled_tiles": len(sample),
                    "tree_cost_per_texel": tree_cost, "exact_cost_per_texel": exact_cost}


