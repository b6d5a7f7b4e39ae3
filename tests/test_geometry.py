"""Small geometry helpers against the numpy functions they stand in for."""

from __future__ import annotations

import numpy as np
import pytest

from wheelarm.geometry import cyclic_next


@pytest.mark.parametrize("shape", [(1,), (4,), (4, 2), (7, 3), (0, 2)])
def test_cyclic_next_is_roll_by_minus_one(shape: tuple[int, ...]) -> None:
    rows = np.random.default_rng(0).normal(size=shape)
    np.testing.assert_array_equal(cyclic_next(rows), np.roll(rows, -1, axis=0))
