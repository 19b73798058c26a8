"""The texel tiles' kernels (numba): their sort keys, where each tile starts, and each tile's
bounding sphere, normal cone and thickness, in passes over the texels that hold nothing per
texel beyond the order (a 4096² lightmap's 12.7M texels through numpy's grouped reductions
took 2.3 GB of temporaries).
"""

import math

import numpy as np
from numba import njit, prange

from .tree_build import facing


@njit(parallel=True, cache=True)
def texel_keys(position, normal, bucket_offset, lo, extent, facings):
    """Each texel's normal bucket (the axis direction nearest its normal, + bucket_offset:
    facings x its instance) above bit 32, and below it the Morton code of its cell in a
    1024³ cubic grid over the texels."""
    out = np.empty(position.shape[0], np.int64)
    for i in prange(position.shape[0]):
        bucket = bucket_offset[i] + facing(normal, i)
        code = 0
        for c in range(3):
            cell = min(1023, max(0, int((position[i, c] - lo[c]) / extent * 1023)))
            for bit in range(10):
                code |= ((cell >> bit) & 1) << (3 * bit + c)
        out[i] = np.int64(bucket) << 32 | code
    return out


@njit(parallel=True, cache=True)
def ordered_steps(position, order):
    """(N - 1,) the distance from each texel to the next in `order`."""
    out = np.empty(max(order.shape[0] - 1, 0))
    for i in prange(out.shape[0]):
        a, b = order[i], order[i + 1]
        dx, dy, dz = position[b, 0] - position[a, 0], position[b, 1] - position[a, 1], position[b, 2] - position[a, 2]
        out[i] = math.sqrt(dx * dx + dy * dy + dz * dz)
    return out


@njit(cache=True)
def tile_starts(run_key, tile_texels):
    """(T,) int64 the first texel of every tile: a new tile every tile_texels texels of a run
    of equal run_key (sorted), and wherever the key changes."""
    n = run_key.shape[0]
    starts = np.empty(n, np.int64)
    count, run_start = 0, 0
    for i in range(n):
        if i > 0 and run_key[i] != run_key[i - 1]:
            run_start = i
        if (i - run_start) % tile_texels == 0:
            starts[count] = i
            count += 1
    return starts[:count]


@njit(parallel=True, cache=True)
def tile_shapes(position, normal, order, tile_start, centre, radius, axis, angle, thickness):
    """Per tile t (texels order[tile_start[t]:tile_start[t + 1]], none empty): the centre of
    its bounding box, the largest distance from it, the unit mean normal (zero where the
    normals cancel) with the largest angle of any normal from it (pi where they cancel), and
    the largest |axis . (p - centre)|."""
    for t in prange(tile_start.shape[0] - 1):
        a, b = tile_start[t], tile_start[t + 1]
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        total = np.zeros(3)
        for j in range(a, b):
            i = order[j]
            for c in range(3):
                lo[c] = min(lo[c], position[i, c])
                hi[c] = max(hi[c], position[i, c])
                total[c] += normal[i, c]
        for c in range(3):
            centre[t, c] = 0.5 * (lo[c] + hi[c])
        length = math.sqrt(total[0] * total[0] + total[1] * total[1] + total[2] * total[2])
        ok = length > 1e-12
        for c in range(3):
            axis[t, c] = total[c] / length if ok else 0.0
        far, widest, thick = 0.0, 0.0, 0.0
        for j in range(a, b):
            i = order[j]
            dx, dy, dz = position[i, 0] - centre[t, 0], position[i, 1] - centre[t, 1], position[i, 2] - centre[t, 2]
            far = max(far, math.sqrt(dx * dx + dy * dy + dz * dz))
            along = dx * axis[t, 0] + dy * axis[t, 1] + dz * axis[t, 2]
            thick = max(thick, abs(along))
            cos = normal[i, 0] * axis[t, 0] + normal[i, 1] * axis[t, 1] + normal[i, 2] * axis[t, 2]
            widest = max(widest, math.acos(min(1.0, max(-1.0, cos))))
        radius[t] = far
        angle[t] = widest if ok else math.pi
        thickness[t] = thick


@njit(cache=True)
def tile_least_light(light, order, tile_start, out):
    """out[t]: the least channel sum of light (N, 3) over tile t's texels
    (order[tile_start[t]:tile_start[t + 1]]), 0 for a tile of none."""
    for t in range(out.shape[0]):
        least = math.inf
        for j in range(tile_start[t], tile_start[t + 1]):
            i = order[j]
            least = min(least, light[i, 0] + light[i, 1] + light[i, 2])
        out[t] = least if least < math.inf else 0.0
