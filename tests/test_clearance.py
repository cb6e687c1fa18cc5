"""The adaptive clearance (cell.planning.clearance) against hand-worked cases, through the
Placement Generator and the action decoding, and its bad values at the command line."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cell.planning.calibration import Calibration
from cell.planning.clearance import (
    ClearanceConfig, Facing, PlacedBox, SideSigmas, clearance, fit_in_footprint, inflation, room, side_sigmas,
)
from perception.measure import BoxMeasurement
from perception.noise import NOMINAL
from policy.errors import InputError
from policy.observation import Placement, build_observation, decode_action
from tests.cli_helpers import cli_rejection

CELL = 0.007
SIGMA = SideSigmas(across_length=0.001, across_width=0.002, centre=0.001, yaw=0.0)  # 3 sigma: 3 and 6 mm
INF = math.inf
CFG = ClearanceConfig(risk_sigmas=3.0)


def placed(x, y, l, w, z=0, rotated=False):
    return Placement(x=x, y=y, z=z, l=l, w=w, h=5, rotated=rotated)


def measured(length=0.1, width=0.06, edge_sigma=0.0003):
    return BoxMeasurement(True, "", length=length, width=width, height=0.05, edge_sigma=edge_sigma)


def test_a_box_against_one_wall_gets_clearance_on_that_side_only():
    hm = np.zeros((40, 30), np.int32)
    p = placed(0, 10, 15, 10)  # 105 x 70 mm footprint for a 100 x 60 mm box, at the -x wall
    fit = fit_in_footprint(hm, p, (0.1, 0.06), SIGMA, CFG, CELL)
    assert fit.needed.as_list() == pytest.approx([0.003, 0.0, 0.0, 0.0])
    # centred, the wall's side would have 2.5 mm of the 5 spare: the box moves over to give it 3
    assert fit.clearance.x_lo == pytest.approx(0.003) and fit.clearance.x_hi == pytest.approx(0.002)
    assert fit.clearance.y_lo == pytest.approx(0.005) and fit.clearance.y_hi == pytest.approx(0.005)  # free: centred
    assert fit.centre == pytest.approx(((0.003 + 0.05) / CELL, 5.0))
    roomy = fit_in_footprint(hm, placed(0, 10, 16, 10), (0.1, 0.06), SIGMA, CFG, CELL)
    assert roomy.clearance.x_lo == roomy.clearance.x_hi == pytest.approx(0.006)  # centred meets the need: centred


def test_free_sides_get_none_and_the_box_sits_centred():
    hm = np.zeros((40, 30), np.int32)
    fit = fit_in_footprint(hm, placed(10, 10, 15, 9), (0.1, 0.06), SIGMA, CFG, CELL)
    assert fit.needed.as_list() == [0.0, 0.0, 0.0, 0.0]
    assert fit.centre == pytest.approx((7.5, 4.5))


def test_only_what_stands_above_the_resting_height_within_reach_counts_and_its_room_is_used():
    hm = np.zeros((40, 30), np.int32)
    hm[25:30, 10:20] = 9  # a taller box right at the footprint's +x edge
    hm[:10, 10:20] = 4    # a lower box (top at 4) right at its -x side: the box at z 4 comes down onto it
    hm[10:25, 22:24] = 9  # a tall box 2 cells past +y: beyond a 2-cell reach (cells 20 and 21 are free)
    p = placed(10, 10, 15, 10, z=4)
    free = room(hm, p, (2, 2), [], CELL)
    assert [f.room for f in free] == [INF, 0.0, INF, INF]
    fit = fit_in_footprint(hm, p, (0.1, 0.06), SIGMA, CFG, CELL)
    assert fit.needed.as_list() == pytest.approx([0.0, 0.003, 0.0, 0.0])
    assert fit.clearance.x_hi == pytest.approx(0.003) and fit.clearance.x_lo == pytest.approx(0.002)
    # one free cell between the footprint and the box: 7 mm of room, more than the 3 needed
    hm[25] = 0
    assert room(hm, p, (2, 2), [], CELL)[1].room == pytest.approx(CELL)
    assert fit_in_footprint(hm, p, (0.1, 0.06), SIGMA, CFG, CELL).needed.as_list() == [0.0] * 4


def test_a_placed_box_believed_inside_its_cell_leaves_that_room():
    """The heightmap marks the whole cell a box edge falls in; where the robot put that box
    says how much of the cell is free."""
    hm = np.zeros((40, 30), np.int32)
    hm[25:30, 10:20] = 9
    p = placed(10, 10, 15, 10)
    neighbour = PlacedBox(x0=25 * CELL + 0.002, x1=30 * CELL, y0=10 * CELL, y1=20 * CELL, top=0.063)
    assert room(hm, p, (2, 2), [neighbour], CELL)[1].room == pytest.approx(0.002)
    fit = fit_in_footprint(hm, p, (0.1, 0.06), SIGMA, CFG, CELL, [neighbour])
    assert fit.needed.x_hi == pytest.approx(0.001)  # 3 mm asked, 2 mm already free
    lower = dataclasses.replace(neighbour, x0=25 * CELL + 0.006, top=0.0)  # a belief below the box's base explains nothing
    assert room(hm, p, (2, 2), [lower], CELL)[1].room == 0.0


def test_an_obstacle_s_own_uncertainty_adds_to_the_side_s():
    """A wall is where the bin is; a placed box is where it was put, give or take its own
    sigma; a raised cell no belief explains is where the heightmap says, give or take the
    registration's."""
    hm = np.zeros((40, 30), np.int32)
    hm[25:30, 10:20] = 9
    p = placed(0, 10, 25, 10)
    sigmas = dataclasses.replace(SIGMA, registration=0.0015)
    unexplained = room(hm, p, (3, 3), [], CELL, registration=0.0015)
    assert unexplained[0] == Facing(0.0, 0.0) and unexplained[1] == Facing(0.0, 0.0015)  # the wall; the cell
    neighbour = PlacedBox(x0=25 * CELL, x1=30 * CELL, y0=10 * CELL, y1=20 * CELL, top=0.063, sigma=0.0004)
    assert room(hm, p, (3, 3), [neighbour], CELL, registration=0.0015)[1] == Facing(0.0, 0.0004)
    fit = fit_in_footprint(hm, placed(0, 10, 25, 10), (0.166, 0.06), sigmas, CFG, CELL, [neighbour])
    assert fit.needed.x_lo == pytest.approx(0.003)  # the wall: 3 x 1 mm
    assert fit.needed.x_hi == pytest.approx(3 * math.hypot(0.001, 0.0004))


def test_a_gap_too_narrow_for_both_sides_clearances_is_refused():
    hm = np.zeros((40, 30), np.int32)
    hm[:10] = 9
    hm[25:] = 9  # the 15-cell gap (105 mm) between two tall boxes: 100 mm + 3 + 3 does not fit
    assert fit_in_footprint(hm, placed(10, 5, 15, 10), (0.1, 0.06), SIGMA, CFG, CELL) is None
    wide = fit_in_footprint(hm, placed(10, 5, 15, 10), (0.098, 0.06), SIGMA, CFG, CELL)
    assert wide.clearance.x_lo == pytest.approx(wide.clearance.x_hi) == pytest.approx(0.0035)  # need + spare / 2


def test_a_rotated_plan_takes_the_length_sides_sigma_along_y():
    hm = np.zeros((40, 30), np.int32)
    fit = fit_in_footprint(hm, placed(0, 0, 10, 16, rotated=True), (0.06, 0.1), SIGMA, CFG, CELL)
    # rotated: -x faces a long side (across_width, 2 mm), -y an end (across_length, 1 mm)
    assert fit.needed.as_list() == pytest.approx([0.006, 0.0, 0.003, 0.0])


# what `gopt-cell calibrate` measures of a cell (cell.planning.calibration)
CALIBRATED = Calibration(placed_centre_mm=0.4, placed_yaw_deg=0.3, station_shift_mm=1.0, station_tilt_mm_per_m=1.75)


def test_a_noisier_measurement_and_a_poorer_calibration_ask_for_more():
    cfg = ClearanceConfig()
    base = side_sigmas(measured(), CALIBRATED, 0.35, False, cfg, station_checked=True)
    rough = side_sigmas(measured(edge_sigma=0.002), CALIBRATED, 0.35, False, cfg, station_checked=True)
    poor = side_sigmas(measured(), dataclasses.replace(CALIBRATED, placed_centre_mm=1.2, placed_yaw_deg=0.6), 0.35,
                       False, cfg, station_checked=True)
    noisy_map = side_sigmas(measured(), CALIBRATED, 0.35, True, cfg, station_checked=True)
    for other in (rough, poor):
        assert other.across_length > base.across_length and other.across_width > base.across_width
    # a noisy heightmap places the edges no placed box explains less well
    assert noisy_map.registration > base.registration
    assert all(a > b for a, b in zip(inflation(noisy_map, cfg), inflation(base, cfg)))
    # the yaw error moves a side's ends by half the other side: the long sides move more
    assert base.across_width > base.across_length
    perfect = side_sigmas(measured(edge_sigma=0.0), Calibration(), 0.35, False,
                          ClearanceConfig(registration_sigma_mm=0.0, carry_sigma_mm=0.0), station_checked=True)
    assert perfect.across_length == perfect.across_width == 0.0
    # the centre and the yaw are the calibration's; a box measured without the station's check
    # adds the station's own error at the box face's distance (1 mm and 0.35 m x 1.75 mm/m)
    assert base.centre == pytest.approx(0.0004)
    assert base.yaw == pytest.approx(math.radians(0.3))
    unchecked = side_sigmas(measured(), CALIBRATED, 0.35, False, cfg, station_checked=False)
    assert unchecked.centre == pytest.approx(math.sqrt(0.0004**2 + 0.001**2 + (0.35 * 0.00175) ** 2))
    # ... unless the calibration was measured without it: then its placed centre has it already
    measured_unchecked = dataclasses.replace(CALIBRATED, station_checked=False)
    assert side_sigmas(measured(), measured_unchecked, 0.35, False, cfg).centre == pytest.approx(0.0004)
    # a side: the centre, half the measured length's error, the yaw's turn of the other half, the sway
    half_width = 0.03
    assert base.across_length == pytest.approx(math.sqrt(0.0004**2 + 0.0003**2 / 2 + (half_width * math.radians(0.3)) ** 2
                                                         + 0.0004**2))
    grow = inflation(base, cfg)
    assert grow == pytest.approx((3 * math.hypot(base.across_length, base.registration),
                                  3 * math.hypot(base.across_width, base.registration)))
    assert clearance(base.across_length, Facing(0.0, 0.0), cfg) == pytest.approx(3 * base.across_length)


def test_side_sigmas_sizes_from_the_cells_calibration_not_the_noise_generators_settings():
    """The adaptive clearance never sees a noise profile's sigmas, which a real cell does not know."""
    import inspect
    import typing

    from cell.planning import clearance as module

    hints = typing.get_type_hints(module.side_sigmas)
    assert hints["cal"] is Calibration
    assert "NoiseConfig" not in inspect.getsource(module) and not hasattr(module, "NoiseConfig")
    with pytest.raises(TypeError, match="calibration"):
        side_sigmas(measured(), NOMINAL, 0.35, False, ClearanceConfig())


def test_the_inflated_item_goes_through_the_placement_generator_and_lands_where_intended():
    """The planner sees the box grown by one side's clearance per axis; the decoded plan puts the
    true box that far from the wall it faces, the rest of the spare room on its free side."""
    hm = np.zeros((80, 52), np.int32)
    hm[:, :20] = 30  # a full-height block along y: the free region starts at y 20
    box = (0.1, 0.06)
    grow = inflation(SIGMA, CFG)
    cells = (math.ceil((box[0] + grow[0]) / CELL), math.ceil((box[1] + grow[1]) / CELL), 8)
    assert cells[:2] == (15, 10)  # 103 mm -> 15 cells, 66 mm -> 10 cells: one side's clearance each
    obs = build_observation(hm, (80, 52, 30), cells)
    action = next(a for a in range(obs.action_mask.size) if obs.action_mask.flat[a]
                  and obs.ems_raw[a % obs.action_mask.shape[1], :2].tolist() == [0, 20] and a < obs.action_mask.shape[1])
    p = decode_action(obs, action)
    assert (p.x, p.y, p.l, p.w, p.rotated) == (0, 20, 15, 10, False)
    fit = fit_in_footprint(obs.heightmap, p, box, SIGMA, CFG, CELL)
    lo_x = (p.x + fit.centre[0]) * CELL - box[0] / 2  # the true box's -x side
    lo_y = (p.y + fit.centre[1]) * CELL - box[1] / 2
    assert lo_x == pytest.approx(0.003)  # against the wall: its 3 mm of the 5 spare
    assert lo_y - 20 * CELL == pytest.approx(0.006)  # against the block: its 6 mm of the 10 spare
    assert 15 * CELL - (lo_x + box[0]) == pytest.approx(0.002)  # the free sides keep the rest
    assert 30 * CELL - (lo_y + box[1]) == pytest.approx(0.004)


def test_clearance_values_are_checked():
    with pytest.raises(InputError, match="risk_sigmas"):
        ClearanceConfig(risk_sigmas=-1.0)
    with pytest.raises(InputError, match="carry_sigma_mm"):
        ClearanceConfig(carry_sigma_mm=float("nan"))
    with pytest.raises(InputError, match="calibration"):
        ClearanceConfig(calibration="no/such/calibration.toml")


@pytest.mark.parametrize("argv, words", [
    (["run", "--buffer-cm", "adaptive", "--config", "{bad}"], "risk_sigmas"),
    (["run", "--buffer-cm", "adaptive", "--buffer-mode", "gap"], "adaptive"),
    (["run", "--buffer-cm", "wide"], "adaptive"),
    (["sweep", "--buffers", "0,adaptive,adaptive", "--episodes", "1"], "twice"),
    (["sweep", "--buffers", "0,adaptve", "--episodes", "1"], "adaptive"),
    (["bench", "episode", "--buffer-cm", "adaptive", "--config", "{bad}"], "risk_sigmas"),
])
def test_bad_adaptive_input_is_one_line_and_exit_2(argv, words, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[clearance]\nrisk_sigmas = -1.0\n")
    out = tmp_path / "out"
    argv = [str(bad) if a == "{bad}" else a for a in argv] + ([] if argv[0] == "bench" else ["--out", str(out)])
    line = cli_rejection(argv, capsys, argv)
    assert words in line
    assert not out.exists()


def test_episode_config_keeps_the_adaptive_buffer_unsized():
    from cell.episode_config import EpisodeConfig, with_buffer

    cfg = with_buffer(EpisodeConfig(), "adaptive")
    assert (cfg.buffer_cm, cfg.buffer_mode) == (0.0, "adaptive")
    assert with_buffer(cfg, 0.7).buffer_mode == "per_side"  # a number over an adaptive config is a fixed buffer
    with pytest.raises(InputError, match="adaptive"):
        dataclasses.replace(cfg, buffer_cm=0.7)


def test_a_box_with_too_little_spare_moves_into_the_free_room_beyond_its_footprint():
    """Cells are whole; a 103 mm box in a 105 mm footprint at the wall keeps its 3 mm from the
    wall and reaches 1 mm into the free cell beyond, rather than being refused."""
    hm = np.zeros((40, 30), np.int32)
    fit = fit_in_footprint(hm, placed(0, 10, 15, 10), (0.103, 0.06), SIGMA, CFG, CELL)
    assert fit.clearance.x_lo == pytest.approx(0.003) and fit.clearance.x_hi == pytest.approx(-0.001)
    hm[15:, 10:20] = 9  # ... unless something stands there
    assert fit_in_footprint(hm, placed(0, 10, 15, 10), (0.103, 0.06), SIGMA, CFG, CELL) is None


def test_an_adaptive_episode_puts_each_true_box_where_its_fit_intended():
    """Under physics: the settled box's centre lies where the fit put it (within the arm's own
    error), every side that faced something kept its clearance, and the record says so."""
    from cell.config import CellConfig
    from cell.episode import run_episode
    from cell.episode_config import EpisodeConfig

    record = run_episode(CellConfig(), EpisodeConfig(buffer_cm=0.0, buffer_mode="adaptive", noise="nominal",
                                                     max_items=3, seed=1)).to_dict()
    assert record["buffer_mode"] == "adaptive" and record["items_packed"] == 3 and not record["failures"]
    assert set(record["station_check"]) == {"shift_mm", "tilt_mm_per_m"}
    # no file given: the shipped calibration of the default cell under `nominal`, named from the package root
    from cell.planning.calibration import load_calibration, shipped_path
    from policy.files import sha256_file

    shipped = shipped_path("", "nominal")
    assert record["calibration"] == {"file": "cell/calibrations/default_nominal.toml", "sha256": sha256_file(shipped)}
    assert record["items"][0]["sigma_mm"]["centre"] == pytest.approx(load_calibration(shipped).placed_centre_mm, abs=1e-3)
    for item in record["items"]:
        assert item["placement_error_mm"] < 2.0
        assert all(c >= n - 1e-3 for c, n in zip(item["clearance_mm"], item["needed_mm"]) if n > 0)
        assert item["sigma_mm"]["x"] > 0 and item["sigma_mm"]["centre"] > 0


def test_a_placed_box_the_heightmap_missed_still_keeps_the_box_away():
    """Beside a tall box the heightmap can miss a few millimetres of its top: the cell reads
    free, but where the robot put that box says it reaches 3 mm into the footprint."""
    hm = np.zeros((40, 30), np.int32)
    hm[:10, 10:20] = 29  # the tall box's cells, as read: up to x 10
    neighbour = PlacedBox(x0=0.0, x1=10 * CELL + 0.003, y0=10 * CELL, y1=20 * CELL, top=0.2, sigma=0.0)
    p = placed(10, 10, 16, 10)
    assert room(hm, p, (2, 2), [neighbour], CELL)[0].room == pytest.approx(-0.003)
    fit = fit_in_footprint(hm, p, (0.1, 0.06), SIGMA, CFG, CELL, [neighbour])
    assert fit.needed.x_lo == pytest.approx(0.006)  # its 3 mm of clearance from where that box really ends
    assert fit.clearance.x_lo == pytest.approx(0.006)
