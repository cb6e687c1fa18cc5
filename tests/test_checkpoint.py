"""Checkpoints: bit-exact save/load and resume, the policy adapter, and bad files -> InputError / exit 2."""

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch

from cell.cli import build_parser, main
from cell.commands.train import build_config, run_options
from policy.checkpoint import load_policy_checkpoint, read_train_state, restore_train_state, save_policy, save_train_state
from policy.errors import InputError
from policy.gopt_agent import GOPTPolicy, load_policy
from policy.network import GOPTNetwork, NetworkConfig
from policy.observation import build_observation
from policy.ppo import PPOTrainer, batch_to_device
from policy.training import RunOptions, TrainingRun
from test_network import synthetic_batch
from test_ppo import one_thread, tiny_config  # noqa: F401 (one_thread: autouse fixture)
from cli_helpers import rejection_line


def weights_equal(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.fixture
def policy_file(tmp_path):
    torch.manual_seed(0)
    net = GOPTNetwork()
    path = tmp_path / "p.safetensors"
    save_policy(path, net, {"env_steps": 123, "env": {"normalization": "per_axis"}})
    return net, path


def test_policy_checkpoint_round_trips_bit_exactly(policy_file):
    net, path = policy_file
    loaded, meta = load_policy_checkpoint(path)
    assert weights_equal(net, loaded)
    assert meta["env_steps"] == 123 and meta["network"]["embed_dim"] == 128
    assert not any(p.name.endswith(".tmp") for p in path.parent.iterdir())


def test_resume_continues_bit_exactly(tmp_path):
    """k updates, save, m more in a fresh trainer == k + m updates in one go."""
    config = tiny_config(seed=3, num_envs=8, num_steps=4, minibatch_size=16)
    straight = PPOTrainer(config)
    for _ in range(3):
        straight.iterate()
    save_train_state(tmp_path / "s.safetensors", straight, {})
    for _ in range(2):
        straight.iterate()
    resumed = PPOTrainer(config)
    state, tensors = read_train_state(tmp_path / "s.safetensors")
    restore_train_state(resumed, state, tensors, tmp_path / "s.safetensors")
    assert resumed.global_step == 3 * 32
    for _ in range(2):
        resumed.iterate()
    assert weights_equal(straight.net, resumed.net)
    assert resumed.global_step == straight.global_step
    for k in straight.obs:
        assert np.array_equal(straight.obs[k], resumed.obs[k])


def test_a_state_from_another_device_resumes_with_a_reseeded_sampler(tmp_path):
    """A GPU run's state (its 16-byte CUDA generator) resumes on this CPU: weights, Adam,
    envs and step count carry over, the sampler is reseeded from seed + step, so two such
    resumes agree with each other, and the restore says so. A state with the device
    unrecorded (written before it was) but a CPU generator resumes bit-exactly."""
    config = tiny_config(seed=3, num_envs=8, num_steps=4, minibatch_size=16)
    trainer = PPOTrainer(config)
    for _ in range(2):
        trainer.iterate()
    save_train_state(tmp_path / "s.safetensors", trainer, {})
    state, tensors = read_train_state(tmp_path / "s.safetensors")
    assert state["device"] == "cpu"
    gpu_state = {**state, "device": "cuda"}
    gpu_tensors = {**tensors, "rng.torch": torch.zeros(16, dtype=torch.uint8)}
    runs = []
    for _ in range(2):
        resumed = PPOTrainer(config)
        note = restore_train_state(resumed, gpu_state, gpu_tensors, tmp_path / "s.safetensors")
        assert "saved on cuda and resumes on cpu" in note
        assert weights_equal(resumed.net, trainer.net) and resumed.global_step == trainer.global_step
        resumed.iterate()
        runs.append(resumed)
    assert weights_equal(runs[0].net, runs[1].net)
    unrecorded = {k: v for k, v in state.items() if k != "device"}
    old = PPOTrainer(config)
    assert restore_train_state(old, unrecorded, tensors, tmp_path / "s.safetensors") is None
    old.iterate()
    trainer.iterate()
    assert weights_equal(old.net, trainer.net)


def test_training_run_resumes_after_stop(tmp_path):
    """The CLI-level run: 2 checkpointed segments give the same weights as one run."""
    def options(out):
        return RunOptions(out_dir=out, eval_every=0, checkpoint_every=128, log_every=64, progress=False)

    config = tiny_config(seed=4, num_envs=8, num_steps=4, minibatch_size=16)
    one = TrainingRun(replace(config, ppo=replace(config.ppo, total_steps=256)), options(tmp_path / "one"))
    one.run()
    TrainingRun(replace(config, ppo=replace(config.ppo, total_steps=128)), options(tmp_path / "two")).run()
    again = TrainingRun(config, replace(options(tmp_path / "two"), total_steps=256), resume=True)
    assert again.trainer.global_step == 128
    again.run()
    assert weights_equal(one.trainer.net, again.trainer.net)
    rows = (tmp_path / "two" / "train.csv").read_text().splitlines()
    assert len(rows) == 1 + 256 // 64  # header + one row per log interval, none duplicated
    assert (tmp_path / "two" / "curve.png").stat().st_size > 0


def test_adapter_picks_the_argmax_feasible_action(policy_file):
    net, path = policy_file
    policy = load_policy(path)
    hm = np.zeros((10, 10), np.int32)
    hm[:4, :6] = 3
    hm[6:, 2:] = 5
    obs = build_observation(hm, (10, 10, 10), (3, 2, 2))
    action = policy.select(obs)
    n_total = obs.action_mask.shape[1]
    assert obs.action_mask[action // n_total, action % n_total]
    batch = {k: v[None] for k, v in {"ems": obs.ems, "ems_mask": obs.ems_mask, "item": obs.item,
                                     "action_mask": obs.action_mask}.items()}
    batch["n_ems"] = np.array([obs.n_ems])
    with torch.inference_mode():
        logits, _ = net.eval()(**batch_to_device(batch, torch.device("cpu")))
    n = logits.shape[2]
    local = int(logits.flatten().argmax())
    assert action == (local // n) * n_total + local % n


def test_policy_is_loaded_once_per_version_of_its_files(policy_file):
    net, path = policy_file
    first = load_policy(path)
    assert load_policy(path) is first  # the cell's next episode reuses it
    torch.manual_seed(1)
    other = GOPTNetwork()
    save_policy(path, other, {"env_steps": 456, "env": {"normalization": "per_axis"}})
    again = load_policy(path)
    assert again is not first and weights_equal(other, again.net)


def test_adapter_rejects_unknown_normalization():
    with pytest.raises(InputError):
        GOPTPolicy(GOPTNetwork(), "log")


def bad_checkpoints(tmp_path, policy_file):
    net, path = policy_file
    cases = {}
    cases["missing"] = tmp_path / "nope.safetensors"
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    shutil.copy(path.with_suffix(".json"), truncated.with_suffix(".json"))
    cases["truncated"] = truncated
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x00" * 64)
    shutil.copy(path.with_suffix(".json"), garbage.with_suffix(".json"))
    cases["garbage"] = garbage
    shapes = tmp_path / "shapes.safetensors"
    save_policy(shapes, GOPTNetwork(NetworkConfig(embed_dim=64)), {})
    meta = json.loads(shapes.with_suffix(".json").read_text())
    meta["network"]["embed_dim"] = 128  # config says 128, weights are 64 wide
    shapes.with_suffix(".json").write_text(json.dumps(meta))
    cases["wrong shapes"] = shapes
    fmt = tmp_path / "format.safetensors"
    shutil.copy(path, fmt)
    fmt.with_suffix(".json").write_text(json.dumps({"format": "something else"}))
    cases["wrong format"] = fmt
    pickle = tmp_path / "model.pt"
    torch.save(net.state_dict(), pickle)
    cases["pickle"] = pickle
    return cases


def test_bad_policy_checkpoints_raise_input_error(tmp_path, policy_file):
    for name, path in bad_checkpoints(tmp_path, policy_file).items():
        with pytest.raises(InputError):
            load_policy(path)


def test_bad_training_state_exits_2_with_one_line(tmp_path, policy_file, capsys):
    _, path = policy_file
    for name, content in {"truncated": path.read_bytes()[:1000], "policy file": path.read_bytes()}.items():
        out = tmp_path / name.replace(" ", "_")
        out.mkdir()
        (out / "state.safetensors").write_bytes(content)
        rc = main(["train", "--out", str(out), "--total-steps", "64", "--no-progress"])
        rejection_line(rc, capsys.readouterr().err, name)


def test_resume_flag_without_a_run_exits_2(tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "empty"), "--resume", "--no-progress"]) == 2
    assert "no training state" in capsys.readouterr().err


def test_bad_policy_checkpoints_exit_2_with_one_line_via_eval(tmp_path, policy_file, capsys):
    for name, path in bad_checkpoints(tmp_path, policy_file).items():
        rc = main(["eval", "--policy", "gopt", "--checkpoint", str(path), "--instances", "1"])
        rejection_line(rc, capsys.readouterr().err, name)


TINY_TOML = (
    "seed = 5\n[ppo]\nnum_envs = 8\nnum_steps = 4\nminibatch_size = 16\n"
    "[env]\nbin_size = [5, 5, 5]\n[network]\nembed_dim = 32\nn_blocks = 1\n"
)
# lr 0 keeps the weights as they started; only a config file may say so (--learning-rate must be above 0)
FROZEN_TOML = TINY_TOML.replace("[ppo]\n", "[ppo]\nlearning_rate = 0\n")


def test_train_cli_with_config_file_writes_run_and_best(tmp_path, capsys):
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_TOML)
    out = tmp_path / "run"
    rc = main(["train", "--config", str(config), "--out", str(out), "--total-steps", "64", "--eval-every", "32",
               "--eval-instances", "4", "--checkpoint-every", "32", "--learning-rate", "1e-3", "--no-progress", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["env_steps"] == 64
    best = json.loads((out / "best.json").read_text())
    assert best["config"]["ppo"]["learning_rate"] == 1e-3 and best["config"]["env"]["bin_size"] == [5, 5, 5]
    assert 0 < best["eval"]["uti"] <= 1 and best["eval"]["instances"] == 4
    net, _ = load_policy_checkpoint(out / "best.safetensors")
    assert net.config.embed_dim == 32


def test_resume_keeps_the_runs_lr_schedule_unless_total_steps_or_learning_rate_is_given(tmp_path, capsys):
    """A resumed run keeps the lr horizon and peak it was started with; --total-steps and
    --learning-rate move them. (The preset's 40 M used to replace the horizon of a run
    resumed without the flag.) It says where it resumes and which flags it ignores."""
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_TOML)
    out = tmp_path / "run"
    argv = ["train", "--config", str(config), "--out", str(out), "--eval-every", "0", "--checkpoint-every", "32",
            "--no-progress"]
    assert main([*argv, "--total-steps", "32", "--learning-rate", "3e-4"]) == 0

    def resumed(*flags):
        args = build_parser().parse_args([*argv, *flags])
        training = TrainingRun(build_config(args), run_options(args), resume=True)
        return training.config.ppo.total_steps, training.config.ppo.learning_rate, training.notes

    assert resumed()[:2] == (32, 3e-4)
    assert resumed("--total-steps", "64")[:2] == (64, 3e-4)
    *schedule, notes = resumed("--total-steps", "64", "--learning-rate", "1e-5")
    assert schedule == [64, 1e-5]
    assert f"resuming {out} at 32 env steps: lr 5e-06, decaying linearly to 0 at 64" in notes
    capsys.readouterr()
    assert main([*argv, "--num-envs", "4", "--seed", "3"]) == 0  # the CLI path: nothing left to train
    err = capsys.readouterr().err
    assert "32 env steps, its horizon: nothing left to train" in err
    assert "--config, --seed, --num-envs: ignored, a resumed run keeps its saved config" in err
    state, _ = read_train_state(out / "state.safetensors")
    assert state["config"]["ppo"]["total_steps"] == 32 and state["global_step"] == 32


def test_train_init_from_starts_with_the_checkpoint_weights(tmp_path, capsys):
    """--init-from: the new run's first weights are the checkpoint's; its records say where
    they came from (also after a resume); a checkpoint of another shape exits 2."""
    config = tmp_path / "tiny.toml"
    config.write_text(FROZEN_TOML)
    torch.manual_seed(9)
    start = GOPTNetwork(NetworkConfig(embed_dim=32, n_blocks=1))
    save_policy(tmp_path / "start.safetensors", start, {"env_steps": 777})
    out = tmp_path / "run"
    args = ["train", "--config", str(config), "--out", str(out), "--eval-every", "0", "--checkpoint-every", "32",
            "--no-progress", "--init-from", str(tmp_path / "start.safetensors")]
    assert main([*args, "--total-steps", "32"]) == 0
    trained, meta = load_policy_checkpoint(out / "latest.safetensors")
    assert weights_equal(start, trained)  # lr 0: the weights are still the checkpoint's
    assert meta["init_from"]["env_steps"] == 777
    capsys.readouterr()
    assert main([*args, "--total-steps", "64"]) == 0  # resumes; the state keeps the provenance
    assert "--init-from" in capsys.readouterr().err  # and says the flag did nothing this time
    _, meta = load_policy_checkpoint(out / "latest.safetensors")
    assert meta["env_steps"] == 64 and meta["init_from"]["env_steps"] == 777
    save_policy(tmp_path / "wide.safetensors", GOPTNetwork(NetworkConfig(embed_dim=64, n_blocks=1)), {})
    rc = main(["train", "--config", str(config), "--out", str(tmp_path / "other"), "--total-steps", "32",
               "--no-progress", "--init-from", str(tmp_path / "wide.safetensors")])
    rejection_line(rc, capsys.readouterr().err, "init-from shape")


def test_train_init_from_widens_a_narrower_checkpoint(tmp_path, capsys):
    """--init-from a checkpoint with narrower transformer MLPs: the run starts from the
    same function (lr 0 keeps it); the other way round exits 2; a run whose config does not
    say takes the checkpoint's network."""
    wide_toml = tmp_path / "wide.toml"
    wide_toml.write_text(FROZEN_TOML + "ffn_expansion = 2\n")
    torch.manual_seed(9)
    start = GOPTNetwork(NetworkConfig(embed_dim=32, n_blocks=1)).eval()
    save_policy(tmp_path / "start.safetensors", start, {"env_steps": 777})
    out = tmp_path / "run"
    assert main(["train", "--config", str(wide_toml), "--out", str(out), "--eval-every", "0", "--checkpoint-every", "32",
                 "--no-progress", "--total-steps", "32",
                 "--init-from", str(tmp_path / "start.safetensors")]) == 0
    trained, meta = load_policy_checkpoint(out / "latest.safetensors")
    assert trained.config.ffn_expansion == 2 and meta["init_from"]["env_steps"] == 777
    x = synthetic_batch(b=3, n=7)
    with torch.inference_mode():
        for got, want in zip(trained(*x), start(*x)):
            torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    narrow_toml = tmp_path / "narrow.toml"
    narrow_toml.write_text(TINY_TOML + "ffn_expansion = 1\n")
    capsys.readouterr()
    rc = main(["train", "--config", str(narrow_toml), "--out", str(tmp_path / "other"), "--total-steps", "32",
               "--no-progress", "--init-from", str(out / "latest.safetensors")])
    rejection_line(rc, capsys.readouterr().err, "init-from, wider")
    # a config that leaves the network's width unsaid takes the checkpoint's
    tiny_toml = tmp_path / "tiny.toml"
    tiny_toml.write_text(TINY_TOML)
    assert main(["train", "--config", str(tiny_toml), "--out", str(tmp_path / "same"), "--total-steps", "32",
                 "--eval-every", "0", "--no-progress", "--init-from", str(out / "latest.safetensors")]) == 0
    assert load_policy_checkpoint(tmp_path / "same" / "latest.safetensors")[0].config.ffn_expansion == 2


def test_train_cli_rejects_bad_config(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ppo]\nnot_a_field = 1\n")
    assert main(["train", "--config", str(bad), "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    assert "not_a_field" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("network", ['transformer = "xyz"', "ffn_expansion = 0", "embed_dim = 100\nn_heads = 3",
                                     'init = "zeros"'])
def test_train_cli_rejects_an_impossible_network(tmp_path, capsys, network):
    bad = tmp_path / "bad.toml"
    bad.write_text(f"[network]\n{network}\n")
    rc = main(["train", "--config", str(bad), "--out", str(tmp_path / "r"), "--no-progress"])
    assert "invalid training config" in rejection_line(rc, capsys.readouterr().err, network)
    assert not (tmp_path / "r").exists()


def test_device_auto_is_this_machine_and_a_missing_gpu_is_one_line(tmp_path, capsys, monkeypatch):
    from policy.ppo import resolve_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    for argv in (["train", "--out", str(tmp_path / "r"), "--device", "cuda", "--no-progress"],
                 ["bench", "train", "--device", "cuda", "--seconds", "0.01"]):
        assert "no CUDA device" in rejection_line(main(argv), capsys.readouterr().err, argv)
    assert not (tmp_path / "r").exists()
