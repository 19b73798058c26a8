"""Conservative rasterization of triangles in lightmap texel space (numba kernel).

A texel that any triangle overlaps gets a sample: at its centre when a triangle covers the
centre, otherwise (and when the centre lies on a chart's border, where xatlas often puts it)
at the centre of the part of the texel's square that the
triangle nearest the centre covers. Not at that triangle's point closest to the centre: that lies on its edge,
and on the edge of a room's corner the other wall is seen exactly edge-on and sends no light,
while everywhere a hair inside it fills a quarter of the view (the Monte Carlo reference
found the bake's corner texels 10-30% dark).
"""

import numpy as np
from numba import njit

_EPS = 1e-9
_NEAR = 1e-3  # texels: how far around a covered centre the surface must go on for it to be inside


@njit(cache=True)
def _plane_barycentric(px, py, ax, ay, bx, by, cx, cy):
    """Barycentrics (of b, of c) of p in the plane of triangle abc, unclamped."""
    v0x, v0y = bx - ax, by - ay
    v1x, v1y = cx - ax, cy - ay
    v2x, v2y = px - ax, py - ay
    den = v0x * v1y - v1x * v0y
    return (v2x * v1y - v1x * v2y) / den, (v0x * v2y - v2x * v0y) / den


@njit(cache=True)
def _closest_point(px, py, ax, ay, bx, by, cx, cy):
    """Closest point of triangle abc to p: (barycentric of b, of c, squared distance)."""
    u, v = _plane_barycentric(px, py, ax, ay, bx, by, cx, cy)  # inside when all three are >= 0
    if u >= 0.0 and v >= 0.0 and u + v <= 1.0:
        return u, v, 0.0
    best_u, best_v, best_d2 = 0.0, 0.0, np.inf
    # Edge ab (b weight t), edge ac (c weight t), edge bc (b weight 1-t, c weight t).
    for edge in range(3):
        if edge == 0:
            sx, sy, ex, ey = ax, ay, bx, by
        elif edge == 1:
            sx, sy, ex, ey = ax, ay, cx, cy
        else:
            sx, sy, ex, ey = bx, by, cx, cy
        dx, dy = ex - sx, ey - sy
        length2 = dx * dx + dy * dy
        t = 0.0
        if length2 > 0.0:
            t = min(1.0, max(0.0, ((px - sx) * dx + (py - sy) * dy) / length2))
        qx, qy = sx + t * dx, sy + t * dy
        d2 = (px - qx) * (px - qx) + (py - qy) * (py - qy)
        if d2 < best_d2:
            best_d2 = d2
            if edge == 0:
                best_u, best_v = t, 0.0
            elif edge == 1:
                best_u, best_v = 0.0, t
            else:
                best_u, best_v = 1.0 - t, t
    return best_u, best_v, best_d2


@njit(cache=True)
def _footprint_centre(x0, y0, ax, ay, bx, by, cx, cy):
    """Centroid of triangle abc clipped to the square [x0, x0+1] x [y0, y0+1], and its area
    (Sutherland-Hodgman against the four sides, then the shoelace formula)."""
    px = np.empty(8)
    py = np.empty(8)
    qx = np.empty(8)
    qy = np.empty(8)
    px[0], py[0], px[1], py[1], px[2], py[2] = ax, ay, bx, by, cx, cy
    n = 3
    for side in range(4):
        m = 0
        for k in range(n):
            sx, sy = px[k], py[k]
            ex, ey = px[(k + 1) % n], py[(k + 1) % n]
            # Signed distance inside the half-plane of this side.
            if side == 0:
                ds, de = sx - x0, ex - x0
            elif side == 1:
                ds, de = x0 + 1.0 - sx, x0 + 1.0 - ex
            elif side == 2:
                ds, de = sy - y0, ey - y0
            else:
                ds, de = y0 + 1.0 - sy, y0 + 1.0 - ey
            if ds >= 0.0:
                qx[m], qy[m] = sx, sy
                m += 1
            if (ds >= 0.0) != (de >= 0.0):
                f = ds / (ds - de)
                qx[m], qy[m] = sx + f * (ex - sx), sy + f * (ey - sy)
                m += 1
        n = m
        for k in range(n):
            px[k], py[k] = qx[k], qy[k]
        if n == 0:
            return 0.0, 0.0, 0.0
    area = 0.0
    gx = 0.0
    gy = 0.0
    for k in range(n):
        cross = px[k] * py[(k + 1) % n] - px[(k + 1) % n] * py[k]
        area += cross
        gx += (px[k] + px[(k + 1) % n]) * cross
        gy += (py[k] + py[(k + 1) % n]) * cross
    if abs(area) < 1e-12:
        return 0.0, 0.0, 0.0
    return gx / (3.0 * area), gy / (3.0 * area), 0.5 * abs(area)


@njit(cache=True)
def _inside_footprint(i, j, ax, ay, bx, by, cx, cy, u, v):
    """Barycentrics of the centre of texel (i, j)'s square clipped to the triangle, or (u, v)
    where that part has no area."""
    fx, fy, area = _footprint_centre(i, j, ax, ay, bx, by, cx, cy)
    if area <= 1e-9:
        return u, v
    return _barycentric(fx, fy, ax, ay, bx, by, cx, cy)


@njit(cache=True)
def _barycentric(px, py, ax, ay, bx, by, cx, cy):
    """Barycentrics (of b, of c) of p, clamped into the triangle."""
    u, v = _plane_barycentric(px, py, ax, ay, bx, by, cx, cy)
    u, v = max(u, 0.0), max(v, 0.0)
    total = u + v
    if total > 1.0:
        u, v = u / total, v / total
    return u, v


@njit(cache=True)
def _overlaps_texel(x0, y0, ax, ay, bx, by, cx, cy):
    """Separating-axis test of triangle abc against the open texel square [x0, x0+1] x [y0, y0+1]."""
    if max(ax, bx, cx) <= x0 + _EPS or min(ax, bx, cx) >= x0 + 1 - _EPS:
        return False
    if max(ay, by, cy) <= y0 + _EPS or min(ay, by, cy) >= y0 + 1 - _EPS:
        return False
    for edge in range(3):
        if edge == 0:
            sx, sy, ex, ey, ox, oy = ax, ay, bx, by, cx, cy
        elif edge == 1:
            sx, sy, ex, ey, ox, oy = bx, by, cx, cy, ax, ay
        else:
            sx, sy, ex, ey, ox, oy = cx, cy, ax, ay, bx, by
        nx, ny = -(ey - sy), ex - sx  # edge normal
        side = nx * (ox - sx) + ny * (oy - sy)  # the triangle's own side of this edge
        # Largest projection of the square onto the normal, towards the triangle's side.
        best = -np.inf
        for k in range(4):
            qx = x0 + (k & 1)
            qy = y0 + (k >> 1)
            proj = nx * (qx - sx) + ny * (qy - sy)
            if side < 0:
                proj = -proj
            best = max(best, proj)
        if best <= _EPS * (abs(nx) + abs(ny)):
            return False
    return True


@njit(cache=True, inline="always")
def _corners(uv_px, t):
    """Triangle t's corners in texel units (uv_px (T, 3, 2)): ax, ay, bx, by, cx, cy."""
    return uv_px[t, 0, 0], uv_px[t, 0, 1], uv_px[t, 1, 0], uv_px[t, 1, 1], uv_px[t, 2, 0], uv_px[t, 2, 1]


@njit(cache=True)
def _degenerate(ax, ay, bx, by, cx, cy):
    return abs((bx - ax) * (cy - ay) - (cx - ax) * (by - ay)) < 1e-12


@njit(cache=True)
def _texel_box(ax, ay, bx, by, cx, cy, width, height):
    """Texel columns i0..i1 and rows j0..j1 a triangle's bounding box touches, clipped."""
    i0 = max(0, int(np.floor(min(ax, bx, cx))))
    i1 = min(width - 1, int(np.floor(max(ax, bx, cx))))
    j0 = max(0, int(np.floor(min(ay, by, cy))))
    j1 = min(height - 1, int(np.floor(max(ay, by, cy))))
    return i0, i1, j0, j1


@njit(cache=True)
def rasterize_texels(uv_px, out_triangle, out_bary, out_dist2):
    """Fill per-texel triangle index, barycentrics (of corners 1, 2) and distance² to centre.

    uv_px: (T, 3, 2) float64 corners in texel units. out_triangle (H, W) int32 = -1,
    out_bary (H, W, 2) float64, out_dist2 (H, W) float64 = inf, all allocated by the caller.
    Returns the number of triangles skipped for zero area in texel space.
    """
    height, width = out_triangle.shape
    skipped = 0
    around = np.zeros((height, width), dtype=np.int32)  # bit q: point q around the centre is covered
    for t in range(uv_px.shape[0]):
        ax, ay, bx, by, cx, cy = _corners(uv_px, t)
        if _degenerate(ax, ay, bx, by, cx, cy):
            skipped += 1
            continue
        i0, i1, j0, j1 = _texel_box(ax, ay, bx, by, cx, cy, width, height)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                u, v, d2 = _closest_point(i + 0.5, j + 0.5, ax, ay, bx, by, cx, cy)
                if d2 == 0.0:
                    for q in range(4):  # four points around the centre: which are on the surface?
                        qx = i + 0.5 + (_NEAR if q & 1 else -_NEAR)
                        qy = j + 0.5 + (_NEAR if q & 2 else -_NEAR)
                        if _closest_point(qx, qy, ax, ay, bx, by, cx, cy)[2] == 0.0:
                            around[j, i] |= 1 << q
                if d2 >= out_dist2[j, i]:
                    continue
                if d2 > 0.0 and not _overlaps_texel(i, j, ax, ay, bx, by, cx, cy):
                    continue
                if d2 > 0.0:
                    u, v = _inside_footprint(i, j, ax, ay, bx, by, cx, cy, u, v)
                out_dist2[j, i] = d2
                out_triangle[j, i] = t
                out_bary[j, i, 0] = u
                out_bary[j, i, 1] = v
    # A covered centre with uncovered points around it lies on a chart's border (an edge or a
    # corner; on an edge two triangles share, all four are covered): into the footprint too.
    for j in range(height):
        for i in range(width):
            t = out_triangle[j, i]
            u, v = out_bary[j, i, 0], out_bary[j, i, 1]
            if t < 0 or out_dist2[j, i] > 0.0 or around[j, i] == 15:
                continue
            ax, ay, bx, by, cx, cy = _corners(uv_px, t)
            out_bary[j, i, 0], out_bary[j, i, 1] = _inside_footprint(i, j, ax, ay, bx, by, cx, cy, u, v)
    return skipped


@njit(cache=True)
def count_centre_coverage(uv_px, out_count):
    """Add to out_count (H, W) int32 the number of triangles whose interior holds each texel centre."""
    height, width = out_count.shape
    for t in range(uv_px.shape[0]):
        ax, ay, bx, by, cx, cy = _corners(uv_px, t)
        if _degenerate(ax, ay, bx, by, cx, cy):
            continue
        i0, i1, j0, j1 = _texel_box(ax, ay, bx, by, cx, cy, width, height)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                e0, e1, e2 = _edge_functions(i + 0.5, j + 0.5, ax, ay, bx, by, cx, cy)
                # Strictly inside, either winding: shared edges between neighbours don't count.
                if (e0 > 0 and e1 > 0 and e2 > 0) or (e0 < 0 and e1 < 0 and e2 < 0):
                    out_count[j, i] += 1


@njit(cache=True, inline="always")
def _edge_functions(px, py, ax, ay, bx, by, cx, cy):
    """Twice the signed areas of p with each edge of triangle abc: all of one sign inside it."""
    return ((bx - ax) * (py - ay) - (by - ay) * (px - ax), (cx - bx) * (py - by) - (cy - by) * (px - bx),
            (ax - cx) * (py - cy) - (ay - cy) * (px - cx))


@njit(cache=True)
def _square_inside(i, j, ax, ay, bx, by, cx, cy):
    """Do all four corners of texel (i, j)'s square lie inside triangle abc (either winding)?"""
    inside = 0
    for k in range(4):
        e0, e1, e2 = _edge_functions(i + (k & 1), j + (k >> 1), ax, ay, bx, by, cx, cy)
        if (e0 >= 0 and e1 >= 0 and e2 >= 0) or (e0 <= 0 and e1 <= 0 and e2 <= 0):
            inside += 1
    return inside == 4


@njit(cache=True)
def texel_areas(uv_px, world_area, out_area):
    """Add to out_area (H, W) float64 the world area of every triangle's part inside each
    texel's square: its area there in texel units (the triangle clipped to the square) times
    its world area over its whole area in texel units. uv_px (T, 3, 2) float64 corners in
    texel units, world_area (T,) float64. Triangles of zero area in texel space add nothing
    (rasterize_texels skips them too)."""
    height, width = out_area.shape
    for t in range(uv_px.shape[0]):
        ax, ay, bx, by, cx, cy = _corners(uv_px, t)
        if _degenerate(ax, ay, bx, by, cx, cy):
            continue
        scale = world_area[t] / (0.5 * abs((bx - ax) * (cy - ay) - (cx - ax) * (by - ay)))
        i0, i1, j0, j1 = _texel_box(ax, ay, bx, by, cx, cy, width, height)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                if _square_inside(i, j, ax, ay, bx, by, cx, cy):
                    out_area[j, i] += scale
                else:
                    out_area[j, i] += _footprint_centre(i, j, ax, ay, bx, by, cx, cy)[2] * scale
