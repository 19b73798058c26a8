"""Sparse receivers: which texels a gather computes, and which it interpolates from them.

Light that is smooth across a chart need not be gathered at every texel (lightmapper.h's
interpolation passes). With --sparse-levels L the gather runs in rounds over a hierarchy of
texel grids: first every texel whose row and column are multiples of S = 2^L (the base, all
computed); then, grid by grid, the texels at multiples of S / 2, S / 4, ..., 1 that are not on
the coarser grid. Each of those has two parents on the coarser grid (across an edge of it) or
four (the corners of its cell). It takes its parents' mean where they are its neighbours on
one smooth surface (kernels/receivers.grid_parents) and their light (and unoccluded light)
differs by at most --interpolation-threshold of its mean; otherwise it is gathered in that
level's round. So shadow edges, creases and chart borders are computed texel by texel, and the
flat, evenly lit inside of a chart from one texel in S². Where most of a grid's texels must be
gathered (MOST_GATHERED), the interpolation stops there and every finer texel is gathered.

The interpolation's error is measured, not assumed, grid by grid, before the grid's texels that
could not be interpolated are gathered: blocks of texels around random lit interpolated ones of
the grid are gathered apart, and the report gives the relative error between the interpolated
texels' light and the same texels gathered (each grid's own, and `interpolation_measured` over
the grids whose interpolation stands). Where that exceeds what interpolation_allowed lets
stand, gather.next_round gathers every texel (the first grid: a floor tile's small parts fail
there, after the base's 1/16 of the texels) or the grid's and every finer grid's texels (a
later grid: the coarser ones passed their own checks).
--sparse-levels auto (chosen_sparse_levels) takes AUTO_LEVELS where the gather casts rays and
the charts are wide, else 0.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .gbuffer import TexelGBuffer
from .kernels.receivers import grid_parents, interpolate_level

# Where more than this share of a grid's texels must be gathered, the interpolation stops:
# its texels and every finer grid's are gathered in one round (a gathered texel among
# interpolated ones costs about 3x one of every texel gathered, whose tiles are compact:
# Cornell box, 1024², 50 µs against 15 µs).
MOST_GATHERED = 0.5
# Each grid's interpolation is measured on this many blocks of texels gathered apart, each
# CHECKED_BLOCK texels square around an interpolated texel of the grid: whole blocks, so that they are
# gathered in tiles like any others (scattered texels in one tile see their visibility
# through probes far apart, an error of their own).
CHECKED_BLOCKS = 16
CHECKED_BLOCK = 15
# --sparse-levels auto: these levels, where visibility rays make each gathered texel costly and
# at least AUTO_INTERPOLABLE of the texels of grid 2 (below a base grid of 4) lie on one smooth
# surface with a neighbour on the base grid: wide charts, a level's floors and walls, not a
# prop's many small parts (their texels lie on chart borders; interpolated, they mostly fail
# the first grid's check or stop there, at the cost of the base round: 1.06-1.43x a gather of
# every texel). The share grows with the lightmap's size (the Godot room: 91.1% at 512², 95.3%
# at 1024², 97.4% at 2048²). 0.93 was chosen on the shared real assets baked at 1024² with
# --sparse-levels 2 against 0 (README, "sparse receivers"); it is a predictor of the
# interpolation's worth, not a measure of it: the check stays.
AUTO_LEVELS = 2
AUTO_INTERPOLABLE = 0.93


class ReceiverLevel(NamedTuple):
    """The texels of one grid of the hierarchy (module docstring)."""

    step: int  # the grid's spacing in texels (S for the base)
    texel: np.ndarray  # (n,) int64 rows of the texel G-buffer
    parent: np.ndarray  # (n, 4) int64 rows of each one's parents, all -1 where it must be gathered (the base: all)


def grid_steps(levels: int) -> tuple[int, ...]:
    """The grids of --sparse-levels `levels`, base first: (2^levels, ..., 2, 1); () for 0 (every
    texel gathered in one round)."""
    return tuple(1 << level for level in range(levels, -1, -1)) if levels > 0 else ()


def chosen_sparse_levels(texels: TexelGBuffer, asked: int | str, rays: bool) -> tuple[int, str | None]:
    """The levels a tree gather with --sparse-levels `asked` runs (rays: whether it casts
    visibility rays), and for auto why."""
    if asked != "auto":
        return asked, None
    if not rays:
        return 0, "auto: the gather casts no visibility rays, so every texel gathered costs less than interpolating"
    base = 1 << AUTO_LEVELS
    level = receiver_level(texels, base, base // 2)
    share = float((level.parent[:, 0] >= 0).mean()) if len(level.texel) else 0.0
    verdict = (f"auto: {share:.1%} of grid {base // 2}'s texels lie on one smooth surface with a neighbour on grid "
               f"{base} (auto interpolates from {AUTO_INTERPOLABLE:.0%} on)")
    if share < AUTO_INTERPOLABLE:
        return 0, f"{verdict}: the charts are too small to interpolate across, every texel gathered"
    return AUTO_LEVELS, verdict


def gather_rounds(levels: tuple[int, ...]) -> int:
    """How many rounds a gather over the grids `levels` (grid_steps) takes: every texel at once
    (no grids), or at most the base and, for each finer grid, the check of its interpolated
    texels and its texels that could not be interpolated (where a check measured more than
    interpolation_allowed lets stand, that round gathers every texel, or the grid's and every
    finer grid's, and is the last: gather.next_round)."""
    return 2 * len(levels) - 1 if levels else 1


def most_gather_rounds(asked: int | str) -> int:
    """The most rounds a gather with --sparse-levels `asked` may take (a cluster lays out
    every round's tasks before the gather's plan says how many it takes)."""
    return gather_rounds(grid_steps(AUTO_LEVELS if asked == "auto" else asked))


def texel_grids(texels: TexelGBuffer, base_step: int) -> np.ndarray:
    """(N,) int64 the grid of every texel: the lowest set bit of row | column, at most base_step."""
    either = texels.texel_index[:, 0].astype(np.int64) | texels.texel_index[:, 1].astype(np.int64)
    lowest = either & -either  # 0 for row = column = 0
    lowest[(either == 0) | (lowest > base_step)] = base_step
    return lowest


def receiver_level(texels: TexelGBuffer, base_step: int, step: int) -> ReceiverLevel:
    """The texels of grid `step` in the hierarchy whose base grid is `base_step`, with their
    parents (made when its round begins: a 4096² lightmap's parents take 400 MB)."""
    texel = np.flatnonzero(texel_grids(texels, base_step) == step)
    parent = np.full((len(texel), 4), -1, dtype=np.int64)
    if step < base_step and len(texel):
        rows, columns = texels.texel_index[:, 0], texels.texel_index[:, 1]
        row_of = np.full((texels.height, texels.width), -1, dtype=np.int32)
        row_of[rows, columns] = np.arange(texels.count, dtype=np.int32)
        grid_parents(texel, texels.texel_index, row_of, step, texels.position, texels.normal, texels.instance,
                     _texel_size(texels), parent)
    return ReceiverLevel(step, texel, parent)


def _texel_size(texels: TexelGBuffer) -> float:
    """The side of a texel on the surface (world units): the root of the upper quartile of the
    texels' areas (most texels lie wholly inside a chart, and xatlas gives every chart about
    the same texel density; the quartile skips the part-covered ones on chart borders)."""
    if texels.area is None or not texels.count:
        return 0.0
    return float(np.sqrt(np.quantile(texels.area, 0.75)))


def interpolate(level: ReceiverLevel, light: np.ndarray, bound: np.ndarray, unoccluded: np.ndarray,
                visibility_error: np.ndarray, threshold: float, floor: float,
                known_light: np.ndarray | None = None) -> np.ndarray:
    """Interpolate `level`'s texels in place where their parents allow it (module docstring);
    the arrays are a gather's over every texel, its parents' already known; the threshold is
    of their light plus known_light's (gather.IndirectPlan's, None: nothing). Returns (n,) bool
    which of the level's texels were interpolated (the others are to be gathered)."""
    interpolated = np.zeros(len(level.texel), dtype=np.bool_)
    known = np.zeros((1, 3)) if known_light is None else known_light
    if len(level.texel):
        interpolate_level(level.texel, level.parent, light, bound, unoccluded, visibility_error, float(threshold),
                          float(floor), known, known_light is not None, interpolated)
    return interpolated


def checked_texels(texels: TexelGBuffer, interpolated: np.ndarray) -> np.ndarray:
    """(n,) int64 sorted rows: the texels gathered apart to measure an interpolation, every
    covered texel of CHECKED_BLOCKS blocks around random texels of `interpolated` (N,) bool."""
    chosen = np.flatnonzero(interpolated)
    if len(chosen) > CHECKED_BLOCKS:
        chosen = np.random.default_rng(0).choice(chosen, CHECKED_BLOCKS, replace=False)
    half = CHECKED_BLOCK // 2
    inside = np.zeros((texels.height, texels.width), dtype=bool)
    for row, column in texels.texel_index[chosen].astype(np.int64):
        inside[max(row - half, 0):row + half + 1, max(column - half, 0):column + half + 1] = True
    return np.flatnonzero(inside[texels.texel_index[:, 0], texels.texel_index[:, 1]])


def interpolation_error(interpolated: np.ndarray, gathered: np.ndarray, estimate: np.ndarray, floor: float,
                        stored: np.ndarray | None = None) -> dict:
    """The relative error of the interpolated texels' light (channel sums (n,)) against the
    same texels gathered, relative to the gathered light or the tolerance floor where larger
    (plus `stored` (n,), what the lightmap stores besides, where --tolerance-of lightmap gives
    it: gather.IndirectPlan.known_light), beside the gathered texels' own visibility estimate
    (estimate (n,)) in the same terms."""
    lit = gathered > 0
    scale = np.maximum(gathered[lit], floor)
    relative_to = "each texel's gathered light, or the tree's tolerance floor where that is larger"
    if stored is not None:
        scale = scale + stored[lit]
        relative_to += ", plus the light the lightmap stores besides it"
    relative = np.abs(interpolated[lit] - gathered[lit]) / scale
    if not relative.size:
        return {"texels": 0}
    return {"texels": int(lit.sum()), "against": "the same texels gathered as computed ones are",
            "relative_to": relative_to,
            "rmse_relative": float(np.sqrt(np.mean(relative**2))), "p95_relative": float(np.quantile(relative, 0.95)),
            "max_relative": float(relative.max()),
            "gathered_visibility_estimate_rms_relative": float(np.sqrt(np.mean((estimate[lit] / scale) ** 2)))}


def combined_measurements(measured: list[dict]) -> dict:
    """The interpolation_error of every grid's check as one (each grid's 95th percentile stays
    its own): the root of the mean of their texels' squares, the largest error."""
    measured = [one for one in measured if one.get("texels")]
    if not measured:
        return {"texels": 0}
    texels = sum(one["texels"] for one in measured)

    def root_mean(key):
        return float(np.sqrt(sum(one["texels"] * one[key] ** 2 for one in measured) / texels))

    return {"texels": texels, "grids": len(measured), "against": measured[0]["against"],
            "relative_to": measured[0]["relative_to"], "rmse_relative": root_mean("rmse_relative"),
            "max_relative": max(one["max_relative"] for one in measured),
            "gathered_visibility_estimate_rms_relative": root_mean("gathered_visibility_estimate_rms_relative")}


def interpolation_allowed(measured: dict, tolerance: float) -> bool:
    """Does the interpolation stand? Its measured relative RMSE is at most --tolerance, or at
    most the visibility estimate of the texels it was measured on: the difference between two
    gathers holds their visibility error, which the interpolation then does not add to."""
    if not measured.get("texels"):
        return True
    return measured["rmse_relative"] <= max(tolerance, measured["gathered_visibility_estimate_rms_relative"])
