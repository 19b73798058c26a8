"""The sky's VPLs, merged per surface cell before the second bounce gathers them.

A sky view is orthographic over the whole scene, so each of K views puts a set of VPLs on
every surface it sees: K views, K coinciding sets (at 256² light images, 16 views made 4.4e5
VPLs on a small building, 256 views 6.9e6, and the tree's cut and its visibility rays grew
with them: 51 s and 399 s for 34k texels). A VPL is a Lambertian emitter whatever the
direction its light came from, so the VPLs of all sky views that lie in one cell of a grid
(cells one light-image pixel wide, the views' own sampling) and face one way (the axis
direction nearest their normal) are one VPL: their reflected flux added; position and normal
their flux-weighted means; patch area the flux-weighted mean over the views of the area each
view's VPLs cover in the cell (every view tiles the same surface); the triangle of the
brightest. What that moves is a VPL by at most a cell, as the light images' pixels already
do. The merged VPLs are listed in 3D Morton order of their cells and handed to the light tree
as one image whose "pixels" are those codes (row: the code's even bits, column: its odd
bits), so the tree's nodes are boxes of cells (light_tree.py).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

_AXIS_BITS = 13  # cells per axis at most 2^13 (light images are at most 8192 pixels wide)
CELL_PIXELS = 1  # a merged VPL's cell, in light-image pixels: as dense as a directional light's VPLs
SAMPLES_PER_CELL = 4  # VPLs of the sky's views that a surface cell gets on average, before merging


def sampled_sky_views(views, lights, distance, triangle, geometric_normals):
    """The light G-buffers' views with the sky's (lights[view.light].part_of == "sky") keeping
    one pixel in stride² as a VPL, standing for all of them (light_gbuffer.LightView), each
    at a phase of its own so that the views sample different pixels. The stride is the
    largest that leaves the cells of 90% of the sky's front-facing hit pixels (cells as the
    merge's, CELL_PIXELS wide) SAMPLES_PER_CELL VPLs on average from all views together:
    counted on the images, so a floor seen by few views through a hole in a roof keeps more
    of its pixels than an open one seen by all. views: LightView; distance, triangle
    (V, R, R) the images; geometric_normals (T, 3) of the soup's triangles."""
    sky = [i for i, view in enumerate(views) if lights[view.light].part_of == "sky"]
    if not sky:
        return views
    res = distance.shape[1]
    cell = CELL_PIXELS * 2 * views[sky[0]].half / res
    keys = []
    for i in sky:
        view = views[i]
        rows, cols = np.nonzero(triangle[i] >= 0)
        front = geometric_normals[triangle[i, rows, cols]] @ view.forward < 0
        rows, cols = rows[front], cols[front]
        pixel = 2 * view.half / res
        a, b = (cols + 0.5) * pixel - view.half, view.half - (rows + 0.5) * pixel
        point = (view.origin + a[:, None] * view.right + b[:, None] * view.up
                 + distance[i, rows, cols][:, None] * view.forward)
        coords = np.floor(point / cell).astype(np.int64) & ((1 << 21) - 1)
        keys.append(coords[:, 0] | coords[:, 1] << 21 | coords[:, 2] << 42)
    keys = np.concatenate(keys)
    stride = 1
    if len(keys):
        _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        stride = max(1, int(math.sqrt(np.quantile(counts[inverse], 0.1) / SAMPLES_PER_CELL)))
    out = list(views)
    for n, i in enumerate(sky):
        phase = int((n * 0.6180339887498949) % 1.0 * stride * stride)
        out[i] = dataclasses.replace(views[i], vpl_stride=stride, vpl_phase=(phase // stride, phase % stride))
    return out


def sky_vpl_mask(light_gbuffers, lights) -> np.ndarray:
    """(V,) bool: which views of the light G-buffers belong to the sky."""
    return np.array([lights[view.light].part_of == "sky" for view in light_gbuffers.views], dtype=bool)


def merge_sky_vpls(position, normal, weight, area, view, pixel, triangle, sky, cell, low):
    """Merge the rows `sky` (K,) bool of the VPL arrays (position, normal (K, 3), weight (K, 3),
    area (K,), view (K,), pixel (K, 2), triangle (K,) or None) per cell of size `cell` from the
    corner `low` (3,) and facing; the other rows are kept as they are, first. Returns the new
    arrays in the same order of fields, and the number of sky VPLs merged."""
    keep = ~sky
    rows = np.flatnonzero(sky)
    coords = np.clip(np.floor((position[rows] - low) / cell).astype(np.int64), 0, (1 << _AXIS_BITS) - 1)
    code = _morton3(coords)
    facing = _facing(normal[rows])
    vkey = view[rows].astype(np.int64)
    # Group by (cell, facing, view) first, for each view's area in the cell; then by (cell, facing).
    order = np.lexsort((vkey, facing, code))
    code, facing, vkey = code[order], facing[order], vkey[order]
    scalar = weight[rows].sum(axis=1)[order]
    cell_start = np.flatnonzero(np.r_[True, (code[1:] != code[:-1]) | (facing[1:] != facing[:-1])])
    view_start = np.flatnonzero(np.r_[True, (code[1:] != code[:-1]) | (facing[1:] != facing[:-1]) |
                                      (vkey[1:] != vkey[:-1])])
    view_area = np.add.reduceat(area[rows][order], view_start)
    view_flux = np.add.reduceat(scalar, view_start)
    view_cell = np.searchsorted(cell_start, view_start, side="right") - 1
    flux = np.add.reduceat(scalar, cell_start)
    safe = np.where(flux > 0, flux, 1.0)
    merged_area = np.bincount(view_cell, view_area * view_flux, len(cell_start)) / safe
    merged_weight = np.add.reduceat(weight[rows][order], cell_start, axis=0)
    merged_position = np.add.reduceat(position[rows][order] * scalar[:, None], cell_start, axis=0) / safe[:, None]
    summed_normal = np.add.reduceat(normal[rows][order] * scalar[:, None], cell_start, axis=0)
    length = np.linalg.norm(summed_normal, axis=1, keepdims=True)
    merged_normal = summed_normal / np.where(length > 0, length, 1.0)
    # Brightest VPL of each cell: the last of its run in (cell, scalar) order.
    cell_of_row = np.repeat(np.arange(len(cell_start)), np.diff(np.r_[cell_start, len(code)]))
    brightest = np.lexsort((scalar, cell_of_row))[np.r_[cell_start[1:], len(code)] - 1]
    merged_triangle = None if triangle is None else triangle[rows][order][brightest]
    merged_code = code[cell_start]
    merged_pixel = np.stack([_even_bits(merged_code), _even_bits(merged_code >> 1)], axis=1).astype(np.int32)
    merged_view = np.full(len(cell_start), view[rows].min() if len(rows) else 0, dtype=view.dtype)
    out = (np.concatenate([position[keep], merged_position]), np.concatenate([normal[keep], merged_normal]),
           np.concatenate([weight[keep], merged_weight]), np.concatenate([area[keep], merged_area]),
           np.concatenate([view[keep], merged_view]), np.concatenate([pixel[keep], merged_pixel]),
           None if triangle is None else np.concatenate([triangle[keep], merged_triangle]))
    return out, len(rows)


def _facing(normal: np.ndarray) -> np.ndarray:
    """(n,) 0-5: the axis direction (+x -x +y -y +z -z) nearest each unit normal."""
    axis = np.argmax(np.abs(normal), axis=1)
    negative = normal[np.arange(len(normal)), axis] < 0
    return axis * 2 + negative


def _morton3(coords: np.ndarray) -> np.ndarray:
    """(n,) int64 3D Morton codes of (n, 3) cell coordinates below 2^_AXIS_BITS."""
    code = np.zeros(len(coords), dtype=np.int64)
    for bit in range(_AXIS_BITS):
        for axis in range(3):
            code |= ((coords[:, axis] >> bit) & 1) << (3 * bit + axis)
    return code


def _even_bits(code: np.ndarray) -> np.ndarray:
    """The bits 0, 2, 4, ... of each code, packed: a 2D Morton code's first coordinate."""
    out = np.zeros(len(code), dtype=np.int64)
    for bit in range(20):
        out |= ((code >> (2 * bit)) & 1) << bit
    return out
