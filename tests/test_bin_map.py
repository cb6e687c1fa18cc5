"""The packing-bin map with the placement memory (perception.bin_map) against the true box poses.

Scenes as in tests/test_heightmap_fusion.py: the packing bin with tall boxes, some stacked,
seen by the cell's three packing cameras (or the centred one alone, which leaves more of
the bin hidden). The memory is the scene's boxes as the robot would remember them (size,
centre, yaw, base); a remembered box put elsewhere than it stands is the check's case.
"""

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import heightmap_fusion as hf  # noqa: E402
from perception.bin_map import RememberedBox, build_map, fit_tops, memory_surface  # noqa: E402
from perception.heightmap import HeightmapConfig, build_heightmap  # noqa: E402

CFG = HeightmapConfig(memory=True, edge_sliver_m=0.0)  # the strict cell rule: the truth tests below hold exactly
TAU = 0.002  # a box edge this close to a cell may read either way (tests/test_heightmap_fusion.py)


@pytest.fixture(scope="module")
def scenes():
    return [hf.render_scene(seed) for seed in range(2)]


def remembered(scene):
    return [RememberedBox(i, tuple(2 * b.half), tuple(b.center[:2]), b.yaw, float(b.center[2] - b.half[2]))
            for i, b in enumerate(scene.boxes)]


def over_mm(heightmap, strict, where):
    return float(np.clip(heightmap - strict, 0, None)[where].sum() * 7.0 / heightmap.size)


@pytest.mark.parametrize("views", [3, 1])
def test_memory_fills_hidden_cells_and_never_reads_below_the_truth(scenes, views):
    for sc in scenes:
        frames = sc.frames[:views]
        old = build_heightmap(frames, sc.grid, CFG)
        new = build_map(frames, sc.grid, remembered(sc), CFG)
        hm = new.heightmap
        strict = hf.truth_cells(sc, 0.0, hm.round_margin_m)
        shrunk = hf.truth_cells(sc, -TAU, hm.round_margin_m)
        assert hm.ok and new.complete and not new.corrections
        assert np.all(hm.heightmap >= shrunk), sc.seed  # no under-read anywhere
        seen = ~hm.occluded
        np.testing.assert_array_equal(hm.heightmap[seen], old.heightmap[seen])  # what a view sees stays as seen
        hidden = hm.occluded
        assert hidden.sum() > 100 and new.explained[hidden].mean() > 0.9
        # the hidden cells' over-read falls to less than half, most of them exactly the truth
        assert over_mm(hm.heightmap, strict, hidden) < 0.5 * over_mm(old.heightmap, strict, hidden), sc.seed
        assert (hm.heightmap[hidden] == strict[hidden]).mean() > 0.7
        assert (hm.heightmap[hidden] == strict[hidden]).mean() > 2 * (old.heightmap[hidden] == strict[hidden]).mean()


def test_memory_under_nominal_noise_stays_above_the_truth(scenes):
    for sc in scenes:
        frames = hf.noisy(sc.frames, "nominal", (sc.seed, 0))
        new = build_map(frames, sc.grid, remembered(sc), CFG)
        old = build_heightmap(frames, sc.grid, CFG)
        hm = new.heightmap
        shrunk = hf.truth_cells(sc, -hf.TAU_M["nominal"], hm.round_margin_m)
        strict = hf.truth_cells(sc, 0.0, hm.round_margin_m)
        below = hm.heightmap < shrunk
        assert not below[hm.occluded].any(), sc.seed  # the hidden cells memory filled: never
        assert below.sum() <= (old.heightmap < shrunk).sum()  # seen cells: as today
        assert over_mm(hm.heightmap, strict, hm.occluded) < 0.6 * over_mm(old.heightmap, strict, hm.occluded)


def test_a_remembered_edge_seen_in_the_next_cell_leaves_it_free_at_0_cm(scenes):
    """`memory_sliver_m` under nominal noise (each camera its own sideways calibration error) with
    the cell's own sliver 0 (0 cm): the cells it changes are a remembered box's edge seen in
    the next cell, so each reads lower than without it, never below the truth (a box edge
    within the noise's `TAU_M` of a cell may read either way), and the over-read falls."""
    changed = 0
    for sc in scenes:
        for draw in range(2):
            frames = hf.noisy(sc.frames, "nominal", (sc.seed, draw))
            off = build_map(frames, sc.grid, remembered(sc), replace(CFG, memory_sliver_m=0.0)).heightmap
            on = build_map(frames, sc.grid, remembered(sc), CFG).heightmap
            shrunk = hf.truth_cells(sc, -hf.TAU_M["nominal"], on.round_margin_m)
            strict = hf.truth_cells(sc, 0.0, on.round_margin_m)
            moved = on.heightmap != off.heightmap
            assert np.all(on.heightmap[moved] < off.heightmap[moved]) and np.all(on.heightmap[moved] >= shrunk[moved])
            over = [np.clip(m.heightmap - strict, 0, None).sum() for m in (on, off)]
            assert over[0] < over[1] if moved.any() else over[0] == over[1]
            changed += int(moved.sum())
    assert changed >= 5


def test_a_seen_floor_within_the_views_noise_reads_the_floor(scenes):
    """Under nominal noise the highest of a view's floor points in a cell reads 2-4 mm, a cell
    up after the 2 mm rounding margin; where the robot put nothing, such a seen reading is the
    bin's floor. Every seen cell that reads otherwise than the views alone (`build_heightmap`)
    reads the floor, and is floor on the truth; most of the floor read a cell up comes down."""
    high = {"views": 0, "map": 0}
    for sc in scenes:
        for draw in range(2):
            frames = hf.noisy(sc.frames, "nominal", (sc.seed, draw))
            views = build_heightmap(frames, sc.grid, CFG)
            hm = build_map(frames, sc.grid, remembered(sc), CFG).heightmap
            shrunk = hf.truth_cells(sc, -hf.TAU_M["nominal"], hm.round_margin_m)
            strict = hf.truth_cells(sc, 0.0, hm.round_margin_m)
            seen = ~hm.occluded
            changed = seen & (hm.heightmap != views.heightmap)
            assert np.all(hm.heightmap[changed] == 0) and np.all(shrunk[changed] == 0), (sc.seed, draw)
            floor = seen & (strict == 0)
            high["views"] += int((views.heightmap[floor] > 0).sum())
            high["map"] += int((hm.heightmap[floor] > 0).sum())
    assert high["views"] >= 40 and high["map"] < high["views"] / 4, high


def test_a_box_that_settled_lower_than_planned_is_corrected(scenes):
    sc = scenes[0]
    high = [replace(b, base=b.base + 0.02) for b in remembered(sc)]  # planned on an over-read map
    new = build_map(sc.frames, sc.grid, high, CFG)
    settled = {c.box for c in new.corrections if c.how == "settled"}
    assert len(settled) >= len(high) - 2 and all(abs(c.dz_mm + 20.0) < 1.0 for c in new.corrections if c.how == "settled")
    for b in new.memory:
        if b.box in settled:
            assert b.top == pytest.approx(sc.boxes[b.box].top, abs=0.002)
    shrunk = hf.truth_cells(sc, -TAU, new.heightmap.round_margin_m)
    assert np.all(new.heightmap.heightmap >= shrunk)
    assert new.record()["memory_corrected_mm"] == pytest.approx(20.0, abs=1.0)


@pytest.mark.parametrize("box", [3, 4, 7, 12])
def test_a_remembered_box_that_moved_is_found_where_it_is(scenes, box):
    sc = scenes[0]
    memory = remembered(sc)
    b = memory[box]
    memory[box] = replace(b, centre=(b.centre[0] + 0.04, b.centre[1]))  # remembered 40 mm off
    new = build_map(sc.frames, sc.grid, memory, CFG)
    (c,) = [c for c in new.corrections if c.box == box]
    assert c.how == "moved" and c.moved_mm == pytest.approx(40.0, abs=4.0)
    (now,) = [m for m in new.memory if m.box == box]
    assert math.dist(now.centre, b.centre) < 0.007 and now.top == pytest.approx(b.top, abs=0.002)
    assert new.complete and new.record()["memory_corrected_mm"] == pytest.approx(c.moved_mm, abs=1.0)
    shrunk = hf.truth_cells(sc, -TAU, new.heightmap.round_margin_m)
    assert np.all(new.heightmap.heightmap >= shrunk)


def test_what_memory_cannot_explain_keeps_the_conservative_bound(scenes):
    sc = scenes[0]
    old = build_heightmap(sc.frames, sc.grid, CFG)
    shrunk = hf.truth_cells(sc, -TAU, old.round_margin_m)
    # a remembered box where the frames see the floor is lost: every hidden cell as today
    ghost = RememberedBox(99, (0.08, 0.06, 0.05), (0.05, 0.05), 0.0, 0.0)
    lost = build_map(sc.frames, sc.grid, remembered(sc) + [ghost], CFG)
    assert not lost.complete and [c.how for c in lost.corrections] == ["lost"]
    assert [m.box for m in lost.memory if m.lost] == [99] and not lost.explained.any()
    np.testing.assert_array_equal(lost.heightmap.heightmap, old.heightmap)
    # ... and stays lost, the map conservative, until a later look finds it
    again = build_map(sc.frames, sc.grid, lost.memory, CFG)
    assert not again.complete and not again.corrections and not again.explained.any()
    # a box the memory lacks (not placed by the robot): it is seen, the hidden cells near it keep their bound
    for missing in range(len(sc.boxes)):
        new = build_map(sc.frames, sc.grid, [m for m in remembered(sc) if m.box != missing], CFG)
        assert np.all(new.heightmap.heightmap >= shrunk), missing
    # no memory at all in a full bin: nearly every hidden cell is near an unexplained top
    empty = build_map(sc.frames, sc.grid, [], CFG)
    assert empty.unexplained_cells > 1000 and np.all(empty.heightmap.heightmap >= shrunk)


def test_empty_bin_and_bad_frames():
    sc = hf.render_scene(0)
    bad = [replace(f, depth=np.zeros_like(f.depth)) for f in sc.frames]
    res = build_map(bad, sc.grid, remembered(sc), CFG)
    assert not res.heightmap.ok and res.heightmap.heightmap.min() == sc.grid.shape[2]


def test_box_tops_fitted_as_rectangles_and_the_memory_surface():
    from perception.heightmap import BinGrid
    from perception.camera import Pose

    grid = BinGrid(Pose(np.eye(3), np.zeros(3)))
    h = np.zeros(grid.shape[:2])
    h[10:25, 5:15] = 0.1
    h[40:60, 30:40] = 0.05
    tops = fit_tops(h, h > 0, grid.cell, 0.005)
    assert sorted((round(t.size[0], 3), round(t.size[1], 3), t.height) for t in tops) == [(0.105, 0.07, 0.1), (0.14, 0.07, 0.05)]
    assert all(abs(t.yaw) < 1e-6 for t in tops)
    # a remembered box covers each cell any part of its footprint does, at its top (+ the unseen margin)
    b = RememberedBox(0, (0.07, 0.035, 0.05), (0.0345, 0.035), 0.0, 0.02)
    surface, owner = memory_surface([b], grid, 0.0, 0.003)
    assert surface[:10, 2:8].min() == pytest.approx(0.073) and surface[10:, :].max() == 0 and surface[:, 8:].max() == 0
    assert (owner == 0).sum() == 10 * 6 and surface[:, :2].max() == 0
    seen = memory_surface([replace(b, seen=True)], grid, 0.0, 0.003)[0]
    assert seen.max() == pytest.approx(0.07)


def test_a_box_covered_by_later_ones_is_not_lost_for_the_floor_an_edge_cell_shows():
    """Hand-worked, from paper seed 4: a 124 x 103 mm box whose top the next boxes cover but
    for a strip two cells wide along its edge; the strip's outer cells see the floor beside it
    (a sliver: the box stands 1 mm inside them). Those edge cells are no evidence that it
    moved: only cells a cell in from its edges check it. Seen as floor inside, it is lost."""
    from perception.bin_map import check_memory
    from perception.heightmap import BinGrid
    from perception.camera import Pose

    grid = BinGrid(Pose(np.eye(3), np.zeros(3)))
    c = grid.cell
    x0, y0 = 10 * c - 0.001, 10 * c  # its edge 1 mm into cell 9
    below = RememberedBox(0, (0.124, 0.103, 0.12), (x0 + 0.062, y0 + 0.0515), 0.0, 0.0)
    cover = RememberedBox(1, (0.124 - 2 * c, 0.103, 0.05), (x0 + 2 * c + (0.124 - 2 * c) / 2, y0 + 0.0515), 0.0, 0.12)
    heights, seen = np.zeros(grid.shape[:2]), np.ones(grid.shape[:2], bool)
    heights[11:28, 10:25] = 0.17  # the cover's top
    heights[10, 10:25] = 0.12  # the strip of the box below, a cell in from its edge
    heights[9, 10:25] = 0.0  # its edge cells: the floor beside it
    checked, corrections = check_memory([below, cover], heights, seen, grid, CFG)
    assert not any(m.lost for m in checked) and not [k for k in corrections if k.how == "lost"]
    heights[10, 10:25] = 0.0  # the strip inside reads the floor too: it is not there
    checked, corrections = check_memory([below, cover], heights, seen, grid, CFG)
    assert checked[0].lost and [k.how for k in corrections] == ["lost"]
