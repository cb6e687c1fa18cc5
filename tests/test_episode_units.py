"""Hand-worked pieces of the episode loop: metres to cells, yaw errors, what the judge reads."""

from __future__ import annotations

import numpy as np
import pytest

from cell.failures import axis_yaw_error as _axis_yaw_error
from cell.episode_config import to_cells
from cell.scene.truth import TrueBox


@pytest.mark.parametrize("metres,cells", [
    (0.070, 10),  # an exact multiple (10 x 7 mm) despite float noise
    (0.0701, 11),  # a tenth of a millimetre more needs a whole cell more
    (0.0699, 10),
    (0.120 + 2 * 0.007, 20),  # a 12 cm box with a 0.7 cm buffer on both sides
    (0.120, 18),  # 17.14 cells -> 18
])
def test_to_cells_rounds_up_to_whole_cells(metres, cells):
    assert to_cells(metres, 0.007) == cells


def _box(yaw_deg, footprint):
    return TrueBox(index=0, pos=np.zeros(3), quat=np.array([1.0, 0, 0, 0]), size=np.array([*footprint, 0.1]),
                   up_axis=2, footprint=footprint, height=0.1, yaw=np.deg2rad(yaw_deg), tilt_deg=0.0,
                   speed=0.0, location="packing")


def test_yaw_error_compares_the_long_axes_modulo_half_a_turn():
    assert _axis_yaw_error(0.0, _box(0.5, (0.12, 0.08))) == pytest.approx(0.5)
    assert _axis_yaw_error(0.0, _box(179.0, (0.12, 0.08))) == pytest.approx(1.0)
    # the first footprint axis is the short one: the long axis is 90 degrees further
    assert _axis_yaw_error(np.pi / 2, _box(-0.3, (0.08, 0.12))) == pytest.approx(0.3)
    assert _axis_yaw_error(0.0, _box(90.0, (0.12, 0.08))) == pytest.approx(90.0)


def test_a_square_box_turned_a_quarter_has_no_yaw_error_but_an_oblong_one_does():
    """Which edge of a 125.5 x 125.4 mm face the station measured longer is noise: the judge's
    yaw is modulo 90 deg where the edges differ by `square_mm` or less."""
    assert _axis_yaw_error(0.0, _box(89.5, (0.1255, 0.1254)), square_mm=20.0) == pytest.approx(0.5)
    assert _axis_yaw_error(0.0, _box(89.5, (0.1255, 0.1254))) == pytest.approx(89.5)
    assert _axis_yaw_error(0.0, _box(89.5, (0.16, 0.12)), square_mm=20.0) == pytest.approx(89.5)


def test_a_box_that_leaves_the_source_bin_without_the_cup_is_a_dropped_box():
    """Judged against the simulator's truth: a box lying on the floor beside the cell (put
    there for the test, as if shaken off a picked box) is one `dropped` failure, once."""
    import mujoco

    from cell.config import CellConfig, PileConfig
    from cell.episode import Episode
    from cell.episode_config import EpisodeConfig

    cell_config = CellConfig(pile=PileConfig(min_boxes=4, fill_ratio=0.0))
    ep = Episode(cell_config, EpisodeConfig(policy="bestfit", noise="none"))
    assert not ep.judge_lost(0) and not ep.failures
    cell = ep.cell
    qadr = cell.model.jnt_qposadr[cell.model.body_jntadr[cell.box_bodies[2]]]
    cell.data.qpos[qadr: qadr + 3] = (0.4, -0.1, 0.1)  # between the station and the packing bin
    mujoco.mj_forward(cell.model, cell.data)
    assert ep.judge_lost(1)
    assert [(f.item, f.kind) for f in ep.failures] == [(1, "dropped")] and "box 2" in ep.failures[0].detail
    assert not ep.judge_lost(2) and len(ep.failures) == 1  # counted once
    ep.cameras.close()


@pytest.mark.parametrize("stops_over_the_pile", [True, False])
def test_a_box_put_back_let_go_over_the_pile_is_a_dropped_box(stops_over_the_pile):
    """A put-back whose guarded way down stops in the air (here forced: the guard reads a stop
    at once) lets the box fall onto the pile; judged against the truth, that is a `dropped`
    failure and the put-back fails. The same put-back left to its guard sets the box down on
    the pile: no failure."""
    from cell.config import CellConfig, PileConfig
    from cell.episode import Episode
    from cell.episode.picking import Picked
    from cell.episode_config import EpisodeConfig

    ep = Episode(CellConfig(pile=PileConfig(min_boxes=4, fill_ratio=0.0)), EpisodeConfig(policy="bestfit", noise="none"))
    cell = ep.cell
    box = next(b for b in cell.true_pick_candidates() if b.tilt_deg < 2.0)
    assert cell.pick(box.index, box.top_center, box.yaw, box.up).ok
    if stops_over_the_pile:
        cell._guarded_line = lambda start, end, speed, monitor, stop: (None, True)
    try:
        ok = ep.put_back(Picked(box.top_center, box.yaw, (box.top_center, 0.05)), [])
        assert cell.held is None
        if stops_over_the_pile:
            assert not ok and [f.kind for f in ep.failures] == ["dropped"], ep.failures
            assert f"box {box.index} let go touching nothing" in ep.failures[0].detail
        else:
            assert ok and not ep.failures, ep.failures
    finally:
        ep.cameras.close()


@pytest.mark.parametrize("first_fall_m, dropped", [(0.03, False), (0.10, True)])
def test_a_put_back_box_is_judged_by_its_fall_to_where_it_first_landed(first_fall_m, dropped):
    """A box let go touching nothing 20 cm over where it now lies: one that touched the pile
    3 cm down and then tumbled the rest of the way was set down on the pile, not dropped; one
    that fell 10 cm before touching anything was dropped (`judge.put_back_fall_m` = 5 cm)."""
    from cell.config import CellConfig, PileConfig
    from cell.episode import Episode
    from cell.episode_config import EpisodeConfig
    from cell.robot.execution import LetGo

    ep = Episode(CellConfig(pile=PileConfig(min_boxes=4, fill_ratio=0.0)), EpisodeConfig(policy="bestfit", noise="none"))
    try:
        lies = float(ep.cell.true_box(1).bottom_center[2])
        ep.cell.let_go = LetGo(1, lies + 0.20, touching=False, landed_z=lies + 0.20 - first_fall_m)
        assert ep.judge_let_go(0) is dropped and ep.cell.let_go is None
        assert [f.kind for f in ep.failures] == (["dropped"] if dropped else [])
    finally:
        ep.cameras.close()


def test_a_plan_the_measured_support_would_not_carry_is_masked_and_the_policy_asked_again():
    """The policy's grid rule calls a footprint more than half on a plateau stable; the cell
    does not when the centre of mass sits on the plateau's (one-cell-wide read) edge."""
    from cell.config import CellConfig
    from cell.episode import Episode
    from cell.episode_config import EpisodeConfig
    from policy.observation import decode_action

    ep = Episode(CellConfig(), EpisodeConfig(policy="bestfit", noise="none", max_items=1))
    L, W, _ = ep.bin_size
    hm = np.full((L, W), 14, np.int32)
    hm[:11, :] = 17  # a plateau up to x = 10 (its last row a box edge read a cell wide)
    asked = []

    class PrefersThePlateauEdge:  # the first feasible action at (0, 0), then whatever is left
        name = "stub"

        def select(self, obs):
            feasible = np.flatnonzero(obs.action_mask)
            at_origin = [a for a in feasible if obs.ems_raw[a % obs.action_mask.shape[1], :2].tolist() == [0, 0]]
            action = int(at_origin[0] if at_origin else feasible[0])
            asked.append(decode_action(obs, action))
            return action

    ep.policy = PrefersThePlateauEdge()
    cells = (20, 20, 5)  # a 20 x 20 footprint at the origin: 55 % on the plateau, centre on its edge
    _, plan, vetoed = ep.plan(hm, cells, box_m=(20 * 0.007, 20 * 0.007))
    first = asked[0]
    assert (first.x, first.y, first.z) == (0, 0, 17)  # the grid rule allowed it
    assert plan is not None and vetoed >= 1
    assert (plan.placement.x, plan.placement.y) != (0, 0) or plan.placement.z != 17


def test_no_stable_fit_when_placements_fit_but_the_support_check_vetoes_each_one():
    """Pillars of 2 x 2 cells a cell apart: a 6 x 6 box fits on them by the grid rule (its
    centre over the hull of the cells it rests on) but the eroded support carries nothing;
    a box that fits nowhere at all is `no_fit`, with nothing vetoed."""
    from cell.config import CellConfig, PileConfig
    from cell.episode import NORMAL_ENDS, Episode
    from cell.episode_config import EpisodeConfig

    ep = Episode(CellConfig(pile=PileConfig(min_boxes=1, fill_ratio=0.0)), EpisodeConfig(policy="bestfit", noise="none"))
    L, W, H = ep.bin_size
    pillars = np.zeros((L, W), np.int32)
    for x in range(0, L, 3):
        for y in range(0, W, 3):
            pillars[x:x + 2, y:y + 2] = 10
    obs, plan, vetoed = ep.plan(pillars, (6, 6, 5), box_m=(6 * 0.007, 6 * 0.007))
    assert plan is None and vetoed == 160 and not obs.action_mask.any()  # every feasible action was asked for
    full = np.full((L, W), H - 2, np.int32)
    obs, plan, vetoed = ep.plan(full, (6, 6, 5), box_m=(6 * 0.007, 6 * 0.007))
    assert plan is None and vetoed == 0  # too tall for what is left: no_fit
    assert "no_stable_fit" in NORMAL_ENDS
    ep.cameras.close()


def test_a_deliberating_episode_expects_its_catalog_never_its_pile():
    from cell.config import CellConfig, PileConfig
    from cell.episode import Episode
    from cell.episode_config import EpisodeConfig
    from cell.planning.futures import future_item_cells
    from policy.deliberate import DeliberatePolicy

    cell_config = CellConfig(pile=PileConfig(min_boxes=1, fill_ratio=0.0))
    ep = Episode(cell_config, EpisodeConfig(noise="none", deliberate="2,3,1", buffer_cm=0.35))
    assert isinstance(ep.policy, DeliberatePolicy) and (ep.policy.k, ep.policy.m, ep.policy.d) == (2, 3, 1)
    types, p = future_item_cells(ep.cell.catalog.size_distribution(), ep.frame.cell, ep.bin_size, 0.35, "per_side")
    np.testing.assert_array_equal(ep.policy.sampler.item_types, types)
    np.testing.assert_array_equal(ep.policy.sampler.probabilities, p)
    record = ep.record("max_items", 0.0, 0.0)
    assert record.deliberate == "2,3,1" and record.policy == "gopt"


def test_a_slot_out_of_reach_or_found_taken_is_planned_elsewhere_then_the_box_is_kept_in_the_hand():
    """The way down is out of reach, then the set-down meets something above its plan (a
    stand-in for `Cell.place`): the box,
    still in the cup, is planned elsewhere with each taken corner masked out, at most
    `place_replans` times or until no plan is left, then the episode ends in `set_down`
    naming the taken slots;
    nothing is let go. The pick and the station are stand-ins, the packing bin's view is real."""
    from cell.config import CellConfig, PileConfig
    from cell.episode import Episode
    from cell.episode_config import EpisodeConfig
    from cell.robot.placing import PlaceOutcome
    from perception.measure import BoxMeasurement

    ep = Episode(CellConfig(pile=PileConfig(min_boxes=1, fill_ratio=0.0)),
                 EpisodeConfig(policy="bestfit", noise="none", place_replans=3))
    m = BoxMeasurement(True, "", length=0.10, width=0.08, height=0.05, offset=np.zeros(2))
    ep.cell.suction.held = 0  # the cup holds box 0
    ep.pick_and_measure = lambda: (0, m, "")
    aimed = []

    def place(target, yaw, grasp, seen=()):
        aimed.append(target[:2].copy())
        if len(aimed) == 1:  # out of reach on the way down, brought back up
            return PlaceOutcome(False, 0, "ik", "unreachable: TCP target", retreated=True)
        return PlaceOutcome(False, 0, "set_down", "met something 30 mm above the plan again", 0.0,
                            set_down={"above_plan_mm": 30.0, "retried": True}, retreated=True)

    ep.cell.place = place
    assert ep.step(0) == "failure"
    # the empty bin is one EMS: its corner in both orientations, then no plan is left
    assert len(aimed) == 2 and not np.allclose(aimed[0], aimed[1])
    assert [f.kind for f in ep.failures] == ["set_down"] and "2 slots tried" in ep.failures[0].detail
    assert ep.plans_rejected == 0 and ep.moves == 1  # a masked corner is no veto; the lift back up was a carrying move
    ep.cameras.close()


def test_a_box_the_piles_drop_left_outside_is_noted_not_judged_and_a_later_one_is_dropped():
    """Judged against the simulator's truth: a box on the floor before the robot moves (a heap
    of large boxes sheds some over the rim as it drops) is `boxes_outside_at_start`, neither a
    failure nor a lost box; one that leaves the source bin later is `dropped` and lost."""
    import mujoco

    from cell.config import CellConfig, PileConfig
    from cell.episode import Episode
    from cell.episode_config import EpisodeConfig

    ep = Episode(CellConfig(pile=PileConfig(min_boxes=4, fill_ratio=0.0)), EpisodeConfig(policy="bestfit", noise="none"))
    cell = ep.cell

    def put_outside(box: int, y: float) -> None:
        qadr = cell.model.jnt_qposadr[cell.model.body_jntadr[cell.box_bodies[box]]]
        cell.data.qpos[qadr: qadr + 3] = (0.4, y, 0.1)  # between the station and the packing bin
        mujoco.mj_forward(cell.model, cell.data)

    put_outside(1, -0.1)
    ep.lost = set()
    assert not ep.judge_lost(None)  # what the episode does once the pile has dropped
    assert ep.outside_at_start == {1} and not ep.failures
    put_outside(2, 0.1)
    assert ep.judge_lost(0)
    assert [(f.item, f.kind) for f in ep.failures] == [(0, "dropped")] and "box 2" in ep.failures[0].detail
    record = ep.record("source_empty", wall_s=0.0, setup_s=0.0)
    assert (record.boxes_lost, record.boxes_outside_at_start) == (1, 1) and not record.success
    ep.cameras.close()


def test_the_attempts_of_the_item_an_episode_ends_on_are_in_its_record():
    """An `unpickable` end leaves no item record: the failed attempts of the item it ended on go
    to the episode's `end_pick_attempts_failed`."""
    from cell.config import CellConfig, PileConfig
    from cell.episode import Episode
    from cell.episode_config import EpisodeConfig

    ep = Episode(CellConfig(pile=PileConfig(min_boxes=4, fill_ratio=0.0)), EpisodeConfig(policy="bestfit", noise="none"))
    tried = [{"kind": "stuck", "tier": "clear", "detail": "held back by the pile"}]

    def nothing_picked():
        ep.attempts = list(tried)
        return None, None, "unpickable: every face seen failed"

    ep.pick_and_measure = nothing_picked
    assert ep.step(0) == "unpickable: every face seen failed"
    record = ep.record("unpickable", wall_s=0.0, setup_s=0.0)
    assert record.end_pick_attempts_failed == tried and record.items == []
    ep.cameras.close()


@pytest.mark.parametrize("truly_full", [False, True])
def test_a_no_fit_on_a_map_read_full_is_judged_false_where_the_true_bin_has_room(truly_full):
    """The judge of a `no_fit` end reads the simulator's surface, not the map: the first item,
    really picked and measured, meets a map that reads the whole bin full. In an empty bin that
    is a false no-fit; where the true surface is full too (put there for the test), a true one."""
    from dataclasses import replace

    from cell.config import CellConfig, PileConfig
    from cell.episode import Episode
    from cell.episode_config import EpisodeConfig
    from cell.episode.sensing import EpisodeSensing

    ep = Episode(CellConfig(pile=PileConfig(min_boxes=4, fill_ratio=0.0)), EpisodeConfig(policy="bestfit", noise="none"))
    full = ep.bin_size[2]

    def look_full():
        view = EpisodeSensing.look_at_bin(ep)
        assert not isinstance(view, str) and not view.truth.any()  # nothing placed yet
        read_full = np.full_like(view.planned_on, full)
        view = replace(view, planned_on=read_full, hm=replace(view.hm, heightmap=read_full))
        return replace(view, truth=np.full_like(view.truth, ep.frame.grid[2] * ep.frame.cell)) if truly_full else view

    ep.look_at_bin = look_full
    assert ep.step(0) == "no_fit"
    assert ep.false_no_fit is (not truly_full)
    assert not ep.items and not ep.failures


def test_the_remembered_tier_of_a_point_is_the_latest_of_the_disks_covering_it():
    """`EpisodePicking.remembered` answers as a scan of every disk would (`choose_pick` asks it
    for each candidate point): the latest tier among the faces left for later and those failed
    in this item that cover the point, None where none does."""
    from types import SimpleNamespace

    from cell.episode.picking import EpisodePicking
    from perception.picking import Tier

    rng = np.random.default_rng(0)
    later = [(rng.uniform(-0.3, 0.3, 3), float(rng.uniform(0.02, 0.1)), Tier.LATER) for _ in range(6)]
    failed = [(rng.uniform(-0.3, 0.3, 3), float(rng.uniform(0.02, 0.1))) for _ in range(4)]
    tier_at = EpisodePicking.remembered(SimpleNamespace(later=later), failed)
    disks = later + [(p, r, Tier.FAILED) for p, r in failed]
    answers = set()
    for point in rng.uniform(-0.35, 0.35, (2000, 3)):
        scan = max((t for p, r, t in disks if np.linalg.norm(point[:2] - p[:2]) <= r), default=None)
        assert tier_at(point) == scan
        answers.add(scan)
    assert answers == {None, Tier.LATER, Tier.FAILED}
    assert EpisodePicking.remembered(SimpleNamespace(later=[]), [])(np.zeros(3)) is None
