"""Records name the code that made them (version, git commit, dirty flag); the sweep key
follows it, so a resumed sweep re-runs what other code made; the tables say which commit."""

from __future__ import annotations

import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

import cell.code_identity as code
from cell.episode_config import EpisodeConfig
from cell.records import crash_record, read_jsonl
from cell.sweep import grid_jobs, made_by_files, run_jobs
from cell.sweep_report import commit_line, sweep_rows, write_markdown
from sweep_standin import StandInCell, standin_episode

ROOT = Path(__file__).resolve().parents[1]
A = {"version": "0.1.0", "commit": "a" * 40, "dirty": False}
B = {"version": "0.1.0", "commit": "b" * 40, "dirty": True}


@pytest.fixture
def identity(monkeypatch):
    """Set this process's code identity for a test (restored after it)."""
    monkeypatch.setattr(code, "_adopted", None)
    return code.adopt


def test_the_identity_is_this_checkouts_head_and_the_package_version(identity):
    found = code.code_identity()
    assert found.keys() == {"version", "commit", "dirty"}
    assert found["version"] == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert found["commit"] == head and isinstance(found["dirty"], bool)
    found["commit"] = "changed"  # a copy: the cached identity stays
    assert code.code_identity()["commit"] == head


def test_without_git_or_outside_a_checkout_commit_and_dirty_are_none(monkeypatch, tmp_path, identity):
    monkeypatch.setattr(code, "SOURCE_ROOT", tmp_path)  # no repository here
    code._measured.cache_clear()
    try:
        assert code.code_identity()["commit"] is None and code.code_identity()["dirty"] is None

        def no_git(*args, **kwargs):
            raise FileNotFoundError("git")

        code._measured.cache_clear()
        monkeypatch.setattr(code.subprocess, "run", no_git)
        found = code.code_identity()
        assert found["commit"] is None and found["dirty"] is None and found["version"]
    finally:
        code._measured.cache_clear()


def test_records_and_crash_records_carry_it(identity):
    identity(A)
    cfg = EpisodeConfig(policy="bestfit")
    made_by = made_by_files(StandInCell(), cfg)
    assert made_by["commit"] == A
    assert crash_record(0, cfg, "k", "boom", made_by).to_dict()["commit"] == A


def test_the_key_follows_the_commit_and_the_dirty_flag(identity):
    def key():
        return grid_jobs(StandInCell(), EpisodeConfig(policy="bestfit"), [0.0], ["none"], episodes=1)[0].key

    identity(A)
    clean = key()
    identity({**A, "dirty": True})
    dirty = key()
    identity(B)
    assert len({clean, dirty, key()}) == 3
    identity(A)
    assert key() == clean


def test_a_sweep_resumed_after_a_code_change_reruns_the_other_codes_records(tmp_path, identity):
    cell, base = StandInCell(), EpisodeConfig(policy="bestfit")
    identity(A)
    run_jobs(grid_jobs(cell, base, [0.0], ["none"], episodes=2), cell, tmp_path, standin_episode, progress=False)
    run_jobs(grid_jobs(cell, base, [0.0], ["none"], episodes=2), cell, tmp_path, standin_episode, progress=False)
    assert len(read_jsonl(tmp_path / "episodes.jsonl")) == 2  # same code: skipped
    identity(B)
    records = run_jobs(grid_jobs(cell, base, [0.0], ["none"], episodes=2), cell, tmp_path, standin_episode,
                       progress=False)
    assert len(read_jsonl(tmp_path / "episodes.jsonl")) == 4 and len(records) == 2  # re-run, not mixed


def _record(seed: int, commit: dict | None) -> dict:
    from cell.records import EpisodeRecord

    record = EpisodeRecord(episode=seed, seed=seed, policy="bestfit", buffer_cm=0.7, noise="none", success=True,
                           commit=commit or {}).to_dict()
    if commit is None:
        del record["commit"]  # written before the field
    return record


def test_tables_say_which_commits_they_measured(tmp_path):
    one = sweep_rows([_record(0, A), _record(1, A)])
    assert one[0]["commit"] == "aaaaaaa"
    mixed = [_record(0, A), _record(1, B), _record(2, None), _record(3, {"version": "0.2.0", "commit": None})]
    assert sweep_rows(mixed)[0]["commit"] == "aaaaaaa/bbbbbbb+dirty/unknown/v0.2.0"
    assert commit_line(mixed[:2]) == "commits aaaaaaa/bbbbbbb+dirty (gopt-cell 0.1.0)"
    write_markdown(one, [_record(0, A)], tmp_path / "sweep.md")
    assert (tmp_path / "sweep.md").read_text().splitlines()[-1] == (
        "Measured with the code at commit aaaaaaa (gopt-cell 0.1.0).")
