"""Pick and place under physics with ideal sensing, judged by the simulator's truth."""

import dataclasses

import numpy as np
import pytest

from cell.config import CellConfig
from cell.ideal import run_cycles
from cell.scene.bins import rim_z, source_interior
from cell.sim import Cell
from policy.errors import InputError


def _check(records):
    assert all(r.place.ok for r in records), [r.place for r in records]  # no drop, no collision
    assert all(r.place.max_contact_force <= CellConfig().motion.max_placement_force for r in records)
    assert np.mean([r.position_error for r in records]) <= 0.002
    assert np.mean([r.yaw_error_deg for r in records]) <= 0.5
    assert all(r.place.rest_time_s is not None and r.place.rest_time_s <= 1.0 for r in records)
    assert all(r.penetration <= 0.001 for r in records)
    assert all(r.place.final.location == "packing" for r in records)
    assert len({r.box for r in records}) == len(records)  # different boxes


def test_three_cycles_land_where_commanded():
    cell = Cell(CellConfig(), seed=0)
    records = run_cycles(cell, 3)
    _check(records)
    for r in records:
        assert r.pick.duration_s + r.place.duration_s < 15.0  # a few seconds, like a UR5e
    for b in cell.true_boxes():  # placed boxes still where they were put
        assert b.speed < 0.001


def test_same_seed_same_motions():
    a, b = Cell(CellConfig(), seed=3), Cell(CellConfig(), seed=3)
    run_cycles(a, 1)
    run_cycles(b, 1)
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    assert a.data.time == b.data.time


def test_placement_outside_the_bin_is_input_error():
    cell = Cell(CellConfig(), seed=0)
    box = cell.true_pick_candidates()[0]
    assert cell.pick(box.index, box.top_center, box.yaw, box.up).ok
    frame = cell.packing_bin_frame()
    with pytest.raises(InputError, match="outside the packing bin"):
        cell.place(frame.origin + np.array([-0.1, 0.1, 0.0]), 0.0, cell.true_grasp())


@pytest.mark.slow
def test_twenty_cycles_land_where_commanded():
    """20 boxes must fit one packing bin with the simple test packer: catalog edges 5-12 cm
    (with the default 5-16 cm catalog it fills the bin after about 15)."""
    cfg = CellConfig()
    cfg = dataclasses.replace(cfg, pile=dataclasses.replace(cfg.pile, max_edge=0.12))
    records = run_cycles(Cell(cfg, seed=0), 20)
    _check(records)
    assert "drop" not in records[-1].failed_picks




@pytest.mark.parametrize("abort_load", [CellConfig().motion.lift_abort_load, 0.01])
def test_lift_out_of_the_pile_is_guarded_by_the_cup_load(abort_load):
    """The default pile's first pickable box comes out well within the cup's rating; with
    a guard that trips on any load the box is put back where it was and let go, not dropped."""
    cfg = CellConfig()
    cfg = dataclasses.replace(cfg, motion=dataclasses.replace(cfg.motion, lift_abort_load=abort_load))
    cell = Cell(cfg, seed=2)
    box = cell.true_pick_candidates()[0]
    outcome = cell.pick(box.index, box.top_center, box.yaw, box.up)
    if abort_load == CellConfig().motion.lift_abort_load:
        assert outcome.ok and cell.held == box.index, outcome
        assert 0 < outcome.max_pull <= abort_load * cfg.suction.force_limit
        assert outcome.max_moment <= abort_load * cfg.suction.moment_limit
        assert cell.true_box(box.index).bottom_center[2] > box.top_center[2]  # out of its nest
    else:
        assert outcome.failure == "stuck" and "put back" in outcome.detail and cell.held is None, outcome
        assert outcome.box is None
        cell.settle(1.0)
        after = cell.true_box(box.index)
        assert after.location == "source" and np.linalg.norm(after.pos - box.pos) < 0.01


def test_put_back_returns_the_box_to_where_it_was_picked():
    """A re-grasp: the box goes back into the pile near where it was picked (the cup kept
    the largest box's edge off the walls) and the cup lets go of it."""
    cfg = CellConfig()
    cell = Cell(cfg, seed=2)
    box = next(b for b in cell.true_pick_candidates() if b.tilt_deg < 2.0)
    assert cell.pick(box.index, box.top_center, box.yaw, box.up).ok
    cell.present_at_station()
    assert cell.put_back(box.top_center, box.yaw) is None
    assert cell.held is None
    cell.settle(1.0)
    after = cell.true_box(box.index)
    assert after.location == "source" and after.speed < 0.001
    keep = cfg.pile.max_edge + 0.01
    lo, hi = source_interior(cfg)
    lo, hi = lo + keep, hi - keep
    set_down_at = np.clip(box.top_center[:2], lo, hi)  # this box came from next to a wall
    assert np.linalg.norm(set_down_at - box.top_center[:2]) > 0.05
    assert np.linalg.norm(after.top_center[:2] - set_down_at) < 0.05  # it may slide a little on the heap


def test_a_heavy_box_put_back_is_let_go_on_the_pile_not_over_it():
    """A 1 kg box carried to the station and put back: the guarded way down starts gently
    (`GUARD_INERTIA_SHARE`), so the wrist reads no push before the pile carries the box. At
    full acceleration this one read four pushes that faded in a row and was let go 28 cm over
    the heap. Judged on the truth: the box touches the pile when the cup lets go."""
    base = CellConfig()
    cell = Cell(dataclasses.replace(base, pile=dataclasses.replace(base.pile, catalog="ecommerce")), seed=3)
    heavy = [b for b in cell.true_pick_candidates() if b.tilt_deg < 2.0 and cell.model.body_mass[cell.box_bodies[b.index]] > 0.9]
    box = next((b for b in heavy[:3] if cell.pick(b.index, b.top_center, b.yaw, b.up).ok), None)  # one the pile lets go of
    assert box is not None
    cell.present_at_station()
    assert cell.put_back(box.top_center, box.yaw) is None
    let_go = cell.let_go  # the truth as the cup let go (`Execution._put_down`), to judge only
    assert let_go is not None and let_go.box == box.index and let_go.touching, let_go


def test_approach_turns_towards_vertical_only_as_far_as_the_cup_seals():
    from cell.robot.picking import APPROACH_TILT_TOLERANCE_DEG, _tilt_towards_vertical

    normal = np.array([np.sin(np.deg2rad(20.0)), 0.0, np.cos(np.deg2rad(20.0))])
    turned = _tilt_towards_vertical(normal, np.deg2rad(20.0), np.deg2rad(APPROACH_TILT_TOLERANCE_DEG))
    assert np.isclose(np.linalg.norm(turned), 1.0) and turned[1] == 0.0 and turned[0] > 0
    assert np.isclose(np.rad2deg(np.arccos(turned[2])), 20.0 - APPROACH_TILT_TOLERANCE_DEG)
    assert APPROACH_TILT_TOLERANCE_DEG < CellConfig().suction.max_tilt_deg
    cell = Cell(CellConfig(), seed=0)
    box = cell.true_pick_candidates()[0]  # a face the wrist reaches square-on keeps its normal
    np.testing.assert_allclose(cell.approach(box.top_center, box.yaw, box.up), box.up / np.linalg.norm(box.up))


def test_placements_keep_the_wall_clearance_whatever_the_plan():
    """A target whose footprint touches a wall moves in to `motion.wall_clearance` from it;
    one already clear of the walls is left alone (hand-worked)."""
    from cell.config import PileConfig
    from cell.robot.placing import Grasp

    cfg = CellConfig(pile=PileConfig(min_boxes=2, fill_ratio=0.0))
    cell = Cell(cfg, seed=0)
    frame = cell.packing_bin_frame()
    grasp = Grasp(offset=np.zeros(3), yaw=0.0, footprint=(0.10, 0.08))
    c = cfg.motion.wall_clearance
    flush = frame.origin + np.array([0.05, 0.04, 0.0])  # footprint against the x = 0 and y = 0 walls
    np.testing.assert_allclose(cell.off_the_walls(flush, 0.0, grasp), flush + [c, c, 0.0])
    turned = frame.origin + np.array([0.04, frame.inner_size[1] - 0.05, 0.0])  # rotated 90 deg, at x = 0 and y = W
    np.testing.assert_allclose(cell.off_the_walls(turned, np.pi / 2, grasp), turned + [c, -c, 0.0])
    middle = frame.origin + np.array([0.2, 0.15, 0.0])
    np.testing.assert_array_equal(cell.off_the_walls(middle, 0.0, grasp), middle)


def _descent_start_errors(cfg: CellConfig) -> list[float]:
    """TCP distance (m) from where the move down to the rim sent it, each time the straight
    move into the packing bin starts with a box in the cup."""
    cell = Cell(cfg, seed=0)
    errors, sent = [], []
    line = cell._line

    def watched(start, end, speed, monitor=None, stop=None, watch=None):
        rim = rim_z(cfg, "packing")
        if cell.held is not None and start.pos[1] < 0 and start.pos[2] > rim:
            if end.pos[2] > rim:  # the move down to over the rim
                sent[:] = [end.pos]
            elif sent:  # the first move into the bin
                errors.append(float(np.linalg.norm(cell.tcp_pose()[0] - sent.pop())))
        return line(start, end, speed, monitor, stop, watch)

    cell._line = watched
    run_cycles(cell, 2)
    return errors


def test_the_arm_is_in_position_before_it_goes_into_the_packing_bin():
    """The fast move down to the rim leaves the TCP millimetres behind its command; a box
    planned 4 mm off a wall met the wall's top when the descent began at once."""
    cfg = CellConfig()
    errors = _descent_start_errors(cfg)
    assert errors and max(errors) <= cfg.motion.in_position_tol
    no_wait = dataclasses.replace(cfg, motion=dataclasses.replace(cfg.motion, in_position_max_s=0.0))
    assert max(_descent_start_errors(no_wait)) > 2 * cfg.motion.in_position_tol  # what the check is for


def test_a_carried_box_leaves_the_source_bin_at_transfer_height():
    """Out of the pile to the station the carried box keeps its height until it is clear of the
    source bin by its own reach: a joint-space transfer straight from over the pile sagged
    about 11 cm and the box swept boxes off the top of the heap over the rim."""
    cell = Cell(CellConfig(), seed=0)
    box = cell.true_pick_candidates()[0]
    assert cell.pick(box.index, box.top_center, box.yaw, box.up).ok
    src, margin = cell.config.bins.source, cell.catalog.max_edge / np.sqrt(2.0)
    heights = []

    def watch() -> None:
        pos = cell.tcp_pose()[0]
        if np.all(np.abs(pos[:2] - src.center_xy) < np.array(src.inner_size[:2]) / 2 + margin):
            heights.append(pos[2])

    cell.on_step.append(watch)
    cell.present_at_station()
    assert cell.held == box.index and len(heights) > 10
    assert min(heights) > cell.transfer_z["source"] - 0.005, (min(heights), cell.transfer_z["source"])


def test_the_source_transfer_height_follows_the_pile_as_the_overhead_camera_measures_it():
    """Every pick's look at the source bin sets how high transfers over it run: the measured
    pile top plus the largest box and the clearance, within a centimetre of the true top's."""
    from cell.episode import Episode
    from cell.episode_config import EpisodeConfig

    ep = Episode(CellConfig(), EpisodeConfig(policy="bestfit", noise="nominal", seed=0))
    cell = ep.cell
    margin = cell.catalog.max_edge + cell.config.motion.clearance
    true_top = max(b.pos[2] + _top_z(b) for b in cell.true_boxes() if b.location == "source")
    cell.set_pile_top(0.0)  # far below the pile: the rim keeps it up
    assert cell.transfer_z["source"] == pytest.approx(rim_z(cell.config, "source") + margin)
    ep.measure_held = lambda: (None, "", "")  # no trip to the station
    box, _, why = ep.pick_and_measure()
    assert box is not None, why
    assert abs(cell.transfer_z["source"] - (true_top + margin)) < 0.01, (cell.transfer_z["source"], true_top + margin)
    ep.cameras.close()


def _top_z(box) -> float:
    """Height of a true box's highest corner above its centre."""
    import mujoco

    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, box.quat)
    return float(np.abs(rot.reshape(3, 3)[2]) @ (box.size / 2))


def test_a_box_let_go_in_the_air_is_noted_where_it_first_lands():
    """`LetGo.landed_z`, the truth the put-back judge reads: a box let go over the pile is
    noted touching nothing, and then at its first contact, lower by its fall: about where it
    comes to rest on the pile (its impact and its tilt as it lands shift that by millimetres)."""
    cell = Cell(CellConfig(), seed=0)
    box = next(b for b in cell.true_pick_candidates() if b.tilt_deg < 2.0)
    assert cell.pick(box.index, box.top_center, box.yaw, box.up).ok
    cell._put_down()  # over the pile at the height the lift left it
    let_go = cell.let_go
    assert let_go is not None and not let_go.touching and let_go.landed_z is None
    cell.settle(2.0)
    rest = float(cell.true_box(box.index).bottom_center[2])
    assert let_go.landed_z is not None and let_go.bottom_z - let_go.landed_z > 0.05, let_go
    assert abs(rest - let_go.landed_z) < 0.02, (rest, let_go)


def test_a_guarded_stop_at_speed_brings_the_arm_to_rest():
    """A guarded move stopped at speed decelerates to rest within the drives' torque: no joint
    turns faster than 0.01 rad/s once held 0.2 s. Holding the joints where they stood at the
    stop clipped the elbow's drive, whose torque flipped sign every physics step for good."""
    cell = Cell(CellConfig(), seed=0)
    start = cell._current_pose()
    end = dataclasses.replace(start, pos=start.pos + [0.0, 0.0, -0.3])
    t_stop = cell.data.time + 0.25
    cell._line(start, end, 1.0, stop=lambda: cell.data.time > t_stop)
    assert cell.stopped_at is not None and cell.stopped_at > t_stop - 0.01
    cell._hold(0.2, None)
    assert np.abs(cell.data.qvel[cell.arm_vadr]).max() < 0.01, cell.data.qvel[cell.arm_vadr]


def test_a_put_back_keeps_from_the_walls_or_takes_the_middle_where_the_bin_is_too_narrow():
    from cell.robot.picking import away_from_walls

    lo, hi = np.array([-0.35, 0.23]), np.array([0.35, 0.73])
    np.testing.assert_allclose(away_from_walls([0.34, 0.25], lo, hi, 0.17), [0.18, 0.40])
    np.testing.assert_allclose(away_from_walls([0.0, 0.5], lo, hi, 0.17), [0.0, 0.5])  # far enough already
    # 0.31 m from both walls of a 0.5 m wide interior cannot be: its middle, not one bound
    np.testing.assert_allclose(away_from_walls([0.34, 0.25], lo, hi, 0.31), [0.04, 0.48])
