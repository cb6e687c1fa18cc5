"""Fused packing-bin heightmap from the cell's packing cameras against the true box poses.

Scenes: a bin of the packing bin's size with tall boxes (up to 18 cm, some stacked),
viewed by the cell's three packing-bin cameras (benchmarks.heightmap_fusion.FUSED_VIEWS)
placed relative to it as `CamerasConfig` places them over the cell's packing bin.
Truth rule as in tests/test_perception_heightmap.py (a cell is as high as the highest
box overlapping any part of it); a box edge within `tau` of a cell may read either
way: TAU (two pixels) under `none`, NOMINAL_TAU under `nominal`, where every camera has
its own 1 mm / 0.1 deg calibration error, which the rim levelling takes out of height
and tilt but not sideways (about 2 mm per axis at 1.2 m, so views disagree by a few mm
at cell edges).
"""

import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import heightmap_fusion as hf  # noqa: E402
from cell.config import CamerasConfig, CellConfig  # noqa: E402
from perception.fusion import ViewEvidence, fuse_views  # noqa: E402
from perception.heightmap import HeightmapConfig, build_heightmap, close_gaps  # noqa: E402
from policy.errors import InputError  # noqa: E402

TAU = 0.002
NOMINAL_TAU = 0.004
SEEN_NOISE_M = 0.001  # a seen top's reading may fall this far below the rounding margin (depth noise)
CFG = HeightmapConfig(edge_sliver_m=0.0)  # the strict cell rule: never below the truth


@pytest.fixture(scope="module")
def scenes():
    return [hf.render_scene(seed) for seed in range(3)]


def test_fused_heightmap_is_exact_where_seen_and_never_below_the_truth(scenes):
    for sc in scenes:
        fused = build_heightmap(sc.frames, sc.grid, CFG)
        one = build_heightmap(sc.frames[0], sc.grid, CFG)
        strict, shrunk = hf.truth_cells(sc, 0.0, fused.round_margin_m), hf.truth_cells(sc, -TAU, fused.round_margin_m)
        assert fused.ok and fused.heightmap.shape == (80, 52)
        seen = ~fused.occluded
        correct = (fused.heightmap >= shrunk) & (fused.heightmap <= strict)
        assert correct[seen].mean() >= 0.99, sc.seed
        assert np.all(fused.heightmap >= shrunk), sc.seed  # occluded cells included
        assert fused.occluded.mean() < 0.6 * one.occluded.mean(), sc.seed
        assert hf.over_read(fused.heightmap, strict).mean() < 0.6 * hf.over_read(one.heightmap, strict).mean()


def test_fused_heightmap_under_nominal_noise_stays_above_the_truth(scenes):
    for sc in scenes:
        for k in range(2):
            frames = hf.noisy(sc.frames, "nominal", (sc.seed, k))
            res = build_heightmap(frames, sc.grid, CFG)
            assert res.ok and 0.0 < res.round_margin_m <= CFG.max_round_margin_m
            shrunk = hf.truth_cells(sc, -NOMINAL_TAU, res.round_margin_m)
            below = res.heightmap < shrunk  # lower than the truth by more than the rounding margin
            # occluded cells: nowhere (the bounds are rays, far above the depth noise)
            assert not below[res.occluded].any(), (sc.seed, k, int(below[res.occluded].sum()))
            # seen cells: the views' mean reading of a top lying just above the margin may
            # fall below it by a little depth noise (0.3 mm at most in 20 scenes)
            noisy_below = res.heightmap < hf.truth_cells(sc, -NOMINAL_TAU, res.round_margin_m + SEEN_NOISE_M)
            assert not noisy_below[~res.occluded].any(), (sc.seed, k, int(noisy_below.sum()))
            assert below.mean() < 0.005
            assert res.occluded.mean() < 0.6 * build_heightmap(frames[0], sc.grid, CFG).occluded.mean()


def _view(measured, shadow, noise=0.0):
    m = np.array(measured, float)[None, :]
    return ViewEvidence(m, np.array(shadow, float)[None, :], float(np.isfinite(m).mean()), noise)


def test_fusion_rule_cell_by_cell():
    inf = np.inf
    # cells: seen by both, agreeing | seen by both, an edge in one | hidden in a, seen in b,
    # with a's stray high point | hidden in both | unknown to both | seen by a only, b unknown
    # | floor points in a, but part of the cell in a's shadow, b unknown
    a = _view([0.050, 0.050, 0.120, 0.010, -inf, 0.030, 0.020], [-inf, -inf, 0.150, 0.090, -inf, -inf, 0.090])
    b = _view([0.0508, 0.140, 0.020, 0.015, -inf, -inf, -inf], [-inf, -inf, -inf, 0.060, -inf, -inf, -inf])
    f = fuse_views([a, b], margin=0.002, fill_iterations=0)
    np.testing.assert_allclose(f.heights[0, [0, 1, 2, 3, 5, 6]], [0.0504, 0.140, 0.020, 0.060, 0.030, 0.090])
    assert np.isnan(f.heights[0, 4])
    np.testing.assert_array_equal(f.seen[0], [True, True, True, False, False, True, False])
    np.testing.assert_array_equal(f.observed[0], [True, True, True, True, False, True, True])
    # a shadow within the margin over a cell's points does not hide it
    assert fuse_views([_view([0.05], [0.0515])], 0.002, 0).seen.all()
    # hidden everywhere: the lowest bound, but never below a point some view saw
    h = fuse_views([_view([0.07], [0.10]), _view([-inf], [0.06])], 0.002, 0).heights
    assert h[0, 0] == pytest.approx(0.07)


def test_a_cell_no_view_knows_stays_unknown_where_filling_reaches_the_map_border():
    """A view with nothing in a corner (no points, no rays) and points only far from it: the
    corner cell is unknown (NaN), never float32's lowest read as a height of 0 cells."""
    inf = np.inf
    measured = np.full((6, 6), -inf)
    measured[5, 5] = 0.05
    f = fuse_views([ViewEvidence(measured, np.full((6, 6), -inf), 1 / 36, 0.0)], margin=0.002, fill_iterations=2)
    assert np.isnan(f.heights[0, 0]) and f.heights[4, 4] == pytest.approx(0.05)


def test_one_frame_or_a_list_of_one_is_the_same_heightmap(scenes):
    sc = scenes[0]
    a, b = build_heightmap(sc.frames[0], sc.grid, CFG), build_heightmap(sc.frames[:1], sc.grid, CFG)
    np.testing.assert_array_equal(a.heightmap, b.heightmap)
    np.testing.assert_array_equal(a.occluded, b.occluded)


def test_packing_views_in_the_config(tmp_path):
    cams = CamerasConfig()
    assert set(hf.FUSED_VIEWS) <= set(cams.named()) and set(cams.packing_views) <= set(cams.named())
    for name in hf.FUSED_VIEWS:  # high above the arm, outside the bin's footprint when tilted
        c = cams.named()[name]
        assert c.pos[2] >= 1.4
        tilted = np.hypot(c.pos[0] - c.target[0], c.pos[1] - c.target[1]) > 1e-6
        assert not tilted or abs(c.pos[0]) > 0.28 + 0.008 or abs(c.pos[1] + 0.55) > 0.1825 + 0.008
    toml = tmp_path / "three.toml"
    toml.write_text('[cameras]\npacking_views = ["packing", "packing_left", "packing_right"]\n')
    assert CellConfig.from_toml(toml).cameras.packing_views == hf.FUSED_VIEWS
    for bad in ([], ["packing", "packing"], ["nowhere"]):
        with pytest.raises(InputError):
            replace(cams, packing_views=tuple(bad))


def test_gap_closing_raises_only_gaps_narrower_than_its_width():
    hm = np.zeros((20, 12), np.int32)
    hm[2:6, :] = 10  # a box along the -y side ...
    hm[9:13, :] = 8  # ... another 3 cells further: the gap rises to the lower side
    hm[19, :] = 4  # one cell from the +x wall: that strip rises to the box's height (walls are full)
    closed = close_gaps(hm, 5, 30)
    assert np.all(closed >= hm)
    np.testing.assert_array_equal(closed[6:9], 8)
    np.testing.assert_array_equal(closed[0:2], 10)  # between the -x wall and the first box
    np.testing.assert_array_equal(closed[13:19], 0)  # 6 cells wide: a box of 5 fits, unchanged
    assert np.all(closed[19] == 4)
    np.testing.assert_array_equal(close_gaps(hm, 0, 30), hm)
