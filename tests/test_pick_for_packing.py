"""Picking for packing (`[perception.picking] prefer = "pack"`): among the clear faces near the
pile's top, the one whose box will lie flat in the packing bin, in a rendered source bin."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmarks import perception_scenes as ps  # noqa: E402
from perception.picking import PACKS_BETTER, WAITS, PickConfig, Tier, TopFace, choose_pick, pack_score  # noqa: E402
from policy.errors import InputError  # noqa: E402
from test_perception_picking import box_under, render, source_grid  # noqa: E402

SKU = (0.10, 0.08, 0.06)
CATALOG = [(SKU, 0.5), ((0.15, 0.15, 0.15), 0.5)]


def two_boxes_of_one_sku(lying_z=0.0):
    """The SKU lying flat (its 10 x 8 face up, on a plinth `lying_z` high) and standing on
    its 8 x 6 end, 12 cm apart: nothing against either."""
    lying = ps.SceneBox(np.array([0.12, 0.17, lying_z + 0.03]), 0.0, np.array([0.05, 0.04, 0.03]))
    standing = ps.SceneBox(np.array([0.32, 0.17, 0.05]), 0.0, np.array([0.04, 0.03, 0.05]))
    boxes = [lying, standing]
    if lying_z:
        boxes.append(ps.SceneBox(np.array([0.12, 0.17, lying_z / 2]), 0.0, np.array([0.07, 0.06, lying_z / 2])))
    return boxes


def picked(cfg, boxes, catalog=CATALOG):
    grid = source_grid()
    frame, truth = render(grid, boxes)
    res = choose_pick(frame, grid, cfg, catalog=catalog)
    assert res.ok, res.reason
    return box_under(grid.pose.inverse().apply(res.target.position), truth), res


def test_pack_prefers_the_box_lying_flat_over_the_same_sku_on_its_end():
    boxes = two_boxes_of_one_sku()
    assert picked(PickConfig(), boxes)[0] == 1  # highest first: the standing one (top at 10 cm)
    lying, res = picked(PickConfig(prefer="pack"), boxes)
    assert lying == 0  # its top 4 cm lower, within the 5 cm band
    assert PACKS_BETTER in {f.rejected for f in res.faces}
    # without the catalog "pack" has nothing to go on: as "highest"
    assert picked(PickConfig(prefer="pack"), boxes, catalog=None)[0] == 1


def test_the_band_keeps_safety_a_much_lower_face_is_not_preferred():
    boxes = two_boxes_of_one_sku()
    assert picked(PickConfig(prefer="pack", pack_band_m=0.03), boxes)[0] == 1  # 4 cm lower: outside a 3 cm band
    # and a face something higher lies against stays behind every clear face, whatever it packs like
    over = ps.SceneBox(np.array([0.12, 0.245, 0.07]), 0.0, np.array([0.05, 0.035, 0.01]))  # across the lying box's edge
    boxes = two_boxes_of_one_sku() + [ps.SceneBox(np.array([0.12, 0.29, 0.03]), 0.0, np.array([0.05, 0.03, 0.03])), over]
    index, res = picked(PickConfig(prefer="pack"), boxes)
    assert index != 0
    lying = min(res.faces, key=lambda f: np.hypot(*(f.center[:2] - [0.12, 0.17])))
    assert lying.rejected == WAITS[Tier.AGAINST_HIGHER]


def test_pack_score_reads_the_standing_height_off_the_face_and_the_catalog():
    sizes, p = np.array([s for s, _ in CATALOG]), np.array([q for _, q in CATALOG])

    def face(l, w, z):
        return TopFace(np.array([0.1, 0.1, z]), np.array([0.0, 0.0, 1.0]), l, w, 0.0, 0.0, 1000, 0.0005)

    assert pack_score(face(0.092, 0.072, 0.06), sizes, p, 0.01) == pytest.approx(1.0)  # seen a little short
    assert pack_score(face(0.072, 0.052, 0.10), sizes, p, 0.01) == pytest.approx(0.10 / 0.06)
    assert pack_score(face(0.14, 0.14, 0.30), sizes, p, 0.01) == pytest.approx(1.0)  # the cube
    # a face seen only in part may be any box it fits on: between
    assert 1.0 < pack_score(face(0.05, 0.04, 0.30), sizes, p, 0.01) < 0.1 / 0.06
    with pytest.raises(InputError):
        PickConfig(prefer="tallest")


def test_both_switches_from_the_cell_config(tmp_path):
    from cell.config import CellConfig

    default = CellConfig().perception
    assert default.picking.prefer == "highest" and default.heightmap.memory is True  # the measured better rules
    toml = tmp_path / "on.toml"
    toml.write_text('[perception.heightmap]\nmemory = false\n\n[perception.picking]\nprefer = "pack"\npack_band_m = 0.04\n')
    on = CellConfig.from_toml(toml).perception
    assert on.heightmap.memory is False and on.picking.prefer == "pack" and on.picking.pack_band_m == 0.04
    toml.write_text('[perception.picking]\nprefer = "flat"\n')
    with pytest.raises(InputError):
        CellConfig.from_toml(toml)
