"""Datasets in other bins: Bin-10 s scaling and the real cell's grid (bin and item scale apart)."""

import numpy as np
import pytest

from policy.dataset import load_dataset, rs_item_types
from policy.errors import InputError


@pytest.fixture(scope="module")
def rs10():
    return load_dataset().head(20)


def test_real_cell_grid_holds_the_bin30_items_of_the_same_sequences(rs10):
    cell = rs10.with_bin((80, 52, 30), item_scale=3)
    assert cell.bin_size == (80, 52, 30)
    np.testing.assert_array_equal(cell.items, 3 * rs10.items)
    # every item is one of {3, 6, 9, 12, 15}^3, and the types are those of Bin-30
    assert set(np.unique(cell.items)) <= {3, 6, 9, 12, 15}
    np.testing.assert_array_equal(np.sort(cell.item_types, axis=0), np.sort(rs_item_types(3), axis=0))


def test_scaled_is_the_bin_and_the_items_times_s(rs10):
    big = rs10.scaled(5)
    assert big.bin_size == (50, 50, 50)
    np.testing.assert_array_equal(big.items, 5 * rs10.items)
    same = rs10.with_bin((50, 50, 50), item_scale=5)
    np.testing.assert_array_equal(big.items, same.items)
    np.testing.assert_array_equal(rs10.with_bin((12, 11, 10)).items, rs10.items)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: d.with_bin((80, 52, 30), item_scale=0), "item scale must be a positive integer"),
        (lambda d: d.with_bin((80, 52, 30), item_scale=2.5), "item scale must be a positive integer"),
        (lambda d: d.with_bin((20, 20, 20), item_scale=5), "does not fit"),  # 25-cell items
        (lambda d: d.scaled(-1), "bin scale must be a positive integer"),
    ],
)
def test_bad_scales_are_input_errors(rs10, make, message):
    with pytest.raises(InputError, match=message):
        make(rs10)
