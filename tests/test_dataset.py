"""Datasets: Bin-10 s scaling, the real cell's grid (bin and item scale apart), and the seeded
generator that wrote the fixed test files."""

import numpy as np
import pytest

from cli_helpers import cli_rejection
from policy.dataset import DEFAULT_DATASET, load_dataset, rs_item_types, sample_rs_dataset, save_dataset
from policy.errors import InputError


@pytest.fixture(scope="module")
def rs10():
    return load_dataset().head(20)


def test_real_cell_grid_holds_the_bin30_items_of_the_same_sequences(rs10):
    cell = rs10.with_bin((80, 52, 30), item_scale=3)
    assert cell.bin_size == (80, 52, 30)
    np.testing.assert_array_equal(cell.items, 3 * rs10.items)
    # every item is one of {3, 6, 9, 12, 15}^3, and the types are those of Bin-30
    assert set(np.unique(cell.items)) <= {3, 6, 9, 12, 15}
    np.testing.assert_array_equal(np.sort(cell.item_types, axis=0), np.sort(rs_item_types(3), axis=0))


def test_scaled_is_the_bin_and_the_items_times_s(rs10):
    big = rs10.scaled(5)
    assert big.bin_size == (50, 50, 50)
    np.testing.assert_array_equal(big.items, 5 * rs10.items)
    same = rs10.with_bin((50, 50, 50), item_scale=5)
    np.testing.assert_array_equal(big.items, same.items)
    np.testing.assert_array_equal(rs10.with_bin((12, 11, 10)).items, rs10.items)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: d.with_bin((80, 52, 30), item_scale=0), "item scale must be a positive integer"),
        (lambda d: d.with_bin((80, 52, 30), item_scale=2.5), "item scale must be a positive integer"),
        (lambda d: d.with_bin((20, 20, 20), item_scale=5), "does not fit"),  # 25-cell items
        (lambda d: d.scaled(-1), "bin scale must be a positive integer"),
    ],
)
def test_bad_scales_are_input_errors(rs10, make, message):
    with pytest.raises(InputError, match=message):
        make(rs10)


def test_the_generator_rewrites_the_shipped_rs10_file_item_for_item(tmp_path):
    """The fixed file came from `gopt-cell dataset`'s defaults (seed 7): the ground truth that
    the generator draws RS sequences the way the paper's test set was drawn."""
    from cell.cli import main

    out = tmp_path / "rs10.npz"
    assert main(["dataset", "--out", str(out)]) == 0
    with np.load(out) as new, np.load(DEFAULT_DATASET) as shipped:
        for key in ("bin_size", "items", "item_types", "seed"):
            np.testing.assert_array_equal(new[key], shipped[key], err_msg=key)
            assert new[key].dtype == shipped[key].dtype, key


def test_the_shipped_cell_file_is_its_documented_command_and_outlasts_the_bin():
    """`rs_cell_test.npz` is `--bin-size 80 52 30 --item-scale 3 --length 300 --seed 8`, and every
    sequence holds more than the bin (so no episode can end by running out of items)."""
    shipped = load_dataset(DEFAULT_DATASET.with_name("rs_cell_test.npz"))
    again = sample_rs_dataset(1000, 300, 8, (80, 52, 30), 3)
    assert shipped.bin_size == (80, 52, 30)
    np.testing.assert_array_equal(shipped.items, again.items)
    volume = np.prod(shipped.items, axis=2).sum(axis=1) / np.prod(shipped.bin_size)
    assert volume.min() > 1.4


def test_sampled_items_are_uniform_over_the_types():
    data = sample_rs_dataset(200, 300, seed=3, bin_size=(30, 30, 30), item_scale=3)
    assert data.items.shape == (200, 300, 3) and set(np.unique(data.items)) == {3, 6, 9, 12, 15}
    counts = np.unique(data.items.reshape(-1, 3), axis=0, return_counts=True)[1]
    assert len(counts) == 125 and counts.min() > 0.8 * counts.mean()  # 480 expected each, sd ~22
    np.testing.assert_array_equal(data.items, sample_rs_dataset(200, 300, 3, (30, 30, 30), 3).items)
    assert not np.array_equal(data.items, sample_rs_dataset(200, 300, 4, (30, 30, 30), 3).items)


def test_save_keeps_the_old_file_when_writing_fails(tmp_path, monkeypatch):
    out = tmp_path / "d.npz"
    save_dataset(out, sample_rs_dataset(2, 5), seed=7)
    before = out.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(OSError):
        save_dataset(out, sample_rs_dataset(3, 5), seed=7)
    assert out.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["d.npz"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--length", "0"], "sequence length must be a positive integer"),
        (["--instances", "-3"], "number of instances must be a positive integer"),
        (["--item-scale", "3"], "does not fit in the 10x10x10 bin"),
        (["--bin-size", "40000", "10", "10"], "--bin-size: must be between 1 and 32767"),  # the file's int16
        (["--seed", "-1"], "seed must be a non-negative integer"),
    ],
)
def test_bad_dataset_requests_are_one_line_errors(tmp_path, capsys, args, message):
    out = tmp_path / "d.npz"
    assert message in cli_rejection(["dataset", "--out", str(out), *args], capsys, args)
    assert not out.exists()
