"""Hand-worked cases of the Placement Generator, the mask and the observation."""

import numpy as np
import pytest

from policy.ems import generate_ems
from policy.observation import N_EMS, build_observation, decode_action


def ems_set(hm, H):
    ems, n = generate_ems(np.asarray(hm, np.int32), H, N_EMS)
    assert not ems[n:].any(), "padded rows must be zero"
    return [tuple(int(v) for v in row) for row in ems[:n]]


def test_empty_bin_is_one_ems_covering_the_floor():
    assert ems_set(np.zeros((6, 4)), 5) == [(0, 0, 0, 6, 4, 5)]


def test_single_box_in_a_corner():
    hm = np.zeros((10, 10))
    hm[0:3, 0:4] = 2
    # the L-shaped floor gives two maximal rectangles; the box top sees the whole bin
    assert ems_set(hm, 10) == [(3, 0, 0, 10, 10, 10), (0, 4, 0, 10, 10, 10), (0, 0, 2, 10, 10, 10)]


def test_staircase():
    hm = np.zeros((4, 4))
    hm[0], hm[1], hm[2] = 3, 2, 1  # steps falling towards +x
    assert ems_set(hm, 10) == [
        (3, 0, 0, 4, 4, 10),
        (2, 0, 1, 4, 4, 10),
        (1, 0, 2, 4, 4, 10),
        (0, 0, 3, 4, 4, 10),
    ]


def test_two_boxes_in_opposite_corners():
    # boxes at the back-left (x 0-1, y 3-5) and front-right (x 3-5, y 0-1), both 4 high
    hm = np.zeros((6, 6))
    hm[0:2, 3:6] = 4
    hm[3:6, 0:2] = 4
    assert ems_set(hm, 10) == [
        (0, 0, 0, 3, 3, 10),  # the floor square in front of both boxes
        (2, 0, 0, 3, 6, 10),  # the column x = 2 between them, full depth
        (0, 2, 0, 6, 3, 10),  # the row y = 2, full width
        (2, 2, 0, 6, 6, 10),  # the back-right floor
        (0, 0, 4, 6, 6, 10),  # everything is <= 4: the whole bin at the boxes' top
        (3, 0, 4, 6, 6, 10),  # pass 1: grown only to +x/+y from the front-right box's corner
        (0, 3, 4, 6, 6, 10),  # pass 1: the same from the back-left box
    ]


def test_full_columns_give_no_ems():
    hm = np.full((3, 3), 5)
    hm[2, 2] = 2
    assert ems_set(hm, 5) == [(2, 2, 2, 3, 3, 5)]
    assert ems_set(np.full((3, 3), 5), 5) == []


def test_clipped_to_n_lowest():
    rng = np.random.default_rng(0)
    hm = rng.integers(0, 9, size=(30, 30))
    ems, n = generate_ems(hm.astype(np.int32), 10, 8)
    full, n_full = generate_ems(hm.astype(np.int32), 10, 10_000)
    assert n == 8 and n_full > 8
    np.testing.assert_array_equal(ems, full[:8])


def test_an_item_that_would_rest_below_the_ems_floor_is_masked_out():
    # a wall across the bin at x = 2..3: the EMS grown from its top covers the low floor
    hm = np.zeros((10, 10), np.int32)
    hm[2:4, :] = 2
    obs = build_observation(hm, (10, 10, 10), (1, 1, 1))
    rows = [tuple(r) for r in obs.ems_raw[: obs.n_ems]]
    over = rows.index((0, 0, 2, 10, 10, 10))
    floor = rows.index((0, 0, 0, 2, 10, 10))
    assert obs.rest_z[0, over] == 0 and not obs.action_mask[:, over].any()  # it would not sit at z = 2
    p = decode_action(obs, floor)
    assert (p.x, p.y, p.z) == (0, 0, 0)
    # a 3x1 item at (0, 0) does rest at z = 2, on the wall cell (2, 0) alone: unstable
    obs = build_observation(hm, (10, 10, 10), (3, 1, 1))
    assert obs.rest_z[0, over] == 2 and not obs.action_mask[0, over]


def test_item_taller_than_the_room_left_is_masked_out():
    hm = np.full((4, 4), 6, np.int32)
    assert build_observation(hm, (4, 4, 10), (2, 2, 4)).action_mask[:, 0].all()
    assert not build_observation(hm, (4, 4, 10), (2, 2, 5)).action_mask.any()


def test_rotation():
    # a 4x2 item in a 3x5 bin only fits rotated (footprint 2 along x, 4 along y)
    obs = build_observation(np.zeros((3, 5)), (3, 5, 3), (4, 2, 1))
    assert not obs.action_mask[0].any() and obs.action_mask[1, 0]
    p = decode_action(obs, N_EMS + 0)
    assert (p.l, p.w, p.h, p.rotated) == (2, 4, 1, True)
    with pytest.raises(ValueError):
        decode_action(obs, 0)


def test_observation_normalization():
    hm = np.zeros((20, 10), np.int32)
    hm[:5, :] = 4
    per_axis = build_observation(hm, (20, 10, 8), (3, 2, 4))
    max_dim = build_observation(hm, (20, 10, 8), (3, 2, 4), normalization="max_dim")
    np.testing.assert_allclose(per_axis.item, [[3 / 20, 2 / 10, 4 / 8], [2 / 20, 3 / 10, 4 / 8]])
    np.testing.assert_allclose(max_dim.item, [[3 / 20, 2 / 20, 4 / 20], [2 / 20, 3 / 20, 4 / 20]])
    n = per_axis.n_ems
    np.testing.assert_allclose(per_axis.ems[:n], per_axis.ems_raw[:n] / [20, 10, 8, 20, 10, 8])
    np.testing.assert_allclose(max_dim.ems[:n], max_dim.ems_raw[:n] / 20)
    assert per_axis.ems.dtype == np.float32 and (per_axis.ems[n:] == 0).all()
    assert per_axis.ems_mask.sum() == n and per_axis.ems_mask[:n].all()
