"""The cell's own item stream (`train|eval --cell P | --catalog C`), `--checkpoint auto`, and a
run on a weighted stream that must learn."""

import dataclasses
import json
from fractions import Fraction

import numpy as np
import pytest

from cell.cli import main
from cell.commands.episode_args import compose_cell_config
from cell.episode_config import EpisodeConfig
from cell.item_stream import ItemStream, resolve_checkpoint
from cell.planning.futures import box_item_cells
from cell.scene.pile import pile_boxes
from cell.sweep import grid_jobs
from cli_helpers import cli_rejection
from policy.checkpoint import save_policy
from policy.network import GOPTNetwork, NetworkConfig
from policy.ppo import EnvConfig, PPOTrainer, TrainConfig, greedy_evaluate
from policy.registry import checkpoint_sha256
from test_ppo import one_thread, random_utilization, tiny_config  # noqa: F401 (one_thread: autouse)

# 112 x 56 x 49 mm (16 x 8 x 7 cells of 7 mm), drawn 3 times as often as a 63 mm cube (9 cells)
TINY_CATALOG = "name,length_mm,width_mm,height_mm,weight\nslab,112,56,49,3\ncube,63,63,63,1\n"


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    path = tmp_path_factory.mktemp("catalog") / "tiny.csv"
    path.write_text(TINY_CATALOG)
    return str(path)


def stream(catalog, buffer_cm=0.0, mode="per_side", faces="area"):
    return ItemStream(compose_cell_config("paper", catalog=catalog), buffer_cm, mode, faces)


def as_fractions(types, probabilities):
    return {tuple(t): Fraction(float(p)).limit_denominator(1000) for t, p in zip(types.tolist(), probabilities)}


def test_the_stream_is_the_catalog_in_the_cells_grid_on_the_picked_faces(catalog):
    # the slab's faces: 112 x 56 (area 16 of 37 parts) up with 49 mm, 112 x 49 (14) up with 56,
    # 56 x 49 (7) up with 112; the footprint's long side first; the cube on any face
    assert as_fractions(*stream(catalog).item_types()) == {
        (16, 8, 7): Fraction(3 * 16, 4 * 37), (16, 7, 8): Fraction(3 * 14, 4 * 37),
        (8, 7, 16): Fraction(3 * 7, 4 * 37), (9, 9, 9): Fraction(1, 4)}
    # 0.7 cm on every side: each footprint edge 14 mm longer (126 -> 18, 70 -> 10, 63 -> 9, 77 -> 11 cells)
    assert set(as_fractions(*stream(catalog, 0.7).item_types())) == {(18, 10, 7), (18, 9, 8), (10, 9, 16), (11, 11, 9)}
    # 0.7 cm between neighbours: 7 mm (119 -> 17, 63 -> 9, 56 -> 8, 70 -> 10 cells)
    assert set(as_fractions(*stream(catalog, 0.7, "gap").item_types())) == {(17, 9, 7), (17, 8, 8), (9, 8, 16), (10, 10, 9)}
    # all faces at random: each axis up a third of the time
    assert as_fractions(*stream(catalog, faces="all").item_types()) == {
        (16, 8, 7): Fraction(1, 4), (16, 7, 8): Fraction(1, 4), (8, 7, 16): Fraction(1, 4), (9, 9, 9): Fraction(1, 4)}
    # a face up on which the box stands taller than the bin is never planned: the others share its chance
    assert box_item_cells((0.112, 0.056, 0.049), 0.007, (80, 52, 10), 0.0, "per_side") == [
        ((16, 7, 8), 14 / 30), ((16, 8, 7), 16 / 30)]


def test_a_pile_is_the_physics_episodes_pile_of_its_seed_on_drawn_faces(catalog):
    s = stream(catalog, 0.7)
    piles = s.piles(3, seed=4)
    assert piles.bin_size == (80, 52, 30) and "seeds 4..6" in piles.description
    for i, seed in enumerate(range(4, 7)):
        boxes = pile_boxes(np.random.default_rng(seed), s.cell_config, s.catalog)  # the episode's own pile
        sequence = piles.items[i][piles.items[i, :, 0] > 0]
        assert len(sequence) == len(boxes)
        for box, cells in zip(boxes, sequence.tolist()):
            assert tuple(cells) in [c for c, _ in box_item_cells(box.size, 0.007, (80, 52, 30), 0.7, "per_side")]
    np.testing.assert_array_equal(s.piles(3, seed=4).items, piles.items)  # seeded
    # over many boxes the faces come up with the stream's chances
    many = s.piles(40).items.reshape(-1, 3)
    many = many[many[:, 0] > 0]
    types, probabilities = s.item_types()
    counts = np.array([(many == t).all(1).sum() for t in types])
    assert counts.sum() == len(many)
    np.testing.assert_allclose(counts / len(many), probabilities, atol=0.04)


def test_eval_packs_the_cells_piles(catalog, capsys):
    assert main(["eval", "--policy", "bestfit", "--catalog", catalog, "--cell", "paper", "--instances", "2",
                 "--seed", "4", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["bin"] == [80, 52, 30] and result["instances"] == 2 and 0.2 < result["uti"] < 1
    assert result["stream"]["catalog"] == "tiny" and result["stream"]["buffer_cm"] == 0.7


@pytest.mark.parametrize("args, message", [
    (["eval", "--policy", "bestfit", "--cell", "paper", "--dataset", "x.npz"], "with --cell or --catalog"),
    (["eval", "--policy", "bestfit", "--cell", "paper", "--bin-scale", "2"], "with --cell or --catalog"),
    (["eval", "--policy", "bestfit", "--buffer-cm", "0.7"], "--buffer-cm needs --cell PRESET or --catalog"),
    (["eval", "--policy", "bestfit", "--pick-faces", "all"], "--pick-faces needs --cell"),
    (["eval", "--policy", "bestfit", "--seed", "3"], "--seed"),
    (["eval", "--policy", "bestfit", "--cell", "nope"], "unknown cell preset"),
    (["eval", "--policy", "bestfit", "--catalog", "nope"], "unknown catalog"),
    (["eval", "--policy", "bestfit", "--cell", "paper", "--buffer-cm", "9"], "buffer must be between"),
    (["eval", "--policy", "bestfit", "--cell", "paper", "--instances", "0"], "number of piles must be a positive integer"),
    (["eval", "--policy", "bestfit", "--cell", "paper", "--pick-faces", "top"], "invalid choice"),
    (["train", "--cell", "paper", "--bin-size", "10", "10", "10"], "the bin is the cell's grid"),
    (["train", "--buffer-mode", "gap"], "--buffer-mode needs --cell"),
    (["train", "--cell", "paper", "--eval-dataset", "x.npz"], "--eval-dataset"),
    (["train", "--cell", "paper", "--init-from", "missing.safetensors"], "checkpoint not found"),
    (["train", "--catalog", "nope"], "unknown catalog"),
])
def test_bad_stream_flags_exit_2_with_one_line(args, message, tmp_path, capsys):
    if args[0] == "train":
        args = [*args, "--out", str(tmp_path / "run"), "--no-progress"]
    assert message in cli_rejection(args, capsys, args)
    assert not (tmp_path / "run").exists()


SMALL_RUN = ("seed = 3\n[ppo]\nnum_envs = 8\nnum_steps = 4\nminibatch_size = 16\n"
             "[network]\nembed_dim = 32\nn_blocks = 1\n")


def test_a_cell_run_trains_on_its_stream_and_resumes_with_its_own_piles(catalog, tmp_path, capsys):
    config = tmp_path / "small.toml"
    config.write_text(SMALL_RUN)
    out = tmp_path / "run"
    common = ["train", "--config", str(config), "--out", str(out), "--eval-every", "32", "--eval-instances", "2",
              "--checkpoint-every", "32", "--no-progress"]
    assert main([*common, "--cell", "paper", "--catalog", catalog, "--buffer-cm", "0.7", "--total-steps", "32"]) == 0
    meta = json.loads((out / "latest.json").read_text())
    assert meta["stream"] == stream(catalog, 0.7).describe()
    assert meta["env"]["bin_size"] == [80, 52, 30] and "piles of seeds 100000..100001" in meta["eval"]["dataset"]
    types, probabilities = stream(catalog, 0.7).item_types()
    assert meta["config"]["env"]["item_types"] == types.tolist()
    capsys.readouterr()
    assert main([*common, "--total-steps", "64"]) == 0  # resumed without the stream's flags: its own
    assert "resuming" in capsys.readouterr().err
    meta = json.loads((out / "latest.json").read_text())
    assert meta["env_steps"] == 64 and meta["stream"]["catalog"] == "tiny"
    assert "piles of seeds 100000..100001" in meta["eval"]["dataset"]
    config.write_text(SMALL_RUN + "[env]\nbin_size = [5, 5, 5]\n")
    assert "[env] bin_size" in cli_rejection(["train", "--config", str(config), "--cell", "paper", "--out",
                                              str(tmp_path / "other"), "--no-progress"], capsys)


@pytest.fixture
def fine_tuned(tmp_path, monkeypatch):
    """A checkpoints folder holding the shipped checkpoint's record and one fine-tuned for the
    paper cell at 0.7 cm per side."""
    import cell.item_stream as item_stream

    folder = tmp_path / "checkpoints"
    folder.mkdir()
    monkeypatch.setattr(item_stream, "CHECKPOINT_DIR", folder)
    monkeypatch.setattr(item_stream, "_said", set())
    describe = ItemStream(compose_cell_config("paper"), 0.7, "per_side").describe()
    path = folder / "gopt_paper_paper_grid_0.7.safetensors"
    save_policy(path, GOPTNetwork(NetworkConfig(embed_dim=32, n_blocks=1)), {"env_steps": 64, "stream": describe})
    save_policy(folder / "older.safetensors", GOPTNetwork(NetworkConfig(embed_dim=32, n_blocks=1)),
                {"env_steps": 32, "stream": describe})  # trained less: not the one chosen
    save_policy(folder / "rs.safetensors", GOPTNetwork(NetworkConfig(embed_dim=32, n_blocks=1)), {"env_steps": 99})
    return path


def test_checkpoint_auto_takes_the_one_fine_tuned_for_the_cell(fine_tuned, capsys):
    assert main(["eval", "--policy", "gopt", "--checkpoint", "auto", "--cell", "paper", "--instances", "1",
                 "--json"]) == 0
    out, err = capsys.readouterr()
    assert "checkpoint auto: " in err and f"{fine_tuned.name}, fine-tuned for cell paper, catalog paper_grid, 0.7 cm" in err
    assert json.loads(out.strip().splitlines()[-1])["checkpoint_sha256"] == checkpoint_sha256("gopt", str(fine_tuned))
    # a narrower buffer: the nearest wider one's, said so
    assert main(["eval", "--policy", "gopt", "--checkpoint", "auto", "--cell", "paper", "--buffer-cm", "0",
                 "--instances", "1", "--json"]) == 0
    out, err = capsys.readouterr()
    assert f"{fine_tuned.name}, fine-tuned for cell paper, catalog paper_grid, 0.7 cm per_side (the nearest wider buffer to 0 cm)" in err
    assert json.loads(out.strip().splitlines()[-1])["checkpoint_sha256"] == checkpoint_sha256("gopt", str(fine_tuned))
    # a wider buffer, another mode, or no cell: the shipped checkpoint, said so
    assert main(["eval", "--policy", "gopt", "--checkpoint", "auto", "--cell", "paper", "--buffer-cm", "1.05",
                 "--instances", "1", "--json"]) == 0
    out, err = capsys.readouterr()
    assert "checkpoint auto: the shipped" in err and "1.05 cm per_side" in err
    assert json.loads(out.strip().splitlines()[-1])["checkpoint_sha256"] == checkpoint_sha256("gopt")
    # episodes: each buffer of a sweep its own; a heuristic none
    cell = compose_cell_config("paper")
    jobs = grid_jobs(cell, dataclasses.replace(cell.episode, checkpoint="auto"), [0.7, 0.0, 1.05], ["none"], 1,
                     ["gopt", "bestfit"])
    assert [(j.config.policy, j.config.buffer_cm, j.config.checkpoint) for j in jobs] == [
        ("gopt", 0.7, str(fine_tuned)), ("gopt", 0.0, str(fine_tuned)), ("gopt", 1.05, ""),
        ("bestfit", 0.7, ""), ("bestfit", 0.0, ""), ("bestfit", 1.05, "")]
    assert resolve_checkpoint(cell, EpisodeConfig(buffer_cm=0.0, buffer_mode="gap")).checkpoint == ""
    assert resolve_checkpoint(cell, EpisodeConfig(checkpoint="x.safetensors")).checkpoint == "x.safetensors"
    # auto is the episodes' default; "shipped" asks for the shipped weights on a cell that has its own
    assert resolve_checkpoint(cell, EpisodeConfig()).checkpoint == str(fine_tuned)
    assert resolve_checkpoint(cell, EpisodeConfig(checkpoint="shipped")).checkpoint == ""


def test_a_weighted_stream_is_drawn_as_weighted_and_learned():
    """The env draws `item_probs`' chances; 60 updates (15k steps, a few seconds) on a stream of
    unit cubes, 5 x 1 bars and 5 x 5 sheets in a 5x5x5 bin must pack 8 points more than the
    untrained network and random placements: a sheet needs a level surface, so cubes and bars
    must fill layers, not towers.

    Measured (sequences below): random 0.207; untrained greedy 0.244 / 0.311, trained 0.432 /
    0.438 for seeds 1 / 2."""
    types, probs = ((1, 1, 1), (5, 1, 1), (5, 5, 1)), (0.5, 0.35, 0.15)
    config = dataclasses.replace(tiny_config(seed=1), env=EnvConfig(bin_size=(5, 5, 5), item_types=types,
                                                                  item_probs=probs))
    trainer = PPOTrainer(config)
    draws = trainer.env.sampler.indices(np.random.default_rng(0), 20_000)
    np.testing.assert_allclose(np.bincount(draws, minlength=3) / 20_000, probs, atol=0.015)
    rng = np.random.default_rng(123)
    sequences = np.array(types, np.int32)[rng.choice(len(types), size=(64, 150), p=probs)]
    untrained = greedy_evaluate(trainer.net, sequences, trainer.config.env)["uti"]
    for _ in range(60):
        trainer.iterate()
    trained = greedy_evaluate(trainer.net, sequences, trainer.config.env)["uti"]
    baseline = random_utilization(sequences)
    assert trained > max(untrained, baseline) + 0.08, (trained, untrained, baseline)
    assert TrainConfig.from_dict(config.to_dict()).env == config.env  # saved with the run and read back
