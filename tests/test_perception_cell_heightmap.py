"""Packing-bin heightmap on the real cell (cell.sim.Cell, its packing camera) against the
simulator's truth (cell.ground_truth.true_heightmap), with the `nominal` sensor."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import perception_cell as pc  # noqa: E402
from cell.cameras import CameraRenderer  # noqa: E402
from cell.ground_truth import true_heightmap  # noqa: E402
from perception.heightmap import HeightmapConfig, build_heightmap, heights_to_cells  # noqa: E402
from perception.noise import NOMINAL, SensorNoise  # noqa: E402

STRICT = HeightmapConfig(edge_sliver_m=0.0)  # any point in a cell counts: never below the truth
BEFORE = HeightmapConfig(level_on_rim=False, noise_sigmas=0.0, edge_sliver_m=0.0)  # the calibrated pose, 0.35 mm rounding margin


@pytest.fixture(scope="module")
def cell():
    return pc.make_cell(2)


def _frame(cell):
    renderer = CameraRenderer(cell.model)
    try:
        return pc.render(cell, renderer, "packing")
    finally:
        renderer.close()


def test_empty_bin_reads_empty_under_nominal_noise(cell):
    clean, grid = _frame(cell), pc.packing_grid(cell)
    before = []
    for seed in range(3):
        noisy = SensorNoise(NOMINAL, seed).frame(clean)
        res = build_heightmap(noisy, grid, STRICT)
        assert res.ok
        assert (res.heightmap == 0).mean() >= 0.99, seed
        assert 0.0 < res.round_margin_m <= HeightmapConfig().max_round_margin_m
        before.append((build_heightmap(noisy, grid, BEFORE).heightmap > 0).mean())
    assert max(before) > 0.1  # the problem this fixes: the calibration offset reads as a cell


def test_bin_with_boxes_matches_the_truth_under_nominal_noise(cell):
    in_bin = pc.fill_packing_bin(cell, 18, np.random.default_rng(2))
    assert len(in_bin) >= 10
    clean, grid, frame = _frame(cell), pc.packing_grid(cell), cell.packing_bin_frame()
    truth = true_heightmap(cell.true_boxes(), frame)
    exact = heights_to_cells(truth, grid.cell, grid.shape[2], HeightmapConfig().ceil_tolerance)
    ideal = build_heightmap(clean, grid, STRICT)
    # noise `none`: levelling on the rim changes nothing, and occluded cells are not below
    # the truth, but for a few at box edges (5 of 674 here, as before this rule: known, open)
    np.testing.assert_array_equal(ideal.heightmap, build_heightmap(clean, grid, BEFORE).heightmap)
    assert (ideal.heightmap < exact)[ideal.occluded].mean() < 0.01
    for seed in range(3):
        res = build_heightmap(SensorNoise(NOMINAL, seed).frame(clean), grid, STRICT)
        seen = ~res.occluded
        cells = heights_to_cells(truth, grid.cell, grid.shape[2], res.round_margin_m / grid.cell)
        err_mm = np.abs(res.heightmap * grid.cell - truth) * 1e3
        assert seen.mean() > 0.8
        assert err_mm[seen].mean() <= 3.5, seed
        assert (res.heightmap == cells)[seen].mean() >= 0.9, seed
        # nothing reads lower than the truth by more than the rounding margin, but for the
        # edges of tops (a pixel's overlap of a cell)
        assert (res.heightmap * grid.cell < truth - res.round_margin_m - 1e-6).mean() < 0.02, seed
