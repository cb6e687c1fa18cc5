"""The cell's support check against hand-worked cases (cell.planning.support)."""

import numpy as np

from cell.planning.support import stands, support_map
from policy.observation import Placement
from policy.packing import feasible_height


def placed(x, y, l, w, z):
    return Placement(x=x, y=y, z=z, l=l, w=w, h=5, rotated=False)


def test_the_floor_always_carries():
    assert stands(np.zeros((20, 20)), placed(3, 3, 10, 10, 0), margin_cells=0.5)


def test_a_box_on_a_whole_plateau_stands():
    hm = np.zeros((30, 30), np.int32)
    hm[5:25, 5:25] = 8
    assert stands(support_map(hm, 1), placed(8, 8, 10, 10, 8), margin_cells=0.5)


def test_a_centre_over_the_plateau_edge_does_not_stand_though_the_grid_rule_says_stable():
    # a 20 x 20 footprint at z 17: rows 0-10 read 17 (the 11th row is a box edge read one
    # cell wide, as the measured heightmap does), the rest 14. 55% support: the paper's rule
    # calls it stable; the real plateau ends at row 10, the centre of mass at row 10.0
    hm = np.full((20, 20), 14, np.int32)
    hm[:11] = 17
    assert feasible_height(hm, 30, 0, 0, 20, 20, 5) == 17  # the policy's mask allows it
    assert not stands(support_map(hm, 1), placed(0, 0, 20, 20, 17), margin_cells=0.5)
    # two more rows of real support put the centre a cell and a half inside: it stands
    hm[:13] = 17
    assert stands(support_map(hm, 1), placed(0, 0, 20, 20, 17), margin_cells=0.5)


def test_a_one_cell_ridge_carries_nothing():
    hm = np.zeros((20, 20), np.int32)
    hm[:, 10] = 6
    assert not stands(hm, placed(5, 5, 10, 10, 6), margin_cells=0.0)


def test_erosion_takes_only_the_rim_cells_of_a_plateau():
    hm = np.zeros((10, 10), np.int32)
    hm[2:8, 2:8] = 4
    eroded = support_map(hm, 1)
    assert (eroded[3:7, 3:7] == 4).all() and eroded[2].max() == 0 and eroded[:, 7].max() == 0
    assert (support_map(hm, 0) == hm).all()


def test_cells_in_the_buffer_ring_do_not_carry_the_box():
    # a 24 x 25 plan at z 20: the plateau under rows 0-9 and a neighbour's edge along the
    # plan's last column (y 24), which the buffer ring covers but the 22 x 23 box does not
    hm = np.full((30, 30), 10, np.int32)
    hm[:10, :] = 20
    hm[:21, 23:] = 20
    p = placed(0, 0, 24, 25, 20)
    assert stands(support_map(hm, 1), p, margin_cells=0.5)  # the ring's strip widens the hull
    assert not stands(support_map(hm, 1), p, margin_cells=0.5, box_cells=(22.0, 23.0))
