"""Stage 6, the second bounce: every texel gathers the light its VPLs reflect (report step 4).

Each lit pixel of every light image is a virtual point light (light_gbuffer.py). Physical mode
(DESIGN.md), receiver p, VPL k with reflected flux Φr,k = albedo_k Φk and patch area A_k:

    E_p = Σ_k Φr,k max(0, cos θc) max(0, cos θp) / (pi (d² + A_k / pi))

Seed mode (the report's equation 1.2): E_p = Σ_l nc_l Σ_pc I_pc cos θp cos θc pc_color /
(1 + d^exp), with I_pc the light arriving at the pixel by equation 1.1 and nc_l = 200 / |Pc_l|
(|Pc_l| the pixels of light l's images that become VPLs: not the guard band, not back
faces, not pixels without flux) unless --nc gives it; the sky's views are one light there.

Methods: `exact` sums precomputed VPL arrays, culled of VPLs that reflect nothing, in a blocked
float32 kernel; `naive` is the report's straightforward double loop over every pixel of every
light image in float64, kept as the reference; `intensity`, `distance` and `tree` traverse the
light trees (light_tree.py, traversal.py), `tree` within a certified error bound, and only they
can cast Embree visibility rays along their cut; `auto` picks tree or exact. Without rays
indirect light passes through walls, as in the report.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .gbuffer import TexelGBuffer
from .kernels.falloff import SEED
from .kernels.gather import BLOCK, gather_naive, gather_physical, gather_seed
from .kernels.tree_build import VplArrays
from .light_gbuffer import LightGBuffers
from .light_tree import LEAF_PIXELS, TILE_TEXELS, TexelTiles, build_light_tree, build_texel_tiles
from .options import BakeOptions
from .receivers import (MOST_GATHERED, checked_texels, chosen_sparse_levels, combined_measurements, gather_rounds,
                        grid_steps, interpolate, interpolation_allowed, interpolation_error, receiver_level,
                        texel_grids)
from .sky_vpls import CELL_PIXELS, merge_sky_vpls, sky_vpl_mask
from .traversal import TreeSums, choose_method, exact_kept, prunes, traverse
from .visibility import decide_indirect_visibility

SEED_NC_PIXELS = 200.0  # the report's captions: nc = |Pc| / 200, read as "divide by |Pc| / 200"


@dataclass(frozen=True)
class SecondBounce:
    """The light one gather brings every covered texel (the second bounce's, or any other
    bounce's), with what is known of its error."""

    irradiance: np.ndarray  # (N, 3) float64, with visibility where rays were cast
    bound: np.ndarray  # (N,) float64 certified bound of the tree's approximation (channel sum; 0: exact)
    unoccluded: np.ndarray  # (N,) float64 channel sum of the unoccluded second bounce the bound is about
    visibility_error: np.ndarray  # (N,) float64 estimated visibility error (channel sum; 0 without rays)
    info: dict  # the report's second_bounce entry


def indirect_light(texels: TexelGBuffer, light_gbuffers: LightGBuffers, lights, options: BakeOptions,
                   bounds: np.ndarray, progress=None, occluder=None, occluder_missing: str | None = None,
                   surface_vpls: "VplSet | None" = None, known_light: np.ndarray | None = None) -> SecondBounce:
    """Second-bounce irradiance of every covered texel, the certified bound of the tree's
    approximation and the estimate of the visibility rays' error (SecondBounce).

    progress, if given, is called with the fraction of texels done (exact method). occluder
    (visibility.Occluder), if given, lets --indirect-visibility cast rays; occluder_missing
    says why there is none. surface_vpls join the light images' VPLs (plan_indirect).
    known_light: (N, 3) the light each texel stores besides this gather's (IndirectPlan.known_light).
    """
    plan = plan_indirect(texels, light_gbuffers, lights, options, bounds, occluder, occluder_missing, surface_vpls,
                         known_light)
    return evaluated(plan, occluder, progress)


def gather_light(texels: TexelGBuffer, vpls: "VplSet", options: BakeOptions, bounds: np.ndarray, progress=None,
                 occluder=None, occluder_missing: str | None = None, what: str = "surface VPLs",
                 known_light: np.ndarray | None = None) -> SecondBounce:
    """The irradiance `vpls` send every covered texel, as indirect_light gathers the second
    bounce's (plan_gather): emitting texels' light, or a later bounce's."""
    return evaluated(plan_gather(texels, vpls, options, bounds, occluder, occluder_missing, what, known_light),
                     occluder, progress)


def evaluated(plan: "IndirectPlan", occluder=None, progress=None) -> SecondBounce:
    """A plan evaluated here, round by round (one part each), with its approximation measured."""
    sums = gather_sums(plan) if plan.levels else None
    parts = [evaluate_indirect(plan, occluder=occluder, progress=progress, into=sums)]
    while not plan.last_round():
        plan = next_round(plan, sums, parts)
        parts = [evaluate_indirect(plan, occluder=occluder, progress=progress, into=sums)]
    return with_measured_approximation(plan, assemble_indirect(plan, parts, sums))


@dataclass(frozen=True)
class IndirectPlan:
    """The second bounce decided but not evaluated: its method and everything evaluating it
    reads. Disjoint parts of its texels (`indirect_parts`) can be evaluated apart, in other
    processes or on other machines, and put together (`assemble_indirect`) into what one
    evaluation gives, bit for bit: a texel's sum depends on its own texel tile (tree methods)
    or on itself alone (exact, naive)."""

    method: str  # naive | exact | intensity | distance | tree; "" where nothing is gathered
    options: BakeOptions
    frame: "_Frame"
    texels: TexelGBuffer
    info: dict  # the report's second_bounce entry so far
    vpls: VplArrays | None = None  # exact: the VPLs that reflect light
    tree: object = None  # tree methods: light_tree.LightTree, its texel tiles, the texels in the frame
    tiles: object = None
    texel_position: np.ndarray | None = None
    occluder: object = None  # with rays: the visibility.Occluder (pickled, its triangles), and the soup
    vpl_triangle: np.ndarray | None = None  # triangle of every tree VPL, in tree order
    naive: tuple = ()  # naive: (light G-buffers, every VPL's weight)
    levels: tuple[int, ...] = ()  # sparse receivers' grid steps, base first (receivers.py); (): every texel at once
    round: int = 0  # the round whose texels `tiles` hold: the base grid's, then a check and a grid's for each finer grid
    receivers: np.ndarray | None = None  # (n,) int64 rows the round gathers (None: every texel)
    checking: bool = False  # the round gathers texels apart to check a grid's interpolation (next_round)
    # tree, --tolerance-of lightmap: (N, 3) float64, the bake's units, the light each texel
    # stores besides this gather's that is known before it (bounces.stored_besides); None: none
    known_light: np.ndarray | None = None

    def last_round(self) -> bool:
        """Is the plan's round its gather's last? Its grids' rounds are over (gather_rounds), or
        it gathers every texel left (the interpolation stopped, or its check failed)."""
        receivers = self.info.get("receivers", {})
        return (self.round + 1 >= gather_rounds(self.levels) or "stopped" in receivers
                or "fallback" in receivers)


class GatherSums(NamedTuple):
    """Every texel's sums across the rounds of a sparse gather (SecondBounce's arrays), and which
    texels were interpolated."""

    light: np.ndarray  # (N, 3) float64
    bound: np.ndarray  # (N,) float64
    unoccluded: np.ndarray  # (N,) float64
    visibility_error: np.ndarray  # (N,) float64
    interpolated: np.ndarray  # (N,) bool


def gather_sums(plan: "IndirectPlan") -> GatherSums:
    """Zero sums for every texel of the plan, for its rounds to fill."""
    n = plan.texels.count
    return GatherSums(np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool))


@dataclass(frozen=True)
class IndirectPart:
    """A part of the second bounce evaluated: texels (n,) int64 rows of the texel G-buffer,
    their irradiance (n, 3), error bounds (n,), unoccluded sums (n,) and estimated visibility
    errors (n,) (SecondBounce's fields), the evaluation's counts. texel None: a round
    evaluated in place, into every texel's sums (GatherSums), which the arrays are."""

    texel: np.ndarray | None
    light: np.ndarray
    bound: np.ndarray
    unoccluded: np.ndarray
    visibility_error: np.ndarray
    stats: dict


@dataclass(frozen=True)
class VplSet:
    """Virtual point lights to gather, whatever made them: the light images' (the second
    bounce), emitting texels (light_gbuffer's units: a cosine emitter of flux pi L_e A), or
    the texels' reflected light after a bounce (albedo x E x A). Physical mode: the gather
    adds Φr cos θc cos θp / (pi (d² + A / pi)) of each (module docstring)."""

    position: np.ndarray  # (K, 3) float64 world
    normal: np.ndarray  # (K, 3) float64 unit
    weight: np.ndarray  # (K, 3) float64 reflected (or emitted) flux Φr, W
    area: np.ndarray  # (K,) float64 patch area A, world units²
    view: np.ndarray  # (K,) int64 which tree it goes in (a light view, or a page of texels)
    pixel: np.ndarray  # (K, 2) int64 (row, col) in that view's image: the tree's quad-tree order
    triangle: np.ndarray  # (K,) int64 soup triangle under it (visibility rays' ends)

    def __len__(self) -> int:
        return len(self.weight)

    def take(self, rows: np.ndarray) -> "VplSet":
        return VplSet(*(np.take(getattr(self, f.name), rows, axis=0) for f in dataclasses.fields(self)))

    def joined(self, other: "VplSet") -> "VplSet":
        return VplSet(*(np.concatenate([getattr(self, f.name), getattr(other, f.name)])
                        for f in dataclasses.fields(self)))


def _reflecting(weight: np.ndarray) -> np.ndarray:
    """(K,) bool: VPLs with light in some channel."""
    return (weight[:, 0] > 0) | (weight[:, 1] > 0) | (weight[:, 2] > 0)


def plan_indirect(texels: TexelGBuffer, light_gbuffers: LightGBuffers, lights, options: BakeOptions,
                  bounds: np.ndarray, occluder=None, occluder_missing: str | None = None,
                  surface_vpls: VplSet | None = None, known_light: np.ndarray | None = None) -> IndirectPlan:
    """Decide the second bounce (method, light trees and texel tiles, visibility) without
    evaluating it; arguments as indirect_light's. surface_vpls, where given, join the light
    images' VPLs: the light emitting surfaces sent that their texels reflect (texel VPLs)."""
    vpls = light_gbuffers.vpls
    all_weight = weight = vpl_weights(light_gbuffers, lights, options)
    reflects = _reflecting(weight)
    info = {
        "method": options.gather,
        "falloff": options.falloff,
        "vpls": int(len(weight)),
        "vpls_used": int(reflects.sum()),
        "vpls_skipped": {"black albedo: reflects nothing": int((~reflects).sum())},
        "pixels_not_vpls": _merged_not_vpls(light_gbuffers),
    }
    keep = np.flatnonzero(reflects)
    triangle = light_gbuffers.triangle[vpls.view, vpls.pixel[:, 0], vpls.pixel[:, 1]]
    light = VplSet(vpls.position, vpls.normal, weight, vpls.area, vpls.view.astype(np.int64),
                   vpls.pixel.astype(np.int64), triangle.astype(np.int64))
    light = light if reflects.all() else light.take(keep)  # in most scenes every VPL reflects
    sky = sky_vpl_mask(light_gbuffers, lights)
    if sky.any() and options.gather != "naive":  # naive sums every pixel of every light image
        sky_views = [light_gbuffers.views[v] for v in np.flatnonzero(sky)]
        cell = CELL_PIXELS * 2 * sky_views[0].half / light_gbuffers.resolution
        others = int((~sky[light.view]).sum())
        merged, count = merge_sky_vpls(light.position, light.normal, light.weight, light.area, light.view, light.pixel,
                                       light.triangle, sky[light.view], cell, bounds[0] - cell)
        light = VplSet(*(np.asarray(a) for a in merged))
        info["sky_vpls"] = {"views": len(sky_views), "vpls": count, "merged_into": len(light) - others,
                            "cell": cell, "how": "the VPLs of every sky view in one cell of this size and facing one "
                                                 "way are one VPL (sky_vpls.py)"}
    naive = (light_gbuffers, all_weight)
    if surface_vpls is not None:
        reflecting = _reflecting(surface_vpls.weight)
        info["surface_vpls"] = {"vpls": len(surface_vpls), "vpls_used": int(reflecting.sum()),
                                "what": "texels reflecting the light emitting surfaces sent them"}
        info["vpls_used"] += int(reflecting.sum())
        light = light.joined(surface_vpls.take(np.flatnonzero(reflecting)))
        naive = ()  # the naive double loop sums light images alone
    return _plan(texels, light, info, options, bounds, occluder, occluder_missing, naive,
                 "no VPL reflects any light (black albedo everywhere it is lit)", known_light)


def plan_gather(texels: TexelGBuffer, vpls: VplSet, options: BakeOptions, bounds: np.ndarray, occluder=None,
                occluder_missing: str | None = None, what: str = "surface VPLs",
                known_light: np.ndarray | None = None) -> IndirectPlan:
    """Decide a gather of `vpls` (emitting texels, or the texels' light after a bounce) as
    plan_indirect decides the second bounce's: the same methods, trees and visibility."""
    reflects = _reflecting(vpls.weight)
    info = {"method": options.gather, "falloff": options.falloff, "vpls": len(vpls),
            "vpls_used": int(reflects.sum()), "vpls_skipped": {"no light to send": int((~reflects).sum())}}
    return _plan(texels, vpls.take(np.flatnonzero(reflects)), info, options, bounds, occluder, occluder_missing,
                 (), f"none of the {what} sends any light", known_light)


def _plan(texels, vpls: VplSet, info, options, bounds, occluder, occluder_missing, naive, nothing,
          known_light=None) -> IndirectPlan:
    """The plan of a gather of `vpls` (all of them with light); naive: the light G-buffers and
    every VPL's weight where the naive double loop can sum them, else () (exact instead);
    known_light as IndirectPlan's, where --tolerance-of lightmap takes it."""
    frame = _Frame.of(bounds, options)
    if options.tolerance_of != "lightmap" or known_light is None or not known_light.any():
        known_light = None
    if not len(vpls):
        info["skipped"] = nothing
        info["pairs_evaluated"] = 0
        return IndirectPlan("", options, frame, texels, info)
    method = options.gather
    if method == "naive" and not naive:
        method = "exact"
        info["naive"] = "the naive double loop sums light images: these VPLs are summed by the exact kernel"
    rays_before = occluder.rays if occluder is not None else 0
    seconds_before = occluder.seconds if occluder is not None else 0.0
    position, normal, weight = vpls.position, vpls.normal, vpls.weight
    vpl_triangle = None  # the soup triangle under each VPL, for rays only
    if occluder is not None and options.indirect_visibility != "none":
        vpl_triangle = vpls.triangle
    use_rays, info["visibility"] = decide_indirect_visibility(
        options, occluder, occluder_missing, (texels.position, texels.geometric_normal, texels.texel_triangle),
        (position, normal, vpl_triangle), weight)
    if use_rays and method == "auto":
        method = "tree"
        info["auto"] = {"chosen": "tree", "why": "visibility casts its rays along the tree's cut"}
    tree = tiles = texel_position = receivers = sparse_why = None
    levels = ()
    if method in ("intensity", "distance", "tree", "auto"):
        texel_position = frame.to_local(texels.position)
        leaf_pixels = options.leaf_pixels or LEAF_PIXELS
        tree = build_light_tree(position, normal, weight, vpls.area, vpls.view, vpls.pixel, frame, leaf_pixels,
                                ray_targets=use_rays)
        # Sparse receivers approximate, as the tree does: the lossless methods gather every texel.
        if method in ("tree", "auto"):
            sparse, sparse_why = chosen_sparse_levels(texels, options.sparse_levels, use_rays)
            levels = grid_steps(sparse)
        receivers = receiver_level(texels, levels[0], levels[0]).texel if levels else None
        tiles = _tiles(texels, texel_position, receivers, options)
        info["tree"] = {"nodes": int(len(tree.vpl_start)), "levels": tree.depth + 1, "leaf_pixels": leaf_pixels,
                        "tiles": int(len(tiles.radius)), "tile_texels": options.tile_texels or TILE_TEXELS,
                        "tolerance_of": _tolerance_of(known_light)}
    if method == "auto":
        method, info["auto"] = choose_method(texels, texel_position, tree, tiles, frame, options, len(vpls),
                                             known_light)
    info["method"] = method
    if method != "tree":  # auto chose the exact sum, which reads no tiles
        levels, receivers = (), None
    if levels:
        info["receivers"] = {"sparse_levels": len(levels) - 1, "base_step": levels[0],
                             "interpolation_threshold": options.interpolation_threshold, "gathered": len(receivers),
                             "interpolated": 0, "interpolation_measured": {"texels": 0},
                             "per_grid": [{"step": levels[0], "texels": len(receivers), "gathered": len(receivers)}]}
        if sparse_why is not None:
            info["receivers"]["why"] = sparse_why
    elif sparse_why is not None and method == "tree":
        info["receivers"] = {"sparse_levels": 0, "why": sparse_why}
    elif options.sparse_levels:
        info["receivers"] = {"sparse_levels": 0, "why": f"{method} gathers every texel"}
    if use_rays:  # the rays that decided; evaluation adds its own
        info["visibility"]["rays"] = occluder.rays - rays_before
        info["visibility"]["ray_seconds"] = round(occluder.seconds - seconds_before, 4)
    if method == "naive":
        info["pairs_evaluated"] = int(texels.count) * int(naive[0].triangle.size)
        return IndirectPlan(method, options, frame, texels, info, naive=naive)
    if method == "exact":
        info["pairs_evaluated"] = int(texels.count) * len(vpls)
        return IndirectPlan(method, options, frame, texels, info, vpls=VplArrays(position, normal, weight, vpls.area))
    return IndirectPlan(method, options, frame, texels, info, tree=tree, tiles=tiles, texel_position=texel_position,
                        occluder=occluder if use_rays else None,
                        vpl_triangle=vpl_triangle[tree.order] if use_rays else None, levels=levels,
                        receivers=receivers, known_light=known_light if method == "tree" else None)


def _tolerance_of(known_light) -> str:
    """What the report says --tolerance is a fraction of."""
    if known_light is None:
        return "each texel's light from this gather"
    return ("each texel's light from this gather plus the light the lightmap stores besides it (direct light, "
            "earlier bounces), the least of a tile's texels' (--tolerance-of lightmap)")


def _tiles(texels: TexelGBuffer, texel_position: np.ndarray, rows: np.ndarray | None, options: BakeOptions):
    """The texel tiles of texels `rows` (None: every texel), their order in rows of the G-buffer."""
    tile_texels = options.tile_texels or TILE_TEXELS
    if rows is None:
        return build_texel_tiles(texel_position, texels.normal, texels.instance, tile_texels)
    if not len(rows):
        return TexelTiles(np.zeros(0, np.int32), np.zeros(1, np.int64), np.zeros((0, 3)), np.zeros(0),
                          np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    tiles = build_texel_tiles(texel_position[rows], texels.normal[rows], texels.instance[rows], tile_texels)
    return dataclasses.replace(tiles, texel_order=rows[tiles.texel_order].astype(np.int32))


def next_round(plan: IndirectPlan, sums: GatherSums, parts: list["IndirectPart"]) -> IndirectPlan:
    """The plan of the round after `plan`'s, whose `parts` are put into `sums` (in place).
    Sparse receivers (receivers.py) take two rounds for every grid after the base: the check of
    the grid's interpolation first (blocks of texels around its interpolated ones, gathered
    apart: receivers.checked_texels), and then, where that measured no more than
    interpolation_allowed lets stand, the grid's texels that could not be interpolated; where
    it measured more, every texel again (the fallback, at the first grid) or the grid's and
    every finer grid's texels (_checked), before the finer grids cost anything. A grid whose
    texels mostly differ from their neighbours stops the interpolation too: it and every finer
    grid are gathered in one round. After the last grid (or a round of every texel left),
    nothing (IndirectPlan.last_round)."""
    info = _merged_info(plan, parts)
    number = plan.round + 1
    rows = np.zeros(0, dtype=np.int64)
    checking = False
    if plan.checking:
        rows = _checked(plan, sums, parts, info)
    else:
        _scatter(sums, parts)
        index = _grid_decided_after(plan.round)
        if index < len(plan.levels) and not plan.last_round():
            rows, checking = _interpolate_grid(plan, sums, info, plan.levels[index])
    tiles = _tiles(plan.texels, plan.texel_position, rows, plan.options) if plan.tiles is not None else None
    return dataclasses.replace(plan, round=number, tiles=tiles, receivers=rows, info=info, checking=checking)


def _grid_decided_after(number: int) -> int:
    """The index in IndirectPlan.levels of the grid whose interpolation is decided after round
    `number` (the base's 0, or a grid's texels), or checked after it (a check): round 2k - 1
    checks grid k, round 2k gathers its texels."""
    return number // 2 + 1


def _interpolate_grid(plan: IndirectPlan, sums: GatherSums, info: dict, step: int) -> tuple[np.ndarray, bool]:
    """Interpolate grid `step`'s texels where their parents allow it (in `sums`): the rows the
    next round gathers, and whether it is the check of the interpolation (else it and every
    finer grid, the interpolation stopped)."""
    level = receiver_level(plan.texels, plan.levels[0], step)
    done = interpolate(level, sums.light, sums.bound, sums.unoccluded, sums.visibility_error,
                       plan.options.interpolation_threshold, info.get("tolerance_floor_irradiance", 0.0),
                       plan.known_light)
    receivers = dict(info["receivers"])
    info["receivers"] = receivers
    receivers["per_grid"] = receivers["per_grid"] + [
        {"step": step, "texels": len(level.texel), "gathered": int(len(level.texel) - done.sum())}]
    if len(level.texel) and 1.0 - done.mean() > MOST_GATHERED:
        this_and_finer = texel_grids(plan.texels, plan.levels[0]) <= step
        return _stopped(sums, receivers, this_and_finer, f"{1.0 - done.mean():.0%} of grid {step}'s texels differ "
                                                         f"from their neighbours"), False
    sums.interpolated[level.texel[done]] = True
    receivers.update(gathered=receivers["gathered"] + int(len(level.texel) - done.sum()),
                     interpolated=receivers["interpolated"] + int(done.sum()))
    on_grid = np.zeros(plan.texels.count, dtype=bool)
    on_grid[level.texel[done]] = True
    lit = on_grid & (sums.unoccluded > 0)  # where there is light to err on (else any)
    return checked_texels(plan.texels, lit if lit.any() else on_grid), True


def _checked(plan: IndirectPlan, sums: GatherSums, parts: list["IndirectPart"], info: dict) -> np.ndarray:
    """After the check of a grid's interpolation (`parts`, gathered apart): its measured error
    in the report, and the rows the next round gathers: the grid's texels not interpolated;
    where the interpolation erred by more than interpolation_allowed lets stand, every texel
    (the first grid checked: the bake is then a gather of every texel's), or this grid's and
    every finer grid's texels (a later one: the coarser grids' interpolation passed its own
    check and stands)."""
    index = _grid_decided_after(plan.round - 1)
    step = plan.levels[index]
    grids = texel_grids(plan.texels, plan.levels[0])
    measured = _interpolation_measured(sums, parts, info.get("tolerance_floor_irradiance", 0.0), grids == step,
                                       plan.known_light)
    receivers = dict(info["receivers"])
    info["receivers"] = receivers
    per_grid = receivers["per_grid"][:-1] + [dict(receivers["per_grid"][-1], interpolation_measured=measured)]
    receivers["per_grid"] = per_grid
    allowed = interpolation_allowed(measured, plan.options.tolerance)
    standing = per_grid if allowed else per_grid[:-1]
    receivers["interpolation_measured"] = combined_measurements([entry["interpolation_measured"] for entry in standing
                                                                 if "interpolation_measured" in entry])
    if allowed:
        return np.flatnonzero((grids == step) & ~sums.interpolated)
    erred = (f"the interpolation of grid {step} erred by {measured['rmse_relative']:.2%} (relative RMSE) on the "
             f"texels checked, above --tolerance {plan.options.tolerance:g} and the gathered texels' visibility "
             f"estimate ({measured['gathered_visibility_estimate_rms_relative']:.2%} RMS)")
    if index > 1:
        return _stopped(sums, receivers, grids <= step, erred)
    sums.interpolated[:] = False
    per_grid[-1] = dict(per_grid[-1], gathered=per_grid[-1]["texels"])
    receivers.update(gathered=plan.texels.count, interpolated=0, fallback=f"{erred}: every texel gathered")
    return np.arange(plan.texels.count, dtype=np.int64)


def _stopped(sums: GatherSums, receivers: dict, this_and_finer: np.ndarray, why: str) -> np.ndarray:
    """Stop the interpolation at a grid (receivers: the report's entry, updated): the rows of its
    texels and every finer grid's (`this_and_finer` (N,) bool), all gathered in the next round."""
    sums.interpolated[this_and_finer] = False
    interpolated = int(sums.interpolated.sum())
    receivers["per_grid"][-1] = dict(receivers["per_grid"][-1], gathered=receivers["per_grid"][-1]["texels"])
    receivers.update(gathered=len(this_and_finer) - interpolated, interpolated=interpolated,
                     stopped=f"{why}: it and every finer grid gathered")
    return np.flatnonzero(this_and_finer)


def _interpolation_measured(sums: GatherSums, parts: list["IndirectPart"], floor: float, on_grid: np.ndarray,
                            known_light: np.ndarray | None = None) -> dict:
    """The interpolated texels on the grid `on_grid` (N,) bool against the same texels gathered
    in the check's `parts`, relative to their light plus known_light's (IndirectPlan's)."""
    checked = [part for part in parts if part.texel is not None and len(part.texel)]
    rows = np.concatenate([part.texel for part in checked]) if checked else np.zeros(0, np.int64)
    gathered = np.concatenate([part.light.sum(axis=1) for part in checked]) if checked else np.zeros(0)
    estimate = np.concatenate([part.visibility_error for part in checked]) if checked else np.zeros(0)
    was = sums.interpolated[rows] & on_grid[rows]
    stored = None if known_light is None else known_light[rows[was]].sum(axis=1)
    return interpolation_error(sums.light[rows[was]].sum(axis=1), gathered[was], estimate[was], floor, stored)


def _scatter(sums: GatherSums, parts: list["IndirectPart"]) -> None:
    """Put parts evaluated apart (not in place) into every texel's sums."""
    for part in parts:
        if part.texel is None:
            continue
        sums.light[part.texel] = part.light
        sums.bound[part.texel] = part.bound
        sums.unoccluded[part.texel] = part.unoccluded
        sums.visibility_error[part.texel] = part.visibility_error


def indirect_parts(plan: IndirectPlan, count: int) -> list[np.ndarray]:
    """At most `count` disjoint parts of the plan's round, together all of it: texel tiles
    (tree methods; dealt round-robin, so each part has tiles from everywhere and about the
    same cost) or runs of texels (exact, naive)."""
    if plan.tiles is not None:
        tiles = len(plan.tiles.radius)
        return [np.arange(first, tiles, count, dtype=np.int64) for first in range(min(count, tiles))]
    texels = plan.texels.count if plan.receivers is None else len(plan.receivers)
    edges = np.linspace(0, texels, min(count, texels) + 1).astype(np.int64)
    return [np.arange(a, b, dtype=np.int64) for a, b in zip(edges[:-1], edges[1:])]


def evaluate_indirect(plan: IndirectPlan, part: np.ndarray | None = None, occluder=None, progress=None,
                      into: GatherSums | None = None) -> IndirectPart:
    """Evaluate the plan's round over one of `indirect_parts` (None: all of it); rays go through
    `occluder`, or the plan's (its copy where the plan was sent to another process). With
    `into` (every texel's sums), a whole round of grid texels is written there in place (the
    part says so: texel None)."""
    texels, options, frame = plan.texels, plan.options, plan.frame
    if plan.receivers is not None and not len(plan.receivers):
        return IndirectPart(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0), {})
    if plan.method in ("", "naive", "exact"):
        texel = np.arange(texels.count, dtype=np.int64) if part is None else part
        out = np.zeros((len(texel), 3))
        if plan.method == "naive":
            light_gbuffers, all_weight = plan.naive
            _naive(texels.position[texel], texels.normal[texel], light_gbuffers, all_weight, options, out)
        elif plan.method == "exact":
            _exact(texels.position[texel], texels.normal[texel], *plan.vpls, options, frame, out, progress)
        return IndirectPart(texel, out, np.zeros(len(texel)), out.sum(axis=1), np.zeros(len(texel)), {})
    occluder = (occluder or plan.occluder) if plan.occluder is not None else None
    rays_before = occluder.rays if occluder is not None else 0
    seconds_before = occluder.seconds if occluder is not None else 0.0
    in_place = into is not None and part is None and not plan.checking
    sums, stats = traverse(texels, plan.texel_position, plan.tree, plan.tiles, frame, options, plan.method,
                           tile_subset=part, occluder=occluder, vpl_triangle=plan.vpl_triangle,
                           into=into if in_place else None, prune=_prunes(plan), known_light=plan.known_light)
    if occluder is not None:
        stats["visibility"] = dict(stats.get("visibility", {}), rays=occluder.rays - rays_before,
                                   ray_seconds=round(occluder.seconds - seconds_before, 4))
    if in_place:
        return IndirectPart(None, into.light, into.bound, into.unoccluded, into.visibility_error, stats)
    texel = np.arange(texels.count, dtype=np.int64)
    if part is not None or plan.receivers is not None:
        texel = plan.tiles.texels_of(part).astype(np.int64)
        sums = TreeSums(*(values[texel] for values in sums))
    return IndirectPart(texel, sums.light, sums.bound, sums.unoccluded, sums.visibility_error, stats)


def assemble_indirect(plan: IndirectPlan, parts: list[IndirectPart], sums: GatherSums | None = None) -> SecondBounce:
    """The SecondBounce of the plan's last round, evaluated in `parts`, and of the rounds
    before it, whose `sums` next_round filled (None: the plan gathered every texel in one
    round). One part of every texel in order (an evaluation here) hands over its arrays as
    they are, uncopied; so do the sums."""
    count = plan.texels.count
    info = _merged_info(plan, parts)
    if sums is not None:
        _scatter(sums, parts)
        out, error_bound, unoccluded, visibility_error = sums.light, sums.bound, sums.unoccluded, sums.visibility_error
    elif len(parts) == 1 and parts[0].texel is not None and np.array_equal(parts[0].texel, np.arange(count)):
        out, error_bound = parts[0].light, parts[0].bound
        unoccluded, visibility_error = parts[0].unoccluded, parts[0].visibility_error
    else:
        out = np.zeros((count, 3))
        error_bound, unoccluded, visibility_error = np.zeros(count), np.zeros(count), np.zeros(count)
        _scatter(GatherSums(out, error_bound, unoccluded, visibility_error, None), parts)
    if not np.all(np.isfinite(out)):
        raise FloatingPointError("the gather produced NaN or Inf")  # a bug, never an input
    return SecondBounce(out, error_bound, unoccluded, visibility_error, info)


def _merged_info(plan: IndirectPlan, parts: list[IndirectPart]) -> dict:
    """The plan's report entry with its parts' counts added."""
    info = dict(plan.info)
    if "visibility" in info:
        info["visibility"] = dict(info["visibility"])
    calibrations = []
    for part in parts:
        for key, value in part.stats.items():
            if key == "visibility":
                for name, number in value.items():
                    if name == "estimate_calibration":  # each part calibrates on its own tiles
                        calibrations.append(number)
                        continue
                    info["visibility"][name] = _added(name, info["visibility"].get(name), number)
            else:
                info[key] = _added(key, info.get(key), value)
    if calibrations:
        before = info["visibility"].get("estimate_calibration")  # an earlier round's
        calibrations = ([] if before is None else [before] if isinstance(before, dict) else list(before)) + calibrations
        info["visibility"]["estimate_calibration"] = calibrations[0] if len(calibrations) == 1 else calibrations
    if "ray_seconds" in info.get("visibility", {}):
        info["visibility"]["ray_seconds"] = round(info["visibility"]["ray_seconds"], 4)
    return info


# Texels on which a tree gather's approximation is measured against the exact sum.
MEASURED_TEXELS = 256


def with_measured_approximation(plan: IndirectPlan, second: SecondBounce) -> SecondBounce:
    """`second` with its report's approximation_measured, for tree methods: the tree gather's
    unoccluded sum against the exact sum over every VPL (with rays, every VPL but those of
    the nodes pruned from the texel's tile as blocked), on MEASURED_TEXELS random texels with
    light, relative errors: what its certified bound is a worst case of."""
    if plan.tree is None:
        return second
    unoccluded = second.unoccluded
    rows = np.flatnonzero(unoccluded > 0)
    rows = np.sort(np.random.default_rng(0).choice(rows, min(MEASURED_TEXELS, len(rows)), replace=False))
    measured = {"texels": 0}
    if len(rows):
        against = "the exact sum over every VPL, without visibility"
        if _prunes(plan):
            value = exact_kept(plan.texels, plan.texel_position, plan.tree, plan.tiles, plan.frame, plan.options,
                               plan.method, plan.occluder, plan.vpl_triangle, rows, plan.known_light)
            against = ("the exact sum over every VPL but those of the nodes pruned from the texel's tile as "
                       "blocked (second_bounce.visibility.pruned_*), without visibility")
        else:
            source = plan.tree.source
            exact = np.zeros((len(rows), 3))
            _exact(plan.texels.position[rows], plan.texels.normal[rows], source.position, source.normal,
                   source.weight, source.area, plan.options, plan.frame, exact)
            value = exact.sum(axis=1)
        lit = value > 0
        # Relative to the tree's tolerance floor where a texel is darker (the tree holds those
        # to the floor, not to their own value: a texel at 1e-12 would say nothing else).
        floor = second.info.get("tolerance_floor_irradiance", 0.0)
        relative = np.abs(unoccluded[rows][lit] - value[lit]) / np.maximum(value[lit], floor)
        measured = {"texels": int(lit.sum()), "against": against,
                    "relative_to": "each texel's exact sum, or the tree's tolerance floor where that is larger",
                    "texels_below_floor": int((value[lit] < floor).sum()),
                    "rmse_relative": float(np.sqrt(np.mean(relative**2))) if lit.any() else 0.0,
                    "max_relative": float(relative.max()) if lit.any() else 0.0}
        if plan.known_light is not None and lit.any():  # what --tolerance is of (--tolerance-of lightmap)
            stored = (np.abs(unoccluded[rows][lit] - value[lit])
                      / np.maximum(value[lit] + plan.known_light[rows][lit].sum(axis=1), floor))
            measured["of_stored_light"] = {
                "relative_to": "each texel's exact sum plus the light the lightmap stores besides it, or the "
                               "tree's tolerance floor where that is larger",
                "rmse_relative": float(np.sqrt(np.mean(stored**2))), "max_relative": float(stored.max())}
    second.info["approximation_measured"] = measured
    return second


def _prunes(plan: IndirectPlan) -> bool:
    """Does the plan's round prune blocked nodes from its cuts (traversal.prunes)? Only a round
    of every texel: sparse receivers' rounds of some of them do not (the unoccluded light their
    interpolation reads is of every node), and the round that gathers every texel again after
    them (second_bounce.receivers.fallback) gives what a bake of every texel gives."""
    every = plan.receivers is None or len(plan.receivers) == plan.texels.count
    return plan.occluder is not None and every and prunes(plan.options, plan.method)


# What traverse() reports that is a setting, the same in every part, not a count.
_SAME_IN_EVERY_PART = ("probes_per_tile", "rays_per_texel_where_mixed", "tolerance_floor_irradiance")


def _added(name, total, value):
    """A count of the parts so far plus the next part's; descriptions and settings stay."""
    if total is None or isinstance(value, str) or name in _SAME_IN_EVERY_PART:
        return value
    return total + value


@dataclass(frozen=True)
class _Frame:
    """The gather's coordinates: centred on the scene and, in physical mode (scale-free),
    divided by its size L; irradiance computed there is scaled back by 1 / L²."""

    centre: np.ndarray
    size: float

    @staticmethod
    def of(bounds, options) -> "_Frame":
        size = max(float(np.linalg.norm(bounds[1] - bounds[0])), 1e-300) if options.falloff == "physical" else 1.0
        return _Frame(0.5 * (bounds[0] + bounds[1]), size)

    def to_local(self, position):
        return (position - self.centre) / self.size

    def disk(self, area):
        """The disk term a = A / pi of patch area A, in local units (the form factor's d² + a)."""
        return area / (math.pi * self.size * self.size)


def vpl_weights(light_gbuffers: LightGBuffers, lights, options: BakeOptions) -> np.ndarray:
    """(K, 3) float64 per VPL: reflected flux albedo * Φ (physical) or I_pc pc_color nc (seed)."""
    vpls = light_gbuffers.vpls
    if options.falloff == "physical":
        return vpls.albedo * vpls.flux
    light_of_view = np.array([view.light for view in light_gbuffers.views], dtype=np.int64)
    light_index = light_of_view[vpls.view] if len(vpls.view) else np.zeros(0, np.int64)
    weight = np.zeros((len(vpls.view), 3))
    wholes: dict = {}  # a light, or the whole its views make up (the sky): normalized once
    for index, light in enumerate(lights):
        wholes.setdefault(light.part_of or index, []).append(index)
    for members in wholes.values():
        pc = int(np.isin(light_index, members).sum())  # |Pc|: the light's pixels that are VPLs
        if not pc:
            continue
        nc = options.nc if options.nc is not None else SEED_NC_PIXELS / pc
        for index in members:
            rows = light_index == index
            intensity = seed_direct(lights[index], vpls.position[rows], vpls.normal[rows], options.exp)
            if vpls.transmitted is not None:  # through the see-through surfaces in front of it
                intensity *= vpls.transmitted[rows, None]
            weight[rows] = intensity * vpls.albedo[rows] * nc
    return weight


def seed_direct(light, position: np.ndarray, normal: np.ndarray, exponent: float) -> np.ndarray:
    """The report's equation 1.1 for one light, unshadowed: I_l f(N_p, L) / (1 + d^exp). (n, 3)

    f is the clamped cosine between the normal and the direction to the light. A spot keeps
    its cone (KHR_lights_punctual); a directional light has no distance and no falloff.
    """
    if light.kind == "directional":
        cos = np.clip(normal @ -light.direction, 0.0, None)
        return cos[:, None] * light.radiant[None, :]
    offset = light.position - position
    d = np.linalg.norm(offset, axis=1)
    to_light = offset / np.maximum(d, 1e-300)[:, None]
    cos = np.clip(np.einsum("nc,nc->n", normal, to_light), 0.0, None)
    falloff = light.falloff(d, -to_light @ light.direction, SEED, exponent)
    return (cos * falloff)[:, None] * light.radiant[None, :]


def _exact(receiver_position, receiver_normal, position, normal, weight, area, options, frame, out,
           progress=None) -> None:
    """Blocked float32 gather over the VPLs that reflect light."""
    args = (receiver_position, receiver_normal, position, normal, weight)
    if options.falloff == "physical":
        out += gather_exact_physical(*args, area, frame.centre, frame.size, progress)
    else:
        out += gather_exact_seed(*args, options.exp, frame.centre, progress)


def _in_chunks(kernel, receivers, emitters, out, progress) -> None:
    """Run `kernel` over slices of the receivers so progress can be told between them."""
    n = len(out)
    chunks = 1 if progress is None else int(np.clip(n // 8192, 1, 100))
    edges = np.linspace(0, n, chunks + 1).astype(np.int64)
    for i in range(chunks):
        a, b = edges[i], edges[i + 1]
        kernel(*(r[a:b] for r in receivers), *emitters, out[a:b])
        if progress is not None:
            progress(b / n)


def gather_exact_physical(receiver_position, receiver_normal, vpl_position, vpl_normal, vpl_weight,
                          vpl_area, centre, size, progress=None) -> np.ndarray:
    """(N, 3) float64 Σ_k w_k max(0, cos θc) max(0, cos θp) / (pi (d² + A_k / pi)), exact kernel.

    Positions (N, 3) / (K, 3) world, normals unit, weights (K, 3) reflected flux, areas (K,).
    Physical mode is scale-free: coordinates are centred on `centre` and divided by `size`
    (the scene's), so float32 carries the same relative precision at every scale; E scales
    back by 1 / size².
    """
    padded = -len(vpl_position) % BLOCK  # zero-weight VPLs round the count up to whole blocks
    receivers = _soa_split((receiver_position - centre) / size) + _soa(receiver_normal)
    emitters = (_soa_split((vpl_position - centre) / size, padded) + _soa(vpl_normal, padded)
                + _soa(vpl_weight, padded))
    out = np.zeros((len(receiver_position), 3))
    disk = _pad(vpl_area / (math.pi * size * size), padded)  # a = A / pi, local units
    _in_chunks(gather_physical, receivers, emitters + (disk,), out, progress)
    return out / (size * size)


def gather_exact_seed(receiver_position, receiver_normal, vpl_position, vpl_normal, vpl_weight,
                      exponent, centre, progress=None) -> np.ndarray:
    """(N, 3) float64 Σ_k w_k max(0, cos θp) max(0, cos θc) / (1 + d^exp), exact kernel.

    The report's falloff is not scale-free, so coordinates are only centred, not scaled.
    """
    padded = -len(vpl_position) % BLOCK
    receivers = _soa_split(receiver_position - centre) + _soa(receiver_normal)
    emitters = _soa_split(vpl_position - centre, padded) + _soa(vpl_normal, padded) + _soa(vpl_weight, padded)
    out = np.zeros((len(receiver_position), 3))
    _in_chunks(gather_seed, receivers, emitters + (np.array([0.5 * exponent], dtype=np.float32),), out, progress)
    return out


def _naive(receiver_position, receiver_normal, light_gbuffers, weight, options, out) -> None:
    """The plain double loop over every pixel of every light image, in float64."""
    vpls = light_gbuffers.vpls
    shape = light_gbuffers.triangle.shape
    rows, cols = vpls.pixel[:, 0], vpls.pixel[:, 1]
    pixel_normal = np.zeros(shape + (3,))
    pixel_weight = np.zeros(shape + (3,))
    pixel_area = np.zeros(shape)
    pixel_normal[vpls.view, rows, cols] = vpls.normal
    pixel_weight[vpls.view, rows, cols] = weight
    pixel_area[vpls.view, rows, cols] = vpls.area
    gather_naive(
        receiver_position, receiver_normal, *light_gbuffers.view_arrays(), light_gbuffers.distance, pixel_normal,
        pixel_weight, pixel_area,
        float(options.exp) if options.falloff == "seed" else 0.0,
        out,
    )


def _merged_not_vpls(light_gbuffers: LightGBuffers) -> dict:
    merged: dict[str, int] = {}
    for info in light_gbuffers.per_light:
        for reason, n in info["pixels_not_vpls"].items():
            merged[reason] = merged.get(reason, 0) + n
    return merged


def _pad(values: np.ndarray, extra: int) -> np.ndarray:
    return np.ascontiguousarray(np.concatenate([values, np.zeros(extra)]), dtype=np.float32)


def _soa_split(values: np.ndarray, extra: int = 0) -> tuple[np.ndarray, ...]:
    """(n, 3) float64 positions to float32 columns: x, y, z high parts, then their remainders."""
    high = values.astype(np.float32)
    low = (values - high.astype(np.float64)).astype(np.float32)
    return _soa(high.astype(np.float64), extra) + _soa(low.astype(np.float64), extra)


def _soa(values: np.ndarray, extra: int = 0) -> tuple[np.ndarray, ...]:
    """(n, c) float64 rows to c contiguous float32 columns, each padded with `extra` zeros."""
    return tuple(_pad(values[:, c], extra) for c in range(values.shape[1]))
