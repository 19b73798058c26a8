"""Sparse receivers' kernels (numba): each texel's parents on the coarser texel grid, and the
interpolation of a level's texels from them where their light agrees.

A texel at (row, column) belongs to the level of the lowest set bit s of row | column (at most
the base step S; row = column = 0 is the base): its parents are the texels of that level's
coarser grid (multiples of 2s) at ±s, two across an edge of that grid (stored twice, so every
texel has four) or the four corners of its cell.
"""

import math

import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True)
def grid_parents(texel, texel_index, row_of, step, position, normal, instance, texel_size, parent):
    """parent[i] (n, 4): the rows of texel[i]'s parents at ±step (texel_index (N, 2) its
    (row, column); row_of (H, W) int32 the row of every covered texel, -1 elsewhere), or all
    -1 where it cannot be interpolated from them: a parent uncovered or off the image, on
    another instance, facing more than ~25° away, farther than 2 step texel_size, or the
    texel farther than step texel_size / 2 from its parents' mean (a chart's border, a
    crease, a hole between two charts that happen to lie side by side in the atlas)."""
    height, width = row_of.shape
    for i in prange(texel.shape[0]):
        t = texel[i]
        r, c = texel_index[t, 0], texel_index[t, 1]
        across_rows = (r // step) % 2 == 1
        across_columns = (c // step) % 2 == 1
        ok = True
        mx, my, mz = 0.0, 0.0, 0.0
        for k in range(4):
            pr = r + ((k // 2) * 2 - 1) * step if across_rows else r
            pc = c + ((k % 2) * 2 - 1) * step if across_columns else c
            if pr < 0 or pr >= height or pc < 0 or pc >= width or row_of[pr, pc] < 0:
                ok = False
                break
            p = row_of[pr, pc]
            parent[i, k] = p
            dx, dy, dz = position[p, 0] - position[t, 0], position[p, 1] - position[t, 1], position[p, 2] - position[t, 2]
            if (instance[p] != instance[t] or math.sqrt(dx * dx + dy * dy + dz * dz) > 2.0 * step * texel_size
                    or normal[p, 0] * normal[t, 0] + normal[p, 1] * normal[t, 1] + normal[p, 2] * normal[t, 2] < 0.9):
                ok = False
                break
            mx, my, mz = mx + 0.25 * dx, my + 0.25 * dy, mz + 0.25 * dz
        if ok and math.sqrt(mx * mx + my * my + mz * mz) > 0.5 * step * texel_size:
            ok = False
        if not ok:
            for k in range(4):
                parent[i, k] = -1


@njit(parallel=True, cache=True)
def interpolate_level(texel, parent, light, bound, unoccluded, visibility_error, threshold, floor, known, with_known,
                      interpolated):
    """Where texel[i]'s four parents' light (channel sums of light (N, 3)) spreads by at
    most `threshold` of its mean (or of `floor`, where that is larger) plus, with_known, the
    light the lightmap stores there besides (known (N, 3), channels added), and so does their
    unoccluded light (the light the tree's bound is about: a shadow's inside is not smooth
    because its light is all zero), give texel[i] the parents' mean of light, bound,
    unoccluded and visibility_error, and set interpolated[i]; elsewhere (or with a parent of
    -1) leave it to be computed."""
    for i in prange(texel.shape[0]):
        interpolated[i] = False
        if parent[i, 0] < 0:
            continue
        low, high, mean = math.inf, -math.inf, 0.0
        low_unoccluded, high_unoccluded, mean_unoccluded = math.inf, -math.inf, 0.0
        for k in range(4):
            p = parent[i, k]
            value = light[p, 0] + light[p, 1] + light[p, 2]
            low, high, mean = min(low, value), max(high, value), mean + 0.25 * value
            value = unoccluded[p]
            low_unoccluded, high_unoccluded = min(low_unoccluded, value), max(high_unoccluded, value)
            mean_unoccluded += 0.25 * value
        t = texel[i]
        besides = known[t, 0] + known[t, 1] + known[t, 2] if with_known else 0.0
        if (high - low > threshold * (max(mean, floor) + besides)
                or high_unoccluded - low_unoccluded > threshold * (max(mean_unoccluded, floor) + besides)):
            continue
        for c in range(3):
            light[t, c] = 0.0
        bound[t], unoccluded[t], visibility_error[t] = 0.0, 0.0, 0.0
        for k in range(4):
            p = parent[i, k]
            for c in range(3):
                light[t, c] += 0.25 * light[p, c]
            bound[t] += 0.25 * bound[p]
            unoccluded[t] += 0.25 * unoccluded[p]
            visibility_error[t] += 0.25 * visibility_error[p]
        interpolated[i] = True
