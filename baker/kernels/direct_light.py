"""Direct irradiance of receivers from punctual lights, shadowed through the light images.

Per receiver p (normal n) and light (DESIGN.md, physical mode):
  point / spot:  E = I * spot(ω) * window(d) * max(0, cos θp) / d²
  directional:   E = E0 * max(0, cos θp)
times the filtered shadow-map visibility. Seed mode (report equation 1.1) uses 1 / (1 + d^exp)
for point and spot lights instead of window(d) / d².

Shadow test, free of scale: the receiver is pushed along its geometric normal by
`normal_offset` light-pixel footprints, then compared with each filter tap's surface. The
tap's depth is not read as a constant but extrapolated along the plane of the surface the tap
saw (its geometric normal and offset), so a planar receiver meets its own plane exactly at any
angle and distance; a tolerance of `bias` footprints absorbs what curvature leaves. Taps are
(2r+1)² bilinear lookups (percentage-closer filtering), which softens the shadow-map aliasing.
"""

import numpy as np
from numba import njit, prange

from .falloff import INVERSE_SQUARE, SEED, falloff
from .light_raster import PERSPECTIVE

KIND_POINT = 0
KIND_SPOT = 1
KIND_DIRECTIONAL = 2
_GRAZING = 0.05  # below this |cos| between tap ray and tap plane, use the stored depth


@njit(cache=True)
def _tap_weight(k, taps, frac):
    """Weight of pixel k of the taps + 1 a row of `taps` bilinear lookups at offset frac touches."""
    if k == 0:
        return 1.0 - frac
    if k == taps:
        return frac
    return 1.0


@njit(cache=True)
def _tap_depth(u, rr, cc, triangle, distance, planes, dx, dy, dz, start_x, start_y, start_z):
    """Where the ray of pixel (rr, cc) of view u meets the surface that pixel sees (its
    triangle's plane, or its stored depth at a grazing angle)."""
    t = triangle[u, rr, cc]
    gx, gy, gz = planes[t, 0], planes[t, 1], planes[t, 2]
    denom = gx * dx + gy * dy + gz * dz
    if abs(denom) > _GRAZING:
        return (planes[t, 3] - gx * start_x - gy * start_y - gz * start_z) / denom
    return distance[u, rr, cc]


@njit(cache=True)
def _visibility(v, px, py, pz, projection, origin, right, up, forward, half, distance, triangle,
                planes, pcf_radius, bias, opacity, next_layer):
    """Filtered fraction of the light of view v that reaches the receiver at (px, py, pz): each
    tap passes what the see-through surfaces in front of the receiver let through (1 -
    opacity each, walking the view's layers: opacity (V, R, R), next_layer (V,))."""
    res = distance.shape[1]
    o = origin[v]
    qx, qy, qz = px - o[0], py - o[1], pz - o[2]
    x = qx * right[v, 0] + qy * right[v, 1] + qz * right[v, 2]
    y = qx * up[v, 0] + qy * up[v, 1] + qz * up[v, 2]
    z = qx * forward[v, 0] + qy * forward[v, 1] + qz * forward[v, 2]
    pixel = 2.0 * half[v] / res
    if projection[v] == PERSPECTIVE:
        if z <= 0.0:
            return 1.0
        a, b = x / z, y / z
        t_receiver = np.sqrt(qx * qx + qy * qy + qz * qz)
        dx, dy, dz = qx / t_receiver, qy / t_receiver, qz / t_receiver
        footprint = t_receiver * pixel
        start_x, start_y, start_z = o[0], o[1], o[2]
    else:
        a, b = x, y
        t_receiver = z
        dx, dy, dz = forward[v, 0], forward[v, 1], forward[v, 2]
        footprint = pixel
        start_x, start_y, start_z = px - z * dx, py - z * dy, pz - z * dz
    # Continuous pixel coordinates, pixel centres at integers.
    col = (a + half[v]) / pixel - 0.5
    row = (half[v] - b) / pixel - 0.5
    c0 = int(np.floor(col))
    r0 = int(np.floor(row))
    fx = col - c0
    fy = row - r0
    taps = 2 * pcf_radius + 1
    lit = 0.0
    for ky in range(taps + 1):
        wy = _tap_weight(ky, taps, fy)
        rr = r0 - pcf_radius + ky
        for kx in range(taps + 1):
            w = _tap_weight(kx, taps, fx) * wy
            if w == 0.0:
                continue
            cc = c0 - pcf_radius + kx
            if rr < 0 or rr >= res or cc < 0 or cc >= res:
                lit += w
                continue
            if triangle[v, rr, cc] < 0:
                lit += w
                continue
            # Each layer of surfaces in front of the receiver passes 1 - its opacity.
            passed = 1.0
            u = v
            while u >= 0 and passed > 0.0 and triangle[u, rr, cc] >= 0:
                t_occluder = _tap_depth(u, rr, cc, triangle, distance, planes, dx, dy, dz, start_x, start_y, start_z)
                if t_receiver <= t_occluder + bias * footprint:
                    break
                passed *= 1.0 - opacity[u, rr, cc]
                u = next_layer[u]
            lit += w * passed
    return lit / (taps * taps)


@njit(cache=True)
def _cube_view(light_views, l, x, y, z):
    """The view of light l's cube face holding a receiver whose direction *to* the light is
    (x, y, z) (faces +x -x +y -y +z -z: a receiver on the light's -x side is in face 1)."""
    ax, ay, az = abs(x), abs(y), abs(z)
    if ax >= ay and ax >= az:
        face = 1 if x > 0 else 0
    elif ay >= az:
        face = 3 if y > 0 else 2
    else:
        face = 5 if z > 0 else 4
    return light_views[l, face]


@njit(parallel=True, cache=True)
def direct_irradiance(position, normal, geometric_normal,
                      kind, light_position, light_direction, radiant, light_range,
                      spot_scale, spot_offset, light_views, view_count,
                      projection, origin, right, up, forward, half, distance, triangle, planes,
                      pcf_radius, normal_offset, bias, min_d2, seed_exponent, opacity, next_layer, out):
    """Fill out (N, 3) float64 with the direct irradiance of N receivers from L lights.

    Receivers: position (N, 3) float64, normal and geometric_normal (N, 3) unit. Lights:
    kind (L,), light_position / light_direction / radiant (L, 3), light_range (L,) (inf for
    none), spot_scale / spot_offset (L,), and their views: light_views (L, 6) view indices,
    view_count (L,) of 0 (unshadowed), 1 (light_views[l, 0]) or 6 (cube faces +x -x +y -y +z
    -z, chosen by the dominant axis; -1 for a face left out, which no receiver can be in).
    Views as in light_raster, with distance (V, R, R) and triangle (V, R, R) images, and
    planes (T, 4): each triangle's unit geometric normal and its dot with a corner; opacity
    (V, R, R) and next_layer (V,): each pixel's surface's opacity and the view of the surfaces
    behind a view's (-1: none), so light is scaled by what see-through surfaces let through.
    seed_exponent > 0 replaces 1/d² and the range window by the report's 1 / (1 + d^exp).
    """
    law = SEED if seed_exponent > 0.0 else INVERSE_SQUARE
    n_receivers = position.shape[0]
    n_lights = kind.shape[0]
    res = distance.shape[1] if distance.shape[0] > 0 else 1
    for i in prange(n_receivers):
        px, py, pz = position[i, 0], position[i, 1], position[i, 2]
        nx, ny, nz = normal[i, 0], normal[i, 1], normal[i, 2]
        gx, gy, gz = geometric_normal[i, 0], geometric_normal[i, 1], geometric_normal[i, 2]
        e0 = 0.0
        e1 = 0.0
        e2 = 0.0
        for l in range(n_lights):
            if kind[l] == KIND_DIRECTIONAL:
                lx, ly, lz = -light_direction[l, 0], -light_direction[l, 1], -light_direction[l, 2]
                attenuation = 1.0
            else:
                vx = light_position[l, 0] - px
                vy = light_position[l, 1] - py
                vz = light_position[l, 2] - pz
                d = np.sqrt(max(vx * vx + vy * vy + vz * vz, min_d2))
                lx, ly, lz = vx / d, vy / d, vz / d
                cos_axis = -(lx * light_direction[l, 0] + ly * light_direction[l, 1] + lz * light_direction[l, 2])
                attenuation = falloff(kind[l] == KIND_SPOT, d, cos_axis, light_range[l], spot_scale[l],
                                      spot_offset[l], law, seed_exponent)
            cos_receiver = nx * lx + ny * ly + nz * lz
            cos_geometric = gx * lx + gy * ly + gz * lz
            if cos_receiver <= 0.0 or cos_geometric <= 0.0 or attenuation <= 0.0:
                continue
            visible = 1.0
            push = 0.0
            if view_count[l] > 0:
                # Cube face of the direction from the light to the receiver (-L).
                v = _cube_view(light_views, l, lx, ly, lz) if view_count[l] == 6 else light_views[l, 0]
                if v >= 0:
                    if projection[v] == PERSPECTIVE:
                        dist = np.sqrt((px - origin[v, 0]) ** 2 + (py - origin[v, 1]) ** 2 + (pz - origin[v, 2]) ** 2)
                        footprint = dist * 2.0 * half[v] / res
                    else:
                        footprint = 2.0 * half[v] / res
                    push = normal_offset * footprint
                    if view_count[l] == 6:
                        # The offset may carry a receiver near a cube edge across it: look it up
                        # in the face of its offset position, or its filter taps fall off the image.
                        v = _cube_view(light_views, l, light_position[l, 0] - px - gx * push,
                                       light_position[l, 1] - py - gy * push, light_position[l, 2] - pz - gz * push)
                if v >= 0:
                    visible = _visibility(v, px + gx * push, py + gy * push, pz + gz * push,
                                          projection, origin, right, up, forward, half,
                                          distance, triangle, planes, pcf_radius, bias, opacity, next_layer)
            scale = attenuation * cos_receiver * visible
            e0 += radiant[l, 0] * scale
            e1 += radiant[l, 1] * scale
            e2 += radiant[l, 2] * scale
        out[i, 0] = e0
        out[i, 1] = e1
        out[i, 2] = e2
