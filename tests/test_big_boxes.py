"""Larger and heavier SKUs (issue #39): constructed catalogs of a long box, a heavy box and a
tray (a flat 30 cm box); what the arm can never carry is refused when the catalog loads,
what it can carry is not, and a carried box crosses the packing bin as high as it hangs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cell.config import CellConfig, PileConfig
from cell.ideal import run_cycles
from cell.scene.catalog import load_catalog, standing_heights
from cell.robot.reach import check_reach
from cell.scene.bins import rim_z
from cell.robot.motion import IKFailure, TcpPose
from cell.sim import Cell
from cli_helpers import cli_rejection
from policy.errors import InputError

HEADER = "name,length_mm,width_mm,height_mm,mass_kg"
PACKING = CellConfig().bins.packing.inner_size  # 560 x 365 x 210 mm


def _config(tmp_path, rows: str) -> CellConfig:
    path = tmp_path / "boxes.csv"
    path.write_text(f"{HEADER}\n{rows}")
    return CellConfig(pile=PileConfig(catalog=str(path)))


def test_a_box_stands_in_the_bin_on_each_face_that_fits_it():
    assert standing_heights((0.3, 0.22, 0.05), PACKING) == [0.05]  # the tray: only flat
    assert standing_heights((0.25, 0.2, 0.15), PACKING) == [0.2, 0.15]  # not on its 25 cm end
    assert standing_heights((0.4, 0.4, 0.1), PACKING) == []  # 40 cm square: wider than the bin
    catalog = load_catalog("ecommerce")
    (low, low_box), (tall, tall_box) = catalog.standing_extremes(PACKING)
    assert (low, tall) == (0.05, 0.2) and "(2" in tall_box  # parcel_l or parcel_m on its 20 cm edge


def test_the_ecommerce_catalog_loads_with_its_tray_and_its_heaviest_parcel():
    config = CellConfig(pile=PileConfig(catalog="ecommerce"))
    catalog = config.pile.load_catalog()
    assert len(catalog.skus) == 12 and catalog.max_edge == pytest.approx(0.3)  # the flat tray
    assert max(s.mass for s in catalog.skus) == pytest.approx(1.5)
    assert 0.05 <= catalog.min_edge and all(0.05 <= e <= 0.3 for s in catalog.skus for e in s.size)
    check_reach(config)  # the 30 cm tray's edge no longer lifts the packing bin's transfers out of reach


def test_a_long_box_the_arm_can_carry_loads_one_it_cannot_is_refused_naming_it(tmp_path):
    check_reach(_config(tmp_path, "plank,400,100,100,1.0\ncube,100,100,100,0.3\n"))
    # 56 cm fits the packing bin lying down, but hanging from the cup before the station has
    # measured it, it needs the TCP 1.52 m up over the source bin
    with pytest.raises(InputError, match=r"box 'plank' \(560 x 100 x 100 mm\).*hang 560 mm below the cup.*source bin"):
        check_reach(_config(tmp_path, "plank,560,100,100,1.0\ncube,100,100,100,0.3\n"))


def test_a_heavy_box_within_the_arm_and_cup_loads_a_heavier_one_is_refused_naming_it(tmp_path):
    _config(tmp_path, "parcel,250,200,150,1.5\n")
    with pytest.raises(InputError, match=r"box 'anvil' \(200 x 150 x 100 mm\) weighs 4.60 kg, over the arm's payload"):
        _config(tmp_path, "parcel,250,200,150,1.5\nanvil,200,150,100,4.6\n")


def test_the_cup_is_fitted_to_a_catalog_whose_heaviest_box_it_would_hold_only_near_its_centre(tmp_path):
    """Hand-worked: the 1.5 kg parcel (250 x 200 x 150 mm), told mass +30 %, sealed at the end of
    its 250 mm face with the 40 mm cup whole on it (2 mm margin) hangs 19.13 N x 103 mm = 1.97 N m
    off the cup: 164 % of what the cup may hold, 0.75 of the guard's 0.8 x 2 N m = 1.20 N m. A
    47 mm cup holds it (19.13 N x 99.5 mm = 1.90 N m of 0.75 x 0.8 x 2 x (47/40)^3 = 1.95), 46 mm
    does not (1.91 of 1.82); the catalog's gift cube (50 mm) takes at most 46 mm (2 mm round it)."""
    ecommerce = CellConfig(pile=PileConfig(catalog="ecommerce"))
    assert ecommerce.suction.cup_diameter == pytest.approx(0.046)
    assert "fitted a 46 mm cup" in ecommerce.cup_note and "'parcel_l'" in ecommerce.cup_note
    assert "164% of the moment it may (1.97 N m of 1.20)" in ecommerce.cup_note
    assert "it too holds 1 box(es) only near their centre" in ecommerce.cup_note  # the parcel, at 105 %
    assert dataclasses.replace(ecommerce).suction == ecommerce.suction  # fitting again keeps it
    assert _config(tmp_path, "parcel,250,200,150,1.5\n").suction.cup_diameter == pytest.approx(0.047)
    default = CellConfig()
    assert default.suction.cup_diameter == pytest.approx(0.04) and default.cup_note == ""  # retail: held everywhere
    assert CellConfig.from_preset("paper").cup_note == ""
    kept = CellConfig(suction=dataclasses.replace(default.suction, fit_cup=False), pile=PileConfig(catalog="ecommerce"))
    assert kept.suction.cup_diameter == pytest.approx(0.04) and "expect heavy boxes to fail" in kept.cup_note


def test_the_cli_says_which_cup_it_fitted(capsys):
    from argparse import Namespace

    from cell.commands.episode_args import load_cell_config

    config = load_cell_config(Namespace(catalog="ecommerce"))
    assert config.suction.cup_diameter == pytest.approx(0.046)
    assert "gopt-cell: catalog ecommerce: fitted a 46 mm cup" in capsys.readouterr().err


def test_a_box_the_arm_cannot_carry_is_one_line_and_exit_2_before_anything_is_written(tmp_path, capsys):
    path = tmp_path / "long.csv"
    path.write_text(f"{HEADER}\nplank,560,100,100,1.0\n")
    out = tmp_path / "out"
    assert "'plank'" in cli_rejection(["run", "--catalog", str(path), "--out", str(out)], capsys)
    assert not out.exists()


def test_a_carried_box_crosses_the_packing_bin_as_high_as_it_hangs_below_the_cup(tmp_path):
    """A catalog with a 30 cm tray and a 30 cm long box: at 6e6de5a the cell refused to build
    ('packing bin placement unreachable', the longest edge lifting every transfer); the box in
    hand now crosses the packing bin's rim `clearance` above it, from its height below the cup."""
    config = _config(tmp_path, "tray,300,220,50,0.7\nlong,300,80,60,0.6\n")
    config = dataclasses.replace(config, pile=dataclasses.replace(config.pile, min_boxes=6, fill_ratio=0.2))
    cell = Cell(config, seed=0)
    sent, transfer = [], cell._transfer

    def spy(pose, region, **kwargs):  # where each joint-space transfer is sent
        sent.append((region, float(pose.pos[2])))
        return transfer(pose, region, **kwargs)

    cell._transfer = spy
    [cycle] = run_cycles(cell, 1)
    assert cycle.place.ok, cycle.place
    height = cycle.place.final.height
    assert height < 0.07  # the tray or the long box lying flat
    [into_packing] = [z for region, z in sent if region == "packing"]
    assert into_packing == pytest.approx(rim_z(config, "packing") + height + config.motion.clearance, abs=0.003)
    # over the source bin and at the station the box is not measured yet: the longest edge bounds it
    assert min(z for region, z in sent if region == "station") == pytest.approx(
        config.cameras.station.pos[2] + config.motion.station_box_gap + 0.3)


# ---------------------------------------------------------------- the pick side of big boxes

def _small_pile(config: CellConfig, **physics) -> CellConfig:
    return dataclasses.replace(config, pile=dataclasses.replace(config.pile, min_boxes=1, fill_ratio=0.0,
                                                                mass_spread=0.0, com_spread=0.0),
                               physics=dataclasses.replace(config.physics, **physics))


def test_the_face_seen_bounds_how_far_a_long_box_or_a_tray_hangs_below_the_cup():
    """The source transfers keep the box the face seen can be over the pile, not the catalog's
    longest edge: a long box seen by its end hangs its whole length, by its side its width;
    a tray seen whole hangs its thickness; a face seen small may be any box's."""
    from cell.robot.lift import face_candidates
    from cell.scene.catalog import _parse

    catalog = _parse("long", f"{HEADER}\nlong,300,80,60,0.6\ntray,300,220,50,0.7\n".encode(), "test")
    assert face_candidates(catalog, 0.08, 0.06, 150.0).hanging == pytest.approx(0.3)  # the long box on its end
    assert face_candidates(catalog, 0.29, 0.075, 150.0).hanging == pytest.approx(0.06)  # on its side, or the tray
    assert face_candidates(catalog, 0.295, 0.215, 150.0).hanging == pytest.approx(0.05)  # the tray alone
    assert face_candidates(catalog, 0.4, 0.4, 150.0).hanging == pytest.approx(0.3)  # nothing fits: anything
    # the retail rule allows any box: the longest edge, as before
    assert face_candidates(load_catalog("retail"), 0.1, 0.1, 150.0).hanging == pytest.approx(0.16)


def test_a_heavy_box_on_a_steep_or_partly_seen_face_waits_and_a_light_one_does_not():
    """The cup's hold is judged against the heaviest box the face seen can be: a 1.5 kg parcel
    sealed at the middle of its whole face holds; seen by a corner (the rest covered) or on a
    steep face sealed off-centre, it may peel: such faces come after the others."""
    from cell.robot.lift import HOLD_SHARE, peel_share
    from cell.scene.catalog import _parse

    catalog = _parse("heavy", f"{HEADER}\nparcel,250,200,150,1.5\ncube,100,100,100,0.3\n".encode(), "test")
    stop = CellConfig().motion.lift_abort_load * CellConfig().suction.moment_limit
    share = lambda size, off, tilt: peel_share(catalog, size, off, tilt, 150.0, stop)  # noqa: E731
    assert share((0.25, 0.2), 0.0, 0.0) < HOLD_SHARE
    assert share((0.12, 0.1), 0.0, 0.0) > HOLD_SHARE  # a corner seen: the parcel's centre may lie 9 cm off
    assert share((0.25, 0.2), 0.06, 40.0) > HOLD_SHARE
    assert share((0.1, 0.1), 0.0, 40.0) > HOLD_SHARE  # the cube's face: or the parcel's corner
    light = _parse("light", f"{HEADER}\ncube,100,100,100,0.3\n".encode(), "test")
    assert peel_share(light, (0.1, 0.1), 0.02, 40.0, 150.0, stop) < 0.5 * HOLD_SHARE
    assert peel_share(load_catalog("retail"), (0.1, 0.1), 0.03, 40.0, 150.0, stop) == 0.0  # no SKU's weight told


def test_a_heavy_box_lifted_off_its_centre_is_told_from_a_stuck_one_by_the_wrist(tmp_path):
    """A 1.5 kg box sealed 11 cm from its centre of mass: the lift's guard stops it (the peel
    moment) and puts it back. The wrist's reading, against what the face's catalog box weighs,
    says heavy, not stuck, and where its centre of mass lies: against the simulator's true
    centre, and the box is lifted when picked there."""
    from cell.robot.lift import face_candidates, judge_stop

    config = _small_pile(_config(tmp_path, "long,300,100,100,1.5\n"), sleep=False)
    config = dataclasses.replace(config, suction=dataclasses.replace(config.suction, cup_diameter=0.04, fit_cup=False))
    cell = Cell(config, seed=0)
    box = cell.true_box(0)
    assert box.location == "source" and box.tilt_deg < 3.0, box  # lying on a 300 x 100 face
    yaw = box.yaw if box.footprint[0] > box.footprint[1] else box.yaw + np.pi / 2  # along its long side
    long_axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    cup = box.top_center + 0.11 * long_axis
    outcome = cell.pick(0, cup, yaw)
    assert not outcome.ok and outcome.failure == "stuck", outcome
    kind, why = judge_stop(cell.lift_stop, face_candidates(cell.catalog, 0.3, 0.1, config.pile.density))
    assert kind == "heavy", why
    true_offset = (box.pos - cup)[:2]  # judging: the simulator's centre of mass (its centre: no spread) where it was sealed
    seen = cell.lift_stop.centre_offset()
    # within 4 cm of it (the filtered, delayed reading of a box still rising): a seal there peels a
    # third or less of what the first one did
    assert np.linalg.norm(seen - true_offset) < 0.04 and np.linalg.norm(seen - true_offset) < 0.35 * np.linalg.norm(true_offset), (seen, true_offset)
    assert cell.true_box(0).location == "source"  # put back, not dropped
    cell.park()
    # sealed there (on the face: along its long side, where the face seen leaves room; the box as
    # it lies after the put-back, as the next look shows it) it lifts
    again = cell.true_box(0)
    assert cell.pick(0, again.top_center + (0.11 + float(seen @ long_axis[:2])) * long_axis, yaw).ok


def _station_episode(tmp_path, rows: str | None, config: CellConfig | None = None):
    """What `cell.episode.sensing.measure_in_hand` needs of an episode: the cell with box 0 to hold,
    the cameras, the perception config, a look without noise."""
    from types import SimpleNamespace

    from cell.cameras import CameraRenderer

    config = _small_pile(config or _config(tmp_path, rows), sleep=False)
    cell = Cell(config, seed=0)
    cameras = CameraRenderer(cell.model)
    cam = config.cameras.station
    ep = SimpleNamespace(cell=cell, cameras=cameras, cell_config=config, perception=config.perception,
                         station_tcp=np.zeros(3))
    ep.look = lambda camera: cameras.render(cell.data, camera, cam.width, cam.height)
    return ep


def _hold_welded(cell: Cell, world_yaw: float, offset: tuple[float, float]) -> np.ndarray:
    """Box 0 under the cup at the station, its top face on the cup plane, `offset` along its own
    axes from the cup, its x axis at `world_yaw`: welded there, as a seal holds it."""
    import mujoco

    m, d = cell.model, cell.data
    size = 2 * m.geom_size[cell.box_geoms[0]]
    tcp, _ = cell.tcp_pose()
    c, s = np.cos(world_yaw), np.sin(world_yaw)
    centre = tcp + np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1], 0.0]) - [0, 0, size[2] / 2]
    adr = m.jnt_qposadr[m.body_jntadr[cell.box_bodies[0]]]
    d.qpos[adr : adr + 3] = centre
    d.qpos[adr + 3 : adr + 7] = [np.cos(world_yaw / 2), 0.0, 0.0, np.sin(world_yaw / 2)]
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    cell.suction._activate(0)
    return size


def test_the_station_sees_a_large_box_past_the_arm_and_one_larger_than_its_view_from_further(tmp_path):
    """A 40 x 30 x 20 cm box held by a corner of its top (the seal's farthest), its long side
    across the camera's narrow (60 deg) side, reaches past the view at the usual distance: the
    station shows it 15 cm further and measures it as the simulator has it. A 30 x 22 cm tray
    held at its centre is measured at the usual height, where the arm's shoulder stands in the
    view's corner under the cup plane (at 6e6de5a: `unmeasurable`, 'reaches the image border')."""
    from cell.episode.sensing import measure_in_hand
    from perception.camera import Pose
    from perception.measure import BORDER, measure_box

    ep = _station_episode(tmp_path, "big,400,300,200,0.3\n")
    cell, config = ep.cell, ep.cell_config
    try:
        cell.present_at_station()
        usual = float(cell.tcp_pose()[0][2])
        # the long side along world y, the image's 60 deg side (the station camera's `up`)
        size = _hold_welded(cell, np.pi / 2, (0.175, 0.125))
        first = measure_box(ep.look("station"), Pose(cell.tcp_pose()[1], cell.tcp_pose()[0]), config.perception.measure)
        assert not first.ok and first.reason.startswith(BORDER), first.reason  # the usual distance cuts it
        m = measure_in_hand(ep)
        assert m.ok, m.reason
        assert ep.station_tcp[2] > usual + config.perception.measure.further_m / 2 - 0.005  # shown further
        true = (max(size[:2]), min(size[:2]), size[2])
        assert np.allclose((m.length, m.width, m.height), true, atol=0.004), (m.length, m.width, m.height, true)
        assert np.linalg.norm(np.sort(np.abs(m.offset)) - [0.125, 0.175]) < 0.004, m.offset
    finally:
        ep.cameras.close()


def test_a_small_box_of_a_large_catalog_is_measured_past_the_arms_shoulder(tmp_path):
    """A 30 cm catalog holds every box 1.26 m up at the station, where the arm's shoulder stands
    10 cm under the cup plane in the view's corner: a 10 cm cube, smaller in the image than the
    shoulder, was taken for it ('reaches the image border', the cube of seed 0 at 6e6de5a). The
    arm's links are taken out by their depth: the cube is measured at the usual height."""
    from cell.episode.sensing import measure_in_hand

    path = tmp_path / "boxes.csv"  # the tray is in the catalog (its 30 cm set the station's height), never drawn
    path.write_text("name,length_mm,width_mm,height_mm,mass_kg,weight\ncube,100,100,100,0.3,1\ntray,300,220,50,0.7,0\n")
    ep = _station_episode(tmp_path, None, CellConfig(pile=PileConfig(catalog=str(path))))
    cell = ep.cell
    try:
        cell.present_at_station()
        usual = float(cell.tcp_pose()[0][2])
        assert usual == pytest.approx(ep.cell_config.cameras.station.pos[2] + 0.4 + 0.3, abs=0.005)
        _hold_welded(cell, 0.3, (0.02, -0.03))
        m = measure_in_hand(ep)
        assert m.ok, m.reason
        assert ep.station_tcp[2] == pytest.approx(usual, abs=0.005)
        assert np.allclose((m.length, m.width, m.height), (0.1, 0.1, 0.1), atol=0.003), (m.length, m.width, m.height)
    finally:
        ep.cameras.close()


def test_a_box_whose_transfer_height_is_out_of_reach_over_it_rises_over_the_bins_middle(tmp_path):
    """A box at the far side of the source bin, lifted clear, with the transfer height 1.42 m
    (a heap and a box that may hang 25 cm): out of the arm's reach over the box, within it over
    the bin's middle. Put back, two such boxes were pushed onto the wall's top and over it
    (e-commerce seeds 8 and 15); the box now rises over the middle, and the pick succeeds."""
    from cell.scene.bins import source_interior

    config = _small_pile(_config(tmp_path, "mailer,220,160,60,0.35\n"), sleep=False)
    cell = Cell(config, seed=0)
    m, d = cell.model, cell.data
    lo, hi = source_interior(config)
    adr = m.jnt_qposadr[m.body_jntadr[cell.box_bodies[0]]]
    d.qpos[adr : adr + 7] = [0.24, hi[1] - 0.09, config.bins.table_height + config.bins.source.floor_thickness + 0.03, 1, 0, 0, 0]
    d.qvel[:] = 0.0
    cell.settle(2.0)
    box = cell.true_box(0)
    assert box.tilt_deg < 2.0, box
    cell.transfer_z["source"] = 1.42
    far = TcpPose(np.array([*box.top_center[:2], 1.42]), 0.0)
    assert isinstance(cell.ik.solve(far, cell.seeds["source"], cell.seeds["source"]), IKFailure)  # out of reach over it
    outcome = cell.pick(0, box.top_center, 0.0)
    assert outcome.ok and cell.held == 0, outcome
    tcp, _ = cell.tcp_pose()
    np.testing.assert_allclose(tcp[:2], (lo + hi) / 2, atol=0.01)
    assert tcp[2] == pytest.approx(1.42, abs=0.01)
