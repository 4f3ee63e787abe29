"""The numpy 3x3 filters of agpipe.terrain.layers equal scipy.ndimage's (the oracle)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from agpipe.terrain.layers import all3x3, max3x3


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (6, 1), (2, 2), (17, 23)])
@pytest.mark.parametrize("seed", [0, 1])
def test_max3x3_equals_ndimage_maximum_filter(shape: tuple[int, int], seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=shape) * 100.0
    a[rng.random(shape) < 0.3] = -np.inf  # holes, as flight_base marks them
    expected = ndimage.maximum_filter(a, size=3, mode="nearest")
    np.testing.assert_array_equal(max3x3(a), expected)


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (6, 1), (3, 3), (17, 23)])
@pytest.mark.parametrize("p_valid", [0.5, 0.95, 1.0])
def test_all3x3_equals_ndimage_minimum_filter(shape: tuple[int, int], p_valid: float) -> None:
    rng = np.random.default_rng(7)
    valid = rng.random(shape) < p_valid
    expected = ndimage.minimum_filter(valid.astype(np.uint8), size=3, mode="constant") > 0
    np.testing.assert_array_equal(all3x3(valid), expected)
