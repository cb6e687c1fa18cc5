"""Steep faces: the cell picks a face tilted past the old 35 deg limits, square-on, from the
measured pile only (issue #21: seed 7 used to end `unpickable` with only such faces left).

The pile is made by hand: one box lying flat in the source bin and a second one leaning on it
with its top face tilted 40 deg, nothing else. The old limits (35 deg in perception and in the
cup's seal) left the leaning box's top out, as they left seed 7's last faces (35-44 deg) out."""

import dataclasses

import mujoco
import numpy as np
import pytest

from cell.cameras import CameraRenderer
from cell.config import CellConfig
from cell.scene.bins import bin_grid
from cell.sim import Cell
from perception.picking import choose_pick

OLD_LIMIT_DEG = 35.0  # PickConfig.max_tilt_deg and SuctionConfig.max_face_tilt_deg before
LEAN_DEG = 40.0


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, rot.ravel())
    return q


def _put(cell: Cell, i: int, pos: np.ndarray, rot: np.ndarray) -> None:
    """Set box `i` at `pos` (world) with orientation `rot` (box axes as columns), at rest."""
    m, d = cell.model, cell.data
    body = cell.box_bodies[i]
    adr, vadr = m.jnt_qposadr[m.body_jntadr[body]], cell.box_vadr[i]
    d.qpos[adr : adr + 3], d.qpos[adr + 3 : adr + 7] = pos, _quat(rot)
    d.qvel[vadr : vadr + 6] = 0.0


def leaning_pile(config: CellConfig) -> Cell:
    """Box 0 flat in the middle of the source bin, shortest edge up; box 1 leaning on its +x top
    edge, its bottom's low edge on the floor, longest edge up the slope, top face tilted
    `LEAN_DEG` towards +x (a face tilted towards the robot, -y, this low and near the front wall
    the wrist cannot meet square-on). Settled under physics."""
    cell = Cell(config, seed=0)
    assert len(cell.box_bodies) == 2
    src, bins = config.bins.source, config.bins
    floor = bins.table_height + src.floor_thickness
    centre = np.array([*src.center_xy, floor])
    a = np.sort(2 * cell.model.geom_size[cell.box_geoms[0]])  # edges, shortest first
    b = np.sort(2 * cell.model.geom_size[cell.box_geoms[1]])
    assert b[2] > 1.2 * a[0] / np.sin(np.radians(LEAN_DEG)), "box 1 must reach past box 0's edge"
    # box 0: axes x = middle edge, y = longest, z = shortest (up)
    sizes0 = 2 * cell.model.geom_size[cell.box_geoms[0]]
    order0 = np.argsort(sizes0)  # local axes by length
    rot0 = np.zeros((3, 3))
    rot0[:, order0[0]], rot0[:, order0[1]], rot0[:, order0[2]] = [0, 0, 1], [1, 0, 0], [0, 1, 0]
    if np.linalg.det(rot0) < 0:
        rot0[:, order0[1]] *= -1
    pos0 = centre + [0.0, 0.0, a[0] / 2]
    _put(cell, 0, pos0, rot0)
    # box 1: slope direction u (up the slope, towards -x), top normal n (tilted towards +x)
    t = np.radians(LEAN_DEG)
    u, n, y = np.array([-np.cos(t), 0.0, np.sin(t)]), np.array([np.sin(t), 0.0, np.cos(t)]), np.array([0.0, 1.0, 0])
    edge_x = pos0[0] + a[1] / 2  # box 0's +x top edge, at height a[0]
    foot = np.array([edge_x + a[0] / np.tan(t), pos0[1], floor])  # where box 1's bottom meets the floor
    sizes1 = 2 * cell.model.geom_size[cell.box_geoms[1]]
    order1 = np.argsort(sizes1)
    rot1 = np.zeros((3, 3))
    rot1[:, order1[0]], rot1[:, order1[1]], rot1[:, order1[2]] = n, y, u
    if np.linalg.det(rot1) < 0:
        rot1[:, order1[1]] *= -1
    _put(cell, 1, foot + u * b[2] / 2 + n * b[0] / 2 + [0.0, 0.0, 0.002], rot1)
    mujoco.mj_forward(cell.model, cell.data)
    cell.settle(3.0)
    return cell


def _source_view(cell: Cell, config: CellConfig):
    """The overhead source frame (ideal sensing), its bin grid and the cell's pick settings, as `Episode` builds them."""
    src, grid = config.bins.source, bin_grid(config, "source")
    cam = config.cameras.source
    renderer = CameraRenderer(cell.model)
    try:
        frame = renderer.render(cell.data, "source", cam.width, cam.height)
    finally:
        renderer.close()
    pick = dataclasses.replace(config.perception.picking, rim_wall_m=src.wall_thickness,
                               cup_radius_m=config.suction.cup_diameter / 2)
    return frame, grid, pick


@pytest.fixture(scope="module")
def pile(tmp_path_factory):
    catalog = tmp_path_factory.mktemp("catalog") / "one_carton.csv"
    catalog.write_text("name,length_mm,width_mm,height_mm\ncarton,150,120,60\n")
    config = CellConfig()
    # sleep off: boxes moved by hand out of a sleeping pile would keep their old geom poses
    config = dataclasses.replace(config, pile=dataclasses.replace(config.pile, catalog=str(catalog), min_boxes=2,
                                                                  fill_ratio=0.0),
                                 physics=dataclasses.replace(config.physics, sleep=False))
    cell = leaning_pile(config)
    return config, cell, *_source_view(cell, config)


def test_the_old_limits_left_the_leaning_face_out(pile):
    config, cell, frame, grid, pick = pile
    leaning = cell.true_box(1)  # truth: to check the scene only
    assert leaning.location == "source" and abs(leaning.tilt_deg - LEAN_DEG) < 4.0, leaning.tilt_deg
    old = choose_pick(frame, grid, dataclasses.replace(pick, max_tilt_deg=OLD_LIMIT_DEG),
                      reachable=lambda p: cell.can_reach(p, 0.0))
    steep = [f for f in old.faces if f.tilt_deg > OLD_LIMIT_DEG + 2]
    assert steep and all(f.rejected.startswith("tilted") for f in steep), [(f.tilt_deg, f.rejected) for f in old.faces]
    assert not old.ok or old.target.face.tilt_deg < OLD_LIMIT_DEG  # the old limits picked the low box, if any


def test_a_face_tilted_40_deg_is_sealed_and_lifted_out(pile):
    """Perception chooses the leaning box's top from the depth frame, the cup approaches along
    the measured normal, seals, and the lift takes the box out and turns it upright, within
    the cup's rating."""
    config, cell, frame, grid, pick = pile
    res = choose_pick(frame, grid, pick, reachable=lambda p: cell.can_reach(p, 0.0))
    assert res.ok, res.reason
    target = res.target
    assert target.face.tilt_deg > OLD_LIMIT_DEG + 2
    axis = cell.approach(target.position, target.yaw, target.normal)
    assert axis is not None
    assert np.degrees(np.arccos(np.clip(axis @ target.normal, -1, 1))) < 1e-6  # square-on
    was = cell.true_box(1)  # truth: to judge only
    out = cell.pick(-1, target.position, target.yaw, normal=axis)
    assert out.ok and out.box == 1 and cell.held == 1, out
    held = cell.true_box(1)
    assert held.location == "held"
    assert held.bottom_center[2] > was.top_center[2]  # out of the pile
    assert held.tilt_deg < 3.0  # the tool turned upright with it
    rating = config.suction
    assert 0 < out.max_pull <= config.motion.lift_abort_load * rating.force_limit
    assert out.max_moment <= config.motion.lift_abort_load * rating.moment_limit
