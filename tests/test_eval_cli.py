"""`gopt-cell eval` end to end, and its answers to bad input (one stderr line, exit 2)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from cli_helpers import cli_rejection, rejection_line


def gopt_cell(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "cell", *args], capture_output=True, text=True, cwd=cwd)


def test_eval_json(tmp_path):
    r = gopt_cell("eval", "--policy", "bestfit", "--instances", "5", "--json")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(result) >= {"policy", "bin", "instances", "uti", "sta", "num", "decision_ms"}
    assert result["policy"] == "bestfit" and result["bin"] == [10, 10, 10] and result["instances"] == 5
    assert 0.3 < result["uti"] < 1.0 and result["num"] > 10
    r = gopt_cell("eval", "--policy", "bestfit", "--instances", "5", "--bin-scale", "3", "--json")
    scaled = json.loads(r.stdout.strip().splitlines()[-1])
    assert scaled["bin"] == [30, 30, 30] and scaled["instances"] == 5


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "garbage.npz").write_bytes(b"not a zip file")
    np.savez(d / "nokeys.npz", something=np.zeros(3))
    np.savez(d / "shape.npz", bin_size=np.array([10, 10, 10]), items=np.ones((4, 3), np.int16))
    np.savez(d / "toobig.npz", bin_size=np.array([10, 10, 10]), items=np.full((2, 3, 3), 11, np.int16))
    return d


@pytest.mark.parametrize(
    "args, message",
    [
        (["--bin-size", "0", "10", "10"], "bin size must be positive"),
        (["--bin-size", "3", "3", "3"], "does not fit"),
        (["--bin-scale", "0"], "bin scale must be a positive"),
        (["--dataset", "{d}/missing.npz"], "not found"),
        (["--dataset", "{d}/garbage.npz"], "cannot read dataset"),
        (["--dataset", "{d}/nokeys.npz"], "lacks keys"),
        (["--dataset", "{d}/shape.npz"], "must have shape"),
        (["--dataset", "{d}/toobig.npz"], "does not fit"),
        (["--policy", "nope"], "unknown policy"),
        (["--instances", "0"], "must be positive"),
    ],
)
def test_bad_input(bad_files, args, message):
    args = [a.format(d=bad_files) for a in args]
    if "--policy" not in args:
        args = ["--policy", "bestfit", *args]
    r = gopt_cell("eval", *args)
    assert message in rejection_line(r.returncode, r.stderr)


def test_bench_unknown_subject():
    r = gopt_cell("bench", "nothing")
    assert r.returncode == 2 and "unknown bench subject" in r.stderr and "Traceback" not in r.stderr


def test_bench_env_json():
    r = gopt_cell("bench", "env", "--seconds", "0.2", "--num-envs", "4", "--json")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["bin"] == [10, 10, 10] and result["steps"] > 0 and result["steps_per_s"] > 0


def test_eval_on_the_real_cell_grid(capsys):
    """`--bin-size 80 52 30 --item-scale 3`: the packed volume is that of the first Num items of
    the sequence times 27 (so the items really were scaled), in the 80 x 52 x 30 bin."""
    from cell.cli import main
    from policy.dataset import load_dataset

    assert main(["eval", "--policy", "bestfit", "--bin-size", "80", "52", "30", "--item-scale", "3",
                 "--instances", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["bin"] == [80, 52, 30] and result["instances"] == 1
    seq = load_dataset().items[0]
    packed = int(result["num"])
    assert 0 < packed <= len(seq) and result["exhausted"] == float(packed == len(seq))
    assert result["uti"] * 80 * 52 * 30 == pytest.approx(27 * int(np.prod(seq[:packed], axis=1).sum()))


def test_eval_on_the_cell_test_file_uses_its_own_bin(capsys):
    """`--dataset rs_cell_test.npz` alone: the file's 80 x 52 x 30 bin, and its 300-item sequence
    outlasts the bin (not exhausted)."""
    from cell.cli import main
    from policy.dataset import DEFAULT_DATASET

    cell_file = DEFAULT_DATASET.with_name("rs_cell_test.npz")
    assert main(["eval", "--policy", "bestfit", "--dataset", str(cell_file), "--instances", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["bin"] == [80, 52, 30] and result["exhausted"] == 0.0 and 60 < result["num"] < 300


@pytest.mark.parametrize(
    "args, message",
    [
        (["--item-scale", "3"], "--item-scale needs --bin-size"),
        (["--bin-scale", "3", "--item-scale", "3"], "--item-scale needs --bin-size"),
        (["--bin-size", "80", "52", "30", "--item-scale", "0"], "item scale must be a positive integer"),
        (["--bin-size", "10", "10", "10", "--item-scale", "3"], "does not fit"),
        (["--bin-scale", "3", "--bin-size", "80", "52", "30"], "not allowed with"),
    ],
)
def test_bad_bin_and_item_scale_combinations(capsys, args, message):
    assert message in cli_rejection(["eval", "--policy", "bestfit", "--instances", "1", *args], capsys, args)


@pytest.mark.parametrize("command", [
    ["dataset", "--out", "unused.npz"],
    ["run", "--out", "unused"],
    ["sweep", "--out", "unused"],
    ["video", "--out", "unused.mp4"],
    ["train", "--out", "unused"],
    ["bench", "episode"],
])
def test_a_negative_seed_is_refused_before_anything_runs(tmp_path, monkeypatch, capsys, command):
    """numpy and torch refuse negative seeds deep inside; every command says so up front."""
    monkeypatch.chdir(tmp_path)
    assert "a seed must be a non-negative integer" in cli_rejection([*command, "--seed", "-1"], capsys, command)
    assert list(tmp_path.iterdir()) == []


def test_a_negative_seed_in_a_training_config_is_one_line(tmp_path, capsys):
    from cell.cli import main

    (tmp_path / "neg.toml").write_text("seed = -1\n")
    rc = main(["train", "--config", str(tmp_path / "neg.toml"), "--out", str(tmp_path / "run"), "--total-steps", "640"])
    assert "seed must be a non-negative integer" in rejection_line(rc, capsys.readouterr().err)
    assert not (tmp_path / "run").exists()
