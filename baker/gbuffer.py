"""Stage 3, texel G-buffer: one receiver sample per lightmap texel.

The report's camera image plane, replaced by texture space (its future-work item): every
texel that a triangle of the atlas touches gets a world position, a normal and an albedo.
Rasterization is conservative, so texels on chart borders that a triangle only partly covers
still get a sample, clamped inside that triangle. Each texel also carries the world area it
stands for (every triangle's part inside its square), which makes it a patch of surface
that can send light on (emitting texels, and the texels' light after each bounce).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .geometry import TriangleSoup, coverage_at, emission_at, opacity_at, surface_at
from .kernels.texel_raster import rasterize_texels, texel_areas


@dataclass(frozen=True)
class TexelGBuffer:
    width: int
    height: int
    covered: np.ndarray  # (H, W) bool: the texel has a sample
    triangle: np.ndarray  # (H, W) int32 soup triangle of the sample, -1 where uncovered
    texel_index: np.ndarray  # (N, 2) int32 (row, column) of each covered texel, row-major order
    position: np.ndarray  # (N, 3) float64 world
    normal: np.ndarray  # (N, 3) float64 unit shading normal (interpolated)
    geometric_normal: np.ndarray  # (N, 3) float64 unit
    albedo: np.ndarray  # (N, 3) float32 linear RGB (8-bit textures and factors need no more: 150 MB less at 4096²)
    instance: np.ndarray  # (N,) int32 the mesh instance each texel lies on
    centre_covered: int  # texels whose centre lies inside their triangle
    degenerate_uv_triangles: int  # triangles with zero area in the lightmap, not rasterized
    cut_out: int = 0  # texels whose sample falls where alpha cuts the surface away: no receivers
    area: np.ndarray | None = None  # (N,) float64 world area of the surface inside each texel's square
    emission: np.ndarray | None = None  # (N, 3) float64 emitted radiance L_e at each sample; None: nothing emits
    opacity: np.ndarray | None = None  # (N,) float64 share of the light each sample's surface stops; None: all 1

    @property
    def reflectance(self) -> np.ndarray:
        """(N, 3) the share of the light arriving at each texel that it reflects: albedo x
        opacity (DESIGN.md, "Alpha"); float32 as the albedo is where nothing is see-through."""
        return self.albedo if self.opacity is None else self.albedo * self.opacity[:, None]

    @property
    def count(self) -> int:
        return len(self.texel_index)

    @property
    def texel_triangle(self) -> np.ndarray:
        """(N,) int32 the soup triangle each covered texel lies on."""
        return self.triangle[self.texel_index[:, 0], self.texel_index[:, 1]]

    def rows(self, rows: np.ndarray) -> "TexelGBuffer":
        """The G-buffer of texels `rows` alone (every per-texel array taken at them; the images kept)."""
        per_texel = ("texel_index", "position", "normal", "geometric_normal", "albedo", "instance", "area",
                     "emission", "opacity")
        return dataclasses.replace(self, **{name: getattr(self, name)[rows] for name in per_texel
                                            if getattr(self, name) is not None})

    def to_image(self, values: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """Scatter per-texel values (N, C) into an (H, W, C) image."""
        image = np.full((self.height, self.width, values.shape[1]), fill, dtype=values.dtype)
        image[self.texel_index[:, 0], self.texel_index[:, 1]] = values
        return image


def build_texel_gbuffer(soup: TriangleSoup, width: int, height: int) -> TexelGBuffer:
    """Rasterize `soup` in its lightmap uv at width x height texels."""
    uv_px = np.ascontiguousarray(soup.lightmap_uv * np.array([width, height], dtype=np.float64))
    triangle = np.full((height, width), -1, dtype=np.int32)
    bary = np.zeros((height, width, 2))
    dist2 = np.full((height, width), np.inf)
    degenerate = rasterize_texels(uv_px, triangle, bary, dist2)
    # Where alpha (MASK below its cutoff, BLEND at 0) cuts the surface away there is nothing to
    # receive light: such texels are left uncovered, and dilation fills them from their neighbours.
    rows, cols = np.nonzero((triangle >= 0) & soup.see_through[np.maximum(triangle, 0)])
    cut = coverage_at(soup, triangle[rows, cols], bary[rows, cols]) <= 0.0
    triangle[rows[cut], cols[cut]] = -1
    covered = triangle >= 0
    rows, cols = np.nonzero(covered)
    surface = surface_at(soup, triangle[rows, cols], bary[rows, cols])
    area = np.zeros((height, width))
    corners = soup.positions
    world_area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    texel_areas(uv_px, world_area, area)
    return TexelGBuffer(
        width=width,
        height=height,
        covered=covered,
        triangle=triangle,
        texel_index=np.stack([rows.astype(np.int32), cols.astype(np.int32)], axis=1),
        position=surface.position,
        normal=surface.normal,
        geometric_normal=surface.geometric_normal,
        albedo=surface.albedo.astype(np.float32),
        instance=soup.instance[triangle[rows, cols]],
        centre_covered=int((dist2[rows, cols] == 0.0).sum()),
        degenerate_uv_triangles=int(degenerate),
        cut_out=int(cut.sum()),
        area=area[rows, cols],
        emission=emission_at(soup, triangle[rows, cols], bary[rows, cols]) if soup.emissive_uv is not None else None,
        opacity=opacity_at(soup, triangle[rows, cols], bary[rows, cols]) if soup.opacity is not None else None,
    )
