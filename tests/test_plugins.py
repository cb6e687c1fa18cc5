"""Policy plug-ins (`--policy package.module:Name`): the example plug-in through `eval`, `run`
and `sweep`, and every broken plug-in a clean rejection (one line naming the spec, exit 2)
or, once an episode runs, the episode's recorded error."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cell.cli import main
from cell.records import read_jsonl
from cli_helpers import cli_rejection
from examples.corner_policy import CornerPolicy
from policy.dataset import DEFAULT_DATASET, load_dataset
from policy.errors import InputError
from policy.evaluate import evaluate
from policy.observation import build_observation
from policy.registry import PluginPolicy, make_policy

CORNER = "examples.corner_policy:CornerPolicy"
SPARSE_PILE = "[pile]\nmin_boxes = 8\nfill_ratio = 0.0\n"
BAD = "gopt_test_bad_plugins"
ROOT = Path(__file__).resolve().parents[1]

BAD_MODULE = '''
import numpy as np

class NoSelect:
    name = "noselect"

class Raises:
    def __init__(self):
        raise RuntimeError("no licence server")

class Float:
    name = "float"
    def select(self, obs):
        return 0.5

class OutOfRange:
    name = "out"
    def select(self, obs):
        return 2 * obs.action_mask.shape[1]

class Infeasible:
    name = "infeasible"
    def select(self, obs):
        return int(np.flatnonzero(~obs.action_mask.ravel())[0])

class SelectRaises:
    name = "boom"
    def select(self, obs):
        raise KeyError("lost")

class Later:
    """Feasible on the episode's warm-up decision, masked out on the first real one."""
    name = "later"
    def __init__(self):
        self.calls = 0
    def select(self, obs):
        self.calls += 1
        feasible = obs.action_mask.ravel()
        return int(np.flatnonzero(feasible if self.calls == 1 else ~feasible)[0])

def factory():
    return Infeasible()

NOT_CALLABLE = 3
'''


@pytest.fixture(scope="module", autouse=True)
def bad_plugins(tmp_path_factory):
    """Broken plug-ins, importable as `gopt_test_bad_plugins:*` (and one that does not import)."""
    d = tmp_path_factory.mktemp("plugins")
    (d / f"{BAD}.py").write_text(BAD_MODULE)
    (d / "gopt_test_broken_plugin.py").write_text("def select(obs)\n    return 0\n")  # a syntax error
    sys.path.insert(0, str(d))
    yield d
    sys.path.remove(str(d))


@pytest.fixture(scope="module")
def sparse(tmp_path_factory):
    config = tmp_path_factory.mktemp("config") / "sparse.toml"
    config.write_text(SPARSE_PILE)
    return config


def test_corner_policy_picks_the_lowest_placement_nearest_the_origin():
    hm = np.zeros((10, 10), np.int32)
    hm[:5, :] = 3  # a step: the low floor is the half at x >= 5
    obs = build_observation(hm, (10, 10, 10), (2, 2, 2))
    policy = make_policy(CORNER)
    assert isinstance(policy, PluginPolicy) and policy.name == "corner"
    a = policy.select(obs)
    n = obs.action_mask.shape[1]
    assert obs.action_mask.flat[a] and obs.rest_z.flat[a] == 0
    assert (obs.ems_raw[a % n, 0], obs.ems_raw[a % n, 1]) == (5, 0)
    assert policy.select(obs) == a  # deterministic


def test_eval_with_the_plugin(capsys):
    assert main(["eval", "--policy", CORNER, "--instances", "5", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["policy"] == "corner" and result["instances"] == 5
    # the same numbers as the class evaluated directly, unwrapped
    direct = evaluate(CornerPolicy(), load_dataset(DEFAULT_DATASET).head(5), progress=False)
    assert result["uti"] == pytest.approx(direct.uti) and result["num"] == direct.num
    assert 0.3 < result["uti"] < 1.0


def test_the_console_script_finds_a_plugin_in_the_current_folder():
    """`gopt-cell` (whose sys.path holds its bin folder, not the current one) imports
    `examples.corner_policy` from where it is run, as `python -m cell` does."""
    script = Path(sys.executable).parent / "gopt-cell"
    if not script.exists():
        pytest.skip("gopt-cell is not installed next to this Python")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([str(script), "eval", "--policy", CORNER, "--instances", "2", "--json"],
                       capture_output=True, text=True, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1])["policy"] == "corner"


@pytest.mark.parametrize("spec, problem", [
    ("gopt_test_no_such_module:X", "cannot import module 'gopt_test_no_such_module': ModuleNotFoundError"),
    ("gopt_test_broken_plugin:X", "cannot import module 'gopt_test_broken_plugin': SyntaxError"),
    (f"{BAD}:Missing", f"module '{BAD}' has no attribute 'Missing'"),
    (f"{BAD}:NOT_CALLABLE", "is not a class or factory"),
    (f"{BAD}:NoSelect", "without a select(obs) method"),
    (f"{BAD}:Raises", "Raises() raised RuntimeError: no licence server"),
    (f"{BAD}:", "must look like package.module:Name"),
    (":Name", "must look like package.module:Name"),
])
def test_a_plugin_that_does_not_load_is_rejected_in_one_line(capsys, spec, problem):
    line = cli_rejection(["eval", "--policy", spec, "--instances", "1"], capsys, spec)
    assert spec in line and problem in line, line


def test_a_checkpoint_the_plugin_does_not_take_is_its_constructors_error(capsys):
    line = cli_rejection(["eval", "--policy", CORNER, "--checkpoint", "w.pt", "--instances", "1"], capsys)
    assert CORNER in line and "CornerPolicy('w.pt') raised ValueError: CornerPolicy takes no checkpoint" in line


@pytest.mark.parametrize("name, problem", [
    ("Float", "returned float '0.5', not an int action"),
    ("OutOfRange", "outside [0, 160)"),
    ("Infeasible", "which the mask rules out"),
    ("factory", "which the mask rules out"),
    ("SelectRaises", "select raised KeyError: 'lost'"),
])
def test_eval_rejects_an_action_that_is_not_feasible(capsys, name, problem):
    spec = f"{BAD}:{name}"
    # --json: no progress bar on stderr (a terminal's bar clears itself before the error)
    line = cli_rejection(["eval", "--policy", spec, "--instances", "2", "--json"], capsys, spec)
    assert spec in line and problem in line, line


def test_evaluate_checks_any_policy_not_only_plugins():
    class Bad:
        name = "bad"

        def select(self, obs):
            return -1

    with pytest.raises(InputError, match="policy bad returned action -1, outside"):
        evaluate(Bad(), load_dataset(DEFAULT_DATASET).head(1), progress=False)


@pytest.mark.parametrize("command", [
    ["run", "--out", "{out}"],
    ["sweep", "--buffers", "0.7", "--episodes", "1", "--out", "{out}"],
    ["video", "--out", "{out}/v.mp4"],
])
@pytest.mark.parametrize("spec", [f"{BAD}:Raises", f"{BAD}:NoSelect", "gopt_test_no_such_module:X"])
def test_episodes_reject_a_plugin_that_does_not_load_before_writing(tmp_path, capsys, command, spec):
    out = tmp_path / "out"
    argv = [a.format(out=out) for a in command] + ["--policy", spec, "--noise", "none"]
    line = cli_rejection(argv, capsys, argv)
    assert spec in line
    assert not out.exists()


@pytest.mark.slow
def test_run_with_the_plugin(tmp_path, sparse, capsys):
    argv = ["run", "--policy", CORNER, "--noise", "none", "--max-items", "2", "--config", str(sparse),
            "--out", str(tmp_path), "--json"]
    assert main(argv) == 0
    (r,) = read_jsonl(tmp_path / "episodes.jsonl")
    assert r["policy"] == CORNER and r["error"] is None, r["error"]
    assert r["items_packed"] == 2 and r["end_reason"] == "max_items" and r["success"], r["failures"]
    assert [it["plan"]["z"] for it in r["items"]] == [0, 0]  # the lowest placement, each time
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["episodes"] == 1


@pytest.mark.slow
@pytest.mark.parametrize("name", ["Infeasible", "Later"])  # at the warm-up decision, and mid-episode
def test_an_infeasible_action_in_an_episode_is_its_recorded_error(tmp_path, sparse, capsys, name):
    argv = ["run", "--policy", f"{BAD}:{name}", "--noise", "none", "--max-items", "1", "--config", str(sparse),
            "--out", str(tmp_path)]
    assert main(argv) == 1  # every episode ended in error: the run says so, its record is kept
    (r,) = read_jsonl(tmp_path / "episodes.jsonl")
    assert r["end_reason"] == "error" and not r["success"]
    assert r["error"].startswith(f"InputError: policy {BAD}:{name} returned action"), r["error"]
    assert "mask rules out" in r["error"]
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.slow
def test_sweep_workers_import_the_plugin(tmp_path, sparse, capsys):
    """A spawned pool worker loads the plug-in by its spec, as the parent did."""
    argv = ["sweep", "--policy", CORNER, "--buffers", "0.7", "--episodes", "1", "--noise", "none",
            "--max-items", "1", "--workers", "2", "--config", str(sparse), "--out", str(tmp_path), "--json"]
    assert main(argv) == 0
    (r,) = read_jsonl(tmp_path / "episodes.jsonl")
    assert r["error"] is None and r["policy"] == CORNER and r["items_packed"] == 1, r["error"]
