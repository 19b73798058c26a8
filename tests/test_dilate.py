"""Dilation: every texel outside the charts takes the value of its nearest covered texel."""

import numpy as np

from baker.dilate import dilate


def test_every_dilated_texel_equals_its_nearest_covered_texel():
    rng = np.random.default_rng(3)
    height, width = 23, 31
    covered = np.zeros((height, width), dtype=bool)
    for _ in range(5):  # a few rectangular charts, and scattered single texels
        r, c = rng.integers(0, height - 4), rng.integers(0, width - 6)
        covered[r:r + rng.integers(1, 5), c:c + rng.integers(1, 7)] = True
    covered[rng.integers(0, height, 8), rng.integers(0, width, 8)] = True
    image = np.where(covered[..., None], rng.random((height, width, 3)), 0.0)
    dilated, count = dilate(image, covered)
    assert count == (~covered).sum()
    np.testing.assert_array_equal(dilated[covered], image[covered])
    rows, cols = np.nonzero(covered)
    for r, c in zip(*np.nonzero(~covered)):
        d2 = (rows - r) ** 2 + (cols - c) ** 2
        nearest = d2 == d2.min()  # ties: any of the equally near texels will do
        candidates = image[rows[nearest], cols[nearest]]
        assert np.any(np.all(candidates == dilated[r, c], axis=1)), (r, c)


def test_nothing_or_everything_covered_leaves_the_image_as_it_is():
    image = np.arange(24, dtype=float).reshape(2, 4, 3)
    for covered in (np.zeros((2, 4), bool), np.ones((2, 4), bool)):
        dilated, count = dilate(image, covered)
        np.testing.assert_array_equal(dilated, image)
        assert count == 0
