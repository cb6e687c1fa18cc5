"""Every subcommand driven with generated bad input, flags and config files alike: the CLI
answers exit 0 or 2, never a traceback or exit 1, and a rejection (2) leaves nothing behind.
A value outside what its flag or config field declares (`arg_type`, `within`, `one_of`,
the field's type), an unknown key or section must be rejected (2); only a value its
declaration allows may be accepted (0) or refused by a later check (2).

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
from policy.bounds import Interval, allows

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


def _check(argv: list[str], prepare=None, bad: bool = False) -> None:
    """`bad`: the input lies outside its declaration, so it must be rejected."""
    with tempfile.TemporaryDirectory() as tmp:
        work, inputs = Path(tmp) / "work", Path(tmp) / "inputs"
        work.mkdir()
        _make_inputs(inputs)
        if prepare is not None:
            prepare(inputs)
        rc, err = _run(argv, work, inputs)
        assert rc in ((2,) if bad else (0, 2)), (argv, rc, err, "outside its declaration, accepted" if bad else "")
        assert "Traceback" not in err, (argv, err)
        if rc == 2:  # one error line, the last; before it at most the CLI's own warnings
            lines = err.splitlines()
            assert lines and "error: " in lines[-1], (argv, err)
            assert all(line.startswith("gopt-cell") and "error: " not in line for line in lines[:-1]), (argv, err)
            left = sorted(str(p.relative_to(work)) for p in work.rglob("*"))
            assert left == [], (argv, err, left)


def _field(cls: type, name: str) -> tuple | None:
    """(type hint, bound, choices) the dataclass `cls` declares for its field `name`, None if it has none."""
    import typing

    fields = {f.name: f for f in dataclasses.fields(cls)}
    if name not in fields:
        return None
    f = fields[name]
    return typing.get_type_hints(cls)[name], f.metadata.get("bound"), f.metadata.get("choices")


def _train_flag_fields() -> list[type]:
    """Where `train`'s flags without a bounded type land: the PPO config and the run's options,
    each flag the field of its own name."""
    from policy.ppo import PPOConfig
    from policy.training import RunOptions

    return [PPOConfig, RunOptions]


def _declared(command: str, action: argparse.Action) -> tuple | None:
    """(kind, bound, choices) a flag's every value is declared to meet, None where nothing is declared:
    its argparse type's (`arg_type`, `int_at_most`), its `choices`, or for `train`'s config flags the
    field it sets."""
    kind, bound = getattr(action.type, "kind", None), getattr(action.type, "bound", None)
    if bound is not None:
        return kind, bound, tuple(action.choices) if action.choices else None
    if action.choices:
        return str, None, tuple(action.choices)
    if command == "train" and action.type in (int, float):
        for cls in _train_flag_fields():
            if (field := _field(cls, action.dest)) is not None:
                _, bound, choices = field
                return action.type, bound, choices
    return None


def _outside(declared: tuple | None, texts: list[str]) -> bool:
    """Whether a value given as `texts` lies outside the flag's declaration (parsed as argparse does)."""
    if declared is None:
        return False
    kind, bound, choices = declared
    for text in texts:
        try:
            value = kind(text)
        except ValueError:
            return True
        if not allows(kind, value, bound, choices):
            return True
    return False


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
    name = command.split()[0]
    flags = _flags(name)

    @fuzz
    @given(_flag_case(command))
    def case(pairs):
        bad = any(_outside(_declared(name, flags[flag]), values) for flag, *values in pairs)
        _check(BASES[command] + [part for pair in pairs for part in pair], bad=bad)

    case()


def _just_outside(kind: type, bound: Interval) -> list[str]:
    """Values next to each end of `bound` on its outside, and 0 and -1 where they are outside."""
    lo_open, lo, hi, hi_open = bound._ends
    step = 1 if kind is int else max(1e-3, 1e-6 * max(abs(lo), abs(hi)))
    ends = [lo if lo_open else lo - step, hi if hi_open else hi + step]
    texts = [str(int(v)) if kind is int else repr(float(v)) for v in ends] + ["0", "-1"]
    return [t for t in dict.fromkeys(texts) if not allows(kind, kind(t), bound)]


@pytest.mark.parametrize("command", sorted(BASES))
def test_values_just_outside_each_declared_flag_bound_are_rejected(command):
    """Every bounded flag, deterministically: the values at each end of its range, on the outside,
    and 0 and -1 where its range excludes them (a count of 0 runs nothing), must exit 2."""
    name = command.split()[0]
    cases = []
    for flag, action in sorted(_flags(name).items()):
        declared = _declared(name, action)
        if declared is None or declared[1] is None or flag in PATH_FLAGS:
            continue
        count = action.nargs if isinstance(action.nargs, int) else 1
        cases += [[flag, *[text] * count] for text in _just_outside(declared[0], declared[1])]
    assert cases, command
    for case in cases:
        _check(BASES[command] + case, bad=True)


def test_bad_bench_subjects_are_rejected_in_one_line():
    @fuzz
    @given(TEXT.filter(lambda subject: subject not in ("perception", "video")))  # those two have no input to check
    def case(subject):
        _check(["bench", subject])

    case()


def _key_outside(root: type, key: tuple[str, ...], value: str) -> bool:
    """Whether the TOML `value` lies outside what the field at `key` under the dataclass `root` declares."""
    import tomllib
    import typing

    cls = root
    for name in key[:-1]:
        cls = typing.get_type_hints(cls)[name]
    hint, bound, choices = _field(cls, key[-1])
    return not allows(hint, tomllib.loads(f"v = {value}")["v"], bound, choices)


def _toml_case(root: type, keys):
    """(a config file, whether it is bad for sure): a value for a known key (bad where its field's
    declaration refuses it), an unknown key or section or broken TOML (bad), or bytes (either)."""
    def table(key: tuple[str, ...], value: str) -> tuple[bytes, bool]:
        section, name = key[:-1], key[-1]
        data = (f"[{'.'.join(section)}]\n" if section else "").encode() + f"{name} = {value}\n".encode()
        return data, _key_outside(root, key, value)

    known = st.builds(table, st.sampled_from(keys), st.sampled_from(TOML_VALUES))
    unknown = st.sampled_from([b"[nosuch]\nx = 1\n", b"nosuch = 1\n", b"[physics]\nnosuch = 1\n", b"[ppo]\nx = 1\n",
                               b"[episode\n", b"physics = 3\n", b"[physics.deeper]\nx = 1\n"]).map(lambda d: (d, True))
    return st.one_of(known, known, unknown, st.binary(max_size=40).map(lambda d: (d, False)))


CONFIG_COMMANDS = ["run", "sweep", "video", "scene", "bench episode", "bench cell"]


@pytest.mark.parametrize("command", CONFIG_COMMANDS)
def test_bad_cell_config_files_are_rejected_in_one_line_or_accepted(command):
    from cell.config import CellConfig

    @fuzz
    @given(_toml_case(CellConfig, _cell_keys()))
    def case(data_bad):
        data, bad = data_bad
        _check(BASES[command] + ["--config", "cfg.toml"], lambda inputs: (inputs / "cfg.toml").write_bytes(data), bad)

    case()


def test_bad_training_config_files_are_rejected_in_one_line_or_accepted():
    from policy.ppo import TrainConfig

    @fuzz
    @given(_toml_case(TrainConfig, _train_keys()))
    def case(data_bad):
        data, bad = data_bad
        _check(BASES["train"] + ["--config", "cfg.toml"], lambda inputs: (inputs / "cfg.toml").write_bytes(data), bad)

    case()


def _just_outside_field(hint, bound: Interval | None, choices: tuple | None) -> list[str]:
    """TOML values just outside a scalar field's declaration, none where the field declares nothing
    so bounded (a string without choices, a tuple: the generated cases cover those)."""
    import typing

    args = [a for a in typing.get_args(hint) if a is not type(None)]
    hint = args[0] if len(args) == 1 and typing.get_origin(hint) is not tuple else hint
    if choices is not None:
        return ['"no such choice"' if isinstance(choices[0], str) else str(max(c for c in choices) + 1)]
    if bound is None or hint not in (int, float):
        return []
    return _just_outside(hint, bound)


def _bounded_keys(obj, prefix: tuple[str, ...] = ()):
    """(TOML path, value just outside its declaration) for every bounded scalar leaf field."""
    import typing

    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from _bounded_keys(value, (*prefix, f.name))
        else:
            for bad in _just_outside_field(hints[f.name], f.metadata.get("bound"), f.metadata.get("choices")):
                yield (*prefix, f.name), bad


def test_a_value_just_outside_each_declared_config_field_is_refused_when_the_file_loads(tmp_path):
    """Every bounded field of the cell's and the training's config, deterministically: a file that
    sets it just outside its declaration does not load (an InputError, what the CLI exits 2 on)."""
    from cell.config import CellConfig
    from policy.errors import InputError
    from policy.ppo import TrainConfig

    cases = [(CellConfig, key, bad) for key, bad in _bounded_keys(CellConfig())]
    cases += [(TrainConfig, key, bad) for key, bad in _bounded_keys(TrainConfig())]
    assert len(cases) > 300
    path = tmp_path / "cfg.toml"
    for root, key, bad in cases:
        assert _key_outside(root, key, bad), (key, bad)
        section = f"[{'.'.join(key[:-1])}]\n" if key[:-1] else ""
        path.write_text(f"{section}{key[-1]} = {bad}\n")
        with pytest.raises(InputError) as refused:
            if root is CellConfig:
                CellConfig.from_toml(path)
            else:
                import tomllib

                TrainConfig.from_dict(tomllib.loads(path.read_text()))
        assert key[-1] in str(refused.value), (key, bad, str(refused.value))
