"""Stage 3, texel G-buffer: one receiver sample per lightmap texel.

The report's camera image plane, replaced by texture space (its future-work item): every
texel that a triangle of the atlas touches gets a world position, a normal and an albedo.
Rasterization is conservative, so texels on chart borders that a triangle only partly covers
still get a sample, clamped inside that triangle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import TriangleSoup, coverage_at, surface_at
from .kernels.texel_raster import rasterize_texels


@dataclass(frozen=True)
class TexelGBuffer:
    width: int
    height: int
    covered: np.ndarray  # (H, W) bool: the texel has a sample
    triangle: np.ndarray  # (H, W) int32 soup triangle of the sample, -1 where uncovered
    texel_index: np.ndarray  # (N, 2) int64 (row, column) of each covered texel, row-major order
    position: np.ndarray  # (N, 3) float64 world
    normal: np.ndarray  # (N, 3) float64 unit shading normal (interpolated)
    geometric_normal: np.ndarray  # (N, 3) float64 unit
    albedo: np.ndarray  # (N, 3) float64 linear RGB
    instance: np.ndarray  # (N,) int32 the mesh instance each texel lies on
    centre_covered: int  # texels whose centre lies inside their triangle
    degenerate_uv_triangles: int  # triangles with zero area in the lightmap, not rasterized
    cut_out: int = 0  # texels whose sample falls where alpha cuts the surface away: no receivers

    @property
    def count(self) -> int:
        return len(self.texel_index)

    @property
    def texel_triangle(self) -> np.ndarray:
        """(N,) int32 the soup triangle each covered texel lies on."""
        return self.triangle[self.texel_index[:, 0], self.texel_index[:, 1]]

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
    return TexelGBuffer(
        width=width,
        height=height,
        covered=covered,
        triangle=triangle,
        texel_index=np.stack([rows, cols], axis=1),
        position=surface.position,
        normal=surface.normal,
        geometric_normal=surface.geometric_normal,
        albedo=surface.albedo,
        instance=soup.instance[triangle[rows, cols]],
        centre_covered=int((dist2[rows, cols] == 0.0).sum()),
        degenerate_uv_triangles=int(degenerate),
        cut_out=int(cut.sum()),
    )
