"""Bad input found where it is declared or first parsed: one line on stderr, exit 2, before
any work starts and with earlier files left as they were; warnings for flags that do nothing."""

from __future__ import annotations

import math
import os
import sys

import pytest
import torch

from cell.cli import build_parser, main
from cell.commands.episode_args import video_settings
from cell.commands.sweep import capped_workers, parse_buffers
from cell.records import read_jsonl
from cell.video import VideoSettings
from cli_helpers import cli_rejection
from policy.checkpoint import load_policy_checkpoint, save_policy
from policy.errors import InputError
from policy.network import GOPTNetwork, NetworkConfig


@pytest.fixture
def no_training(monkeypatch):
    """Fails the test if a training run is even built."""
    import policy.training

    def refuse(*args, **kwargs):
        raise AssertionError("training started")

    monkeypatch.setattr(policy.training, "TrainingRun", refuse)


# ----------------------------------------------------------------------------- 1. train --out


@pytest.mark.parametrize("under", ["", "sub", "sub/deeper"])
def test_train_out_that_is_a_file_or_under_one_fails_before_training(tmp_path, capsys, no_training, under):
    afile = tmp_path / "afile"
    afile.write_text("keep me\n")
    out = afile / under if under else afile
    line = cli_rejection(["train", "--out", str(out), "--no-progress"], capsys, under)
    assert str(out) in line and "not a folder" in line
    assert afile.read_text() == "keep me\n" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


# ----------------------------------------------------------------------------- 2. train config


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "-inf", "0", "2", "abc"])
def test_train_learning_rate_outside_its_range_is_one_line(tmp_path, capsys, no_training, value):
    line = cli_rejection(["train", f"--learning-rate={value}", "--out", str(tmp_path / "r"), "--no-progress"],
                         capsys, value)
    assert "--learning-rate" in line and value in line
    if value != "abc":
        assert "(0, 1]" in line
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("toml, names", [
    ('[ppo]\nlearning_rate = "abc"\n', ["learning_rate", "'abc'", "finite number"]),
    ('[ppo]\nnum_envs = "abc"\n', ["num_envs", "'abc'", "integer"]),
    ("[ppo]\nnum_envs = 1.5\n", ["num_envs", "1.5", "integer"]),
    ("[ppo]\nclip_coef = nan\n", ["clip_coef", "nan", "finite number"]),
    ("[ppo]\nnorm_adv = 1\n", ["norm_adv", "true or false"]),
    ("[ppo]\nlearning_rate = -0.1\n", ["learning_rate", "-0.1", "[0, 1]"]),
    ("[ppo]\nlearning_rate = 5\n", ["learning_rate", "5", "[0, 1]"]),
    ("[episode]\nmax_items = 3\n", ["[episode]"]),
    ("[nosuch]\n", ["[nosuch]"]),
    ("[ppo]\nnum_envs = 8\n[nosuch.deeper]\nx = 1\n", ["[nosuch]"]),
    ("colour = 3\n", ["key colour"]),
    ("ppo = 3\n", ["[ppo] section", "3"]),
])
def test_train_config_values_of_the_wrong_kind_and_unknown_sections_are_one_line(
    tmp_path, capsys, no_training, toml, names
):
    config = tmp_path / "bad.toml"
    config.write_text(toml)
    line = cli_rejection(["train", "--config", str(config), "--out", str(tmp_path / "r"), "--no-progress"],
                         capsys, toml)
    assert all(name in line for name in names), line
    assert not (tmp_path / "r").exists()


def test_a_valid_config_still_builds_and_a_config_may_freeze_the_weights(tmp_path):
    from cell.commands.train import build_config

    config = tmp_path / "ok.toml"
    config.write_text("seed = 4\n[ppo]\nlearning_rate = 0\nnum_envs = 8\nnorm_adv = true\n[env]\nbin_size = [5, 5, 5]\n")
    built = build_config(build_parser().parse_args(["train", "--config", str(config)]))
    assert built.ppo.learning_rate == 0.0 and isinstance(built.ppo.learning_rate, float)
    assert built.ppo.num_envs == 8 and built.ppo.norm_adv is True and built.seed == 4
    flagged = build_config(build_parser().parse_args(["train", "--config", str(config), "--learning-rate", "3e-4"]))
    assert flagged.ppo.learning_rate == 3e-4


# ----------------------------------------------------------------------------- 3. upper bounds


@pytest.mark.parametrize("argv, flag, allowed", [
    (["eval", "--policy", "bestfit", "--bin-scale", "100000"], "--bin-scale", "between 1 and 100"),
    (["bench", "env", "--bin-scale", "100000"], "--bin-scale", "between 1 and 100"),
    (["bench", "train", "--bin-scale", "100000"], "--bin-scale", "between 1 and 100"),
    (["eval", "--policy", "bestfit", "--bin-size", "40000", "40000", "10"], "--bin-size", "between 1 and 1000"),
    (["eval", "--policy", "bestfit", "--bin-size", "80", "52", "30", "--item-scale", "10000000000"],
     "--item-scale", "between 1 and 1000"),
    (["train", "--bin-size", "40000", "40000", "10", "--out", "{tmp}/r"], "--bin-size", "between 1 and 1000"),
    (["dataset", "--out", "{tmp}/d.npz", "--instances", "100000000", "--length", "100000000"],
     "--instances", "between 1 and 1000000"),
    (["dataset", "--out", "{tmp}/d.npz", "--length", "100000000"], "--length", "between 1 and 100000"),
    (["dataset", "--out", "{tmp}/d.npz", "--instances", "1000000", "--length", "100000"],
     "--instances 1000000 x --length 100000", "at most 20000000"),
    (["dataset", "--out", "{tmp}/d.npz", "--item-scale", "100000000000"], "--item-scale", "between 1 and 32767"),
])
def test_sizes_above_their_bound_are_refused_before_allocating(tmp_path, capsys, argv, flag, allowed):
    argv = [a.format(tmp=tmp_path) for a in argv]
    line = cli_rejection(argv, capsys, argv)
    assert flag in line and allowed in line, line
    assert list(tmp_path.iterdir()) == []


def test_the_bounds_admit_every_real_bin():
    parse = build_parser().parse_args
    assert parse(["eval", "--policy", "bestfit", "--bin-scale", "10"]).bin_scale == 10  # Bin-100
    assert parse(["eval", "--policy", "bestfit", "--bin-size", "80", "52", "30", "--item-scale", "3"]).bin_size == [
        80, 52, 30]
    assert parse(["bench", "env", "--bin-scale", "10"]).bin_scale == 10
    args = parse(["dataset", "--out", "x.npz", "--bin-size", "80", "52", "30", "--item-scale", "3", "--length", "300"])
    assert (args.instances, args.length) == (1000, 300)


# ----------------------------------------------------------------------------- 4. bench --seconds


@pytest.mark.parametrize("value", ["nan", "inf", "0", "-1", "1e9"])
def test_bench_seconds_must_be_positive_and_finite(capsys, value):
    line = cli_rejection(["bench", "env", f"--seconds={value}"], capsys, value)
    assert "--seconds" in line and value in line and "(0, 86400]" in line


# ----------------------------------------------------------------------------- 5. resume


EARLIER = b'{"episode": 0, "key": "abc", "seed": 0}\n'
NOT_RECORDS = ["[1, 2]", "null", "{}", '{"episode": 1, "seed": 1}', '{"key": 3}', '"key"', "7"]


def _resume_argv(command: str, out) -> list[str]:
    common = ["--out", str(out), "--policy", "bestfit", "--max-items", "1"]
    if command == "run":
        return ["run", *common]
    return ["sweep", *common, "--buffers", "0", "--episodes", "1", "--workers", "1"]


@pytest.mark.parametrize("command", ["run", "sweep"])
@pytest.mark.parametrize("bad", NOT_RECORDS)
def test_resume_from_a_line_that_is_not_a_record_is_one_line_and_keeps_the_file(tmp_path, capsys, command, bad):
    out = tmp_path / "out"
    out.mkdir()
    data = EARLIER + bad.encode() + b"\n" + EARLIER.replace(b"abc", b"def")
    (out / "episodes.jsonl").write_bytes(data)
    line = cli_rejection(_resume_argv(command, out), capsys, (command, bad))
    assert str(out / "episodes.jsonl") in line and "line 2" in line and "not an episode record" in line
    assert (out / "episodes.jsonl").read_bytes() == data and [p.name for p in out.iterdir()] == ["episodes.jsonl"]


def test_read_jsonl_names_the_line_of_bad_json_and_keeps_reading_good_files(tmp_path):
    path = tmp_path / "episodes.jsonl"
    path.write_bytes(EARLIER + b"\n" + b"{not json\n")
    with pytest.raises(InputError, match="line 3"):
        read_jsonl(path)
    path.write_bytes(EARLIER + b"\n" + EARLIER + b'{"key": "torn')  # a blank line and a torn tail: fine
    assert [r["key"] for r in read_jsonl(path)] == ["abc", "abc"]


# ----------------------------------------------------------------------------- 6. NaN weights


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_checkpoint_with_nan_or_inf_weights_is_refused_at_load(tmp_path, capsys, bad):
    torch.manual_seed(0)
    net = GOPTNetwork(NetworkConfig(embed_dim=32, n_blocks=1))
    with torch.no_grad():
        next(net.parameters()).view(-1)[3] = bad
    path = tmp_path / "diverged.safetensors"
    save_policy(path, net, {"env_steps": 1})
    with pytest.raises(InputError, match="NaN or infinite") as exc:
        load_policy_checkpoint(path)
    assert str(path) in str(exc.value)
    line = cli_rejection(["eval", "--policy", "gopt", "--checkpoint", str(path), "--instances", "1"], capsys)
    assert str(path) in line and "NaN or infinite" in line


# ----------------------------------------------------------------------------- 7. normalizations, warnings


def test_minus_zero_buffer_is_zero():
    (value,) = parse_buffers("-0")
    assert value == 0 and math.copysign(1, value) == 1 and f"{value:g}" == "0"
    assert [math.copysign(1, v) for v in parse_buffers("-0.0,0.7")] == [1, 1]
    with pytest.raises(InputError, match="twice"):
        parse_buffers("0,-0")


def test_workers_above_the_cores_are_capped_with_a_warning(capsys, monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    assert capped_workers(9, local=True) == 4
    assert capsys.readouterr().err.strip() == "gopt-cell sweep: warning: --workers 9 is more than the 4 cores; using 4"
    assert capped_workers(4, local=True) == 4 and capped_workers(9, local=False) == 9  # a Ray cluster: its cores
    assert capsys.readouterr().err == ""
    assert capped_workers(9, local=True, forced=True) == 9  # --oversubscribe: as given, still said
    assert "--oversubscribe" in capsys.readouterr().err


def test_sweep_runs_with_at_most_the_cores(tmp_path, capsys, monkeypatch):
    import cell.commands.sweep as sweep

    seen = {}

    def stop(jobs, cell_config, out, fn, workers, **kw):
        seen["workers"] = workers
        raise InputError("stop")

    monkeypatch.setattr(sweep, "run_jobs", stop)
    cores = os.cpu_count() or 1
    argv = ["sweep", "--out", str(tmp_path / "s"), "--policy", "bestfit", "--buffers", "0", "--episodes", "1",
            "--workers", str(cores + 3)]
    assert main(argv) == 2
    warning, error = capsys.readouterr().err.strip().splitlines()
    assert f"--workers {cores + 3}" in warning and f"using {cores}" in warning and error.endswith("stop")
    assert seen["workers"] == cores


@pytest.mark.parametrize("flags, warned", [
    (["--fps", "10"], "--fps"),
    (["--size", "320", "240", "--video-speed", "2"], "--size, --video-speed"),
    ([], None),
    (["--video", "--fps", "10"], None),
])
def test_run_warns_that_video_flags_do_nothing_without_video(tmp_path, capsys, monkeypatch, flags, warned):
    import cell.commands.run as run

    def stop(*args, **kwargs):
        raise InputError("stop")

    monkeypatch.setattr(run, "run_jobs", stop)
    assert main(["run", "--out", str(tmp_path / "r"), "--policy", "bestfit", *flags]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    if warned:
        assert lines[0] == f"gopt-cell run: warning: {warned} ignored without --video" and len(lines) == 2
    else:
        assert len(lines) == 1 and lines[0].endswith("stop")


def test_video_settings_default_when_no_flag_is_given():
    parse = build_parser().parse_args
    assert video_settings(parse(["video", "--out", "x.mp4"])) == VideoSettings()
    given = video_settings(parse(["video", "--out", "x.mp4", "--fps", "12", "--size", "320", "240"]))
    assert given == VideoSettings(fps=12, width=320, height=240)


# ----------------------------------------------------------------------------- 8. declared bounds


def _config(tmp_path, text: str | bytes):
    path = tmp_path / "cell.toml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return str(path)


@pytest.mark.parametrize("toml, key, value, allowed", [
    ("[physics]\niterations = -1\n", "physics.iterations", "-1", "an integer in [1, 1000]"),
    ("[physics]\niterations = 0\n", "physics.iterations", "0", "an integer in [1, 1000]"),
    ("[physics]\nsleep_tolerance = -1\n", "physics.sleep_tolerance", "-1", "a finite number in (0, 1]"),
    ("[perception.measure]\nmin_face_px = -200\n", "perception.measure.min_face_px", "-200", "an integer in [1, 1000000]"),
    ("[episode]\nsupport_erosion_cells = 1000\n", "episode.support_erosion_cells", "1000", "an integer in [0, 10]"),
    ("[episode]\nseed = -1\n", "episode.seed", "-1", "a non-negative integer in [0, 4294967295]"),
    ("[bins.source]\nwall_thickness = 1\n", "bins.source.wall_thickness", "1", "a finite number in [0.002, 0.05]"),
    ("[cameras.station]\nfovy_deg = nan\n", "cameras.station.fovy_deg", "nan", "a finite number in [1, 150]"),
    ("[physics]\ncondim = 1\n", "physics.condim", "1", "one of 3, 4, 6"),
    ("[physics]\ncontact_solref = [-0.02, 1]\n", "physics.contact_solref", "(-0.02, 1.0)",
     "a list of 2 entries, each a finite number in (0, 10]"),
])
@pytest.mark.parametrize("command", ["run", "sweep", "video", "bench episode"])
def test_a_config_value_outside_its_declared_bounds_is_one_line_naming_key_value_and_range(
    tmp_path, capsys, toml, key, value, allowed, command
):
    out = tmp_path / "out"
    argv = {"run": ["run", "--out", str(out)], "video": ["video", "--out", str(out / "v.mp4")],
            "sweep": ["sweep", "--out", str(out), "--buffers", "0", "--episodes", "1"],
            "bench episode": ["bench", "episode"]}[command]
    line = cli_rejection([*argv, "--policy", "bestfit", "--config", _config(tmp_path, toml)], capsys, (command, toml))
    assert f"{key} must be {allowed}, got {value}" in line, line
    assert not out.exists()


def test_a_seed_is_checked_alike_as_a_flag_and_in_a_config_file(tmp_path, capsys):
    flag = cli_rejection(["run", "--out", str(tmp_path / "r"), "--seed", "-1"], capsys)
    file = cli_rejection(["run", "--out", str(tmp_path / "r"), "--config", _config(tmp_path, "[episode]\nseed = -1\n")],
                         capsys)
    assert "seed must be a non-negative integer in [0, 4294967295], got -1" in flag
    assert "seed must be a non-negative integer in [0, 4294967295], got -1" in file
    huge = cli_rejection(["train", "--out", str(tmp_path / "t"), "--seed", str(2**64)], capsys)  # torch: < 2**64
    assert "--seed" in huge and str(2**64) in huge
    assert list(tmp_path.iterdir()) == [tmp_path / "cell.toml"]


@pytest.mark.parametrize("flags, names", [
    (["--num-envs", "0"], ["ppo.num_envs", "[1, 4096]", "got 0"]),
    (["--total-steps", "0"], ["ppo.total_steps", "got 0"]),
    (["--clip-coef", "nan"], ["ppo.clip_coef", "nan"]),
    (["--eval-instances", "-1"], ["--eval-instances", "[0, 1000000]", "got -1"]),
    (["--checkpoint-every", "0"], ["--checkpoint-every", "got 0"]),
    (["--threads", "0"], ["--threads", "[1, 1024]"]),
])
def test_training_flags_outside_their_bounds_are_one_line(tmp_path, capsys, no_training, flags, names):
    line = cli_rejection(["train", "--out", str(tmp_path / "r"), "--no-progress", *flags], capsys, flags)
    assert all(name in line for name in names), line
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("toml, names", [
    ("[env]\nbin_size = [0, 10, 10]\n", ["env.bin_size", "each an integer in [1, 1000]"]),
    ("[env]\nbin_size = 5\n", ["env.bin_size", "a list of 3 entries"]),
    ('[env]\nnormalization = "x"\n', ["env.normalization", "one of 'per_axis', 'max_dim'"]),
    ("[network]\nembed_dim = 100000\n", ["network.embed_dim", "[1, 1024]"]),
    ("[ppo]\nrollout_chunks = 9\nnum_envs = 8\n", ["ppo.rollout_chunks 9", "8 envs"]),
    ("seed = 99999999999999999999\n", ["seed must be a non-negative integer"]),
])
def test_training_config_values_outside_their_bounds_are_one_line(tmp_path, capsys, no_training, toml, names):
    line = cli_rejection(["train", "--config", _config(tmp_path, toml), "--out", str(tmp_path / "r"), "--no-progress"],
                         capsys, toml)
    assert all(name in line for name in names), line
    assert not (tmp_path / "r").exists()


def test_a_pile_past_the_box_cap_is_refused_when_the_config_loads(tmp_path, capsys):
    from cell.config import MAX_PILE_BOXES, CellConfig

    toml = '[suction]\ncup_diameter = 0.03\n[pile]\ncatalog = "rs_grid"\nmin_boxes = 1\nfill_ratio = FILL\n'
    assert CellConfig.from_toml(_config(tmp_path, toml.replace("FILL", "1.0")))  # ~147 boxes: fine
    line = cli_rejection(["run", "--out", str(tmp_path / "r"), "--config", _config(tmp_path, toml.replace("FILL", "2"))],
                         capsys)
    assert "pile.fill_ratio 2 takes about 293 boxes of catalog rs_grid" in line and f"the {MAX_PILE_BOXES}" in line


@pytest.mark.parametrize("command", [
    ["run", "--out", "{tmp}/r"], ["sweep", "--out", "{tmp}/r", "--buffers", "0", "--episodes", "1"],
    ["video", "--out", "{tmp}/r/v.mp4"], ["train", "--out", "{tmp}/r"], ["scene", "--out", "{tmp}/r"],
])
def test_a_config_that_is_not_utf8_is_one_line(tmp_path, capsys, command):
    config = _config(tmp_path, b"[episode]\nnoise = \"\xe9\xff\"\n")
    argv = [a.format(tmp=tmp_path) for a in command]
    line = cli_rejection([*argv, "--config", config], capsys, command)
    assert line.endswith(f"config {config} is not UTF-8 text")
    assert not (tmp_path / "r").exists()


def test_the_bounds_checker_names_the_key_and_stores_canonical_values():
    from dataclasses import dataclass

    from policy.bounds import FieldError, check_fields, one_of, within

    @dataclass(frozen=True)
    class Section:
        count: int = within(3, "[1, 10]")
        share: float = within(0.5, "(0, 1]")
        size: tuple[float, float] = within((1.0, 2.0), "(0, 3]")
        mode: str = one_of("a", ("a", "b"))
        flag: bool = True

        def __post_init__(self):
            check_fields(self, "sec")

    made = Section(share=1, size=[1, 3])
    assert made.share == 1.0 and isinstance(made.share, float) and made.size == (1.0, 3.0)
    for kwargs, message in [
        ({"count": 0}, "sec.count must be an integer in [1, 10], got 0"),
        ({"count": 2.0}, "sec.count must be an integer in [1, 10], got 2.0"),
        ({"count": True}, "sec.count must be an integer in [1, 10], got True"),
        ({"share": math.inf}, "sec.share must be a finite number in (0, 1], got inf"),
        ({"size": (1.0,)}, "sec.size must be a list of 2 entries, each a finite number in (0, 3], got (1.0,)"),
        ({"mode": "c"}, "sec.mode must be one of 'a', 'b', got 'c'"),
        ({"flag": 1}, "sec.flag must be true or false, got 1"),
    ]:
        with pytest.raises(FieldError) as exc:
            Section(**kwargs)
        assert str(exc.value) == message and exc.value.at("cell.sec").args[0] == "cell." + message


NOT_YET_BOUNDED = {"episode.buffer_cm"}  # hand-checked in EpisodeConfig, messages pinned


def test_every_numeric_config_field_declares_its_range():
    """The cell's, the training's and the run's: each int or float field (or tuple of them) carries
    `within` or `one_of`, so nothing numeric is taken unchecked from a file or a flag."""
    import dataclasses
    import typing

    from cell.config import CellConfig
    from policy.ppo import TrainConfig
    from policy.training import RunOptions

    def numeric(hint) -> bool:
        args = [a for a in typing.get_args(hint) if a is not type(None) and a is not Ellipsis]
        return hint in (int, float) or any(numeric(a) for a in args)

    def unbounded(obj, prefix: str) -> list[str]:
        hints, found = typing.get_type_hints(type(obj)), []
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                found += unbounded(value, f"{prefix}{f.name}.")
            elif numeric(hints[f.name]) and not ({"bound", "choices"} & set(f.metadata)):
                found.append(prefix + f.name)
        return found

    missing = unbounded(CellConfig(), "") + unbounded(TrainConfig(), "") + unbounded(RunOptions(out_dir="x"), "run.")
    assert [k for k in missing if k not in NOT_YET_BOUNDED] == []


# ----------------------------------------------------------------------------- 9. partial files


def _dead_pid() -> int:
    import subprocess
    import sys

    child = subprocess.Popen([sys.executable, "-c", ""])
    child.wait()
    return child.pid


def test_a_new_video_removes_the_partial_files_of_killed_runs_and_says_so(tmp_path, capsys):
    stale = tmp_path / f".episode_seed0.{_dead_pid()}-0123abcd.partial.mp4"
    live = tmp_path / f".episode_seed1.{os.getpid()}-0123abcd.partial.mp4"  # a run still writing it
    other = tmp_path / ".notes.partial.txt"
    for path in (stale, live, other):
        path.write_bytes(b"half a video")
    from cell.video import VideoWriter

    VideoWriter(tmp_path / "episode_seed2.mp4", VideoSettings()).close(ok=False)
    assert not stale.exists() and live.exists() and other.exists()
    assert capsys.readouterr().err.strip() == f"gopt-cell: removed {stale}, the partial video of a run that was killed"


@pytest.mark.parametrize("exists", [False, True])
def test_a_failed_video_leaves_no_folder_it_made(tmp_path, capsys, monkeypatch, exists):
    import cell.episode

    def fail(*args, **kwargs):
        raise InputError("stop")

    monkeypatch.setattr(cell.episode, "run_episode", fail)
    if exists:
        (tmp_path / "new").mkdir()
    line = cli_rejection(["video", "--out", str(tmp_path / "new" / "deeper" / "v.mp4"), "--policy", "bestfit"], capsys)
    assert line.endswith("stop")
    assert [p.name for p in tmp_path.iterdir()] == (["new"] if exists else [])
    assert not (tmp_path / "new" / "deeper").exists()


# ----------------------------------------------------------------------------- 10. physics health


def test_physics_warnings_count_mujocos_warnings_by_kind_and_name_an_instability():
    from types import SimpleNamespace

    import mujoco

    from cell.scene.truth import instability
    from cell.sim import Cell

    model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size=".1"/></body></worldbody></mujoco>')
    cell = SimpleNamespace(data=mujoco.MjData(model))
    assert Cell.physics_warnings(cell) == {}
    cell.data.qvel[0] = math.nan  # MuJoCo warns and resets the simulation
    mujoco.mj_step(model, cell.data)
    warnings = Cell.physics_warnings(cell)
    assert warnings == {"badqvel": 1}
    assert instability(warnings) == "physics went unstable (badqvel x1): MuJoCo reset the simulation"
    assert instability({"contactfull": 4}) == ""


def test_sweep_rows_total_the_physics_warnings_and_old_records_count_none():
    from cell.records import EpisodeRecord
    from cell.sweep_report import markdown_table, sweep_rows

    def record(seed, **extra):
        return EpisodeRecord(episode=seed, seed=seed, policy="bestfit", buffer_cm=0.7, noise="none", success=True,
                             **extra).to_dict()

    old = record(0)
    del old["physics_warnings"]  # written before the field
    rows = sweep_rows([old, record(1, physics_warnings={"contactfull": 2, "badqacc": 1}), record(2)])
    assert len(rows) == 1 and rows[0]["physics_warnings"] == 3
    header, _, line = markdown_table(rows, [old]).splitlines()
    assert header.split(" | ")[11] == "physics warnings" and line.split(" | ")[11] == "3"
    assert record(3)["physics_warnings"] == {}


# ----------------------------------------------------------------------------- 11. counts, GL, runs that all crashed


@pytest.mark.parametrize("argv, flag", [
    (["bench", "episode", "--episodes", "0"], "--episodes"),
    (["bench", "episode", "--episodes", "-2"], "--episodes"),
    (["bench", "episode", "--max-items", "0"], "--max-items"),
    (["bench", "train", "--num-envs", "0"], "--num-envs"),  # a subject that does not use it
    (["bench", "cell", "--bin-scale", "0"], "--bin-scale"),
    (["run", "--out", "{tmp}/r", "--episodes", "0"], "--episodes"),
    (["run", "--out", "{tmp}/r", "--max-items", "0"], "--max-items"),
    (["run", "--out", "{tmp}/r", "--fps", "0"], "--fps"),  # without --video too
    (["run", "--out", "{tmp}/r", "--video", "--size", "0", "0"], "--size"),
    (["run", "--out", "{tmp}/r", "--video", "--video-speed", "-1"], "--video-speed"),
    (["sweep", "--out", "{tmp}/r", "--buffers", "0", "--episodes", "0"], "--episodes"),
    (["sweep", "--out", "{tmp}/r", "--buffers", "0", "--episodes", "1", "--workers", "0"], "--workers"),
    (["sweep", "--out", "{tmp}/r", "--buffers", "0", "--episodes", "1", "--max-items", "-1"], "--max-items"),
    (["video", "--out", "{tmp}/r/v.mp4", "--max-items", "0"], "--max-items"),
    (["video", "--out", "{tmp}/r/v.mp4", "--fps", "0"], "--fps"),
    (["eval", "--policy", "bestfit", "--instances", "0"], "instances"),
    (["dataset", "--out", "{tmp}/r/d.npz", "--instances", "0"], "instances"),
    (["dataset", "--out", "{tmp}/r/d.npz", "--bin-size", "0", "10", "10"], "bin size"),
    (["train", "--out", "{tmp}/r", "--num-steps", "0"], "num_steps"),
])
def test_a_count_of_zero_or_below_is_one_line_and_runs_nothing(tmp_path, capsys, monkeypatch, no_training, argv, flag):
    import cell.episode
    import cell.sweep

    def refuse(*args, **kwargs):
        raise AssertionError("work started")

    monkeypatch.setattr(cell.episode, "run_episode", refuse)
    monkeypatch.setattr(cell.sweep, "_local", refuse)
    argv = [a.format(tmp=tmp_path) for a in argv]
    if argv[0] in ("run", "sweep", "video"):
        argv += ["--policy", "bestfit"]
    line = cli_rejection(argv, capsys, argv)
    assert flag in line, line
    assert list(tmp_path.iterdir()) == []


def test_max_items_zero_still_means_no_cap_in_a_config_file():
    from cell.episode_config import EpisodeConfig

    assert EpisodeConfig(max_items=0).max_items == 0
    with pytest.raises(InputError, match=r"episode.max_items must be an integer in \[0, 100000\], got -1"):
        EpisodeConfig(max_items=-1)


def test_the_cli_picks_egl_where_no_backend_is_set_and_there_is_no_display():
    from cell.cli import choose_gl_backend

    env: dict[str, str] = {}
    assert choose_gl_backend(env, "linux") == "egl" and env == {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    env = {"PYOPENGL_PLATFORM": "osmesa"}
    assert choose_gl_backend(env, "linux") == "osmesa" and env["MUJOCO_GL"] == "osmesa"
    for kept in ({"MUJOCO_GL": "glfw"}, {"DISPLAY": ":0"}, {"WAYLAND_DISPLAY": "wayland-0"}):
        env = dict(kept)
        assert choose_gl_backend(env, "linux") is None and env == kept
    assert choose_gl_backend({}, "darwin") is None


def test_the_cli_sizes_numpys_blas_pool_before_numpy_is_imported():
    import subprocess

    from cell.cli import one_blas_thread

    env: dict[str, str] = {}
    one_blas_thread(env)
    assert env == {"OPENBLAS_NUM_THREADS": "1"}
    env = {"OPENBLAS_NUM_THREADS": "4"}
    one_blas_thread(env)
    assert env == {"OPENBLAS_NUM_THREADS": "4"}
    # OpenBLAS reads the variable once, when numpy loads: the CLI's module must not import it
    probe = "import sys, cell.cli; print('numpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.strip() == "False"


def _headless_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")}
    return {**env, "OMP_NUM_THREADS": "1", **extra}


def _cli(args: list[str], env: dict[str, str], cwd):
    import subprocess

    return subprocess.run([sys.executable, "-m", "cell", *args], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the off-screen back-ends are Linux's")
def test_a_rendering_command_without_mujoco_gl_on_a_headless_machine_renders(tmp_path):
    import json

    done = _cli(["run", "--policy", "bestfit", "--noise", "none", "--max-items", "1", "--out", str(tmp_path / "r"),
                 "--json"], _headless_env(), tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    (record,) = read_jsonl(tmp_path / "r" / "episodes.jsonl")
    assert record["error"] is None and record["items_packed"] == 1, record["error"]
    assert json.loads(done.stdout.splitlines()[-1])["errors"] == 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="GLFW without a display fails on Linux")
@pytest.mark.parametrize("backend", ["glfw", "bogus"])
def test_a_backend_that_cannot_render_here_is_one_line_saying_what_to_set(tmp_path, backend):
    done = _cli(["video", "--policy", "bestfit", "--out", str(tmp_path / "r" / "v.mp4")],
                _headless_env(MUJOCO_GL=backend), tmp_path)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert "MUJOCO_GL=egl" in lines[0] and ("cannot render" in lines[0] or backend in lines[0]), lines[0]
    assert not (tmp_path / "r").exists()


def _crashing(monkeypatch, crash_seeds):
    """run_episode raises for `crash_seeds`; other seeds get a plain successful record."""
    import cell.episode
    from cell.records import EpisodeRecord

    def episode(cell_config, cfg, **kwargs):
        if cfg.seed in crash_seeds:
            raise RuntimeError(f"no GL context for seed {cfg.seed}")
        return EpisodeRecord(episode=0, seed=cfg.seed, policy=cfg.policy, buffer_cm=cfg.buffer_cm, noise=cfg.noise,
                             success=True, items_packed=1)

    monkeypatch.setattr(cell.episode, "run_episode", episode)


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_run_and_sweep_exit_1_when_every_episode_ended_in_error(tmp_path, capsys, monkeypatch, command):
    _crashing(monkeypatch, {0, 1})
    out = tmp_path / "out"
    argv = [command, "--out", str(out), "--policy", "bestfit", "--episodes", "2", "--json"]
    argv += ["--buffers", "0", "--workers", "1"] if command == "sweep" else []
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"gopt-cell {command}: error: every episode (2) ended in error; "
                              "the first: RuntimeError: no GL context for seed 0"), err
    assert [r["error"] is not None for r in read_jsonl(out / "episodes.jsonl")] == [True, True]  # recorded all the same
    if command == "sweep":
        assert (out / "sweep.csv").exists() and (out / "sweep.md").exists()


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_run_and_sweep_exit_0_when_some_episode_ran(tmp_path, capsys, monkeypatch, command):
    _crashing(monkeypatch, {0})
    argv = [command, "--out", str(tmp_path / "out"), "--policy", "bestfit", "--episodes", "2"]
    argv += ["--buffers", "0", "--workers", "1"] if command == "sweep" else []
    assert main(argv) == 0
    assert "every episode" not in capsys.readouterr().err
