"""Box catalogs as data, the cup's size, buffer modes, the paper preset and what a record
says made it: parsing and rejections, the pile's frequencies, hand-worked cell counts."""

from __future__ import annotations

import dataclasses
import hashlib
from collections import Counter

import numpy as np
import pytest

from cell.config import CellConfig, PileConfig, SuctionConfig
from cell.episode_config import EpisodeConfig, inflated, to_cells
from cell.records import read_jsonl
from cell.planning.futures import future_item_cells
from cell.scene.catalog import RETAIL, Catalog, Sku, catalog_names, draw_pile, load_catalog
from cell.sweep import grid_jobs, run_jobs
from cli_helpers import cli_rejection
from policy.errors import InputError
from policy.registry import DEFAULT_CHECKPOINTS
from sweep_standin import StandInCell, standin_episode

PACKING_VOLUME = 0.56 * 0.365 * 0.21
HEADER = "name,length_mm,width_mm,height_mm"


def _csv(tmp_path, text: str, name: str = "boxes.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_retail_draws_the_pile_every_earlier_figure_was_measured_with():
    """The pre-catalog draw (three edges in 5 mm steps, then a look), pinned on seed 0."""
    boxes = draw_pile(np.random.default_rng(0), load_catalog(RETAIL), 30, 1.0, PACKING_VOLUME, 150.0, 0.5, 200)
    assert len(boxes) == 34
    assert boxes[0].size == (0.145, 0.12, 0.105) and boxes[0].look == 1
    assert boxes[0].mass == pytest.approx(0.145 * 0.12 * 0.105 * 150.0)
    assert all(0.05 <= e <= 0.16 and round(e / 0.005, 6).is_integer() for b in boxes for e in b.size)


def test_a_csv_catalog_gives_sizes_masses_and_weights(tmp_path):
    path = _csv(tmp_path, f"{HEADER},mass_kg,weight\nsmall,100,80,60,0.4,1\nlarge,150,120,90,,3\n")
    catalog = load_catalog(str(path))
    assert catalog.name == "boxes" and catalog.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert [s.size for s in catalog.skus] == [(0.1, 0.08, 0.06), (0.15, 0.12, 0.09)]
    assert [s.mass for s in catalog.skus] == [0.4, None] and [s.weight for s in catalog.skus] == [1.0, 3.0]
    boxes = draw_pile(np.random.default_rng(1), catalog, 1, 1.0, PACKING_VOLUME, 150.0, 0.5, 200)
    for b in boxes:  # the listed mass, else volume x density
        assert b.mass == pytest.approx(0.4 if b.size[0] == 0.1 else 0.15 * 0.12 * 0.09 * 150.0)
    assert sum(b.volume for b in boxes) >= PACKING_VOLUME


def test_the_pile_draws_each_box_as_often_as_its_weight_says(tmp_path):
    catalog = load_catalog(str(_csv(tmp_path, f"{HEADER},weight\na,100,80,60,1\nb,110,80,60,2\nc,120,80,60,7\n")))
    counts: Counter = Counter()
    for seed in range(300):  # 300 seeded piles of about 40 boxes each
        counts.update(b.size[0] for b in draw_pile(np.random.default_rng(seed), catalog, 1, 0.6, PACKING_VOLUME,
                                                   150.0, 0.5, 200))
    n = sum(counts.values())
    share = {edge: counts[edge] / n for edge in (0.1, 0.11, 0.12)}
    for edge, expected in ((0.1, 0.1), (0.11, 0.2), (0.12, 0.7)):
        assert share[edge] == pytest.approx(expected, abs=4 * np.sqrt(expected * (1 - expected) / n) + 1e-3)
    assert n > 5000
    # the same seed draws the same pile
    a, b = (draw_pile(np.random.default_rng(7), catalog, 1, 0.6, PACKING_VOLUME, 150.0, 0.5, 200) for _ in range(2))
    assert a == b


@pytest.mark.parametrize("text,message", [
    ("", "is empty"),
    ("name,length_mm,width_mm\nx,100,80\n", "lacks the column height_mm"),
    (f"{HEADER}\n", "lists no boxes"),
    (f"{HEADER}\nx,100,eighty,60\n", "'eighty' is not a number"),
    (f"{HEADER}\nx,100,0,60\n", "must be a positive number"),
    (f"{HEADER}\nx,100,-5,60\n", "must be a positive number"),
    (f"{HEADER}\nx,100,nan,60\n", "must be a positive number"),
    (f"{HEADER}\nx,100,80\n", "3 fields, the header has 4"),
    (f"{HEADER},colour\nx,100,80,60,red\n", "unknown column 'colour'"),
    (f"{HEADER},weight\nx,100,80,60,0\n", "every weight is 0"),
    (f"{HEADER}\nhuge,600,400,300\n", "fits the packing bin .* in no orientation"),
    (f"{HEADER}\nstick,200,30,30\n", "no face the 40 mm cup can seal on"),
    (f"{HEADER},mass_kg\nbrick,150,100,80,9\n", "over the arm's payload"),
])
def test_bad_catalogs_are_one_line_errors(tmp_path, text, message):
    path = _csv(tmp_path, text)
    with pytest.raises(InputError, match=message):
        CellConfig(pile=PileConfig(catalog=str(path)))


def test_a_box_longer_than_the_bin_is_deep_is_valid_when_it_fits_lying_down(tmp_path):
    path = _csv(tmp_path, f"{HEADER}\nlong,300,80,60\n")  # 30 cm, the packing bin is 21 cm deep
    assert CellConfig(pile=PileConfig(catalog=str(path))).pile.load_catalog().max_edge == pytest.approx(0.3)


def test_unknown_and_unreadable_catalogs(tmp_path):
    with pytest.raises(InputError, match="unknown catalog 'nope'.*retail"):
        load_catalog("nope")
    with pytest.raises(InputError, match="cannot read catalog"):
        load_catalog(str(tmp_path / "missing.csv"))
    (tmp_path / "latin1.csv").write_bytes(f"{HEADER}\nb\xf6x,100,80,60\n".encode("latin-1"))
    with pytest.raises(InputError, match="not UTF-8"):
        load_catalog(str(tmp_path / "latin1.csv"))
    assert {"retail", "paper_grid", "rs_grid"} <= set(catalog_names())


def test_a_config_names_its_catalog_file_relative_to_itself(tmp_path):
    (tmp_path / "cell").mkdir()
    _csv(tmp_path / "cell", f"{HEADER}\nx,100,80,60\n", "mine.csv")
    config = tmp_path / "cell" / "cell.toml"
    config.write_text('[pile]\ncatalog = "mine.csv"\n')
    assert CellConfig.from_toml(config).pile.load_catalog().name == "mine"


def test_the_cup_sets_what_can_be_picked_and_what_it_holds():
    small = SuctionConfig(cup_diameter=0.03)
    assert SuctionConfig().force_limit == 75.0 and SuctionConfig().moment_limit == 2.0
    assert small.force_limit == pytest.approx(75.0 * 0.75**2) and small.moment_limit == pytest.approx(2.0 * 0.75**3)
    assert SuctionConfig(cup_diameter=0.03, max_force=50.0).force_limit == 50.0  # a rating given wins
    with pytest.raises(InputError, match="no face the 40 mm cup"):
        CellConfig(pile=PileConfig(catalog="rs_grid"))  # 41 mm faces: too small for the 40 mm cup
    CellConfig(pile=PileConfig(catalog="rs_grid"), suction=small)


def test_a_box_heavier_than_the_cup_holds_is_rejected(tmp_path):
    heavy = _csv(tmp_path, f"{HEADER},mass_kg\nheavy,150,100,80,4.4\n")  # 43 N: under the arm's payload
    CellConfig(pile=PileConfig(catalog=str(heavy)))  # the 40 mm cup holds 75 N
    with pytest.raises(InputError, match="more than the cup holds"):
        CellConfig(pile=PileConfig(catalog=str(heavy)), suction=SuctionConfig(cup_diameter=0.03, fit_cup=False))  # 42 N
    fitted = CellConfig(pile=PileConfig(catalog=str(heavy)), suction=SuctionConfig(cup_diameter=0.03))
    assert fitted.suction.cup_diameter > 0.03 and fitted.suction.force_limit > 43  # a cup fitted to the box
    with pytest.raises(InputError, match="cup_diameter"):
        SuctionConfig(cup_diameter=0.5)


def test_the_scene_draws_the_cup_at_its_size():
    from cell.scene.compose import compile_model, compose

    config = CellConfig(pile=PileConfig(min_boxes=1, fill_ratio=0.0), suction=SuctionConfig(cup_diameter=0.03))
    arena, names = compose(config, None)
    model = compile_model(arena, names)
    assert model.geom(names.cup_geom.replace("/cup", "/cup_lip")).size[0] == pytest.approx(0.015)
    assert model.geom(names.cup_geom).size[0] == pytest.approx(0.014 * 0.75)


@pytest.mark.parametrize("measured_mm,buffer_cm,per_side,gap", [
    (63.0, 0.0, 9, 9),  # 9 cells exactly, no buffer: the modes agree
    (63.0, 0.7, 11, 10),  # per side: 63 + 2 x 7 = 77 -> 11 cells; gap: 63 + 7 = 70 -> 10
    (63.1, 0.7, 12, 11),  # a tenth of a mm more: a whole cell more in either mode
    (60.0, 0.35, 10, 10),  # per side 67 -> 10; gap 63.5 -> 10
    (59.0, 0.35, 10, 9),  # per side 66 -> 10; gap 62.5 -> 9: the sum is rounded once, not each half
])
def test_gap_and_per_side_cell_counts(measured_mm, buffer_cm, per_side, gap):
    m = measured_mm / 1000
    assert to_cells(inflated(m, buffer_cm, "per_side"), 0.007) == per_side
    assert to_cells(inflated(m, buffer_cm, "gap"), 0.007) == gap


def test_buffer_mode_is_checked():
    with pytest.raises(InputError, match="buffer mode"):
        EpisodeConfig(buffer_mode="both")


def test_the_paper_preset_and_a_config_over_it(tmp_path):
    from cell.commands.episode_args import load_cell_config
    import argparse

    paper = CellConfig.from_preset("paper")
    assert paper.preset == "paper" and paper.bins.grid_size() == (80, 52, 30)
    assert paper.pile.catalog == "paper_grid" and paper.episode.buffer_mode == "per_side"
    mine = tmp_path / "mine.toml"
    mine.write_text("[episode]\nbuffer_cm = 0.35\nbuffer_mode = \"gap\"\n")
    layered = load_cell_config(argparse.Namespace(cell="paper", config=str(mine), catalog="retail"))
    assert layered.preset == "paper" and layered.episode.buffer_cm == 0.35 and layered.episode.buffer_mode == "gap"
    assert layered.pile.catalog == "retail"
    with pytest.raises(InputError, match="unknown cell preset 'nope'"):
        CellConfig.from_preset("nope")


def test_bad_catalog_or_preset_on_the_command_line_exits_2_before_anything_is_written(tmp_path, capsys):
    bad = _csv(tmp_path, f"{HEADER}\nx,100,80\n")
    for command in (["run"], ["sweep", "--buffers", "0", "--episodes", "1"]):
        out = tmp_path / f"out_{command[0]}"
        assert "3 fields" in cli_rejection([*command, "--catalog", str(bad), "--out", str(out)], capsys)
        assert "unknown cell preset" in cli_rejection([*command, "--cell", "nope", "--out", str(out)], capsys)
        assert not out.exists()
    video = tmp_path / "v.mp4"
    assert "unknown catalog" in cli_rejection(["video", "--catalog", "nope", "--out", str(video)], capsys)
    assert not video.exists()
    assert "unknown catalog" in cli_rejection(["bench", "episode", "--catalog", "nope"], capsys)


def test_a_resumed_sweep_reruns_episodes_whose_checkpoint_or_catalog_changed(tmp_path):
    """The key hashes the weights file's and the catalog's contents, not their names."""
    weights = tmp_path / "weights.safetensors"
    weights.write_bytes(b"first")
    base = EpisodeConfig(policy="gopt", checkpoint=str(weights))
    catalog = _csv(tmp_path, f"{HEADER}\nx,100,80,60\n")
    cell = StandInCell(pile=PileConfig(catalog=str(catalog)))
    out = tmp_path / "sweep"

    def sweep():
        return run_jobs(grid_jobs(cell, base, [0.0, 0.7], ["none"], 2), cell, out, standin_episode)

    first = sweep()
    assert len(first) == 4 and len(read_jsonl(out / "episodes.jsonl")) == 4
    sweep()
    assert len(read_jsonl(out / "episodes.jsonl")) == 4  # unchanged files: nothing reruns
    weights.write_bytes(b"second")
    sweep()
    assert len(read_jsonl(out / "episodes.jsonl")) == 8  # new weights at the same path: all rerun
    catalog.write_text(f"{HEADER}\nx,100,80,61\n")
    sweep()
    assert len(read_jsonl(out / "episodes.jsonl")) == 12


@pytest.mark.slow
def test_an_episode_record_names_its_weights_catalog_preset_and_buffer_mode(tmp_path):
    from cell.cli import main

    config = tmp_path / "sparse.toml"
    config.write_text("[pile]\nmin_boxes = 8\nfill_ratio = 0.0\n")
    argv = ["run", "--seed", "3", "--policy", "gopt", "--noise", "none", "--max-items", "1", "--buffer-mode", "gap",
            "--config", str(config), "--out", str(tmp_path / "out")]
    assert main(argv) == 0
    (r,) = read_jsonl(tmp_path / "out" / "episodes.jsonl")
    assert r["checkpoint_sha256"] == hashlib.sha256(DEFAULT_CHECKPOINTS["gopt"].read_bytes()).hexdigest()
    assert (r["catalog"], r["cell_preset"], r["buffer_mode"]) == ("retail", "default", "gap")
    assert r["catalog_sha256"] == load_catalog(RETAIL).sha256 and r["items_packed"] == 1


def test_the_cells_futures_are_its_catalog_in_cells_on_each_face():
    # one SKU 70 x 35 x 21 mm on 7 mm cells: 10 x 5 x 3 cells; it lies on a face as often as the
    # face is large (35 x 70 : 21 x 70 : 21 x 35 = 10 : 6 : 3), its footprint long side first
    sizes = Catalog("one", "", (Sku("a", (0.07, 0.035, 0.021), None, 1.0),)).size_distribution()
    types, p = future_item_cells(sizes, 0.007, (80, 52, 30), 0.0, "per_side")
    assert {tuple(t): round(q * 19, 9) for t, q in zip(types.tolist(), p)} == {(10, 5, 3): 10, (10, 3, 5): 6, (5, 3, 10): 3}
    # a 0.7 cm buffer on every side grows each footprint edge by 14 mm (2 cells); none for adaptive
    buffered, _ = future_item_cells(sizes, 0.007, (80, 52, 30), 0.7, "per_side")
    assert sorted(map(tuple, buffered.tolist())) == [(7, 5, 10), (12, 5, 5), (12, 7, 3)]
    assert sorted(map(tuple, future_item_cells(sizes, 0.007, (80, 52, 30), 0.7, "adaptive")[0].tolist())) == \
        sorted(map(tuple, types.tolist()))
    # standing on its end it is taller than a 9-cell bin: never planned, so never expected
    low, q = future_item_cells(sizes, 0.007, (80, 52, 9), 0.0, "per_side")
    assert (5, 3, 10) not in map(tuple, low.tolist()) and abs(q.sum() - 1) < 1e-12



def test_the_retail_rules_sizes_are_what_it_draws_on_average():
    retail = load_catalog(RETAIL)
    sizes = retail.size_distribution()
    assert abs(sum(p for _, p in sizes) - 1.0) < 1e-9
    assert abs(sum(float(np.prod(s)) * p for s, p in sizes) - retail.mean_volume) < 1e-12
