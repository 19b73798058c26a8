"""Stage 7, dilation: baked values pushed out of the charts into every uncovered texel.

Bilinear filtering at a chart border mixes in texels outside the chart, and mip-mapping mixes
in texels far from it; filling every uncovered texel with its nearest covered texel's value
means neither ever pulls in black.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def dilate(image: np.ndarray, covered: np.ndarray) -> tuple[np.ndarray, int]:
    """(H, W, C) image with uncovered texels set to their nearest covered texel; and their count."""
    if covered.all() or not covered.any():
        return image.copy(), 0
    _, (rows, cols) = ndimage.distance_transform_edt(~covered, return_indices=True)
    return image[rows, cols], int((~covered).sum())
