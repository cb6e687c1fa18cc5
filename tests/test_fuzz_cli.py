"""Every subcommand driven with generated bad input, flags and config files alike: the CLI
answers exit 0 or 2, never a traceback or exit 1, and a rejection (2) leaves nothing behind.

The work after the input checks (episodes, training, evaluation, the scene export, the
benches' measured loops) is stubbed to raise `Accepted`, so a case that passes every check
counts as exit 0 and no case runs a long job; the checks themselves run for real.
`GOPT_FUZZ_EXAMPLES=N` runs N examples per test instead of the default few.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cell.cli import build_parser, main

EXAMPLES = int(os.environ.get("GOPT_FUZZ_EXAMPLES", "20"))
fuzz = settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize="GOPT_FUZZ_EXAMPLES" not in os.environ,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


class Accepted(Exception):
    """Raised where the real work would start: the input passed every check."""


def _accept(*args, **kwargs):
    raise Accepted


# where each command's work starts once its input is checked
STUBS = [
    ("cell.sweep", "_local"), ("cell.sweep", "connect_ray"),  # run, sweep
    ("cell.episode", "run_episode"),  # video, bench episode
    ("policy.training", "TrainingRun"), ("cell.commands.eval", "evaluate"), ("cell.export", "export_scene"),
    ("policy.benchmark", "BatchedPackingEnv"), ("policy.train_benchmark", "PPOTrainer"), ("cell.benchmark", "Cell"),
]


@pytest.fixture(scope="module", autouse=True)
def stubbed_work():
    import importlib

    with pytest.MonkeyPatch.context() as mp:
        for module, name in STUBS:
            mp.setattr(importlib.import_module(module), name, _accept)
        yield


# base argv per command: valid and cheap; {out} is a path in an empty work folder
BASES = {
    "eval": ["eval", "--policy", "bestfit", "--instances", "2"],
    "train": ["train", "--out", "{out}", "--no-progress"],
    "run": ["run", "--out", "{out}", "--policy", "bestfit", "--max-items", "1"],
    "sweep": ["sweep", "--out", "{out}", "--policy", "bestfit", "--buffers", "0", "--episodes", "1", "--workers", "1"],
    "video": ["video", "--out", "{out}/v.mp4", "--policy", "bestfit", "--max-items", "1"],
    "scene": ["scene", "--out", "{out}"],
    "dataset": ["dataset", "--out", "{out}/d.npz", "--instances", "2", "--length", "3"],
    "bench env": ["bench", "env"], "bench train": ["bench", "train"], "bench cell": ["bench", "cell"],
    "bench episode": ["bench", "episode", "--policy", "bestfit", "--max-items", "1"],
}
SKIPPED_FLAGS = {"-h", "--help", "--out", "--backend", "--ray-address"}  # --out: its own tests; Ray: a cluster
PATH_FLAGS = {"--config", "--checkpoint", "--dataset", "--catalog", "--init-from", "--eval-dataset"}

BAD_TEXT = ["-1", "0", "-0", "nan", "inf", "-inf", "1e309", "-1e309", "abc", "", " ", "1.5", "0x10", "1_000",
            "99999999999999999999999", "-99999999999999999999999", "1e-320", "٣", "None", "true", "[]", ",", "0,0",
            "nan,1", "-1,-1", "gopt", "adaptive", "retail", "paper", "cuda", "none,none"]
TEXT = st.one_of(
    st.sampled_from(BAD_TEXT),
    st.integers(max_value=0).map(str), st.integers(min_value=10**7).map(str),
    st.floats(max_value=0.0).map(repr), st.floats(min_value=1e7).map(repr),
    st.text(st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=6),
)
PATHS = st.sampled_from(["missing.toml", "missing.csv", "missing.safetensors", "dir", "not_utf8", "garbage", "empty"])
TOML_VALUES = ["-1", "0", "1", "1e308", "-1e308", "inf", "nan", "-inf", "99999999999999999999999", '"abc"', '""',
               "true", "[]", "[1, 2]", "[-1, -1, -1]", "[nan, 0, 0]", "[0, 0, 0]", "{}", "1.5", "-0.0", "3", "1000"]


def _flags(command: str) -> dict[str, argparse.Action]:
    """The optional flags of a command, by option string (switches left out: they take no value)."""
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    return {a.option_strings[-1]: a for a in sub._actions
            if a.option_strings and a.option_strings[-1] not in SKIPPED_FLAGS and a.nargs != 0}


def _leaf_keys(obj, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every leaf field of a nested config dataclass, as its TOML path."""
    keys = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        keys += _leaf_keys(value, (*prefix, f.name)) if dataclasses.is_dataclass(value) else [(*prefix, f.name)]
    return keys


def _cell_keys():
    from cell.config import CellConfig

    return _leaf_keys(CellConfig())


def _train_keys():
    from policy.ppo import TrainConfig

    return _leaf_keys(TrainConfig())


def _make_inputs(folder: Path) -> None:
    folder.mkdir()
    (folder / "dir").mkdir()
    (folder / "not_utf8").write_bytes(b"\xff\xfe[physics]\ntimestep = \xe9\n")
    (folder / "garbage").write_bytes(b"\x00\x01 not a file of any kind {[")
    (folder / "empty").write_bytes(b"")


def _run(argv: list[str], work: Path, inputs: Path) -> tuple[int, str]:
    """main(argv) in `work` with `{out}` and input names resolved: (exit code, stderr)."""
    argv = [a.replace("{out}", str(work / "out")) for a in argv]
    err = io.StringIO()
    with contextlib.chdir(inputs), contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except Accepted:
            rc = 0
        except SystemExit as exc:  # argparse's own rejections
            rc = exc.code
    return rc, err.getvalue()


def _check(argv: list[str], prepare=None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        work, inputs = Path(tmp) / "work", Path(tmp) / "inputs"
        work.mkdir()
        _make_inputs(inputs)
        if prepare is not None:
            prepare(inputs)
        rc, err = _run(argv, work, inputs)
        assert rc in (0, 2), (argv, rc, err)
        assert "Traceback" not in err, (argv, err)
        if rc == 2:  # one error line, the last; before it at most the CLI's own warnings
            lines = err.splitlines()
            assert lines and "error: " in lines[-1], (argv, err)
            assert all(line.startswith("gopt-cell") and "error: " not in line for line in lines[:-1]), (argv, err)
            left = sorted(str(p.relative_to(work)) for p in work.rglob("*"))
            assert left == [], (argv, err, left)


def _flag_case(command: str):
    """(flag, values) pairs for `command`: bad text for most flags, bad files for file flags."""
    flags = _flags(command.split()[0])

    def values(flag: str):
        action = flags[flag]
        count = action.nargs if isinstance(action.nargs, int) else 1
        one = PATHS if flag in PATH_FLAGS else TEXT
        return st.lists(one, min_size=count, max_size=count).map(lambda vs: [flag, *vs])

    return st.lists(st.sampled_from(sorted(flags)).flatmap(values), min_size=1, max_size=2)


@pytest.mark.parametrize("command", sorted(BASES))
def test_bad_flag_values_are_rejected_in_one_line_or_accepted(command):
    @fuzz
    @given(_flag_case(command))
    def case(pairs):
        _check(BASES[command] + [part for pair in pairs for part in pair])

    case()


def test_bad_bench_subjects_are_rejected_in_one_line():
    @fuzz
    @given(TEXT.filter(lambda subject: subject not in ("perception", "video")))  # those two have no input to check
    def case(subject):
        _check(["bench", subject])

    case()


def _toml_case(keys):
    """A config file: a bad value for a known key, an unknown key or section, or bytes."""
    def table(key: tuple[str, ...], value: str) -> bytes:
        section, name = key[:-1], key[-1]
        return (f"[{'.'.join(section)}]\n" if section else "").encode() + f"{name} = {value}\n".encode()

    known = st.builds(table, st.sampled_from(keys), st.sampled_from(TOML_VALUES))
    unknown = st.sampled_from([b"[nosuch]\nx = 1\n", b"nosuch = 1\n", b"[physics]\nnosuch = 1\n", b"[ppo]\nx = 1\n",
                               b"[episode\n", b"physics = 3\n", b"[physics.deeper]\nx = 1\n"])
    return st.one_of(known, known, unknown, st.binary(max_size=40))


CONFIG_COMMANDS = ["run", "sweep", "video", "scene", "bench episode", "bench cell"]


@pytest.mark.parametrize("command", CONFIG_COMMANDS)
def test_bad_cell_config_files_are_rejected_in_one_line_or_accepted(command):
    @fuzz
    @given(_toml_case(_cell_keys()))
    def case(data):
        _check(BASES[command] + ["--config", "cfg.toml"], lambda inputs: (inputs / "cfg.toml").write_bytes(data))

    case()


def test_bad_training_config_files_are_rejected_in_one_line_or_accepted():
    @fuzz
    @given(_toml_case(_train_keys()))
    def case(data):
        _check(BASES["train"] + ["--config", "cfg.toml"], lambda inputs: (inputs / "cfg.toml").write_bytes(data))

    case()
