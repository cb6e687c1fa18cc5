"""The set-down under physics: the wrist feels the support, wherever it really is; a box that
meets something above its plan is moved away once, then brought back up in the hand, to be
placed elsewhere;
a box released half over an edge slides off and the judge calls it `misplaced`."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cell.config import CellConfig, PileConfig
from cell.episode_config import EpisodeConfig
from cell.failures import judge_placement
from cell.scene.bins import transfer_height
from cell.sim import Cell


def _cell(**motion) -> Cell:
    cfg = CellConfig(pile=PileConfig(min_boxes=4, fill_ratio=0.0))
    return Cell(dataclasses.replace(cfg, motion=dataclasses.replace(cfg.motion, **motion)), seed=0)


def _pick(cell: Cell, skip: tuple[int, ...] = ()):
    """A box in the cup, shown to the station, its true grasp and payload told (ideal sensing)."""
    box = next(b for b in cell.true_pick_candidates() if b.index not in skip and b.tilt_deg < 5.0)
    assert cell.pick(box.index, box.top_center, box.yaw, box.up).ok
    cell.present_at_station()
    cell.tell_payload(cell.true_payload())
    return box.index, cell.true_grasp()


def _long_yaw(grasp) -> float:
    """The yaw of the box's long axis when `place` turns its first footprint axis to 0."""
    return 0.0 if grasp.footprint[0] >= grasp.footprint[1] else np.pi / 2


def _floor(cell: Cell, dx: float = 0.0) -> np.ndarray:
    frame = cell.packing_bin_frame()
    return frame.origin + np.array([frame.inner_size[0] / 2 + dx, frame.inner_size[1] / 2, 0.0])


@pytest.fixture(scope="module")
def on_the_floor():
    """One box set down on the bin's floor where the plan said the support was 5 cm higher (a
    map that read the surface too high): the cell of the next tests."""
    cell = _cell()
    box, grasp = _pick(cell)
    aim = _floor(cell) + [0.0, 0.0, 0.05]
    outcome = cell.place(aim, 0.0, grasp)
    cell.settle(1.0)
    return cell, box, grasp, aim, outcome


def test_a_set_down_goes_on_below_the_plan_until_the_wrist_feels_the_support(on_the_floor):
    cell, box, grasp, aim, outcome = on_the_floor
    assert outcome.ok, outcome
    assert outcome.set_down["above_plan_mm"] == pytest.approx(-50.0, abs=3.0)  # felt the floor, 5 cm lower
    final = cell.true_box(box)
    assert final.bottom_center[2] == pytest.approx(cell.packing_bin_frame().origin[2], abs=0.002)
    assert final.tilt_deg < 1.0 and outcome.max_contact_force < CellConfig().judge.dangerous_force_n
    assert judge_placement(0, final, {}, {}, cell.packing_bin_frame(), EpisodeConfig(), (aim, _long_yaw(grasp))) == []


def test_a_box_planned_where_another_stands_is_moved_once_then_kept_in_the_hand(on_the_floor):
    """The plan says floor where the first box stands (a map that read too low): the wrist
    feels the box's top far above the plan, the set-down moves away from the contact and tries
    once more, meets it again and stops: `set_down`, the box still in the cup, nothing let go."""
    cell, first, _, aim, _ = on_the_floor
    box, grasp = _pick(cell, skip=(first,))
    outcome = cell.place(cell.true_box(first).bottom_center, 0.0, grasp)
    assert outcome.failure == "set_down" and "again" in outcome.detail, outcome
    assert outcome.set_down["retried"] and outcome.set_down["blocked_mm"] > 20.0
    assert np.linalg.norm(outcome.set_down["shift_mm"]) == pytest.approx(1000 * CellConfig().motion.set_down_shift, rel=1e-3)
    assert cell.held == box and outcome.retreated
    # brought straight back up over the bin, still held: the episode can plan it elsewhere
    assert cell.tcp_pose()[0][2] == pytest.approx(transfer_height(cell.config, "packing", 0.0, grasp.height), abs=0.005)
    elsewhere = _floor(cell, dx=0.12)
    assert cell.place(elsewhere, 0.0, grasp).ok
    cell.settle(1.0)
    assert np.linalg.norm(cell.true_box(box).bottom_center[:2] - elsewhere[:2]) < 0.01


def test_no_support_within_the_search_is_a_failure_not_a_blind_release():
    cell = _cell(set_down_search=0.01)
    box, grasp = _pick(cell)
    outcome = cell.place(_floor(cell) + [0.0, 0.0, 0.05], 0.0, grasp)
    assert outcome.failure == "set_down" and "no support" in outcome.detail, outcome
    assert cell.held == box


def test_a_box_released_half_over_an_edge_slides_off_and_is_misplaced():
    """Built: the second box is aimed at the first one's top with its centre 2 cm beyond the
    first one's edge. The wrist feels the top at the plan and lets go; the box tips off, and
    the judge, comparing it with where it was aimed, names it."""
    cell = _cell()
    first, grasp = _pick(cell)
    assert cell.place(_floor(cell, dx=-0.12), 0.0, grasp).ok
    cell.settle(1.0)
    below = cell.true_box(first)
    box, grasp = _pick(cell, skip=(first,))
    edge = below.bottom_center[0] + 0.5 * below.extent_xy[0]
    aim = np.array([edge + 0.02, below.bottom_center[1], below.top_center[2]])
    outcome = cell.place(aim, 0.0, grasp)
    assert abs(outcome.set_down["above_plan_mm"]) <= 1000 * CellConfig().motion.set_down_tolerance, outcome
    cell.settle(2.0)
    kinds = [f.kind for f in judge_placement(1, cell.true_box(box), {}, {}, cell.packing_bin_frame(), EpisodeConfig(),
                                             (aim, _long_yaw(grasp)))]
    assert "misplaced" in kinds, cell.true_box(box)
