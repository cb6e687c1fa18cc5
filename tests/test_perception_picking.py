"""Pick detection in a rendered source bin against the box poses MuJoCo reports."""

import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import perception_scenes as ps  # noqa: E402
from cell.cameras import CameraRenderer  # noqa: E402
from perception.camera import DepthFrame, Pose  # noqa: E402
from perception.heightmap import BinGrid  # noqa: E402
from perception.picking import WAITS, PickConfig, PointsByX, Tier, choose_pick  # noqa: E402

CFG = PickConfig()


def source_grid(yaw=0.0):
    return BinGrid(Pose(ps.yaw_matrix(yaw), np.array([0.0, 0.5, 0.05])), (0.45, 0.35, 0.25))


def render(grid, boxes_bin):
    scene = ps.bin_scene(grid, boxes_bin)
    model = mujoco.MjModel.from_xml_string(scene.xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = CameraRenderer(model)
    frame = renderer.render(data, "overhead", ps.WIDTH, ps.HEIGHT)
    renderer.close()
    return frame, ps.boxes_from_sim(model, data, grid.pose)


def box_under(point_bin, boxes, tol=0.002):
    """Index of the box whose top face contains the point, or None."""
    for i, b in enumerate(boxes):
        q = ps.yaw_matrix(b.yaw).T @ (point_bin - b.center)
        if abs(q[0]) <= b.half[0] and abs(q[1]) <= b.half[1] and abs(q[2] - b.half[2]) < tol:
            return i
    return None


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_pick_point_lies_on_the_highest_box_top_with_the_cup_on_it(seed):
    grid = source_grid(0.2 * seed)
    # the tallest box stands against a wall and is too narrow to keep the cup off it
    wall_box = ps.SceneBox(np.array([0.022, 0.2, 0.125]), 0.0, np.array([0.021, 0.06, 0.125]))
    boxes = ps.random_bin_boxes(np.random.default_rng(seed), grid, 12, existing=(wall_box,))
    frame, truth = render(grid, boxes)
    res = choose_pick(frame, grid, CFG)
    assert res.ok, res.reason
    p = grid.pose.inverse().apply(res.target.position)
    i = box_under(p, truth)
    assert i is not None, "pick point is not on any box's top face"
    chosen = truth[i]
    assert i != 0, "picked the box against the wall"
    others = [b.top for b in truth[1:]]
    assert chosen.top >= max(others) - 0.005
    # the cup's seal disk lies on the face
    q = ps.yaw_matrix(chosen.yaw).T @ (p - chosen.center)
    assert np.all(np.abs(q[:2]) <= chosen.half[:2] - CFG.cup_radius_m + 1e-3)
    # yaw: the face's long side, approach straight down onto a level face
    long_axis = chosen.yaw + (0.0 if chosen.half[0] >= chosen.half[1] else np.pi / 2) + 0.2 * seed
    d = (res.target.yaw - long_axis + np.pi / 2) % np.pi - np.pi / 2
    assert abs(np.degrees(d)) < 1.0
    np.testing.assert_allclose(res.target.approach, [0, 0, -1], atol=0.01)


def test_nothing_to_pick_is_a_result():
    grid = source_grid()
    frame, _ = render(grid, [])
    res = choose_pick(frame, grid, CFG)
    assert not res.ok and res.target is None and "no box" in res.reason
    blank = DepthFrame(np.full_like(frame.depth, np.nan), frame.intrinsics, frame.pose)
    assert not choose_pick(blank, grid, CFG).ok
    assert not choose_pick(DepthFrame(np.zeros((0, 0)), frame.intrinsics, frame.pose), grid, CFG).ok


def test_a_lone_box_against_the_wall_cannot_be_picked():
    grid = source_grid()
    frame, _ = render(grid, [ps.SceneBox(np.array([0.024, 0.2, 0.1]), 0.0, np.array([0.023, 0.06, 0.1]))])
    res = choose_pick(frame, grid, CFG)
    # the cup either reaches the wall or has the wall's rim standing over it
    assert not res.ok and ("wall" in res.reason or "higher" in res.reason)


def _stick_across(with_clear_box: bool):
    """A box B with a stick (too narrow for the cup) lying across one end of its top, and
    optionally a lower box C with nothing against it."""
    grid = source_grid()
    under = ps.SceneBox(np.array([0.15, 0.16, 0.04]), 0.0, np.array([0.09, 0.07, 0.04]))
    stick = ps.SceneBox(np.array([0.08, 0.16, 0.095]), 0.0, np.array([0.015, 0.1, 0.015]))
    clear = ps.SceneBox(np.array([0.34, 0.2, 0.025]), 0.3, np.array([0.05, 0.04, 0.025]))
    frame, truth = render(grid, [under, stick] + ([clear] if with_clear_box else []))
    res = choose_pick(frame, grid, CFG)
    assert res.ok, res.reason
    return box_under(grid.pose.inverse().apply(res.target.position), truth), res


def test_a_face_with_something_higher_lying_against_it_comes_after_a_clear_one():
    # a box lying across the picked one rides up with it and is shaken off on the way (seeds
    # 15 and 39 of the 2026-12-18 sweep): the lower box with nothing against it goes first
    chosen, res = _stick_across(with_clear_box=True)
    assert chosen == 2, f"picked box {chosen}, not the clear lower box"
    assert "something higher lies against it" in {f.rejected for f in res.faces}
    assert res.target.higher_at is None


def test_a_face_with_something_against_it_is_still_picked_when_nothing_else_is():
    chosen, res = _stick_across(with_clear_box=False)
    assert chosen == 0
    # where the stick touches the face's edge: over the stick (it spans x 0.065-0.095 m across
    # the box's end; the box spans x 0.06-0.24 m, y 0.09-0.23 m)
    at = source_grid().pose.inverse().apply(res.target.higher_at)
    assert 0.05 < at[0] < 0.1 and 0.09 < at[1] < 0.23, at


def test_a_face_under_one_left_for_later_comes_last():
    # a box left for later (a pick of it got stuck) lying across another: picking the one under
    # it carries it along (seed 8 of the 2026-12-23 run); a face against a taller neighbour
    # goes first, lower as it is
    grid = source_grid()
    under = ps.SceneBox(np.array([0.12, 0.12, 0.04]), 0.0, np.array([0.08, 0.06, 0.04]))
    across = ps.SceneBox(np.array([0.06, 0.12, 0.1]), 0.0, np.array([0.05, 0.04, 0.02]))
    tall = ps.SceneBox(np.array([0.33, 0.25, 0.075]), 0.0, np.array([0.015, 0.05, 0.075]))
    beside = ps.SceneBox(np.array([0.388, 0.25, 0.025]), 0.0, np.array([0.04, 0.05, 0.025]))
    frame, truth = render(grid, [under, across, tall, beside])
    first = choose_pick(frame, grid, CFG)
    assert first.ok and box_under(grid.pose.inverse().apply(first.target.position), truth) == 1
    left = first.target.face.center

    def remembered(world):
        return Tier.LATER if np.linalg.norm(grid.pose.inverse().apply(world)[:2] - left[:2]) < 0.06 else None

    res = choose_pick(frame, grid, CFG, remembered=remembered)
    assert res.ok and box_under(grid.pose.inverse().apply(res.target.position), truth) == 3
    reasons = {f.rejected for f in res.faces}
    assert WAITS[Tier.AGAINST_LEFT] in reasons and WAITS[Tier.LATER] in reasons


def test_the_faces_the_cell_remembers_come_in_tier_order_after_every_face_seen():
    # four boxes apart, the higher the later the cell has left it: the lowest seen clear goes
    # first, then the one whose tube was blocked, then the one left for later in an earlier
    # item, and one failed in this item last, whatever their heights
    grid = source_grid()
    boxes = [ps.SceneBox(np.array([x, y, h / 2]), 0.0, np.array([0.04, 0.03, h / 2]))
             for x, y, h in ((0.1, 0.1, 0.04), (0.33, 0.1, 0.07), (0.1, 0.25, 0.1), (0.33, 0.25, 0.13))]
    frame, truth = render(grid, boxes)
    left = {1: Tier.TUBE_BLOCKED, 2: Tier.LATER, 3: Tier.FAILED}

    def remembered(world):
        return left.get(box_under(grid.pose.inverse().apply(world), truth, tol=0.01))

    order = []
    for _ in range(4):
        res = choose_pick(frame, grid, CFG, remembered=remembered)
        assert res.ok
        box = box_under(grid.pose.inverse().apply(res.target.position), truth)
        order.append((box, res.target.tier))
        left[box] = Tier.FAILED  # tried, and failed
    assert order == [(0, Tier.CLEAR), (1, Tier.TUBE_BLOCKED), (2, Tier.LATER), (3, Tier.FAILED)]


def test_the_reach_is_asked_of_a_few_points_a_face_spread_over_it():
    """An arm that reaches none of a 20 x 16 cm face's thousands of suction points is asked of at
    most `reach_checks` of them: the `reach_near` nearest the centre, then none within
    `reach_spacing_m` of a miss (a miss costs up to four IK solves); one that reaches only a side
    of the face 3 cm from its centre still gets a point there, and the search stops at the first
    point reached."""
    grid = source_grid()
    box = ps.SceneBox(np.array([0.22, 0.17, 0.05]), 0.0, np.array([0.10, 0.08, 0.05]))
    frame, _ = render(grid, [box])
    asked = []

    def nowhere(p):
        asked.append(grid.pose.inverse().apply(p)[:2])
        return False

    res = choose_pick(frame, grid, CFG, reachable=nowhere)
    assert not res.ok and "reach" in res.reason
    assert 1 < len(asked) <= CFG.reach_checks
    near, spread = asked[:CFG.reach_near], asked[CFG.reach_near:]
    assert max(np.hypot(*(a - near[0])) for a in near) < 0.01 and spread
    assert min(np.hypot(*(a - b)) for k, a in enumerate(spread) for b in near + spread[:k]) >= CFG.reach_spacing_m - 1e-6
    asked.clear()

    def one_side(p):
        asked.append(p)
        return grid.pose.inverse().apply(p)[0] > box.center[0] + 0.03

    res = choose_pick(frame, grid, CFG, reachable=one_side)
    assert res.ok and grid.pose.inverse().apply(res.target.position)[0] > box.center[0] + 0.03
    assert len(asked) <= CFG.reach_checks
    np.testing.assert_allclose(res.target.position, asked[-1])  # the first point reached


def test_points_over_a_box_of_the_floor_are_those_a_scan_finds_in_their_order():
    rng = np.random.default_rng(0)
    for _ in range(100):
        pts = rng.normal(size=(int(rng.integers(0, 3000)), 3)) * 0.2
        lo, size = rng.normal(size=2) * 0.2, rng.uniform(0.0, 0.3, size=2)
        inside = (pts[:, 0] >= lo[0]) & (pts[:, 0] < lo[0] + size[0]) & (pts[:, 1] >= lo[1]) & (pts[:, 1] < lo[1] + size[1])
        assert np.array_equal(PointsByX(pts).within(lo, size), pts[inside])
