"""The staging shelf under physics: a box set down on a slot by the guarded set-down stays there,
and a real pick (the cup onto where the robot set its top) takes it back off; judged by the
simulator's true pose. The sweep's staging axis and its rows."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cell.commands.sweep import parse_slots
from cell.config import CellConfig, with_staging
from cell.sim import Cell
from cell.sweep import grid_jobs
from cell.sweep_report import sweep_rows
from policy.errors import InputError


def _shelf_cell(slots: int = 3) -> Cell:
    cfg = with_staging(CellConfig.from_preset("paper"), slots)
    return Cell(dataclasses.replace(cfg, pile=dataclasses.replace(cfg.pile, min_boxes=4, fill_ratio=0.0)), seed=0)


def test_a_box_set_on_the_shelf_stays_on_its_slot_and_is_picked_back_off():
    cell = _shelf_cell()
    box = next(b for b in cell.true_pick_candidates() if b.tilt_deg < 5.0)
    assert cell.pick(box.index, box.top_center, box.yaw, box.up).ok
    cell.present_at_station()
    cell.tell_payload(cell.true_payload())
    grasp = cell.true_grasp()
    st = cell.config.staging
    target = np.array([*st.slot_xy(2), st.height])
    outcome = cell.place(target, 0.0, grasp, region="staging")
    assert outcome.ok and cell.held is None, outcome.detail
    assert abs(outcome.set_down["above_plan_mm"]) < 2.0  # the wrist felt the shelf where it stands
    cell.settle(1.0)
    on_shelf = cell.true_box(box.index)
    assert on_shelf.location == "staging" and on_shelf.tilt_deg < 1.0
    assert np.linalg.norm(on_shelf.bottom_center - target) < 0.005  # on its slot, on the shelf's top
    back = cell.pick(-1, target + [0.0, 0.0, grasp.height], 0.0, region="staging")
    assert back.ok and back.box == box.index, back.detail
    cell.present_at_station()
    assert cell.held == box.index and cell.true_box(box.index).location == "held"


def test_the_shelf_is_in_the_scene_only_with_slots():
    def names(slots: int) -> set[str]:
        model = _shelf_cell(slots).model
        return {model.geom(i).name for i in range(model.ngeom)}

    assert "shelf/top" in names(1) and not any(n.startswith("shelf/") for n in names(0))


def test_the_staging_axis_gives_each_job_its_shelf_and_a_key_of_its_own():
    cell = CellConfig()
    jobs = grid_jobs(cell, cell.episode, [0.7], ["none"], episodes=2, stagings=[0, 3])
    assert [j.cell.staging.slots for j in jobs] == [0, 0, 3, 3]
    assert len({j.key for j in jobs}) == 4 and jobs[0].key == grid_jobs(cell, cell.episode, [0.7], ["none"], 2)[0].key


@pytest.mark.parametrize("text", ["", "1,1", "a", "1.5"])
def test_bad_staging_lists_are_one_line_errors(text):
    with pytest.raises(InputError):
        parse_slots(text)


def test_too_many_slots_is_an_input_error():
    with pytest.raises(InputError, match="staging.slots"):
        with_staging(CellConfig(), 7)


def _record(seed: int, slots: int, uti: float, sim_s: float, moves: list[dict]) -> dict:
    return {"policy": "gopt", "noise": "nominal", "buffer_cm": 0.7, "buffer_mode": "per_side", "success": True,
            "utilization": uti, "items_packed": 10, "sim_s": sim_s, "failures": [], "items": [], "seed": seed,
            "placement_error_mm": {"mean": 0.3, "max": 1.0}, "end_reason": "no_fit",
            "staging": None if not slots else {"slots": slots, "moves": moves, "s": sum(m["s"] for m in moves)}}


def test_sweep_rows_set_the_shelf_against_no_shelf():
    moves = [{"move": "set_down", "s": 4.0}, {"move": "pick_up", "s": 3.0}]
    rows = sweep_rows([_record(0, 0, 0.40, 100.0, []), _record(0, 3, 0.47, 120.0, moves)])
    assert [r["staging"] for r in rows] == [0, 3]
    assert rows[1]["utilization_gain_pts"] == pytest.approx(7.0)
    assert rows[1]["cycle_s_cost_per_box"] == pytest.approx(2.0)  # 120 / 10 - 100 / 10
    assert rows[1]["staging_s_per_box"] == pytest.approx(0.7) and rows[0]["staging_s_per_box"] == 0.0
    assert "staging" not in sweep_rows([_record(0, 0, 0.40, 100.0, [])])[0]


def test_a_staged_box_whose_pick_back_fails_is_left_on_its_slot_and_the_tote_goes_on():
    """A pick back off the shelf judged stuck (the cup let go of the box on its slot) ended the
    episode `unpickable` (paper cell, 3 slots, seeds 12 and 18): the box is left there, its slot
    taken, never planned again, and the next box comes from the tote."""
    from cell.episode import Episode
    from cell.episode_config import EpisodeConfig
    from cell.robot.picking import PickOutcome
    from cell.staging import AGAIN, Staged
    from perception.measure import BoxMeasurement

    cfg = with_staging(CellConfig.from_preset("paper"), 2)
    ep = Episode(dataclasses.replace(cfg, pile=dataclasses.replace(cfg.pile, min_boxes=4, fill_ratio=0.0)),
                 EpisodeConfig(policy="bestfit", noise="none"))
    shelf = ep.shelf
    st = cfg.staging
    shelf.slots[0] = Staged(3, BoxMeasurement(True, "", 0.10, 0.08, 0.06), np.array([*st.slot_xy(0), st.height]), 0.0)
    tried = []

    def stuck(box, point, yaw, *args, **kwargs):
        tried.append(kwargs.get("region"))
        return PickOutcome(False, None, "stuck", "box 3 loaded the cup with 3 N, 0.81 N m lifting it; put back")

    ep.cell.pick = stuck
    assert shelf.pick_up(0, 0) == AGAIN and tried == ["staging"]
    assert shelf.left_on == {0} and shelf.slots[0] is not None and shelf.free() == 1
    assert shelf.moves[-1]["move"] == "pick_up" and not shelf.moves[-1]["ok"] and "stuck" in shelf.moves[-1]["why"]
    # nothing in hand and only the box left on the shelf: nothing to plan it with, the tote is empty
    assert shelf.decide(1, None, None, None, ep.look_at_bin()) == "source_empty"
    assert shelf.record()["left"] == [3]
    ep.cameras.close()
