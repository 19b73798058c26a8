"""The Monte Carlo reference's per-sample geometry (numba): ray set-up, hit points, each
light's unshadowed irradiance and photon density, connections between two surface points.

Its own code on purpose: baker.reference must not share the bake's light transport (it shares
the lights' definition, kernels.falloff, alone). Rays go to Embree in the scene's local frame
(centred, divided by its size), float32.
"""

import math

from numba import njit, prange

from .falloff import INVERSE_SQUARE
from .falloff import falloff as light_falloff

POINT, SPOT, DIRECTIONAL = 0, 1, 2


@njit(cache=True, inline="always")
def _lift(px, py, pz, gx, gy, gz, triangle, centroids, centre, size, eps):
    """A ray end off a surface: eps along the normal g and as far towards its triangle's
    centroid (a point on an edge must not start in the plane of the neighbouring face)."""
    lx = (px - centre[0]) / size + eps * gx
    ly = (py - centre[1]) / size + eps * gy
    lz = (pz - centre[2]) / size + eps * gz
    ix, iy, iz = centroids[triangle, 0] - lx, centroids[triangle, 1] - ly, centroids[triangle, 2] - lz
    length = math.sqrt(ix * ix + iy * iy + iz * iz)
    pull = min(0.5, eps / length) if length > 0.0 else 0.0
    return lx + pull * ix, ly + pull * iy, lz + pull * iz


@njit(cache=True, inline="always")
def _frame(nx, ny, nz):
    """Two unit vectors perpendicular to the unit (nx, ny, nz) and to each other."""
    if abs(nx) < 0.9:
        tx, ty, tz = 0.0, nz, -ny  # n x (1, 0, 0)
    else:
        tx, ty, tz = -nz, 0.0, nx  # n x (0, 1, 0)
    t = math.sqrt(tx * tx + ty * ty + tz * tz)
    tx, ty, tz = tx / t, ty / t, tz / t
    return tx, ty, tz, ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx


@njit(parallel=True, cache=True)
def hemisphere_rays(u, position, normal, geometric, triangle, centroids, centre, size, eps, start, direction):
    """Cosine-weighted directions about the shading normals from uniform u (n, 2)."""
    for i in prange(u.shape[0]):
        r, phi = math.sqrt(u[i, 0]), 2.0 * math.pi * u[i, 1]
        z = math.sqrt(max(1.0 - u[i, 0], 0.0))
        nx, ny, nz = normal[i, 0], normal[i, 1], normal[i, 2]
        tx, ty, tz, bx, by, bz = _frame(nx, ny, nz)
        a, b = r * math.cos(phi), r * math.sin(phi)
        direction[i, 0] = a * tx + b * bx + z * nx
        direction[i, 1] = a * ty + b * by + z * ny
        direction[i, 2] = a * tz + b * bz + z * nz
        start[i, 0], start[i, 1], start[i, 2] = _lift(position[i, 0], position[i, 1], position[i, 2], geometric[i, 0],
                                                      geometric[i, 1], geometric[i, 2], triangle[i], centroids, centre,
                                                      size, eps)


@njit(parallel=True, cache=True)
def photon_rays(u, light, kind, light_position, light_direction, lowest_cos, disk_radius, centre, size, start,
                direction):
    """Photons of lights light[i]: a direction uniform over the sphere (point) or the cone
    down to lowest_cos (spot) from the light, or (directional) a start uniform over a disk of
    disk_radius (local units) one unit before the scene's centre."""
    for i in prange(u.shape[0]):
        k = light[i]
        ax, ay, az = light_direction[k, 0], light_direction[k, 1], light_direction[k, 2]
        tx, ty, tz, bx, by, bz = _frame(ax, ay, az)
        phi = 2.0 * math.pi * u[i, 1]
        if kind[k] == DIRECTIONAL:
            r = disk_radius * math.sqrt(u[i, 0])
            a, b = r * math.cos(phi), r * math.sin(phi)
            start[i, 0] = -ax + a * tx + b * bx
            start[i, 1] = -ay + a * ty + b * by
            start[i, 2] = -az + a * tz + b * bz
            direction[i, 0], direction[i, 1], direction[i, 2] = ax, ay, az
        else:
            c = 1.0 - u[i, 0] * (1.0 - lowest_cos[k])
            s = math.sqrt(max(1.0 - c * c, 0.0))
            a, b = s * math.cos(phi), s * math.sin(phi)
            direction[i, 0] = a * tx + b * bx + c * ax
            direction[i, 1] = a * ty + b * by + c * ay
            direction[i, 2] = a * tz + b * bz + c * az
            for c3 in range(3):
                start[i, c3] = (light_position[k, c3] - centre[c3]) / size


@njit(parallel=True, cache=True)
def hit_points(triangle, bary, corners, corner_normals, geometric_normals, position, normal, geometric):
    """Position, shading normal (interpolated; the facet's where corners cancel) and facet
    normal at barycentrics (of corners 1, 2) on soup triangles; rows with triangle -1 are left."""
    for i in prange(triangle.shape[0]):
        t = triangle[i]
        if t < 0:
            continue
        b1, b2 = bary[i, 0], bary[i, 1]
        b0 = 1.0 - b1 - b2
        for c in range(3):
            position[i, c] = b0 * corners[t, 0, c] + b1 * corners[t, 1, c] + b2 * corners[t, 2, c]
            normal[i, c] = b0 * corner_normals[t, 0, c] + b1 * corner_normals[t, 1, c] + b2 * corner_normals[t, 2, c]
            geometric[i, c] = geometric_normals[t, c]
        length = math.sqrt(normal[i, 0] ** 2 + normal[i, 1] ** 2 + normal[i, 2] ** 2)
        for c in range(3):
            normal[i, c] = normal[i, c] / length if length > 1e-6 else geometric[i, c]


@njit(parallel=True, cache=True)
def hemisphere_hits(triangle, distance, direction, normal_from, geometric_at, p_area):
    """Area density p_A = cos θx cos θy / (pi d²) of each hemisphere sample's hit, 0 where it
    missed or saw a back face (distance in world units)."""
    for i in prange(triangle.shape[0]):
        p_area[i] = 0.0
        if triangle[i] < 0:
            continue
        dx, dy, dz = direction[i, 0], direction[i, 1], direction[i, 2]
        cos_y = -(geometric_at[i, 0] * dx + geometric_at[i, 1] * dy + geometric_at[i, 2] * dz)
        cos_x = normal_from[i, 0] * dx + normal_from[i, 1] * dy + normal_from[i, 2] * dz
        if cos_y > 0.0 and cos_x > 0.0:
            p_area[i] = cos_x * cos_y / (math.pi * max(distance[i] * distance[i], 1e-300))


@njit(parallel=True, cache=True)
def light_terms(kind, light_position, light_direction, radiant, light_range, spot_scale, spot_offset, cos_outer,
                density_scale, position, normal, geometric, triangle, centroids, centre, size, eps, irradiance,
                density, start, unit, length):
    """For one light at surface points: DESIGN.md's direct irradiance before shadowing (n, 3),
    the area density of its photons there (n,) (density_scale = P(light) / solid angle, or
    / disk area for a directional light), and the shadow ray (local frame)."""
    for i in prange(position.shape[0]):
        if kind == DIRECTIONAL:
            lx, ly, lz = -light_direction[0], -light_direction[1], -light_direction[2]
            falloff, reach, d = 1.0, 4.0, 1.0  # a shadow ray beyond the scene (local units)
            axis = 1.0
        else:
            ox, oy, oz = light_position[0] - position[i, 0], light_position[1] - position[i, 1], \
                light_position[2] - position[i, 2]
            d = max(math.sqrt(ox * ox + oy * oy + oz * oz), 1e-300)
            lx, ly, lz = ox / d, oy / d, oz / d
            reach = max(d / size - eps, 0.0)
            axis = -(lx * light_direction[0] + ly * light_direction[1] + lz * light_direction[2])
            falloff = light_falloff(kind == SPOT, d, axis, light_range, spot_scale, spot_offset, INVERSE_SQUARE, 0.0)
        cos = normal[i, 0] * lx + normal[i, 1] * ly + normal[i, 2] * lz
        cos_g = geometric[i, 0] * lx + geometric[i, 1] * ly + geometric[i, 2] * lz
        lit = cos > 0.0 and cos_g > 0.0 and falloff > 0.0
        for c in range(3):
            irradiance[i, c] = cos * falloff * radiant[c] if lit else 0.0
        if kind == DIRECTIONAL:
            density[i] = density_scale * abs(cos_g)
        elif kind == SPOT and axis < cos_outer:
            density[i] = 0.0
        else:
            density[i] = density_scale * abs(cos_g) / (d * d)
        start[i, 0], start[i, 1], start[i, 2] = _lift(position[i, 0], position[i, 1], position[i, 2], geometric[i, 0],
                                                      geometric[i, 1], geometric[i, 2], triangle[i], centroids, centre,
                                                      size, eps)
        unit[i, 0], unit[i, 1], unit[i, 2] = lx, ly, lz
        length[i] = reach


@njit(parallel=True, cache=True)
def connections(x_position, x_normal, x_geometric, x_triangle, y_position, y_geometric, y_triangle, centroids,
                centre, size, eps, start, unit, length, p_area):
    """The ray from texel x to surface point y, and p_A = cos θx cos θy / (pi d²); p_A is 0
    where the path cannot carry light (y behind x's shading or facet plane, or x behind y's)."""
    for i in prange(x_position.shape[0]):
        # From the texel's lifted ray start, as hemisphere rays leave it: a texel on the edge of
        # a corner sees the other wall edge-on from the edge itself but fully from its start.
        ax, ay, az = _lift(x_position[i, 0], x_position[i, 1], x_position[i, 2], x_geometric[i, 0],
                           x_geometric[i, 1], x_geometric[i, 2], x_triangle[i], centroids, centre, size, eps)
        ex, ey, ez = _lift(y_position[i, 0], y_position[i, 1], y_position[i, 2], y_geometric[i, 0],
                           y_geometric[i, 1], y_geometric[i, 2], y_triangle[i], centroids, centre, size, eps)
        dx = y_position[i, 0] - (ax * size + centre[0])
        dy = y_position[i, 1] - (ay * size + centre[1])
        dz = y_position[i, 2] - (az * size + centre[2])
        d2 = dx * dx + dy * dy + dz * dz
        p_area[i] = 0.0
        length[i] = 0.0
        if d2 <= 0.0:
            continue
        d = math.sqrt(d2)
        dx, dy, dz = dx / d, dy / d, dz / d
        cos_x = x_normal[i, 0] * dx + x_normal[i, 1] * dy + x_normal[i, 2] * dz
        cos_xg = x_geometric[i, 0] * dx + x_geometric[i, 1] * dy + x_geometric[i, 2] * dz
        cos_y = -(y_geometric[i, 0] * dx + y_geometric[i, 1] * dy + y_geometric[i, 2] * dz)
        if cos_x <= 0.0 or cos_xg <= 0.0 or cos_y <= 0.0:
            continue
        p_area[i] = cos_x * cos_y / (math.pi * d2)
        start[i, 0], start[i, 1], start[i, 2] = ax, ay, az
        sx, sy, sz = ex - ax, ey - ay, ez - az
        s = math.sqrt(sx * sx + sy * sy + sz * sz)
        if s > 0.0:
            unit[i, 0], unit[i, 1], unit[i, 2] = sx / s, sy / s, sz / s
            length[i] = s


@njit(parallel=True, cache=True)
def escape_rays(position, geometric, triangle, direction, centroids, centre, size, eps, start, unit, length):
    """Rays from surface points along unit world directions (n, 3) out of the scene (to the
    sky): lifted starts, the directions, and a length beyond every triangle (local units)."""
    for i in prange(position.shape[0]):
        start[i, 0], start[i, 1], start[i, 2] = _lift(position[i, 0], position[i, 1], position[i, 2], geometric[i, 0],
                                                      geometric[i, 1], geometric[i, 2], triangle[i], centroids, centre,
                                                      size, eps)
        for c in range(3):
            unit[i, c] = direction[i, c]
        length[i] = 4.0  # the scene lies within 0.5 of its centre
