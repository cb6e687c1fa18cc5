"""`gopt-cell calibrate` and the calibration files the adaptive clearance reads (cell.planning.calibration)."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

from cell.cli import main
from cell.config import CellConfig
from cell.planning.calibration import (
    Calibration, calibration_path, load_calibration, shipped_names, shipped_path, to_toml,
)
from policy.errors import InputError
from policy.files import sha256_file
from tests.cli_helpers import cli_rejection

GOOD = Calibration(placed_centre_mm=2.0, placed_yaw_deg=0.5, station_shift_mm=1.0, station_tilt_mm_per_m=2.0,
                   placements_seen=10, repeat_views=5, station_checks=1)


def write(path, cal=GOOD, header="# test\n"):
    path.write_text(to_toml(cal, header))
    return path


def test_the_calibrate_command_writes_a_file_the_clearance_reads(tmp_path, capsys):
    """Two cycles: a file with its header (command, cell, noise, cycles, date) and sigmas a
    calibration loads; nothing else is left beside it."""
    out = tmp_path / "cal" / "mine.toml"
    assert main(["calibrate", "--cycles", "2", "--out", str(out), "--json"]) == 0
    text = out.read_text()
    lines = text.splitlines()
    assert lines[0] == f"# made by: gopt-cell calibrate --noise nominal --cycles 2 --seed 1000 --out {out}"
    assert lines[1].startswith("# cell default, noise nominal, 2 cycles in 1 episodes (seeds 1000-1000), 20")
    cal = load_calibration(out)
    assert cal.placements_seen >= 1 and cal.station_checks == 1 and cal.station_checked
    assert 0 < cal.placed_centre_mm < 5 and 0 <= cal.placed_yaw_deg < 3 and cal.station_shift_mm > 0
    assert tomllib.loads(text)["sigmas"]["placed_centre_mm"] == cal.placed_centre_mm
    assert sorted(p.name for p in out.parent.iterdir()) == ["mine.toml"]  # written to a temporary file, renamed
    # and an adaptive run takes it (checked when its flags are read)
    assert main(["run", "--buffer-cm", "adaptive", "--calibration", str(out), "--out", str(tmp_path / "r"),
                 "--episodes", "1", "--max-items", "1", "--policy", "bestfit", "--json"]) == 0
    record = __import__("json").loads((tmp_path / "r" / "episodes.jsonl").read_text().splitlines()[0])
    assert record["calibration"] == {"file": str(out), "sha256": sha256_file(out)}


@pytest.mark.parametrize("argv, words", [
    (["calibrate", "--cycles", "0"], "--cycles"),
    (["calibrate", "--cycles", "-3"], "--cycles"),
    (["calibrate", "--cycles", "100000"], "--cycles"),
    (["calibrate", "--noise", "loud"], "noise"),
    (["calibrate", "--cell", "nowhere"], "preset"),
    (["calibrate", "--seed", "-1"], "seed"),
])
def test_bad_calibrate_input_is_one_line_and_exit_2(argv, words, tmp_path, capsys):
    out = tmp_path / "c.toml"
    line = cli_rejection([*argv, "--out", str(out)], capsys, argv)
    assert words in line
    assert not out.exists()


@pytest.mark.parametrize("name, words", [("c.txt", ".toml"), ("folder.toml", "folder")])
def test_a_bad_calibrate_output_is_one_line_and_exit_2(name, words, tmp_path, capsys):
    (tmp_path / "folder.toml").mkdir()
    line = cli_rejection(["calibrate", "--out", str(tmp_path / name)], capsys, name)
    assert words in line


@pytest.mark.parametrize("content, words", [
    ("not [toml", "TOML"),
    ("[other]\nx = 1\n", "[sigmas]"),
    ("[sigmas]\nplaced_centre_mm = 1.0\n", "missing"),
    (to_toml(GOOD, "#\n").replace("placed_yaw_deg = 0.5", "placed_yaw_deg = -1.0"), "placed_yaw_deg"),
    (to_toml(GOOD, "#\n").replace("placed_yaw_deg = 0.5", 'placed_yaw_deg = "wide"'), "placed_yaw_deg"),
    (to_toml(GOOD, "#\n") + "bogus = 1\n", "bogus"),
])
def test_a_bad_calibration_file_is_one_line_and_exit_2(content, words, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(content)
    with pytest.raises(InputError, match=words.replace("[", r"\[").replace("]", r"\]")):
        load_calibration(bad)
    out = tmp_path / "out"
    line = cli_rejection(["run", "--buffer-cm", "adaptive", "--calibration", str(bad), "--out", str(out)], capsys, bad)
    assert "calibration" in line and not out.exists()
    config = tmp_path / "cell.toml"  # the config key, relative to its file
    config.write_text('[clearance]\ncalibration = "bad.toml"\n')
    line = cli_rejection(["sweep", "--buffers", "adaptive", "--episodes", "1", "--config", str(config),
                          "--out", str(out)], capsys, config)
    assert "calibration" in line and not out.exists()


def test_a_missing_calibration_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "out"
    line = cli_rejection(["run", "--buffer-cm", "adaptive", "--calibration", str(tmp_path / "none.toml"),
                          "--out", str(out)], capsys, "missing")
    assert "not a file" in line and not out.exists()
    with pytest.raises(InputError, match="no shipped calibration"):
        calibration_path("", "nowhere", "nominal")


def test_the_shipped_calibrations_are_found_by_cell_preset_and_noise_name():
    assert {"default_nominal", "default_high", "paper_nominal", "paper_high"} <= set(shipped_names())
    for name in shipped_names():
        cal = load_calibration(shipped_path(*name.split("_")))
        assert cal.placements_seen >= 40 and cal.station_checks >= 4, name
        text = shipped_path(*name.split("_")).read_text()
        assert text.startswith("# made by: gopt-cell calibrate "), name
    assert calibration_path("", "", "high") == shipped_path("default", "high")
    assert calibration_path("", "paper", "nominal").name == "paper_nominal.toml"
    assert calibration_path("x.toml", "paper", "nominal").name == "x.toml"  # a file given wins


def test_an_adaptive_episode_sizes_from_the_calibration_it_is_given(tmp_path):
    """Its sigmas are the file's (the station checked: the placed centre as measured), and its
    record names the file and its sha256; a fixed buffer's record names none."""
    from cell.episode import run_episode
    from cell.episode_config import EpisodeConfig

    path = write(tmp_path / "wide.toml")
    cell = CellConfig()
    cell = dataclasses.replace(cell, clearance=dataclasses.replace(cell.clearance, calibration=str(path)))
    record = run_episode(cell, EpisodeConfig(policy="bestfit", buffer_cm=0.0, buffer_mode="adaptive",
                                             noise="nominal", max_items=1, seed=2)).to_dict()
    assert record["calibration"] == {"file": str(path), "sha256": sha256_file(path)}
    sigma = record["items"][0]["sigma_mm"]
    assert sigma["centre"] == pytest.approx(2.0) and sigma["yaw_deg"] == pytest.approx(0.5)
    assert min(sigma["x"], sigma["y"]) > 2.0
    fixed = run_episode(cell, EpisodeConfig(policy="bestfit", buffer_cm=0.7, noise="nominal", max_items=1, seed=2))
    assert fixed.calibration == ""


def test_the_estimate_is_within_a_factor_of_the_truth():
    """Judging the estimate (the test may read the truth; the calibration does not): on 10
    cycles under `nominal`, the placed centre's and yaw's sigmas the cell measured lie within a
    factor of 2.5 of the true placement errors of the boxes it saw."""
    import cell.calibrate as calibrate

    episodes = []

    class Watching(calibrate._Watching):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            episodes.append(self)

    original = calibrate._Watching
    calibrate._Watching = Watching
    try:
        cal, samples, _ = calibrate.calibrate(CellConfig(), "nominal", 10)
    finally:
        calibrate._Watching = original
    true_centre, true_yaw = [], []
    for ep in episodes:
        for item, placed in zip(ep.items, ep.placements):
            if placed.seen:
                true_centre += list(np.subtract(item["final_mm"][:2], item["target_mm"][:2]))
                yaw = item["yaw_error_deg"] % 90.0
                true_yaw.append(min(yaw, 90.0 - yaw))
    assert cal.placements_seen >= 6
    centre, yaw = math.sqrt(np.mean(np.square(true_centre))), math.sqrt(np.mean(np.square(true_yaw)))
    assert centre / 2.5 < cal.placed_centre_mm < 2.5 * centre
    assert yaw / 2.5 < cal.placed_yaw_deg < 2.5 * yaw
