"""Hand-worked cases of the packing rules of SPEC §2: resting height, bounds, stability."""

import numpy as np
import pytest

from policy.packing import feasible_height, place


def heightmap(L, W, cells=(), height=2):
    hm = np.zeros((L, W), np.int32)
    for x, y in cells:
        hm[x, y] = height
    return hm


def test_floor_is_stable():
    assert feasible_height(heightmap(10, 10), 10, 3, 3, 2, 2, 2) == 0


def test_rests_on_the_highest_cell_under_it():
    hm = heightmap(10, 10)
    hm[0:3, 0:4] = 2
    hm[3, 0] = 1
    # 4x4 footprint over the 3x4 block (12 of 16 cells at z=2): > 50 % support
    assert feasible_height(hm, 10, 0, 0, 4, 4, 3) == 2


def test_more_than_half_support_is_stable_without_hull():
    # support cells in one corner row of a 3x1 item: 2 of 3 > 50 %, centre (1, 0) still fine
    hm = heightmap(5, 5, [(0, 0), (1, 0)])
    assert feasible_height(hm, 5, 0, 0, 3, 1, 1) == 2


def test_single_support_cell_is_unstable():
    hm = heightmap(10, 10, [(1, 1)])  # exactly under the centre, still only one cell
    assert feasible_height(hm, 10, 0, 0, 3, 3, 1) == -1


@pytest.mark.parametrize(
    "cells, stable",
    [
        ([(0, 0), (2, 2)], True),  # centre (1, 1) on the diagonal segment
        ([(0, 0), (2, 0)], False),  # segment along the front edge misses the centre
        ([(0, 2), (2, 0)], True),  # the other diagonal
    ],
)
def test_two_support_cells(cells, stable):
    hm = heightmap(10, 10, cells)
    assert (feasible_height(hm, 10, 0, 0, 3, 3, 1) == 2) is stable


def test_two_cells_under_an_even_footprint():
    # 2x2 item: centre (0.5, 0.5) in cell-centre coordinates
    assert feasible_height(heightmap(4, 4, [(0, 0), (1, 1)]), 4, 0, 0, 2, 2, 1) == 2
    assert feasible_height(heightmap(4, 4, [(0, 0), (1, 0)]), 4, 0, 0, 2, 2, 1) == -1


@pytest.mark.parametrize(
    "n, cells, stable",
    [
        (3, [(0, 0), (2, 0), (1, 2)], True),  # triangle around the centre (1, 1)
        (3, [(0, 0), (1, 0), (0, 1)], False),  # triangle in one corner: centre outside
        (3, [(0, 0), (2, 2), (0, 1)], True),  # centre on the hull's edge counts as inside
        (3, [(0, 0), (1, 1), (2, 2)], True),  # collinear through the centre
        (3, [(0, 0), (1, 0), (2, 0)], False),  # collinear, centre off the line
        (4, [(0, 0), (0, 3), (3, 0), (3, 3)], True),  # four corners of a 4x4 item, centre (1.5, 1.5)
        (4, [(0, 0), (1, 0), (0, 1), (1, 1)], False),  # a 2x2 patch in one corner
    ],
)
def test_convex_hull_branch(n, cells, stable):
    hm = heightmap(6, 6, cells)
    assert (feasible_height(hm, 10, 0, 0, n, n, 1) == 2) is stable


def test_lower_cells_do_not_support():
    # the corner cells are at 1, only (2, 2) reaches the resting height 2
    hm = heightmap(6, 6, [(0, 0), (0, 2), (2, 0)], height=1)
    hm[2, 2] = 2
    assert feasible_height(hm, 10, 0, 0, 3, 3, 1) == -1


def test_item_taller_than_the_room_left():
    hm = heightmap(4, 4)
    hm[:, :] = 7
    assert feasible_height(hm, 10, 0, 0, 2, 2, 3) == 7
    assert feasible_height(hm, 10, 0, 0, 2, 2, 4) == -1


def test_bounds():
    hm = heightmap(6, 4)
    assert feasible_height(hm, 5, 4, 0, 2, 4, 1) == 0
    assert feasible_height(hm, 5, 5, 0, 2, 1, 1) == -1  # x + l > L
    assert feasible_height(hm, 5, 0, 1, 1, 4, 1) == -1  # y + w > W


def test_place_writes_the_top_over_the_footprint():
    hm = heightmap(5, 5)
    place(hm, 1, 2, 3, 2, 0, 4)
    expected = np.zeros((5, 5), np.int32)
    expected[1:4, 2:4] = 4
    np.testing.assert_array_equal(hm, expected)
