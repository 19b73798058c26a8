"""Stage 2, unwrap: lightmap UVs (TEXCOORD_1) for every mesh instance, packed in one atlas.

xatlas charts and packs all instances together, each instance with charts of its own. An asset
whose every primitive already has TEXCOORD_1, used by one instance each, keeps it unless
`unwrap` forces new ones.

UV convention (DESIGN.md): uv (0, 0) is the left edge of the image's top row, v grows
downwards, texel (i, j) covers [i, i+1) x [j, j+1) in uv * (width, height).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from .errors import UnwrapError
from .kernels.texel_raster import count_centre_coverage
from .options import BakeOptions
from .scene import Scene


@dataclass(frozen=True)
class ChartedInstance:
    """Lightmap layout of one MeshInstance (seams split vertices, so there are V' >= V)."""

    vertex_source: np.ndarray  # (V',) int64: index of the instance vertex each new vertex copies
    uv: np.ndarray  # (V', 2) float64 lightmap uv in [0, 1]
    triangles: np.ndarray  # (F, 3) int64 into the V' vertices, same order as the instance's


@dataclass(frozen=True)
class Atlas:
    width: int  # texels
    height: int  # texels
    instances: tuple[ChartedInstance, ...]  # parallel to Scene.instances
    source: str  # "xatlas" or "TEXCOORD_1"
    reason: str  # why this source was used, for the report
    chart_count: int
    texels_per_unit: float  # texels per scene unit (world length)


# An asset's TEXCOORD_1 whose triangles overlap on more than this share of the texels they
# cover is a texture layout, not a lightmap layout (overlapping charts would share texels).
MAX_OWN_UV1_OVERLAP = 0.005


def unwrap(scene: Scene, options: BakeOptions) -> Atlas:
    """Choose or make the lightmap UVs of `scene` at the size `options` ask for."""
    keep_reason = _own_uv1_problem(scene, options.resolution)
    if not options.unwrap and keep_reason is None:
        return _atlas_from_uv1(scene, options)
    if options.unwrap:
        reason = "--unwrap was given"
    else:
        reason = keep_reason
    return _atlas_from_xatlas(scene, options, reason)


def _own_uv1_problem(scene: Scene, resolution: int) -> str | None:
    """Why the asset's TEXCOORD_1 cannot serve as the lightmap layout, or None if it can."""
    missing = [inst.name for inst in scene.instances if inst.uv1 is None]
    if missing:
        return f"{len(missing)} of {len(scene.instances)} mesh instances have no TEXCOORD_1"
    shared = Counter((inst.mesh, inst.primitive) for inst in scene.instances)
    if max(shared.values()) > 1:
        return "a mesh with TEXCOORD_1 is instanced, and instances need charts of their own"
    for inst in scene.instances:
        uv = inst.uv1[np.unique(inst.triangles)]
        if uv.min() < -1e-6 or uv.max() > 1 + 1e-6:
            return f"TEXCOORD_1 of {inst.name} leaves the unit square"
        if _area(inst.uv1, inst.triangles) <= 1e-12:
            return f"TEXCOORD_1 of {inst.name} has no area"
    count = np.zeros((resolution, resolution), dtype=np.int32)
    for inst in scene.instances:
        count_centre_coverage(np.ascontiguousarray(inst.uv1[inst.triangles] * resolution), count)
    overlap = (count > 1).sum() / max(1, (count > 0).sum())
    if overlap > MAX_OWN_UV1_OVERLAP:
        return f"TEXCOORD_1 overlaps itself on {overlap:.0%} of its texels"
    return None


def _atlas_from_uv1(scene: Scene, options: BakeOptions) -> Atlas:
    world = sum(_area(inst.positions, inst.triangles) for inst in scene.instances)
    uv_area = sum(_area(inst.uv1, inst.triangles) for inst in scene.instances)
    size = options.resolution
    if options.texel_density is not None:
        size = math.ceil(math.sqrt(world / max(uv_area, 1e-30)) * options.texel_density)
        _check_size(size, size, options)
    charted = tuple(
        ChartedInstance(
            vertex_source=np.arange(len(inst.positions), dtype=np.int64),
            uv=inst.uv1.copy(),
            triangles=inst.triangles.copy(),
        )
        for inst in scene.instances
    )
    return Atlas(
        width=size,
        height=size,
        instances=charted,
        source="TEXCOORD_1",
        reason="every primitive carries its own TEXCOORD_1",
        chart_count=0,
        texels_per_unit=size * math.sqrt(uv_area / max(world, 1e-300)),
    )


def _atlas_from_xatlas(scene: Scene, options: BakeOptions, reason: str) -> Atlas:
    import xatlas

    # xatlas works in float32 with absolute epsilons: give it the scene at unit size, so
    # charting does not change with the asset's scale.
    origin, extent = scene.bounds[0], max(scene.extent, 1e-300)
    # All instances go to xatlas as one mesh: with one add_mesh per instance, xatlas 0.0.11
    # crashes now and then (a race in its threaded mesh import). Each instance is moved to a
    # cell of its own in a grid, so no vertex of one is colocated with another's and every
    # chart stays within one instance.
    grid = max(1, math.ceil(len(scene.instances) ** (1 / 3)))
    used_vertices, positions, triangles, face_counts, offset = [], [], [], [], 0
    for index, inst in enumerate(scene.instances):
        used = np.unique(inst.triangles)
        remap = np.full(len(inst.positions), -1, dtype=np.int64)
        remap[used] = np.arange(len(used)) + offset
        cell = np.array([index % grid, index // grid % grid, index // (grid * grid)], dtype=np.float64)
        positions.append((inst.positions[used] - origin) / extent + 2.0 * cell)
        triangles.append(remap[inst.triangles])
        used_vertices.append(used)
        face_counts.append(len(inst.triangles))
        offset += len(used)
    merged_positions = np.ascontiguousarray(np.concatenate(positions), dtype=np.float32)
    merged_triangles = np.ascontiguousarray(np.concatenate(triangles), dtype=np.uint32)

    def generate(resolution: int, texels_per_unit: float):
        atlas = xatlas.Atlas()
        atlas.add_mesh(merged_positions, merged_triangles)
        pack = xatlas.PackOptions()
        pack.resolution = resolution
        pack.texels_per_unit = texels_per_unit
        pack.padding = options.padding
        pack.bilinear = True
        pack.bruteForce = False
        try:
            atlas.generate(pack_options=pack)
        except Exception as exc:  # xatlas reports failures as RuntimeError
            raise UnwrapError(f"{scene.source.name}: xatlas failed ({exc})") from None
        return atlas

    if options.texel_density is not None:
        atlas = generate(0, options.texel_density * extent)
        _check_size(atlas.width, atlas.height, options)
        width, height = atlas.width, atlas.height
    else:
        width = height = options.resolution
        # xatlas's own estimate of texels per unit overshoots the resolution; shrink the
        # density until every chart fits one page of exactly resolution² texels.
        atlas = generate(options.resolution, 0.0)
        density = atlas.texels_per_unit * min(1.0, 0.98 * options.resolution / max(atlas.width, atlas.height))
        for _ in range(12):
            atlas = generate(options.resolution, density)
            if atlas.atlas_count == 1 and atlas.width <= width and atlas.height <= height:
                break
            density *= 0.9
        else:
            raise UnwrapError(
                f"{scene.source.name}: the charts do not fit one {width}x{height} atlas with "
                f"padding {options.padding}; raise --resolution or lower --padding"
            )
    vmapping, tris, uv = atlas[0]
    vmapping = np.asarray(vmapping, dtype=np.int64)
    tris = np.asarray(tris, dtype=np.int64)
    uv = np.asarray(uv, dtype=np.float64) * [atlas.width / width, atlas.height / height]
    # Split the merged result back per instance: faces keep their order, and xatlas emits
    # each output vertex for the faces of one input vertex, so vertices follow faces.
    all_used = np.concatenate(used_vertices)
    charted, first_face = [], 0
    for used, faces in zip(used_vertices, face_counts):
        inst_tris = tris[first_face:first_face + faces]
        own = np.unique(inst_tris)
        local = np.full(len(vmapping), -1, dtype=np.int64)
        local[own] = np.arange(len(own))
        charted.append(ChartedInstance(vertex_source=all_used[vmapping[own]], uv=uv[own], triangles=local[inst_tris]))
        first_face += faces
    return Atlas(
        width=width,
        height=height,
        instances=tuple(charted),
        source="xatlas",
        reason=reason,
        chart_count=int(atlas.chart_count),
        texels_per_unit=float(atlas.texels_per_unit) / extent,
    )


def _check_size(width: int, height: int, options: BakeOptions) -> None:
    if max(width, height) > options.max_resolution:
        raise UnwrapError(
            f"--texel-density {options.texel_density} needs a {width}x{height} lightmap, above "
            f"the limit of {options.max_resolution}; lower the density"
        )


def _area(points: np.ndarray, triangles: np.ndarray) -> float:
    p = points[triangles]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    if points.shape[1] == 2:
        return float(0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum())
    return float(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum())
