"""Stage 7, dilation: baked values pushed out of the charts into every uncovered texel.

Bilinear filtering at a chart border mixes in texels outside the chart, and mip-mapping mixes
in texels far from it; filling every uncovered texel with its nearest covered texel's value
means neither ever pulls in black.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def dilate(image: np.ndarray, covered: np.ndarray) -> tuple[np.ndarray, int]:
    """The (H, W, C) image with its uncovered texels set to their nearest covered texel's value,
    in place (a 4096² lightmap's copy would be 400 MB more); and how many were set."""
    if covered.all() or not covered.any():
        return image, 0
    empty = ~covered
    rows, cols = ndimage.distance_transform_edt(empty, return_distances=False, return_indices=True)
    image[empty] = image[rows[empty], cols[empty]]
    return image, int(empty.sum())
