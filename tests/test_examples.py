"""The examples in `examples/` run as written: `--help`, and each on tiny settings (a sparse
pile from a config file, one item, the bestfit heuristic, ideal sensing), as subprocesses
from the repository root the way a user runs them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ("one_episode", "small_sweep", "pick_place", "gym_plugin_policy")
SPARSE_PILE = "[pile]\nmin_boxes = 8\nfill_ratio = 0.0\n"
TINY = ["--max-items", "1", "--policy", "bestfit", "--noise", "none"]


def example(name: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([sys.executable, str(ROOT / "examples" / f"{name}.py"), *args],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)


@pytest.fixture(scope="module")
def sparse(tmp_path_factory):
    config = tmp_path_factory.mktemp("config") / "sparse.toml"
    config.write_text(SPARSE_PILE)
    return str(config)


@pytest.mark.parametrize("name", EXAMPLES)
def test_help(name):
    r = example(name, "--help")
    assert r.returncode == 0, r.stderr
    assert "usage:" in r.stdout and f"examples/{name}.py" in r.stdout  # the docstring's own command line


def test_bad_input_is_one_line(sparse):
    r = example("one_episode", "--config", sparse, "--policy", "bestfit", "--noise", "loud")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "noise profile" in r.stderr


@pytest.mark.slow
def test_one_episode(sparse):
    r = example("one_episode", "--config", sparse, "--seed", "3", *TINY, "--json")
    assert r.returncode == 0, r.stderr
    record = json.loads(r.stdout.strip().splitlines()[-1])
    assert record["seed"] == 3 and record["policy"] == "bestfit" and record["noise"] == "none"
    assert record["items_packed"] == 1 and record["end_reason"] == "max_items" and record["success"]
    assert "success rate        100.0%" in r.stdout and "item 0: box" in r.stdout


@pytest.mark.slow
def test_small_sweep_records_and_resumes(tmp_path, sparse):
    out = tmp_path / "sweep"
    r = example("small_sweep", "--out", str(out), "--config", sparse, *TINY)
    assert r.returncode == 0, r.stderr
    lines = (out / "episodes.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]
    assert sorted((rec["buffer_cm"], rec["seed"]) for rec in records) == [(0.35, 0), (0.35, 1), (0.7, 0), (0.7, 1)]
    assert all(rec["error"] is None and rec["items_packed"] == 1 for rec in records), [rec["error"] for rec in records]
    assert r.stdout.count("bestfit noise none buffer") == 2
    again = example("small_sweep", "--out", str(out), "--config", sparse, *TINY)  # every episode already there
    assert again.returncode == 0, again.stderr
    assert (out / "episodes.jsonl").read_text().splitlines() == lines
    assert again.stdout == r.stdout


@pytest.mark.slow
def test_pick_place():
    r = example("pick_place", "--cycles", "1")
    assert r.returncode == 0, r.stderr
    assert "placed 1/1" in r.stdout


@pytest.mark.slow
def test_gym_plugin_policy(sparse, tmp_path):
    """The corner plug-in through the Gymnasium env: two steps, two boxes placed, the frame saved."""
    frame = tmp_path / "frame.png"
    r = example("gym_plugin_policy", "--config", sparse, "--steps", "2", "--noise", "none", "--frame", str(frame))
    assert r.returncode == 0, r.stderr
    assert r.stdout.count(": box ") == 2 and "true utilization" in r.stdout and frame.stat().st_size > 0
