"""Sweep mechanics with a cheap stand-in episode: resume, crash capture, pool and Ray agree."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cell.episode_config import EpisodeConfig
from cell.records import read_jsonl, without_timings
from cell.sweep import episode_key, grid_jobs, run_jobs
from policy.errors import InputError
from sweep_standin import CRASH_SEED, StandInCell, standin_episode

BASE = EpisodeConfig(policy="bestfit", seed=12)
CELL = StandInCell()


def _by_key(records):
    return {r["key"]: without_timings(r) for r in records}


def test_grid_gives_every_group_the_same_seeds_and_distinct_keys():
    jobs = grid_jobs(CELL, BASE, [0.0, 0.7], ["none", "high"], episodes=3)
    assert len(jobs) == 12 and len({j.key for j in jobs}) == 12
    for noise in ("none", "high"):
        for buffer in (0.0, 0.7):
            group = [j for j in jobs if j.config.noise == noise and j.config.buffer_cm == buffer]
            assert [(j.episode, j.config.seed) for j in group] == [(0, 12), (1, 13), (2, 14)]
    # the key follows the whole configuration, cell included
    cfg = jobs[0].config
    assert episode_key(CELL, cfg) == jobs[0].key
    assert episode_key(StandInCell(name="other"), cfg) != jobs[0].key
    assert episode_key(CELL, dataclasses.replace(cfg, tilt_limit_deg=5.0)) != jobs[0].key


def test_crash_is_recorded_and_the_sweep_goes_on(tmp_path):
    jobs = grid_jobs(CELL, BASE, [0.0], ["none"], episodes=3)  # seeds 12, 13 (crashes), 14
    records = run_jobs(jobs, CELL, tmp_path, standin_episode, progress=False)
    assert [r["seed"] for r in records] == [12, 13, 14]
    crashed = records[1]
    assert crashed["seed"] == CRASH_SEED and not crashed["success"]
    assert crashed["error"].startswith("RuntimeError: physics went unstable")
    assert crashed["end_reason"] == "error" and crashed["buffer_cm"] == 0.0
    assert records[0]["success"] and records[0]["error"] is None
    assert records[2]["utilization"] == pytest.approx(0.7 + 0.014)
    assert len(read_jsonl(tmp_path / "episodes.jsonl")) == 3


def test_rerun_skips_finished_episodes_and_adds_only_new_ones(tmp_path):
    run_jobs(grid_jobs(CELL, BASE, [0.0], ["none"], episodes=2), CELL, tmp_path, standin_episode, progress=False)
    first = (tmp_path / "episodes.jsonl").read_bytes()
    jobs = grid_jobs(CELL, BASE, [0.0, 0.7], ["none"], episodes=2)
    records = run_jobs(jobs, CELL, tmp_path, standin_episode, progress=False)
    after = (tmp_path / "episodes.jsonl").read_bytes()
    assert after.startswith(first)  # earlier lines untouched
    assert len(read_jsonl(tmp_path / "episodes.jsonl")) == 4
    assert [r["key"] for r in records] == [j.key for j in jobs]


def test_local_pool_gives_the_same_records_as_in_process(tmp_path):
    jobs = grid_jobs(CELL, BASE, [0.0, 0.7], ["none"], episodes=3)
    serial = run_jobs(jobs, CELL, tmp_path / "serial", standin_episode, progress=False)
    pooled = run_jobs(jobs, CELL, tmp_path / "pool", standin_episode, workers=2, progress=False)
    assert _by_key(pooled) == _by_key(serial)


KILLED_SWEEP = """
import sys
from cell.episode_config import EpisodeConfig
from cell.sweep import grid_jobs, run_jobs
from sweep_standin import StandInCell, standin_episode
cell = StandInCell(sleep_s=0.25)
jobs = grid_jobs(cell, EpisodeConfig(policy="bestfit", seed=20), [0.0, 0.7], ["none"], episodes=5)
run_jobs(jobs, cell, sys.argv[1], standin_episode, workers=int(sys.argv[2]), progress=False)
"""


@pytest.mark.parametrize("workers", [1, 2])
def test_killed_sweep_rerun_has_no_duplicates_and_no_gaps(tmp_path, workers):
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.getcwd()])}
    proc = subprocess.Popen([sys.executable, "-c", KILLED_SWEEP, str(out), str(workers)], env=env,
                            start_new_session=True)
    path = out / "episodes.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not path.exists() or path.read_bytes().count(b"\n") < 3):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    lines = path.read_bytes().split(b"\n")
    assert lines[-1] == b"" and all(json.loads(line) for line in lines[:-1])  # whole lines only
    killed_with = len(lines) - 1
    assert 3 <= killed_with < 10
    cell = StandInCell(sleep_s=0.25)
    jobs = grid_jobs(cell, EpisodeConfig(policy="bestfit", seed=20), [0.0, 0.7], ["none"], episodes=5)
    run_jobs(jobs, cell, out, standin_episode, workers=workers, progress=False)
    keys = [r["key"] for r in read_jsonl(path)]
    assert len(keys) == len(set(keys)) == 10
    assert set(keys) == {j.key for j in jobs}


def test_pool_workers_end_with_a_killed_sweep(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.getcwd()])}
    proc = subprocess.Popen([sys.executable, "-c", KILLED_SWEEP, str(tmp_path / "out"), "2"], env=env,
                            start_new_session=True)
    path = tmp_path / "out" / "episodes.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not path.exists():
        time.sleep(0.05)
    proc.kill()  # the sweep alone, as `kill -9 PID` or the OOM killer does: not its group
    proc.wait()
    deadline = time.monotonic() + 30  # a worker still starting up ends once it has started
    alive = True
    while alive and time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)  # the workers share the sweep's process group
            time.sleep(0.1)
        except ProcessLookupError:
            alive = False
    if alive:
        os.killpg(proc.pid, signal.SIGKILL)
    assert not alive, "pool workers outlived their sweep"


def test_ray_gives_the_same_records_as_the_local_pool(tmp_path):
    ray = pytest.importorskip("ray")
    import sweep_standin

    # Ray workers import `cell` from the installed package; this test-only module travels by value.
    ray.cloudpickle.register_pickle_by_value(sweep_standin)
    jobs = grid_jobs(CELL, BASE, [0.0, 0.7], ["nominal"], episodes=2)
    local = run_jobs(jobs, CELL, tmp_path / "local", standin_episode, progress=False)
    on_ray = run_jobs(jobs, CELL, tmp_path / "ray", standin_episode, workers=2, backend="ray", progress=False)
    assert _by_key(on_ray) == _by_key(local)


def test_unreachable_ray_address_is_input_error_and_writes_nothing(tmp_path):
    pytest.importorskip("ray")
    jobs = grid_jobs(CELL, BASE, [0.0], ["none"], episodes=1)
    with pytest.raises(InputError, match="cannot reach Ray cluster"):
        run_jobs(jobs, CELL, tmp_path / "out", standin_episode, backend="ray", address="127.0.0.1:9")
    assert not (tmp_path / "out").exists()
