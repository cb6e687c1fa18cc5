"""Ground-truth heightmap, utilization and placement judging from true poses, on hand-worked boxes."""

from __future__ import annotations

import numpy as np
import pytest

import dataclasses

from cell.episode_config import EpisodeConfig
from cell.failures import judge_neighbours, judge_placement
from cell.ground_truth import SLIVER_M, fully_inside, true_heightmap, true_utilization
from cell.scene.bins import BinFrame
from cell.scene.truth import TrueBox

FRAME = BinFrame(origin=np.array([1.0, 2.0, 0.5]), inner_size=np.array([0.56, 0.365, 0.21]), cell=0.007, grid=(80, 52, 30))


def _box(flb_cells, size, yaw_deg=0.0, location="packing", z=0.0, tilt_deg=0.0):
    """A box with its front-left-bottom corner at grid cell `flb_cells` (before yaw), tilted about x."""
    size = np.asarray(size, float)
    centre_local = np.array([flb_cells[0] * 0.007 + size[0] / 2, flb_cells[1] * 0.007 + size[1] / 2, z + size[2] / 2])
    yaw, tilt = np.deg2rad(yaw_deg) / 2, np.deg2rad(tilt_deg) / 2
    qz, qx = np.array([np.cos(yaw), 0, 0, np.sin(yaw)]), np.array([np.cos(tilt), np.sin(tilt), 0, 0])
    quat = np.array([qz[0] * qx[0], qz[0] * qx[1], qz[3] * qx[1], qz[3] * qx[0]])  # qz * qx
    return TrueBox(index=0, pos=FRAME.origin + centre_local, quat=quat,
                   size=size, up_axis=2, footprint=(size[0], size[1]), height=size[2], yaw=np.deg2rad(yaw_deg),
                   tilt_deg=tilt_deg, speed=0.0, location=location)


def test_axis_aligned_box_on_cell_boundaries_covers_exactly_its_cells():
    hm = true_heightmap([_box((3, 4), (0.070, 0.035, 0.05))], FRAME)
    expected = np.zeros((80, 52))
    expected[3:13, 4:9] = 0.05
    np.testing.assert_allclose(hm, expected, atol=1e-9)


def test_a_box_poking_into_a_cell_raises_that_whole_cell_and_stacks_take_the_max():
    low = _box((0, 0), (0.0705, 0.035, 0.04))  # 0.5 mm into cell x = 10
    high = _box((5, 0), (0.021, 0.021, 0.03), z=0.04)  # on top of it
    hm = true_heightmap([low, high], FRAME)
    assert hm[10, 0] == pytest.approx(0.04) and hm[11, 0] == 0.0
    assert hm[5:8, 0:3] == pytest.approx(0.07) and hm[8, 0] == pytest.approx(0.04)
    # judging under-reads: a 0.5 mm sliver is no surface, 3 mm into a cell is
    deep = true_heightmap([low, high, _box((0, 10), (0.073, 0.035, 0.04))], FRAME, touch=SLIVER_M)
    assert deep[10, 0] == 0.0 and deep[9, 0] == pytest.approx(0.04) and deep[10, 10] == pytest.approx(0.04)


def test_rotated_box_covers_the_cells_its_diamond_touches():
    b = _box((20, 20), (0.07, 0.07, 0.05), yaw_deg=45)
    hm = true_heightmap([b], FRAME)
    c = 25  # the centre lies on the corner between cells 24 and 25 (both axes)
    assert hm[c, c] == hm[c - 1, c - 1] == pytest.approx(0.05)
    # the diamond |dx| + |dy| <= 7.07 cells around the centre
    assert hm[c + 7, c] == pytest.approx(0.05) and hm[c + 8, c] == 0.0  # square [7, 8] x [0, 1]: touches
    assert hm[c + 3, c + 3] == pytest.approx(0.05)  # nearest corner (3, 3): 6 < 7.07
    assert hm[c + 4, c + 4] == 0.0  # nearest corner (4, 4): 8 > 7.07
    assert hm[c + 7, c + 1] == 0.0 and hm[c + 6, c + 1] == pytest.approx(0.05)  # corners 8 and 7


def test_boxes_outside_the_packing_bin_are_not_in_its_heightmap_or_utilization():
    inside = _box((0, 0), (0.14, 0.0875, 0.105))
    assert true_utilization([inside], FRAME) == pytest.approx(0.14 * 0.0875 * 0.105 / (0.56 * 0.365 * 0.21))
    held = _box((0, 0), (0.14, 0.0875, 0.105), location="held")
    assert true_utilization([held], FRAME) == 0.0 and true_heightmap([held], FRAME).max() == 0.0


def test_a_box_above_the_rim_is_not_fully_inside_and_does_not_count():
    tall = _box((0, 0), (0.07, 0.07, 0.10), z=0.12)  # top at 0.22 > 0.21 rim
    assert not fully_inside(tall, FRAME) and true_utilization([tall], FRAME) == 0.0
    assert fully_inside(_box((0, 0), (0.07, 0.07, 0.10), z=0.11), FRAME)


CFG = EpisodeConfig()  # tilt 10 deg, displacement 10 mm, rim margin 5 mm


def _kinds(placed, before=None, now=None):
    return [f.kind for f in judge_placement(4, placed, before or {}, now or {}, FRAME, CFG)]


def test_a_well_placed_box_has_no_failure():
    assert _kinds(_box((10, 10), (0.1, 0.08, 0.06))) == []


def test_tilt_beyond_the_limit_is_toppled():
    # raised by 12 mm so that the lowest corner of the tilted box stays above the floor
    assert _kinds(_box((10, 10), (0.1, 0.08, 0.06), tilt_deg=9.0, z=0.012)) == []
    failures = judge_placement(4, _box((10, 10), (0.1, 0.08, 0.06), tilt_deg=15.0, z=0.012), {}, {}, FRAME, CFG)
    assert [(f.item, f.kind) for f in failures] == [(4, "toppled")] and "15.0 deg" in failures[0].detail


def test_overhang_past_a_wall_or_the_rim_beyond_the_margin_is_outside():
    width = 0.365  # the bin's inner width
    assert _kinds(_box((0, 0), (0.1, width + 0.003, 0.06))) == []  # 3 mm over: within the 5 mm margin
    assert _kinds(_box((0, 0), (0.1, width + 0.010, 0.06))) == ["outside"]
    assert _kinds(_box((0, 0), (0.1, 0.1, 0.10), z=0.118)) == ["outside"]  # top 8 mm above the rim
    assert _kinds(_box((0, 0), (0.1, 0.1, 0.10), location="elsewhere")) == ["outside"]


def test_neighbours_that_moved_or_fell_are_judged_too():
    n0, n1 = _box((40, 0), (0.1, 0.1, 0.1)), _box((40, 20), (0.1, 0.1, 0.1))
    before = {7: n0.pos.copy(), 8: n1.pos.copy()}
    nudged = dataclasses.replace(n0, pos=n0.pos + [0.012, 0, 0])
    pushed_a_bit = dataclasses.replace(n1, pos=n1.pos + [0, 0.004, 0])
    failures = judge_placement(4, _box((0, 0), (0.1, 0.1, 0.1)), before, {7: nudged, 8: pushed_a_bit}, FRAME, CFG)
    assert [(f.kind, f.detail) for f in failures] == [("displaced", "box 7 moved 12.0 mm")]
    fallen = dataclasses.replace(n1, tilt_deg=80.0)
    assert _kinds(_box((0, 0), (0.1, 0.1, 0.1)), before, {7: n0, 8: fallen}) == ["toppled"]
    # a collapse is what the placement did to the others, never the placed box's own topple
    assert [f.kind for f in judge_neighbours(4, before, {7: n0, 8: fallen}, CFG)] == ["toppled"]
    assert judge_neighbours(4, before, {7: n0, 8: n1}, CFG) == []
    assert _kinds(_box((10, 10), (0.1, 0.08, 0.06), tilt_deg=15.0, z=0.012), before, {7: n0, 8: n1}) == ["toppled"]


def test_a_box_far_from_where_it_was_aimed_or_turned_is_misplaced():
    """Hand-worked: the judge compares the settled box with where the robot aimed its
    bottom-face centre and the yaw of its long axis (`[judge]`: 20 mm, 10 deg by default)."""
    from cell.config import JudgeConfig

    placed = _box((10, 10), (0.12, 0.08, 0.06))
    aim = placed.bottom_center.copy()

    def kinds(target, yaw=0.0, box=placed, judge=None):
        return [f.kind for f in judge_placement(4, box, {}, {}, FRAME, CFG, (target, yaw), judge)]

    assert kinds(aim) == []
    assert kinds(aim + [0.015, 0.0, 0.0]) == []  # 15 mm off: within the tolerance
    assert kinds(aim + [0.0, 0.0, 0.05]) == []  # landed lower than planned (the map read it high): not misplaced
    assert kinds(aim + [0.018, 0.018, 0.0]) == ["misplaced"]  # 25 mm off in plan view
    assert kinds(aim + [0.015, 0.0, 0.0], judge=JudgeConfig(misplaced_mm=10.0)) == ["misplaced"]
    assert kinds(aim, yaw=np.deg2rad(12.0)) == ["misplaced"]  # turned past 10 deg
    assert kinds(aim, yaw=np.pi / 2) == ["misplaced"]  # an oblong box a quarter turn round
    square = _box((10, 10), (0.10, 0.095, 0.06))
    assert kinds(square.bottom_center, yaw=np.pi / 2, box=square) == []  # a square one covers the same place
    failure = judge_placement(4, placed, {}, {}, FRAME, CFG, (aim + [0.271, 0.0, 0.147], 0.0))[0]
    assert failure.kind == "misplaced" and "271 mm" in failure.detail and "-147 mm in height" in failure.detail


def test_an_item_fits_the_true_surface_by_the_policy_rule_or_not():
    """Hand-worked false no-fit judging: on an empty bin a 10 x 10 x 10 cell item fits; with a
    box 0.2 m tall over the whole floor (29 cells of 30, rounded up) it does not, and a 1-cell
    one does; `true_heightmap`'s metres are rounded up to cells as the planner's map is."""
    from cell.ground_truth import fits_on_truth

    empty = np.zeros((80, 52))
    assert fits_on_truth(empty, FRAME, (10, 10, 10))
    full = np.full((80, 52), 0.2)  # 28.57 cells -> 29
    assert not fits_on_truth(full, FRAME, (10, 10, 2)) and fits_on_truth(full, FRAME, (10, 10, 1))
    assert not fits_on_truth(empty, FRAME, (81, 10, 1))  # longer than the bin, both ways round
