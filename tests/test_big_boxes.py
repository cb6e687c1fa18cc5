"""Larger and heavier SKUs (issue #39): constructed catalogs of a long box, a heavy box and a
tray (a flat 30 cm box); what the arm can never carry is refused when the catalog loads,
what it can carry is not, and a carried box crosses the packing bin as high as it hangs."""

from __future__ import annotations

import dataclasses

import pytest

from cell.config import CellConfig, PileConfig
from cell.ideal import run_cycles
from cell.scene.catalog import load_catalog, standing_heights
from cell.robot.reach import check_reach
from cell.scene.bins import rim_z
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
