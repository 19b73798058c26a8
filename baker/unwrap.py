"""Stage 2, unwrap: lightmap UVs (TEXCOORD_1) for every mesh instance, packed in one atlas.

xatlas charts and packs all instances together, each instance with charts of its own. An asset
whose every primitive already has TEXCOORD_1, used by one instance each, keeps it unless
`unwrap` forces new ones.

UV convention (DESIGN.md): uv (0, 0) is the left edge of the image's top row, v grows
downwards, texel (i, j) covers [i, i+1) x [j, j+1) in uv * (width, height).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from .asset_warnings import warning
from .errors import UnwrapError
from .kernels.texel_raster import count_centre_coverage
from .options import BakeOptions
from .scene import Scene
from .xatlas_atlas import XatlasAtlas


@dataclass(frozen=True)
class ChartedInstance:
    """Lightmap layout of one MeshInstance (seams split vertices, so there are V' >= V)."""

    vertex_source: np.ndarray  # (V',) int64: index of the instance vertex each new vertex copies
    uv: np.ndarray  # (V', 2) float64 lightmap uv in [0, 1] of its triangles' page
    triangles: np.ndarray  # (F, 3) int64 into the V' vertices, same order as the instance's
    page: np.ndarray | None = None  # (F,) int64 the atlas page of each triangle; None: page 0


@dataclass(frozen=True)
class AtlasPage:
    """One lightmap image of the atlas: its own EXR, and its own texture in the baked asset."""

    name: str  # "lightmap" for an atlas of one page, else the mesh's (per-mesh) or page<k>
    width: int
    height: int
    row: int  # the first row of the canvas it takes (pages are stacked, PAGE_GAP rows apart)


@dataclass(frozen=True)
class Atlas:
    """The lightmap layout: pages, stacked into one canvas that the texel G-buffer and the
    lightmap array cover (one page: the canvas is that page)."""

    width: int  # canvas texels (the widest page)
    height: int  # canvas texels (every page and the gaps between them)
    instances: tuple[ChartedInstance, ...]  # parallel to Scene.instances
    source: str  # "xatlas" or "TEXCOORD_1"
    reason: str  # why this source was used, for the report
    chart_count: int
    texels_per_unit: float  # texels per scene unit (world length)
    pages: tuple[AtlasPage, ...] = ()  # () for one page covering the canvas
    layout: str = "shared"  # "shared": one atlas for every mesh; "per-mesh": a page per placed mesh
    notes: tuple[dict, ...] = ()  # warnings (asset_warnings.warning) the layout has to give

    @property
    def page_list(self) -> tuple[AtlasPage, ...]:
        return self.pages or (AtlasPage("lightmap", self.width, self.height, 0),)

    def canvas_uv(self, index: int) -> np.ndarray:
        """(F, 3, 2) lightmap uv of instance `index`'s corners in the canvas (uv x (width,
        height) are canvas texels)."""
        chart = self.instances[index]
        uv = chart.uv[chart.triangles]
        if not self.pages:
            return uv
        page = chart.page if chart.page is not None else np.zeros(len(chart.triangles), np.int64)
        size = np.array([[p.width, p.height] for p in self.pages], dtype=np.float64)[page]
        row = np.array([p.row for p in self.pages], dtype=np.float64)[page]
        texels = uv * size[:, None, :]
        texels[:, :, 1] += row[:, None]
        return texels / [self.width, self.height]


# An asset's TEXCOORD_1 whose triangles overlap on more than this share of the texels they
# cover is a texture layout, not a lightmap layout (overlapping charts would share texels).
MAX_OWN_UV1_OVERLAP = 0.005
PAGE_GAP = 4  # canvas rows between pages: no texel of one page's charts reaches the next
MIN_PAGE = 8  # a per-mesh page is at least this many texels a side


def unwrap(scene: Scene, options: BakeOptions) -> Atlas:
    """Choose or make the lightmap UVs of `scene` at the size `options` ask for, in one shared
    atlas or a page per placed mesh (`options.atlas`; auto: per mesh where the asset's own
    TEXCOORD_1 overlaps across meshes, or a mesh is instanced, but each mesh's is a layout)."""
    meshes = _mesh_groups(scene)
    if options.unwrap:
        return _atlas_from_xatlas(scene, options, "--unwrap was given",
                                  meshes if options.atlas == "per-mesh" else None)
    shared = _own_uv1_problem(scene, range(len(scene.instances)), options.resolution)
    if shared is None and options.atlas != "per-mesh":
        return _atlas_from_uv1(scene, options, None)
    each = next((problem for members in meshes.values()
                 if (problem := _own_uv1_problem(scene, members, options.resolution)) is not None), None)
    across = shared is not None and shared[0] in ("overlap", "instanced")
    if options.atlas == "per-mesh" or (options.atlas == "auto" and across and each is None):
        if each is None:
            return _atlas_from_uv1(scene, options, meshes)
        return _atlas_from_xatlas(scene, options, each[1], meshes)
    return _atlas_from_xatlas(scene, options, shared[1], None)


def _mesh_groups(scene: Scene) -> dict[str, list[int]]:
    """The instances of every placed mesh (a node's, or one EXT_mesh_gpu_instancing
    instance's), by a name unique among them: the mesh's, with its node's where it is placed
    more than once."""
    placed: dict[tuple, list[int]] = {}
    for index, inst in enumerate(scene.instances):
        placed.setdefault((inst.node, inst.gpu_instance), []).append(index)
    meshes = scene.document.get("meshes")
    nodes = scene.document.get("nodes")
    mesh_of = {key: scene.instances[members[0]].mesh for key, members in placed.items()}
    count = Counter(mesh_of.values())
    groups: dict[str, list[int]] = {}
    for key, members in placed.items():
        mesh = mesh_of[key]
        name = meshes[mesh].get("name") or f"mesh{mesh}"
        if count[mesh] > 1:
            name += "@" + (nodes[key[0]].get("name") or f"node{key[0]}") + (f"#{key[1]}" if key[1] >= 0 else "")
        unique, n = name, 1
        while unique in groups:
            n += 1
            unique = f"{name}~{n}"
        groups[unique] = members
    return groups


def _own_uv1_problem(scene: Scene, members, resolution: int) -> tuple[str, str] | None:
    """(kind, why) the asset's TEXCOORD_1 of the instances `members` cannot serve as one
    lightmap layout, or None if it can; kind is missing, instanced, outside, empty or overlap."""
    instances = [scene.instances[i] for i in members]
    missing = [inst.name for inst in instances if inst.uv1 is None]
    if missing:
        return "missing", f"{len(missing)} of {len(instances)} mesh instances have no TEXCOORD_1"
    shared = Counter((inst.mesh, inst.primitive) for inst in instances)
    if max(shared.values()) > 1:
        return "instanced", "a mesh with TEXCOORD_1 is instanced, and instances need charts of their own"
    for inst in instances:
        uv = inst.uv1[np.unique(inst.triangles)]
        if uv.min() < -1e-6 or uv.max() > 1 + 1e-6:
            return "outside", f"TEXCOORD_1 of {inst.name} leaves the unit square"
        if _area(inst.uv1, inst.triangles) <= 1e-12:
            return "empty", f"TEXCOORD_1 of {inst.name} has no area"
    count = np.zeros((resolution, resolution), dtype=np.int32)
    for inst in instances:
        count_centre_coverage(np.ascontiguousarray(inst.uv1[inst.triangles] * resolution), count)
    overlap = (count > 1).sum() / max(1, (count > 0).sum())
    if overlap > MAX_OWN_UV1_OVERLAP:
        return "overlap", f"TEXCOORD_1 overlaps itself on {overlap:.0%} of its texels"
    return None


def _stack(sizes: list[tuple[str, int, int]]) -> tuple[int, int, tuple[AtlasPage, ...]]:
    """Canvas width, height and pages of pages (name, width, height) stacked top to bottom."""
    if len(sizes) == 1:
        return sizes[0][1], sizes[0][2], ()
    pages, row = [], 0
    for name, width, height in sizes:
        pages.append(AtlasPage(name, width, height, row))
        row += height + PAGE_GAP
    return max(w for _, w, _ in sizes), row - PAGE_GAP, tuple(pages)


def _page_names(names: list[str]) -> list[str]:
    """Names for pages that are file-name safe and unique."""
    out = []
    for name in names:
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name) or "page"
        unique, n = safe, 1
        while unique in out:
            n += 1
            unique = f"{safe}_{n}"
        out.append(unique)
    return out


def _atlas_from_uv1(scene: Scene, options: BakeOptions, meshes: dict[str, list[int]] | None) -> Atlas:
    """The asset's own TEXCOORD_1: one atlas (meshes None) or a page per placed mesh, each page
    the same texels per unit: --texel-density, or the density at which the pages together
    hold --resolution squared texels."""
    groups = meshes or {"lightmap": list(range(len(scene.instances)))}
    world = {name: sum(_area(scene.instances[i].positions, scene.instances[i].triangles) for i in members)
             for name, members in groups.items()}
    uv_area = {name: max(sum(_area(scene.instances[i].uv1, scene.instances[i].triangles) for i in members), 1e-30)
               for name, members in groups.items()}
    notes = []
    if options.texel_density is not None:
        density = options.texel_density
    elif meshes is None:
        density = options.resolution * math.sqrt(uv_area["lightmap"] / max(world["lightmap"], 1e-300))
    else:
        density = options.resolution / math.sqrt(sum(world[n] / uv_area[n] for n in groups))
    sizes = []
    for name in groups:
        if meshes is None and options.texel_density is None:
            side = options.resolution
        else:
            side = math.ceil(math.sqrt(world[name] / uv_area[name]) * density)
        if side > options.max_resolution:
            notes.append(warning("page_size_capped", (
                f"the lightmap of '{name}' would need {side}x{side} texels at {density:.3g} texels per unit: capped at "
                f"--max-resolution {options.max_resolution} (its own TEXCOORD_1 cannot be split into pages)")))
            side = options.max_resolution
        side = max(side, MIN_PAGE if meshes is not None else 1)
        sizes.append((name, side, side))
    names = _page_names(list(groups)) if meshes is not None else ["lightmap"]
    width, height, pages = _stack([(n, w, h) for n, (_, w, h) in zip(names, sizes)])
    page_of = {i: k for k, members in enumerate(groups.values()) for i in members}
    charted = tuple(
        ChartedInstance(
            vertex_source=np.arange(len(inst.positions), dtype=np.int64),
            uv=inst.uv1.copy(),
            triangles=inst.triangles.copy(),
            page=np.full(len(inst.triangles), page_of[i], dtype=np.int64),
        )
        for i, inst in enumerate(scene.instances)
    )
    total_world = sum(world.values())
    texels = sum(w * h * uv_area[name] for (name, w, h) in sizes)
    return Atlas(
        width=width,
        height=height,
        instances=charted,
        source="TEXCOORD_1",
        reason=("every primitive carries its own TEXCOORD_1" if meshes is None else
                "each mesh's own TEXCOORD_1 is a lightmap layout, but they overlap each other (or a mesh is "
                "placed more than once): one lightmap per mesh"),
        chart_count=0,
        texels_per_unit=math.sqrt(texels / max(total_world, 1e-300)),
        pages=pages,
        layout="shared" if meshes is None else "per-mesh",
        notes=tuple(notes),
    )


def _atlas_from_xatlas(scene: Scene, options: BakeOptions, reason: str,
                       meshes: dict[str, list[int]] | None) -> Atlas:
    """New charts by xatlas: one atlas for every instance (meshes None), or a page per placed
    mesh; at --texel-density, charts that do not fit one --max-resolution page go on more."""
    origin, extent = scene.bounds[0], max(scene.extent, 1e-300)
    groups = meshes or {"lightmap": list(range(len(scene.instances)))}
    world = {name: sum(_area(scene.instances[i].positions, scene.instances[i].triangles) for i in members)
             for name, members in groups.items()}
    total_world = max(sum(world.values()), 1e-300)
    charted: list[ChartedInstance | None] = [None] * len(scene.instances)
    sizes, charts, texels_per_unit = [], 0, []
    for group_name, members in groups.items():
        if options.texel_density is not None:
            side = None
        elif meshes is None:
            side = options.resolution
        else:  # the pages share resolution² texels as their meshes share the surface
            side = max(MIN_PAGE, round(options.resolution * math.sqrt(world[group_name] / total_world)))
        pages, group_charted, count, tpu = _xatlas_pages(scene, members, options, side, origin, extent)
        for i, chart in zip(members, group_charted):
            charted[i] = dataclasses.replace(chart, page=chart.page + len(sizes))
        if len(pages) == 1:
            sizes.append((group_name, *pages[0]))
        else:
            sizes += [(f"{group_name}{k}" if meshes is None and group_name == "lightmap" else f"{group_name}_{k}", w, h)
                      for k, (w, h) in enumerate(pages)]
        charts += count
        texels_per_unit.append(tpu)
    if meshes is None and len(sizes) > 1:
        sizes = [(f"page{k}", w, h) for k, (_, w, h) in enumerate(sizes)]
    names = _page_names([n for n, _, _ in sizes]) if len(sizes) > 1 else ["lightmap"]
    width, height, pages = _stack([(n, w, h) for n, (_, w, h) in zip(names, sizes)])
    return Atlas(
        width=width,
        height=height,
        instances=tuple(charted),
        source="xatlas",
        reason=reason,
        chart_count=charts,
        texels_per_unit=float(np.mean(texels_per_unit)),
        pages=pages,
        layout="shared" if meshes is None else "per-mesh",
    )


def _xatlas_pages(scene: Scene, members: list[int], options: BakeOptions, side: int | None, origin, extent):
    """xatlas charts of the instances `members` on pages: one side x side page (side given),
    or at --texel-density one page as large as needed, or, where that is above
    --max-resolution, as many --max-resolution pages as the charts need. Returns ([(width,
    height)] of the pages, [ChartedInstance] parallel to members with pages from 0, the
    chart count, texels per scene unit)."""
    import xatlas

    # xatlas works in float32 with absolute epsilons: give it the scene at unit size, so
    # charting does not change with the asset's scale.
    # All instances go to xatlas as one mesh: with one add_mesh per instance, xatlas 0.0.11
    # crashes now and then (a race in its threaded mesh import). Each instance is moved to a
    # cell of its own in a grid, so no vertex of one is colocated with another's and every
    # chart stays within one instance.
    instances = [scene.instances[i] for i in members]
    grid = max(1, math.ceil(len(instances) ** (1 / 3)))
    used_vertices, positions, triangles, face_counts, offset = [], [], [], [], 0
    for index, inst in enumerate(instances):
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

    def generate(resolution: int, texels_per_unit: float) -> XatlasAtlas:
        made = XatlasAtlas()
        made.atlas.add_mesh(merged_positions, merged_triangles)
        pack = xatlas.PackOptions()
        pack.resolution = resolution
        pack.texels_per_unit = texels_per_unit
        pack.padding = options.padding
        pack.bilinear = True
        pack.bruteForce = False
        try:
            made.atlas.generate(pack_options=pack)
        except Exception as exc:  # xatlas reports failures as RuntimeError
            made.close()
            raise UnwrapError(f"{scene.source.name}: xatlas failed ({exc})") from None
        return made

    def regenerate(previous: XatlasAtlas, resolution: int, texels_per_unit: float) -> XatlasAtlas:
        previous.close()
        return generate(resolution, texels_per_unit)

    if side is None:
        made = generate(0, options.texel_density * extent)
        if max(made.atlas.width, made.atlas.height) > options.max_resolution:
            # Too large for one page: xatlas packs the charts into pages of the largest size.
            made = regenerate(made, options.max_resolution, options.texel_density * extent)
        width, height = made.atlas.width, made.atlas.height
    else:
        width = height = side
        # xatlas's own estimate of texels per unit overshoots the resolution; shrink the
        # density until every chart fits one page of exactly resolution² texels.
        made = generate(side, 0.0)
        density = made.atlas.texels_per_unit * min(1.0, 0.98 * side / max(made.atlas.width, made.atlas.height))
        for _ in range(12):
            made = regenerate(made, side, density)
            if made.atlas.atlas_count == 1 and made.atlas.width <= width and made.atlas.height <= height:
                break
            density *= 0.9
        else:
            made.close()
            raise UnwrapError(
                f"{scene.source.name}: the charts do not fit one {width}x{height} atlas with "
                f"padding {options.padding}; raise --resolution or lower --padding"
            )
    with made:
        atlas = made.atlas
        vmapping, tris, uv = atlas[0]
        # A vertex xatlas placed in no chart (of a face it left out, such as a zero-area one)
        # has atlas 2^32 - 1: such a face takes the page of a corner that has one, or page 0.
        vertex_page = np.asarray(atlas.get_mesh_vertex_assignment(0)[0], dtype=np.int64)
        atlas_size = (atlas.width, atlas.height)
        page_count = max(int(atlas.atlas_count), 1)
        chart_count = int(atlas.chart_count)
        texels_per_unit = float(atlas.texels_per_unit)
        del atlas  # so that closing `made` drops the last reference
    vmapping = np.asarray(vmapping, dtype=np.int64)
    tris = np.asarray(tris, dtype=np.int64)
    uv = np.asarray(uv, dtype=np.float64) * [atlas_size[0] / width, atlas_size[1] / height]
    vertex_page[vertex_page >= page_count] = -1
    # Split the merged result back per instance: faces keep their order, and xatlas emits
    # each output vertex for the faces of one input vertex, so vertices follow faces.
    all_used = np.concatenate(used_vertices)
    charted, first_face = [], 0
    for used, faces in zip(used_vertices, face_counts):
        inst_tris = tris[first_face:first_face + faces]
        own = np.unique(inst_tris)
        local = np.full(len(vmapping), -1, dtype=np.int64)
        local[own] = np.arange(len(own))
        corner_pages = vertex_page[inst_tris]
        charted.append(ChartedInstance(vertex_source=all_used[vmapping[own]], uv=uv[own], triangles=local[inst_tris],
                                       page=np.maximum(corner_pages.max(axis=1), 0)))
        first_face += faces
    pages = [(width, height)] * page_count
    return pages, charted, chart_count, texels_per_unit / extent


def _area(points: np.ndarray, triangles: np.ndarray) -> float:
    p = points[triangles]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    if points.shape[1] == 2:
        return float(0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum())
    return float(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum())
