"""Heightmap from rendered depth against the true box poses MuJoCo reports.

Truth rule (benchmarks/perception_scenes.true_heights): a cell is as high as the
highest box overlapping any part of it. Overlaps thinner than TAU (2 mm, two of the
camera's ~1.1 mm pixels: a box corner's tip that thin is one or two pixels) are
ambiguous: there a cell may read either the height with footprints shrunk by TAU or
the strict one.
"""

import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import perception_scenes as ps  # noqa: E402
from cell.cameras import CameraRenderer  # noqa: E402
from perception.camera import DepthFrame, Pose  # noqa: E402
from perception.heightmap import HeightmapConfig, build_heightmap, heights_to_cells  # noqa: E402

TAU = 0.002
CFG = HeightmapConfig(edge_sliver_m=0.0)  # the strict rule: any point in a cell counts (the sliver: its own test)


def render(scene, cameras=("overhead",)):
    model = mujoco.MjModel.from_xml_string(scene.xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = CameraRenderer(model)
    frames = [renderer.render(data, c, ps.WIDTH, ps.HEIGHT) for c in cameras]
    renderer.close()
    truth = ps.boxes_from_sim(model, data, scene.grid.pose)
    return frames, truth


def truth_cells(truth, grid, eps=0.0):
    return heights_to_cells(ps.true_heights(truth, grid, eps), grid.cell, grid.shape[2], CFG.ceil_tolerance)


SCENES = {
    "nadir": dict(bin_yaw=0.0, offset=(0.0, 0.0)),
    "rotated-bin": dict(bin_yaw=0.3, offset=(0.0, 0.0)),
    "oblique": dict(bin_yaw=-0.2, offset=(0.12, 0.06)),
}


@pytest.mark.parametrize("name", SCENES)
def test_heightmap_equals_truth_on_visible_cells_and_never_below_it(name):
    spec = SCENES[name]
    grid = ps.default_grid(spec["bin_yaw"])
    boxes = ps.random_bin_boxes(np.random.default_rng(list(SCENES).index(name)), grid, 14)
    assert len(boxes) >= 12
    (frame,), truth = render(ps.bin_scene(grid, boxes, cameras={"overhead": spec["offset"]}))
    res = build_heightmap(frame, grid, CFG)
    assert res.ok, res.reason
    assert res.heightmap.shape == (80, 52) and res.heightmap.dtype == np.int32
    strict, shrunk = truth_cells(truth, grid), truth_cells(truth, grid, -TAU)
    visible = ~res.occluded
    assert visible.mean() > 0.6
    correct = (res.heightmap >= shrunk) & (res.heightmap <= strict)
    assert correct[visible].mean() >= 0.99
    assert np.all(res.heightmap[res.occluded] >= shrunk[res.occluded])
    # away from edges the float heights are the top surfaces (up to a shadow bound
    # within the rounding tolerance, below which a cell is not called occluded)
    exact = ps.true_heights(truth, grid)
    inner = visible & (ps.true_heights(truth, grid, -grid.cell) == ps.true_heights(truth, grid, grid.cell)) & (exact > 0)
    assert inner.sum() > 500
    assert np.abs(res.heights_m[inner] - exact[inner]).max() < CFG.ceil_tolerance * grid.cell + 1e-4


def test_a_second_view_shrinks_the_occluded_area_and_stays_conservative():
    grid = ps.default_grid(0.0)
    boxes = ps.random_bin_boxes(np.random.default_rng(7), grid, 14)
    scene = ps.bin_scene(grid, boxes, cameras={"left": (-0.15, 0.0), "right": (0.15, 0.0)})
    (f1, f2), truth = render(scene, cameras=("left", "right"))
    one = build_heightmap(f1, grid, CFG)
    both = build_heightmap([f1, f2], grid, CFG)
    assert both.ok
    assert both.occluded.mean() < 0.7 * one.occluded.mean()
    strict, shrunk = truth_cells(truth, grid), truth_cells(truth, grid, -TAU)
    assert np.all(both.heightmap[both.occluded] >= shrunk[both.occluded])
    correct = (both.heightmap >= shrunk) & (both.heightmap <= strict)
    assert correct[~both.occluded].mean() >= 0.99


def test_empty_bin_is_flat():
    grid = ps.default_grid(0.0)
    (frame,), _ = render(ps.bin_scene(grid, []))
    res = build_heightmap(frame, grid, CFG)
    assert res.ok and res.coverage > 0.99
    assert np.all(res.heightmap == 0) and not res.occluded.any()


def test_bad_frames_are_flagged_with_a_full_heightmap():
    grid = ps.default_grid(0.0)
    (frame,), _ = render(ps.bin_scene(grid, []))
    looking_up = DepthFrame(frame.depth, frame.intrinsics, Pose(np.eye(3), frame.pose.t))
    elsewhere = DepthFrame(frame.depth, frame.intrinsics, Pose(frame.pose.R, frame.pose.t + [3.0, 0.0, 0.0]))
    bad = {
        "looking-up": looking_up,
        "empty": DepthFrame(np.zeros((0, 0), np.float32), frame.intrinsics, frame.pose),
        "all-nan": DepthFrame(np.full_like(frame.depth, np.nan), frame.intrinsics, frame.pose),
        "elsewhere": elsewhere,
    }
    for name, f in bad.items():
        res = build_heightmap(f, grid, CFG)
        assert not res.ok and res.reason, name
        assert np.all(res.heightmap == grid.shape[2]) and res.occluded.all(), name
    assert not build_heightmap([], grid, CFG).ok


def test_rounding_up_to_whole_cells_with_a_tolerance():
    c = 0.007
    h = np.array([0.0, 3 * c, 3 * c + 1e-4, 3 * c + 0.001, -0.002, 1.0])
    np.testing.assert_array_equal(heights_to_cells(h, c, 30, 0.05), [0, 3, 3, 4, 0, 30])


def test_a_surface_reaching_less_than_the_sliver_into_a_cell_leaves_it_free():
    """A box top 1 mm into the next cell (a view's sideways offset shows a neighbour's edge
    there) leaves that cell at the floor with `edge_sliver_m` = 1.5 mm and raises it without;
    a top 3.5 mm into the next cell raises it either way (the truth, never below it)."""
    grid = ps.default_grid(0.0)
    c = grid.cell
    half = np.array([0.03, 0.03, 0.04])
    # box A's +x face 1 mm past the boundary x = 20 c; box B's +x face 3.5 mm past x = 40 c
    a = ps.SceneBox(np.array([20 * c + 0.001 - half[0], 0.1, half[2]]), 0.0, half)
    b = ps.SceneBox(np.array([40 * c + 0.0035 - half[0], 0.25, half[2]]), 0.0, half)
    (frame,), _ = render(ps.bin_scene(grid, [a, b]))
    rows_a = slice(int((0.1 - 0.02) / c), int((0.1 + 0.02) / c))
    rows_b = slice(int((0.25 - 0.02) / c), int((0.25 + 0.02) / c))
    strict = build_heightmap(frame, grid, HeightmapConfig(edge_sliver_m=0.0))
    sliver = build_heightmap(frame, grid, HeightmapConfig(edge_sliver_m=0.0015))
    top = heights_to_cells(np.array([2 * half[2]]), c, grid.shape[2], CFG.ceil_tolerance)[0]
    assert np.all(strict.heightmap[20, rows_a] == top)  # today's rule: any point in the cell
    assert np.all(sliver.heightmap[20, rows_a] == 0)
    assert np.all(sliver.heightmap[40, rows_b] == top) and np.all(strict.heightmap[40, rows_b] == top)
    assert np.all(sliver.heightmap[19, rows_a] == top) and np.all(sliver.heightmap[21, rows_a] == 0)



def test_a_box_top_in_the_wall_band_hidden_behind_a_stack_is_not_bounded_by_the_walls_shadow():
    """The paper cell's corner (seeds 4, 5 and 11 at 0 cm, docs/bin-map.md): a 103 mm box 4 mm
    from one wall and 2 mm from the other, an 82 mm box stacked on it short of the far wall,
    seen by the paper's three packing views. The band along the walls drops the top's points
    there and the rays they would start, so the corner cells, hidden behind the stack, were
    bounded by the walls' shadow alone: 6 cells against 15. They are now filled from what
    is known around them."""
    from benchmarks.heightmap_fusion import FUSED_VIEWS, packing_cameras_xml
    from cell.config import CellConfig

    config, grid = CellConfig.from_preset("paper"), ps.default_grid(0.0)
    low, high = np.array([0.041, 0.041, 0.0515]), np.array([0.041, 0.041, 0.041])
    boxes = [ps.SceneBox(np.array([0.0454, 0.3212, low[2]]), 0.0, low),
             ps.SceneBox(np.array([0.0427, 0.301, 2 * low[2] + high[2]]), 0.0, high)]
    xml = ps.bin_scene(grid, boxes).xml.replace(
        "</worldbody>", packing_cameras_xml(grid, config, FUSED_VIEWS) + "\n  </worldbody>")
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = CameraRenderer(model)
    cams = config.cameras.named()
    frames = [renderer.render(data, n, cams[n].width, cams[n].height) for n in FUSED_VIEWS]
    renderer.close()
    shrunk = truth_cells(ps.boxes_from_sim(model, data, grid.pose), grid, -TAU)
    assert shrunk[:5, 51].min() == 15
    for band in (0.009, 0.012):  # the views' bands reach 9-12 mm in the cell
        assert np.all(build_heightmap(frames, grid, replace(CFG, wall_margin_m=band)).heightmap >= shrunk)
