"""The pick side's one retry policy (`Episode.pick_and_measure`): the first of perception's
candidate faces in `Tier` order is tried, a face that fails moves down that order, and an item
has `PICK_ATTEMPTS` attempts in all. Perception, the arm and the station are stand-ins: these
check the decisions."""

import numpy as np
import pytest

import cell.episode as episode
from cell.config import CellConfig, PileConfig
from cell.episode_config import EpisodeConfig
from cell.robot.picking import PickOutcome
from perception.measure import BoxMeasurement
from perception.picking import PickResult, PickTarget, Tier, TopFace

UP = np.array([0.0, 0.0, 1.0])


def _face(p: np.ndarray) -> TopFace:
    return TopFace(center=p, normal=UP, length=0.1, width=0.08, yaw=0.0, tilt_deg=0.0, pixels=1000, spread_m=0.0)


@pytest.fixture
def stand_in(monkeypatch):
    """An episode whose perception sees `pile` (faces' points, highest first) and offers them
    in tier order, and whose arm lifts with `outcome(k)` for face k (a PickOutcome) and records
    the faces it tried in `tried`; the station measures what `measured` says."""
    ep = episode.Episode(CellConfig(pile=PileConfig(min_boxes=1, fill_ratio=0.0)),
                         EpisodeConfig(policy="bestfit", noise="none"))
    ep.pile, ep.tried, ep.measured = [], [], (None, "", "")

    def choose(frame, grid, cfg, reachable=None, remembered=None, catalog=None, hold=None):
        (tier, _), p = min(((remembered(p) or Tier.CLEAR, k), p) for k, p in enumerate(ep.pile) if reachable(p))
        return PickResult(True, "", PickTarget(p, UP, -UP, 0.0, _face(p), tier), [_face(p) for p in ep.pile])

    def pick(box, point, yaw, normal=None, look=None, look_again_at=None):
        k = min(range(len(ep.pile)), key=lambda k: np.linalg.norm(point[:2] - ep.pile[k][:2]))
        ep.tried.append(k)
        return ep.outcome(k)

    def put_back(picked, failed, later=False):
        failed.append(picked.face)
        return True

    monkeypatch.setattr(episode.picking, "choose_pick", choose)
    monkeypatch.setattr(episode.picking, "pile_top", lambda *a, **k: None)  # the stand-in sees no frame
    ep.look = lambda camera, self_filter=False: None
    ep.cell.can_reach = lambda *a, **k: True
    ep.tube_clear = lambda frame, cup: None  # nor a pile for the tool to meet
    ep.cell.approach = lambda point, yaw, normal, clear=None: normal
    ep.cell.pick = pick
    ep.cell.park = lambda: None
    ep.measure_held = lambda: ep.measured
    ep.put_back = put_back
    yield ep
    ep.cameras.close()


def _stuck(k: int) -> PickOutcome:
    return PickOutcome(False, None, "stuck", f"box {k} loaded the cup; put back")


def test_a_face_stuck_in_the_pile_is_left_for_later_items(stand_in):
    """A box that got stuck lifting it is avoided by the next items while another face is
    pickable, and tried again once it is the only one left."""
    ep = stand_in
    ep.pile = [np.array([0.1, 0.45, 0.8]), np.array([-0.15, 0.45, 0.8])]  # wedged, free
    stuck = {0}  # the wedged box is stuck the first time

    def outcome(k):
        if k in stuck:
            stuck.discard(k)
            return _stuck(k)
        return PickOutcome(True, k, None)

    ep.outcome = outcome
    assert ep.pick_and_measure()[0] == 1 and ep.tried == [0, 1]  # stuck, then the other box
    assert [(a["kind"], a["tier"]) for a in ep.attempts] == [("stuck", "clear")] and ep.pick_tier == "clear"
    assert ep.pick_and_measure()[0] == 1 and ep.tried == [0, 1, 1]  # the next item leaves the wedged box out
    del ep.pile[1]  # the free box is gone
    assert ep.pick_and_measure()[0] == 0 and ep.tried == [0, 1, 1, 0]  # the only one left: tried again, and it comes out
    assert ep.pick_tier == "later" and ep.later == []


def test_every_face_failed_in_the_item_is_tried_once_more_then_it_ends(stand_in):
    ep = stand_in
    ep.pile = [np.array([0.1, 0.45, 0.8]), np.array([-0.15, 0.45, 0.8])]
    ep.outcome = _stuck  # both stuck, every time
    box, _, why = ep.pick_and_measure()
    assert box is None and why.startswith("unpickable: every face seen failed in this item, twice")
    # each once, then once more: the first as failed in this item, the second as left for
    # later (its failure in this item forgotten with the first's when the item went over them)
    assert ep.tried == [0, 1, 0, 1]
    assert [a["tier"] for a in ep.attempts] == ["clear", "clear", "failed", "later"]


def test_an_item_has_one_budget_of_attempts_whatever_fails(stand_in):
    """Failed picks and boxes put back unmeasured count alike: PICK_ATTEMPTS in all (each put-back
    once started a whole budget of picks anew)."""
    ep = stand_in
    ep.pile = [np.array([0.3 * k, 0.45, 0.8]) for k in range(2 * episode.PICK_ATTEMPTS)]  # apart, more than the budget
    ep.outcome = lambda k: _stuck(k) if k % 2 else PickOutcome(True, k, None)  # every other one stuck
    ep.measured = (None, "unmeasurable", "unmeasurable: the box hangs askew")  # the others put back
    box, _, why = ep.pick_and_measure()
    assert box is None and len(ep.tried) == len(ep.attempts) == episode.PICK_ATTEMPTS
    assert ep.tried == list(range(episode.PICK_ATTEMPTS))  # a new face each time, highest first
    assert {a["kind"] for a in ep.attempts} == {"stuck", "unmeasurable"}
    assert why == "unpickable: box 15 loaded the cup; put back"  # what the last attempt said


def test_a_face_the_cup_does_not_seal_on_twice_is_left_like_a_stuck_one(stand_in):
    """A face is tried elsewhere on it after the cup did not seal (a point 4 cm off is outside
    the first one's retry disk), but after a second miss the face is left, for later items too:
    the face seen is no single box's top (e-commerce seed 18 tried one five times)."""
    ep = stand_in
    ep.pile = [np.array([0.1, 0.45, 0.8]), np.array([0.14, 0.45, 0.8]), np.array([0.065, 0.45, 0.8]),
               np.array([-0.2, 0.45, 0.8])]  # three points of one face, then another box
    ep.outcome = lambda k: (PickOutcome(False, None, "no_seal", "box 7: cup footprint not on the face") if k < 3
                            else PickOutcome(True, k, None))
    assert ep.pick_and_measure()[0] == 3
    assert ep.tried == [0, 1, 3]  # not the face's third point
    assert [a["kind"] for a in ep.attempts] == ["no_seal", "no_seal"]
    assert ep.pick_and_measure()[0] == 3 and ep.tried == [0, 1, 3, 3]  # the next item picks the other box first


def _held(ep: episode.Episode, box: int) -> PickOutcome:
    ep.cell.suction.held = box  # the cup holds it
    return PickOutcome(True, box, None)


def test_a_box_standing_taller_than_the_bin_is_deep_is_put_back_and_another_picked(stand_in):
    """A long box on its end in the pile (measured 25 cm tall, the packing bin is 21 cm
    deep) is put back where it was picked and its face left out; the next box is packed, and
    the next item picks another box before it tries that face again (it lies on its end still)."""
    ep, put_back = stand_in, []
    del ep.measure_held, ep.put_back  # the episode's own, on a stand-in station and put-back
    ep.pile = [np.array([0.3, 0.4, 0.8]), np.array([0.5, 0.4, 0.8])]
    ep.outcome = lambda k: _held(ep, (3, 5)[k])
    heights = iter([0.25, 0.10, 0.12])
    ep.measure = lambda: BoxMeasurement(True, "", length=0.3, width=0.08, height=next(heights))
    ep.cell.put_back = lambda point, yaw: put_back.append(point[0]) or None
    box, m, why = ep.pick_and_measure()
    assert (box, m.height, why) == (5, 0.10, "")
    assert put_back == [pytest.approx(0.3)]  # the standing box went back where it was picked
    assert ep.tried == [0, 1]  # and its face is left out of the next pick
    assert [(a["kind"], a["tier"]) for a in ep.attempts] == [("too_tall", "clear")]
    assert ep.pick_and_measure()[0] == 5 and ep.tried == [0, 1, 1]  # the standing box waits (the stand-in's pile stays)


def test_a_box_the_cup_lets_go_of_on_the_way_to_the_station_is_a_dropped_box(stand_in):
    """A drop between the pick and the station (the cup's vacuum switch says the cup is
    empty) ends the episode as a `dropped` failure, with the cup's reason; it used to read
    as an unmeasurable box, and the next pick went on."""
    ep = stand_in
    del ep.measure_held
    ep.pile = [np.array([0.0, 0.4, 0.8])]
    ep.outcome = lambda k: _held(ep, 0)

    def measure():  # the cup lets go on the way
        ep.cell.suction.held, ep.cell.last_drop = None, "box 0: suction moment 2.90 N m > 2.00 N m"
        return BoxMeasurement(False, "no box in the cup")

    ep.measure = measure
    assert ep.pick_and_measure() == (None, None, "failure")
    assert [f.kind for f in ep.failures] == ["dropped"] and "station" in ep.failures[0].detail
    assert "2.90 N m" in ep.failures[0].detail


def test_a_box_the_cup_lets_go_of_while_it_is_put_back_is_a_dropped_box(stand_in):
    """A put-back is a carrying move like any other: a drop on it (the cell says "drop") ends
    the episode as `dropped`, not as an IK failure, and it counts as a carrying move."""
    ep = stand_in
    del ep.measure_held, ep.put_back
    ep.pile = [np.array([0.1, 0.4, 0.8])]
    ep.outcome = lambda k: _held(ep, 0)
    ep.measure = lambda: BoxMeasurement(False, "the box hangs too askew")
    ep.cell.put_back = lambda point, yaw: ("drop", "box 0: suction pull 80 N > 75 N")
    box, m, why = ep.pick_and_measure()
    assert (box, why) == (None, "failure")
    assert [(f.kind, f.detail) for f in ep.failures] == [("dropped", "put back: box 0: suction pull 80 N > 75 N")]
    assert ep.moves == 1
    assert [a["kind"] for a in ep.attempts] == ["unmeasurable"]  # the attempt is recorded before the put-back
