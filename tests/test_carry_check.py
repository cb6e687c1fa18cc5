"""The look after the lift in the cell: a box lying across the picked one rises with it, the
overhead camera sees it (the robot's own pixels filtered out), and the box goes back down
before the arm turns away, instead of carrying the other box over the rim (issue #21: seeds
13 and 21 of the 2026-12-23 run lost boxes that way).

The pile is made by hand: a carton flat in the source bin and a stick lying across its middle
and beyond both its sides. The stick is left for later (as a box whose pick failed), so the
carton's two halves are the faces to pick. A second pile has a short box lying on the carton's
far half, where the arm hides it from the camera over the lift: the look from over the camera's
nadir sees it (seed 21 of the 2026-12-23 run carried such a box over the far wall)."""

import dataclasses

import mujoco
import numpy as np
import pytest

import cell.episode as episode
from cell.config import CellConfig
from cell.episode_config import EpisodeConfig
from perception.picking import Tier
from tests.test_steep_picks import _put

CATALOG = "name,length_mm,width_mm,height_mm\ncarton,170,100,60\nstick,200,50,50\n"


def _pile_of_two(tmp_path, catalog: str) -> tuple[episode.Episode, np.ndarray, float, float]:
    """An episode whose pile drew one box of each of `catalog`'s two kinds (`ep.carton` the one
    with the longer middle edge, `ep.stick` the other), where to lay them: the source bin's
    floor (world), and the carton's and the stick's shortest edges."""
    csv = tmp_path / "carton_and_stick.csv"
    csv.write_text(catalog)
    base = CellConfig()
    config = dataclasses.replace(base, pile=dataclasses.replace(base.pile, catalog=str(csv), min_boxes=2, fill_ratio=0.0),
                                 physics=dataclasses.replace(base.physics, sleep=False))
    for seed in range(20):  # a pile drawn with one box of each kind
        ep = episode.Episode(config, EpisodeConfig(seed=seed, policy="bestfit", noise="none"))
        edges = [np.sort(2 * ep.cell.model.geom_size[g]) for g in ep.cell.box_geoms]
        if len(edges) == 2 and abs(edges[0][1] - edges[1][1]) > 0.03:  # middle edges 100 and 50 or 60 mm
            break
        ep.cameras.close()
    else:
        raise AssertionError("no seed drew a carton and a stick")
    ep.carton, ep.stick = (0, 1) if edges[0][1] > edges[1][1] else (1, 0)
    src, bins = config.bins.source, config.bins
    floor = np.array([*src.center_xy, bins.table_height + src.floor_thickness])
    return ep, floor, edges[ep.carton][0], edges[ep.stick][0]


def _settle(ep: episode.Episode) -> None:
    mujoco.mj_forward(ep.cell.model, ep.cell.data)
    ep.cell.settle(2.0)


def _episode(tmp_path, stick_across: bool) -> episode.Episode:
    ep, floor, height, tall = _pile_of_two(tmp_path, CATALOG)
    _put(ep.cell, ep.carton, floor + [0.0, 0.0, height / 2], _lying(ep, ep.carton, up=0, along=[1, 0, 0]))
    # the stick across the carton's middle along y, or on the floor beside it
    where = floor + ([0.0, 0.0, height + tall / 2 + 0.001] if stick_across else [0.0, 0.2, tall / 2 + 0.001])
    _put(ep.cell, ep.stick, where, _lying(ep, ep.stick, up=0, along=[0, 1, 0]))
    _settle(ep)
    # where a pick of the stick failed: along its middle (the carton's halves lie 6-10 cm aside)
    ep.later = [(where + [0.0, y, 0.0], 0.024, Tier.LATER) for y in np.arange(-0.1, 0.101, 0.02)]
    return ep


def _hidden_episode(tmp_path) -> episode.Episode:
    """The carton 10 cm beyond the middle of the bin, away from the robot, its long edge along
    y; a short box (the `stick`) lying across its far 5 cm and left for later: the near 12 cm
    of the carton's face is picked, the cup 6-11 cm from the short box, which the tool and the
    wrist hide from the camera over the lift."""
    ep, floor, height, tall = _pile_of_two(tmp_path, "name,length_mm,width_mm,height_mm\ncarton,170,100,60\ntile,110,60,50\n")
    _put(ep.cell, ep.carton, floor + [0.0, 0.1, height / 2], _lying(ep, ep.carton, up=0, along=[0, 1, 0]))
    where = floor + [0.0, 0.16, height + tall / 2 + 0.001]
    _put(ep.cell, ep.stick, where, _lying(ep, ep.stick, up=0, along=[1, 0, 0]))
    _settle(ep)
    ep.later = [(where + [x, 0.0, 0.0], 0.024, Tier.LATER) for x in np.arange(-0.04, 0.041, 0.02)]
    return ep


def _lying(ep: episode.Episode, box: int, up: int, along) -> np.ndarray:
    """Box axes (columns) laying `box` with its `up`-th shortest edge up (0 or 1), its longest
    edge `along` (x or y)."""
    order = np.argsort(ep.cell.model.geom_size[ep.cell.box_geoms[box]])  # local axes, shortest first
    along = np.asarray(along, float)
    rot = np.zeros((3, 3))
    rot[:, order[up]], rot[:, order[2]] = [0.0, 0.0, 1.0], along
    rot[:, order[1 - up]] = np.cross([0.0, 0.0, 1.0], along)
    if np.linalg.det(rot) < 0:
        rot[:, order[1]] *= -1
    return rot


@pytest.mark.parametrize("stick_across", [True, False])
def test_a_box_lying_across_the_picked_one_is_seen_coming_along_and_put_back(tmp_path, monkeypatch, stick_across):
    ep = _episode(tmp_path, stick_across)
    monkeypatch.setattr(episode.picking, "PICK_ATTEMPTS", 1)  # one pick: what the look says of it
    monkeypatch.setattr(ep, "measure_held", lambda: (None, "", ""))  # no trip to the station
    try:
        box, _, why = ep.pick_and_measure()
        if stick_across:
            assert box is None and [a["kind"] for a in ep.attempts] == ["carried"], (why, ep.attempts)
            assert "rose with it" in ep.attempts[0]["detail"]
            assert ep.cell.held is None
            # truth, to judge only: both boxes back in the source bin, the stick still on the carton
            assert ep.cell.true_box(ep.carton).location == "source"
            assert ep.cell.true_box(ep.stick).location == "source"
        else:  # nothing lies on the carton: the same look lets it go on to the station
            assert box == ep.carton and ep.attempts == [], (why, ep.attempts)
    finally:
        ep.cameras.close()


@pytest.mark.parametrize("look_again", [True, False])
def test_a_box_the_arm_hides_is_seen_from_over_the_nadir_and_put_back(tmp_path, monkeypatch, look_again):
    ep = _hidden_episode(tmp_path)
    monkeypatch.setattr(episode.picking, "PICK_ATTEMPTS", 1)
    monkeypatch.setattr(ep, "measure_held", lambda: (None, "", ""))
    carry = dataclasses.replace(ep.perception.carry, look_again=look_again)
    monkeypatch.setattr(ep, "perception", dataclasses.replace(ep.perception, carry=carry))
    try:
        box, _, why = ep.pick_and_measure()
        stick = ep.cell.true_box(ep.stick)
        if look_again:
            assert box is None and [a["kind"] for a in ep.attempts] == ["carried"], (why, ep.attempts)
            assert "held up again" in ep.attempts[0]["detail"]
            assert ep.cell.held is None
            assert ep.cell.true_box(ep.carton).location == "source" and stick.location == "source"
            assert stick.pos[2] < ep.cell.true_box(ep.carton).pos[2] + 0.1  # back down on the carton
        else:  # the look over the lift alone misses it: the carton goes on with the box riding on it
            assert box == ep.carton and ep.attempts == [], (why, ep.attempts)
            assert stick.pos[2] > ep.cell.true_box(ep.carton).pos[2]  # truth, to judge only
    finally:
        ep.cameras.close()


def test_a_box_something_came_along_with_goes_back_down_until_the_pile_carries_it(tmp_path):
    """What came along may fall into the nest while the box is held up: here the tile is set
    there (by hand) as the look reports something carried. The way back down is guarded: the
    carton stops on the tile and is let go there, instead of being driven into its old place
    through it (two boxes pressed back into their nests tipped over the wall: e-commerce seeds
    26 and 32, docs/big-boxes.md)."""
    ep, floor, height, tall = _pile_of_two(tmp_path, "name,length_mm,width_mm,height_mm\ncarton,170,100,60\ntile,110,60,50\n")
    cell = ep.cell
    nest = floor + [0.0, 0.0, height / 2]
    _put(cell, ep.carton, nest, _lying(ep, ep.carton, up=0, along=[1, 0, 0]))
    _put(cell, ep.stick, floor + [0.0, 0.18, tall / 2 + 0.001], _lying(ep, ep.stick, up=0, along=[1, 0, 0]))
    _settle(ep)

    def look(moved):  # the tile slides into the nest under the lifted carton
        _put(cell, ep.stick, floor + [0.0, 0.0, tall / 2 + 0.001], _lying(ep, ep.stick, up=0, along=[1, 0, 0]))
        mujoco.mj_forward(cell.model, cell.data)
        return "something rose with it"

    pressed = [0.0]
    cell.on_step.append(lambda: pressed.__setitem__(0, max([pressed[0]] + [f for name, f in cell.box_contacts(ep.carton)
                                                                              if name == cell.names.boxes[ep.stick]])))
    try:
        top = floor + [0.0, 0.0, height]
        outcome = cell.pick(ep.carton, top, 0.0, look=look)
        assert not outcome.ok and outcome.failure == "carried", outcome
        cell.settle(1.0)
        carton, tile = cell.true_box(ep.carton), cell.true_box(ep.stick)  # truth, to judge only
        assert carton.pos[2] > floor[2] + tall + height / 2 - 0.01, carton.pos  # it lies on the tile
        assert tile.location == "source" and np.linalg.norm(tile.pos[:2] - floor[:2]) < 0.02
        assert pressed[0] < 40.0, pressed  # let go on it, not driven through it
    finally:
        ep.cameras.close()
