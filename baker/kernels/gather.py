"""The second-bounce gather: every receiver texel sums over every VPL (numba kernels).

Physical mode (DESIGN.md), VPL k with reflected flux Φr,k, patch area A_k, at distance d:
    E_p += Φr,k * max(0, cos θc) * max(0, cos θp) / (pi * (d² + A_k / pi))
With the unnormalized cosines c_p = n_p·(x_k - p) and c_c = -n_k·(x_k - p) (each d times the
true cosine) the term is Φr,k c_p c_c / (pi d² (d² + a_k)), a_k = A_k / pi: one division, no
square root. The disk term keeps it finite as d -> 0 (at most Φr,k / A_k).

Seed mode (report equation 1.2), VPL weight w_k = I_pc * pc_color * nc:
    E_p += w_k * max(0, cos θp) * max(0, cos θc) / (1 + d^exp)

Physical and seed mode are one kernel each, made from one loop over their term (a mode switch
inside the inner loop cost 8% of the speed in a side-by-side run). The exact kernels
take float32 structure-of-arrays, coordinates already centred and divided
by the scene size so that float32 is equally precise at every scale, and each coordinate as
two floats (high part and remainder) so that the differences of nearby points stay exact; terms are summed in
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


@njit(cache=True, fastmath=True, inline="always")
def _pair(px, py, pz, pxl, pyl, pzl, nx, ny, nz, qx, qy, qz, qxl, qyl, qzl, mx, my, mz):
    """(d², c_p, c_c) of a texel and a VPL in two-float coordinates (see the module); the
    unnormalized cosines are clamped at 0."""
    zero = np.float32(0.0)
    # The high parts of nearby points subtract exactly, so close pairs keep their digits.
    dx = (qx - px) + (qxl - pxl)
    dy = (qy - py) + (qyl - pyl)
    dz = (qz - pz) + (qzl - pzl)
    d2 = dx * dx + dy * dy + dz * dz
    cp = max(nx * dx + ny * dy + nz * dz, zero)
    cc = max(-(mx * dx + my * dy + mz * dz), zero)
    return d2, cp, cc


@njit(cache=True, fastmath=True, inline="always")
def physical_term(px, py, pz, pxl, pyl, pzl, nx, ny, nz, qx, qy, qz, qxl, qyl, qzl, mx, my, mz, a):
    """cp cc / (d² (d² + a)): pi times the physical term."""
    d2, cp, cc = _pair(px, py, pz, pxl, pyl, pzl, nx, ny, nz, qx, qy, qz, qxl, qyl, qzl, mx, my, mz)
    return cp * cc / (d2 * (d2 + a) + np.float32(1e-30))


@njit(cache=True, fastmath=True, inline="always")
def seed_term(px, py, pz, pxl, pyl, pzl, nx, ny, nz, qx, qy, qz, qxl, qyl, qzl, mx, my, mz, half_exp):
    """cos θp cos θc / (1 + d^exp) = cp cc / (d² (1 + (d²)^(exp/2)))."""
    d2, cp, cc = _pair(px, py, pz, pxl, pyl, pzl, nx, ny, nz, qx, qy, qz, qxl, qyl, qzl, mx, my, mz)
    return cp * cc / ((d2 + np.float32(1e-30)) * (np.float32(1.0) + d2**half_exp))


def _make_gather(physical):
    """A blocked gather kernel over physical_term or seed_term. Each thread takes two texels at
    a time, so every VPL read from memory serves both (the kernel is bound by memory traffic,
    not arithmetic). The term is chosen by a bool, not passed as a function: numba's cache
    keys a closure by its free variables, and a function's changes from process to process
    (each bake compiled the kernel again, 1.5 s)."""

    @njit(parallel=True, fastmath=True, cache=True)
    def kernel(rx, ry, rz, rxl, ryl, rzl, rnx, rny, rnz, vx, vy, vz, vxl, vyl, vzl, vnx, vny, vnz,
               wr, wg, wb, extra, out):
        n = rx.shape[0]
        k = vx.shape[0]
        zero = np.float32(0.0)
        for pair in prange((n + 1) // 2):
            i0 = 2 * pair
            i1 = min(i0 + 1, n - 1)
            ax, ay, az, axl, ayl, azl = rx[i0], ry[i0], rz[i0], rxl[i0], ryl[i0], rzl[i0]
            anx, any_, anz = rnx[i0], rny[i0], rnz[i0]
            bx, by, bz, bxl, byl, bzl = rx[i1], ry[i1], rz[i1], rxl[i1], ryl[i1], rzl[i1]
            bnx, bny, bnz = rnx[i1], rny[i1], rnz[i1]
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            b0 = 0.0
            b1 = 0.0
            b2 = 0.0
            for block in range(k // BLOCK):
                base = block * BLOCK
                s0 = zero
                s1 = zero
                s2 = zero
                t0 = zero
                t1 = zero
                t2 = zero
                for jj in range(BLOCK):  # a constant trip count: LLVM vectorizes this loop
                    j = base + jj
                    e = extra[j] if physical else extra[0]
                    if physical:  # a constant of the kernel: numba prunes the other branch
                        ta = physical_term(ax, ay, az, axl, ayl, azl, anx, any_, anz, vx[j], vy[j], vz[j], vxl[j],
                                           vyl[j], vzl[j], vnx[j], vny[j], vnz[j], e)
                        tb = physical_term(bx, by, bz, bxl, byl, bzl, bnx, bny, bnz, vx[j], vy[j], vz[j], vxl[j],
                                           vyl[j], vzl[j], vnx[j], vny[j], vnz[j], e)
                    else:
                        ta = seed_term(ax, ay, az, axl, ayl, azl, anx, any_, anz, vx[j], vy[j], vz[j], vxl[j], vyl[j],
                                       vzl[j], vnx[j], vny[j], vnz[j], e)
                        tb = seed_term(bx, by, bz, bxl, byl, bzl, bnx, bny, bnz, vx[j], vy[j], vz[j], vxl[j], vyl[j],
                                       vzl[j], vnx[j], vny[j], vnz[j], e)
                    s0 += wr[j] * ta
                    s1 += wg[j] * ta
                    s2 += wb[j] * ta
                    t0 += wr[j] * tb
                    t1 += wg[j] * tb
                    t2 += wb[j] * tb
                a0 += s0
                a1 += s1
                a2 += s2
                b0 += t0
                b1 += t1
                b2 += t2
            scale = _INV_PI if physical else 1.0
            out[i0, 0] += a0 * scale
            out[i0, 1] += a1 * scale
            out[i0, 2] += a2 * scale
            if i1 != i0:
                out[i1, 0] += b0 * scale
                out[i1, 1] += b1 * scale
                out[i1, 2] += b2 * scale

    return kernel


# Physical: extra = the disk term a (K,) float32, a = A / (pi L²) in local units; out gains E L² per texel.
gather_physical = _make_gather(True)
# Seed: extra = [exp / 2] (1,) float32, coordinates in scene units.
gather_seed = _make_gather(False)


@njit(parallel=True, cache=True)
def gather_naive(position, normal, projection, origin, right, up, forward, half,
                 depth, pixel_normal, weight, area, seed_exponent, out):
    """The report's naive gather, in float64: for every receiver, every pixel of every view.

    position, normal (N, 3) receivers; views as in light_raster; per pixel (V, R, R):
    depth (inf where nothing is seen), pixel_normal (.., 3), weight (.., 3) the reflected
    flux (physical) or seed weight, area the patch area A (world units²: the disk term is
    A / pi). seed_exponent <= 0: physical mode.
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
