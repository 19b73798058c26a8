"""Rasterization of the scene from the lights into depth images (numba kernel).

Each pixel keeps the nearest surface along its ray: the triangle, the barycentrics and the
distance. A pixel is filled by an exact ray-triangle test inside the triangle's projected
bounding box, so perspective-correct interpolation and near-plane crossing need no special
case. Work is split into (view, band of rows) tasks, run in parallel.
"""

import numpy as np
from numba import njit, prange

from .opacity import opacity_at

PERSPECTIVE = 0
ORTHOGRAPHIC = 1
MAX_BANDS_PER_VIEW = 16
RASTER_TASKS = 64  # (view, band) tasks to aim for: enough to keep every core busy
# Edges are widened by this much (in barycentrics), so a ray through an edge that two
# triangles share hits at least one of them whatever the rounding: no cracks between them.
_EDGE_EPS = 1e-9


@njit(cache=True)
def _view_coords(p, origin, right, up, forward):
    qx, qy, qz = p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]
    x = qx * right[0] + qy * right[1] + qz * right[2]
    y = qx * up[0] + qy * up[1] + qz * up[2]
    z = qx * forward[0] + qy * forward[1] + qz * forward[2]
    return x, y, z


@njit(cache=True)
def _row_range(tri, projection, origin, right, up, forward, half, res, near):
    """Pixel bounding box (col0, col1, row0, row1) of a triangle in a view; col0 > col1 if none."""
    xs = np.empty(9)
    ys = np.empty(9)
    n = 0
    vx = np.empty(3)
    vy = np.empty(3)
    vz = np.empty(3)
    for k in range(3):
        vx[k], vy[k], vz[k] = _view_coords(tri[k], origin, right, up, forward)
    if projection == PERSPECTIVE:
        # Clip against z = near (Sutherland-Hodgman on one plane) before projecting.
        for k in range(3):
            a, b = k, (k + 1) % 3
            if vz[a] > near:
                xs[n] = vx[a] / vz[a]
                ys[n] = vy[a] / vz[a]
                n += 1
            if (vz[a] > near) != (vz[b] > near):
                t = (near - vz[a]) / (vz[b] - vz[a])
                xs[n] = (vx[a] + t * (vx[b] - vx[a])) / near
                ys[n] = (vy[a] + t * (vy[b] - vy[a])) / near
                n += 1
        if n == 0:
            return 1, 0, 1, 0
    else:
        for k in range(3):
            xs[k] = vx[k]
            ys[k] = vy[k]
        n = 3
    xmin, xmax, ymin, ymax = xs[0], xs[0], ys[0], ys[0]
    for k in range(1, n):
        xmin = min(xmin, xs[k])
        xmax = max(xmax, xs[k])
        ymin = min(ymin, ys[k])
        ymax = max(ymax, ys[k])
    scale = res / (2.0 * half)
    col0 = int(np.floor((xmin + half) * scale - 0.5))
    col1 = int(np.ceil((xmax + half) * scale - 0.5))
    row0 = int(np.floor((half - ymax) * scale - 0.5))
    row1 = int(np.ceil((half - ymin) * scale - 0.5))
    return max(col0, 0), min(col1, res - 1), max(row0, 0), min(row1, res - 1)


@njit(cache=True)
def _intersect(ox, oy, oz, dx, dy, dz, tri):
    """Möller-Trumbore: (t, u, v) of the ray o + t d with the triangle, t = -1 on a miss.

    u and v may be out of [0, 1] by _EDGE_EPS; callers clamp where they interpolate."""
    e1x, e1y, e1z = tri[1, 0] - tri[0, 0], tri[1, 1] - tri[0, 1], tri[1, 2] - tri[0, 2]
    e2x, e2y, e2z = tri[2, 0] - tri[0, 0], tri[2, 1] - tri[0, 1], tri[2, 2] - tri[0, 2]
    px, py, pz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return -1.0, 0.0, 0.0
    inv = 1.0 / det
    sx, sy, sz = ox - tri[0, 0], oy - tri[0, 1], oz - tri[0, 2]
    u = (sx * px + sy * py + sz * pz) * inv
    if u < -_EDGE_EPS or u > 1.0 + _EDGE_EPS:
        return -1.0, 0.0, 0.0
    qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    if v < -_EDGE_EPS or u + v > 1.0 + _EDGE_EPS:
        return -1.0, 0.0, 0.0
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    return t, u, v


def bands_per_view(views: int) -> int:
    """Bands of rows each of `views` views is split into: every task tests every triangle
    against its band, so bands are only as many as the cores need (a sky's 64 views: one each;
    16 a view spent 8x as long on the same images of a 64k-triangle room)."""
    return min(MAX_BANDS_PER_VIEW, max(1, -(-RASTER_TASKS // max(views, 1))))


@njit(parallel=True, cache=True)
def rasterize_views(triangles, projection, origin, right, up, forward, half, near, beyond, see_through,
                    opacity, out_distance, out_triangle, out_bary, bands):
    """Nearest hit per pixel of every view that is farther than beyond[v, row, col] and not
    cut out: a hit on a see-through triangle (see_through (T,) bool) whose opacity there
    (opacity: kernels.opacity.OpacityArrays) is 0 is passed through.

    triangles (T, 3, 3) float64 world. Per view v: projection[v] (PERSPECTIVE or
    ORTHOGRAPHIC), origin/right/up/forward[v] (3,), half[v] (tan of the half field of view,
    or half width in world units), near[v]. beyond (V, R, R) float64: -inf for the nearest
    surface, a distance for the one behind it, inf for none. Outputs (V, R, R): out_distance
    float64 = inf (distance from the light, or from the image plane for orthographic views),
    out_triangle int32 = -1, out_bary (V, R, R, 2) float64. bands: tasks per view (bands of
    rows; bands_per_view).
    """
    views, res = out_distance.shape[0], out_distance.shape[1]
    band_rows = (res + bands - 1) // bands
    for task in prange(views * bands):
        v = task // bands
        band0 = (task % bands) * band_rows
        band1 = min(res - 1, band0 + band_rows - 1)
        o, r, u_, f = origin[v], right[v], up[v], forward[v]
        pixel = 2.0 * half[v] / res
        for t in range(triangles.shape[0]):
            tri = triangles[t]
            c0, c1, r0, r1 = _row_range(tri, projection[v], o, r, u_, f, half[v], res, near[v])
            r0 = max(r0, band0)
            r1 = min(r1, band1)
            for row in range(r0, r1 + 1):
                b = half[v] - (row + 0.5) * pixel
                for col in range(c0, c1 + 1):
                    if beyond[v, row, col] == np.inf:
                        continue
                    a = (col + 0.5) * pixel - half[v]
                    if projection[v] == PERSPECTIVE:
                        dx = f[0] + a * r[0] + b * u_[0]
                        dy = f[1] + a * r[1] + b * u_[1]
                        dz = f[2] + a * r[2] + b * u_[2]
                        hit, bu, bv = _intersect(o[0], o[1], o[2], dx, dy, dz, tri)
                        distance = hit * np.sqrt(dx * dx + dy * dy + dz * dz)
                    else:
                        ox = o[0] + a * r[0] + b * u_[0]
                        oy = o[1] + a * r[1] + b * u_[1]
                        oz = o[2] + a * r[2] + b * u_[2]
                        hit, bu, bv = _intersect(ox, oy, oz, f[0], f[1], f[2], tri)
                        distance = hit
                    if hit > 0.0 and beyond[v, row, col] < distance < out_distance[v, row, col]:
                        if see_through[t] and opacity_at(t, min(max(bu, 0.0), 1.0), min(max(bv, 0.0), 1.0),
                                                         opacity) <= 0.0:
                            continue  # a cut-out texel: the light passes
                        out_distance[v, row, col] = distance
                        out_triangle[v, row, col] = t
                        out_bary[v, row, col, 0] = bu
                        out_bary[v, row, col, 1] = bv
