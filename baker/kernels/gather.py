"""The second-bounce gather: every receiver texel sums over every VPL (numba kernels).

Physical mode (DESIGN.md), VPL k with reflected flux Φr,k, patch area A_k, at distance d:
    E_p += Φr,k * max(0, cos θc) * max(0, cos θp) / (pi * (d² + A_k / pi))
With the unnormalized cosines c_p = n_p·(x_k - p) and c_c = -n_k·(x_k - p) (each d times the
true cosine) the term is Φr,k c_p c_c / (pi d² (d² + a_k)), a_k = A_k / pi: one division, no
square root. The disk term keeps it finite as d -> 0 (at most Φr,k / A_k).

Seed mode (report equation 1.2), VPL weight w_k = I_pc * pc_color * nc:
    E_p += w_k * max(0, cos θp) * max(0, cos θc) / (1 + d^exp)

Physical and seed mode have a kernel each, although their loops match line for line: a mode
switch inside the inner loop cost 8% of the speed in a side-by-side run. The exact kernels
take float32 structure-of-arrays, coordinates already centred and divided
by the scene size so that float32 is equally precise at every scale; terms are summed in
float32 over blocks of BLOCK VPLs (vectorized) and the block sums in float64, so a texel's
error stays near float32 rounding of one block however many VPLs there are. The VPL arrays'
length must be a multiple of BLOCK: the caller pads them with zero-weight VPLs. The naive kernel
is the plain double loop in float64 over every pixel of every light image, turning depth into
position for every pair: the reference the exact kernel is checked against.
"""

import math

import numpy as np
from numba import njit, prange

BLOCK = 128
_INV_PI = 1.0 / math.pi


@njit(parallel=True, fastmath=True, cache=True)
def gather_physical(rx, ry, rz, rnx, rny, rnz, vx, vy, vz, vnx, vny, vnz, wr, wg, wb, va, out):
    """out[i] += sum_k of the physical term; all inputs float32 (N,) or (K,), out (N, 3) float64.

    Coordinates in scene units divided by the scene size L (so out is E * L²).
    """
    n = rx.shape[0]
    k = vx.shape[0]
    zero = np.float32(0.0)
    tiny = np.float32(1e-30)
    for i in prange(n):
        px, py, pz = rx[i], ry[i], rz[i]
        nx, ny, nz = rnx[i], rny[i], rnz[i]
        acc_r = 0.0
        acc_g = 0.0
        acc_b = 0.0
        for block in range(k // BLOCK):
            base = block * BLOCK
            br = zero
            bg = zero
            bb = zero
            for jj in range(BLOCK):  # a constant trip count: LLVM vectorizes this loop
                j = base + jj
                dx = vx[j] - px
                dy = vy[j] - py
                dz = vz[j] - pz
                d2 = dx * dx + dy * dy + dz * dz
                cp = max(nx * dx + ny * dy + nz * dz, zero)
                cc = max(-(vnx[j] * dx + vny[j] * dy + vnz[j] * dz), zero)
                t = cp * cc / (d2 * (d2 + va[j]) + tiny)
                br += wr[j] * t
                bg += wg[j] * t
                bb += wb[j] * t
            acc_r += br
            acc_g += bg
            acc_b += bb
        out[i, 0] += acc_r * _INV_PI
        out[i, 1] += acc_g * _INV_PI
        out[i, 2] += acc_b * _INV_PI


@njit(parallel=True, fastmath=True, cache=True)
def gather_seed(rx, ry, rz, rnx, rny, rnz, vx, vy, vz, vnx, vny, vnz, wr, wg, wb, exponent, out):
    """out[i] += sum_k w_k max(0, cos θp) max(0, cos θc) / (1 + d^exp); float32 in, float64 out.

    Coordinates in scene units (the report's falloff is not scale-free: no normalization).
    """
    n = rx.shape[0]
    k = vx.shape[0]
    zero = np.float32(0.0)
    one = np.float32(1.0)
    half_exp = np.float32(0.5 * exponent)
    tiny = np.float32(1e-30)
    for i in prange(n):
        px, py, pz = rx[i], ry[i], rz[i]
        nx, ny, nz = rnx[i], rny[i], rnz[i]
        acc_r = 0.0
        acc_g = 0.0
        acc_b = 0.0
        for block in range(k // BLOCK):
            base = block * BLOCK
            br = zero
            bg = zero
            bb = zero
            for jj in range(BLOCK):  # a constant trip count: LLVM vectorizes this loop
                j = base + jj
                dx = vx[j] - px
                dy = vy[j] - py
                dz = vz[j] - pz
                d2 = dx * dx + dy * dy + dz * dz
                cp = max(nx * dx + ny * dy + nz * dz, zero)
                cc = max(-(vnx[j] * dx + vny[j] * dy + vnz[j] * dz), zero)
                # cos θp cos θc = cp cc / d²; d^exp = (d²)^(exp/2)
                t = cp * cc / ((d2 + tiny) * (one + d2**half_exp))
                br += wr[j] * t
                bg += wg[j] * t
                bb += wb[j] * t
            acc_r += br
            acc_g += bg
            acc_b += bb
        out[i, 0] += acc_r
        out[i, 1] += acc_g
        out[i, 2] += acc_b


@njit(parallel=True, cache=True)
def gather_naive(position, normal, projection, origin, right, up, forward, half,
                 depth, pixel_normal, weight, area, seed_exponent, out):
    """The report's naive gather, in float64: for every receiver, every pixel of every view.

    position, normal (N, 3) receivers; views as in light_raster; per pixel (V, R, R):
    depth (inf where nothing is seen), pixel_normal (.., 3), weight (.., 3) the reflected
    flux (physical) or seed weight, area the patch area. seed_exponent <= 0: physical mode.
    A pixel's position is recomputed from its depth for every pair, as the report's naive
    version does; pixels of zero weight are visited and skipped.
    """
    n = position.shape[0]
    views, res = depth.shape[0], depth.shape[1]
    for i in prange(n):
        px, py, pz = position[i, 0], position[i, 1], position[i, 2]
        nx, ny, nz = normal[i, 0], normal[i, 1], normal[i, 2]
        e0 = 0.0
        e1 = 0.0
        e2 = 0.0
        for v in range(views):
            pixel = 2.0 * half[v] / res
            for row in range(res):
                b = half[v] - (row + 0.5) * pixel
                for col in range(res):
                    w0, w1, w2 = weight[v, row, col, 0], weight[v, row, col, 1], weight[v, row, col, 2]
                    if w0 == 0.0 and w1 == 0.0 and w2 == 0.0:
                        continue
                    a = (col + 0.5) * pixel - half[v]
                    t = depth[v, row, col]
                    if projection[v] == 0:  # perspective: along the normalized pixel ray
                        rx = forward[v, 0] + a * right[v, 0] + b * up[v, 0]
                        ry = forward[v, 1] + a * right[v, 1] + b * up[v, 1]
                        rz = forward[v, 2] + a * right[v, 2] + b * up[v, 2]
                        length = math.sqrt(rx * rx + ry * ry + rz * rz)
                        qx = origin[v, 0] + rx / length * t
                        qy = origin[v, 1] + ry / length * t
                        qz = origin[v, 2] + rz / length * t
                    else:  # orthographic: from the pixel on the image plane
                        qx = origin[v, 0] + a * right[v, 0] + b * up[v, 0] + forward[v, 0] * t
                        qy = origin[v, 1] + a * right[v, 1] + b * up[v, 1] + forward[v, 1] * t
                        qz = origin[v, 2] + a * right[v, 2] + b * up[v, 2] + forward[v, 2] * t
                    dx, dy, dz = qx - px, qy - py, qz - pz
                    d2 = dx * dx + dy * dy + dz * dz
                    d = math.sqrt(d2)
                    if d == 0.0:
                        continue
                    cos_p = (nx * dx + ny * dy + nz * dz) / d
                    cos_c = -(pixel_normal[v, row, col, 0] * dx + pixel_normal[v, row, col, 1] * dy
                              + pixel_normal[v, row, col, 2] * dz) / d
                    if cos_p <= 0.0 or cos_c <= 0.0:
                        continue
                    if seed_exponent > 0.0:
                        f = cos_p * cos_c / (1.0 + d ** seed_exponent)
                    else:
                        f = cos_p * cos_c / (math.pi * (d2 + area[v, row, col] / math.pi))
                    e0 += w0 * f
                    e1 += w1 * f
                    e2 += w2 * f
        out[i, 0] += e0
        out[i, 1] += e1
        out[i, 2] += e2


@njit(parallel=True, fastmath=True, cache=True)
def yardstick_float32(rx, ry, rz, rnx, rny, rnz, vx, vy, vz, vnx, vny, vnz, wr, wg, wb, va, out):
    """The plain kernel the benchmark measures against: the physical term, float32 throughout,
    one float32 accumulator per channel, no blocking. out (N, 3) float32."""
    n = rx.shape[0]
    k = vx.shape[0]
    zero = np.float32(0.0)
    tiny = np.float32(1e-30)
    for i in prange(n):
        px, py, pz = rx[i], ry[i], rz[i]
        nx, ny, nz = rnx[i], rny[i], rnz[i]
        ar = zero
        ag = zero
        ab = zero
        for j in range(k):
            dx = vx[j] - px
            dy = vy[j] - py
            dz = vz[j] - pz
            d2 = dx * dx + dy * dy + dz * dz
            cp = max(nx * dx + ny * dy + nz * dz, zero)
            cc = max(-(vnx[j] * dx + vny[j] * dy + vnz[j] * dz), zero)
            t = cp * cc / (d2 * (d2 + va[j]) + tiny)
            ar += wr[j] * t
            ag += wg[j] * t
            ab += wb[j] * t
        out[i, 0] = ar * np.float32(_INV_PI)
        out[i, 1] = ag * np.float32(_INV_PI)
        out[i, 2] = ab * np.float32(_INV_PI)
