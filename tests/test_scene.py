"""Cell configuration, scene composition and the settled source pile, against the compiled model."""

import dataclasses

import mujoco
import numpy as np
import pytest

from cell.config import CameraConfig, CamerasConfig, CellConfig, PhysicsConfig, PileConfig, RobotConfig
from cell.ideal import FlatPacker
from cell.scene.compose import compile_model, compose
from cell.sim import Cell
from policy.errors import InputError


@pytest.fixture(scope="module")
def cell():
    return Cell(CellConfig(), seed=0)


def test_default_grid_is_the_papers():
    assert CellConfig().bins.grid_size() == (80, 52, 30)


def test_toml_overrides_and_rejects(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text("[bins.packing]\ncenter_xy = [0.05, -0.55]\n[physics]\ntimestep = 0.001\n")
    cfg = CellConfig.from_toml(good)
    assert cfg.bins.packing.center_xy == (0.05, -0.55) and cfg.physics.timestep == 0.001
    assert cfg.bins.packing.inner_size == (0.56, 0.365, 0.21)  # untouched default
    for text in ("[bins.packing]\ncentre = [0, 0]\n", "[physics]\ntimestep = 'fast'\n", "[physics]\ntimestep = 1.0\n", "[nope]\n"):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(InputError):
            CellConfig.from_toml(bad)
    with pytest.raises(InputError):
        CellConfig.from_toml(tmp_path / "missing.toml")


def test_bad_input_is_input_error(tmp_path):
    with pytest.raises(InputError, match="fits the packing bin .* in no orientation"):
        CellConfig(pile=PileConfig(max_edge=0.4))
    with pytest.raises(InputError, match="outside the scene"):
        CellConfig(cameras=dataclasses.replace(CamerasConfig(), packing=CameraConfig(pos=(0, -0.55, 9.0), target=(0, -0.55, 0.6))))
    with pytest.raises(InputError, match="not found"):
        RobotConfig(mjcf_path=str(tmp_path / "no_robot.xml"))
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(InputError, match="cannot load robot"):
        compose(CellConfig(robot=RobotConfig(mjcf_path=str(broken))), None)
    with pytest.raises(InputError, match="time constant"):
        PhysicsConfig(timestep=0.004, contact_solref=(0.004, 1.0))


def test_tool_is_attached_not_welded_and_bins_have_real_walls():
    cfg = CellConfig()
    arena, names = compose(cfg, None)
    model = compile_model(arena, names)
    assert model.neq == 0  # no weld holds the tool: it is part of the arm's tree
    tool = model.body(names.tool_body).id
    chain = []
    while tool:
        chain.append(model.body(tool).name)
        tool = model.body_parentid[tool]
    assert "robot/wrist_3_link" in chain
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    walls = {n.split("/")[1]: model.geom(n).id for n in names.packing_bin_geoms}
    inner_x = (data.geom_xpos[walls["wall_right"]][0] - model.geom_size[walls["wall_right"]][0]) - (
        data.geom_xpos[walls["wall_left"]][0] + model.geom_size[walls["wall_left"]][0])
    inner_y = (data.geom_xpos[walls["wall_back"]][1] - model.geom_size[walls["wall_back"]][1]) - (
        data.geom_xpos[walls["wall_front"]][1] + model.geom_size[walls["wall_front"]][1])
    floor_top = data.geom_xpos[walls["floor"]][2] + model.geom_size[walls["floor"]][2]
    depth = data.geom_xpos[walls["wall_left"]][2] + model.geom_size[walls["wall_left"]][2] - floor_top
    np.testing.assert_allclose([inner_x, inner_y, depth], [0.56, 0.365, 0.21], atol=1e-9)
    assert 2 * model.geom_size[walls["wall_left"]][0] == pytest.approx(cfg.bins.packing.wall_thickness)
    assert model.vis.global_.offwidth >= 640 and model.vis.global_.offheight >= 480
    assert model.stat.extent == pytest.approx(cfg.physics.scene_extent)
    for cam in ("packing", "source", "station", "overview"):
        assert model.camera(cam).fovy[0] == pytest.approx(getattr(cfg.cameras, cam).fovy_deg)


def test_station_camera_looks_up_and_overhead_looks_down(cell):
    d = cell.data
    view = lambda name: -d.cam_xmat[cell.model.camera(name).id].reshape(3, 3)[:, 2]  # noqa: E731
    assert view("station")[2] > 0.99 and view("packing")[2] < -0.99 and view("source")[2] < -0.99


def test_pile_fills_the_packing_bin_and_rests_in_the_source_bin(cell):
    boxes = cell.true_boxes()
    assert len(boxes) >= 30
    assert sum(np.prod(b.size) for b in boxes) >= 0.8 * np.prod(cell.config.bins.packing.inner_size)
    assert all(0.05 - 1e-9 <= e <= 0.16 + 1e-9 for b in boxes for e in b.size)
    assert sum(b.location == "source" for b in boxes) >= 0.9 * len(boxes)  # a few bounce off the heap
    assert max(b.speed for b in boxes) < 0.002
    assert cell.max_penetration() < 0.001
    pile = cell.config.pile
    for i, spec in enumerate(cell.boxes_spec):  # what is inside strays from the catalog's box, within its spread
        nominal = np.prod(spec.size) * pile.density
        assert (1 - pile.mass_spread) * nominal <= spec.mass <= (1 + pile.mass_spread) * nominal
        assert np.all(np.abs(spec.com) <= pile.com_spread * np.asarray(spec.size) / 2 + 1e-12)
        body = cell.box_bodies[i]
        assert cell.model.body_mass[body] == pytest.approx(spec.mass)
        np.testing.assert_allclose(cell.model.body_ipos[body], spec.com, atol=1e-9)
    assert np.ptp([s.mass / (np.prod(s.size) * pile.density) for s in cell.boxes_spec]) > 0.2


def test_a_heap_of_large_boxes_is_held_to_the_rim_and_its_overflow_set_aside():
    """Thirty e-commerce parcels overfill the source bin: a box settled with its centre over the
    rim lies on the heap, where a pick's nudge slides it over the wall. Such boxes are dropped
    again and, once the bin holds no more, set aside in the parking row off the cell."""
    def pile(centre_limit):
        cfg = CellConfig()
        cfg = dataclasses.replace(cfg, pile=dataclasses.replace(cfg.pile, catalog="ecommerce",
                                                                max_centre_above_rim=centre_limit))
        cell = Cell(cfg, seed=0)
        src = cfg.bins.source
        rim = cfg.bins.table_height + src.floor_thickness + src.inner_size[2]
        return cell, rim, cell.true_boxes()

    _, rim, heaped = pile(2.0)  # the top rule alone
    assert sum(b.location == "source" and b.pos[2] > rim for b in heaped) >= 3
    cell, rim, boxes = pile(0.0)
    inside = [b for b in boxes if b.location == "source"]
    aside = [b for b in boxes if b.location == "elsewhere"]
    assert len(inside) + len(aside) == len(boxes) and len(aside) >= 3
    assert all(b.pos[2] <= rim for b in inside)
    assert all(b.pos[2] < 0.2 and b.speed < 0.002 for b in aside)  # at rest on the floor, below the tables


def test_same_seed_same_pile(cell):
    again = Cell(CellConfig(), seed=0)
    np.testing.assert_array_equal(again.data.qpos, cell.data.qpos)
    other = Cell(CellConfig(), seed=1)
    assert [b.size for b in other.boxes_spec] != [b.size for b in cell.boxes_spec]


def test_full_packing_bin_stays_put_without_sleeping(cell):
    """MuJoCo issue #366: soft contacts let stacks creep. Boxes stacked in layers to the rim of
    the packing bin (initial state set here, as the pile's is) must not move over 5 s."""
    cfg = dataclasses.replace(CellConfig(), physics=dataclasses.replace(PhysicsConfig(), sleep=False))
    bin_cell = Cell(cfg, seed=0)
    m, d = bin_cell.model, bin_cell.data
    packer = FlatPacker(bin_cell.packing_bin_frame())
    stacked = []
    for i, spec in enumerate(bin_cell.boxes_spec):
        slot = packer.slot(spec.size[:2], spec.size[2])
        if slot is None:
            continue
        adr, vadr = m.jnt_qposadr[m.body_jntadr[bin_cell.box_bodies[i]]], bin_cell.box_vadr[i]
        d.qpos[adr : adr + 3] = slot.bottom_center + [0, 0, spec.size[2] / 2 + 5e-4]
        d.qpos[adr + 3 : adr + 7] = [np.cos(slot.yaw / 2), 0, 0, np.sin(slot.yaw / 2)]
        d.qvel[vadr : vadr + 6] = 0
        packer.record(slot.bottom_center, np.array(spec.size[:2] if slot.yaw == 0 else spec.size[1::-1]), spec.size[2])
        stacked.append(bin_cell.box_bodies[i])
    assert len(stacked) >= 15 and packer.height.max() > 0.15  # a full bin, in layers
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, nstep=int(0.5 / cfg.physics.timestep))  # contacts take their load
    before = d.xpos[stacked].copy()
    mujoco.mj_step(m, d, nstep=int(5.0 / cfg.physics.timestep))
    assert np.abs(d.xpos[stacked] - before).max() < 0.001
    assert bin_cell.max_penetration() < 0.001
