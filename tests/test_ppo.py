"""PPO: GAE by hand, minibatch partition, action indexing, and a learning run that must beat random."""

import numpy as np
import pytest
import torch

from policy.benchmark import random_feasible_actions
from policy.env import BatchedPackingEnv
from policy.network import NetworkConfig
from policy.observation import reindex_action
import policy.ppo as ppo_module
from cli_helpers import rejection_line
from policy.ppo import EnvConfig, PPOConfig, PPOTrainer, TrainConfig, gae, greedy_evaluate

TINY_TYPES = ((2, 3, 1), (3, 2, 2), (1, 2, 3), (2, 2, 2), (3, 3, 1), (1, 4, 2))


@pytest.fixture(autouse=True)
def one_thread():
    """Small networks train fastest on one thread; two contend with the machine's other jobs."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny_config(seed: int = 1, **ppo) -> TrainConfig:
    settings = dict(num_envs=32, num_steps=8, minibatch_size=64, update_epochs=2, learning_rate=1e-3,
                    anneal_lr=False, norm_adv=True, ent_coef=0.01, total_steps=10**9)
    settings.update(ppo)
    return TrainConfig(
        ppo=PPOConfig(**settings),
        env=EnvConfig(bin_size=(5, 5, 5), item_types=TINY_TYPES),
        network=NetworkConfig(embed_dim=32, n_blocks=1),
        seed=seed,
    )


def test_gae_matches_hand_computation():
    # one env, 3 steps, episode ends after step 1 (index 1); gamma 0.5, lambda 0.5
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [1.5]])
    d = torch.tensor([[0.0], [1.0], [0.0]])
    nv = torch.tensor([2.0])
    adv, ret = gae(r, v, d, nv, gamma=0.5, lam=0.5)
    d2 = 3.0 + 0.5 * 2.0 - 1.5  # 2.5
    d1 = 2.0 - 1.0  # terminal: 1.0
    d0 = 1.0 + 0.5 * 1.0 - 0.5  # 1.0
    expected = torch.tensor([[d0 + 0.25 * d1], [d1], [d2]])
    torch.testing.assert_close(adv, expected)
    torch.testing.assert_close(ret, expected + v)


def test_gamma_one_lambda_one_gives_monte_carlo_returns():
    r = torch.rand(6, 3)
    v = torch.rand(6, 3)
    d = torch.zeros(6, 3)
    d[5] = 1.0
    _, ret = gae(r, v, d, torch.rand(3), gamma=1.0, lam=1.0)
    torch.testing.assert_close(ret[0], r.sum(0))


def test_action_index_round_trip():
    a = torch.arange(0, 2 * 80)
    a = a[(a % 80) < 13]  # only EMSs inside the padded length
    local = reindex_action(a, 80, 13)
    assert local.max() < 26
    assert torch.equal(reindex_action(local, 13, 80), a)


@pytest.mark.parametrize("bucket", [True, False])
def test_minibatches_cover_every_sample_once(bucket):
    trainer = PPOTrainer(tiny_config(bucket_minibatches=bucket))
    n_ems = np.random.default_rng(0).integers(1, 30, size=256)
    batches = trainer.minibatches(n_ems)
    assert sorted(np.concatenate(batches).tolist()) == list(range(256))
    assert all(len(b) == 64 for b in batches)
    if bucket:  # bucketed: the minibatches hold disjoint EMS-count ranges
        spans = sorted((n_ems[b].min(), n_ems[b].max()) for b in batches)
        assert all(hi <= lo_next for (_, hi), (lo_next, _) in zip(spans, spans[1:]))


def test_rollout_actions_are_feasible_and_logged():
    trainer = PPOTrainer(tiny_config())
    trainer.collect()
    mask = trainer.buf["action_mask"].flatten(2)  # (T, B, 2N)
    chosen = mask.gather(2, trainer.actions[..., None]).squeeze(-1)
    assert chosen.all()
    assert torch.all(trainer.logprobs <= 0)
    assert trainer.global_step == 32 * 8


def random_utilization(sequences: np.ndarray) -> float:
    env = BatchedPackingEnv(len(sequences), bin_size=(5, 5, 5), sequences=sequences)
    obs, util, rng = env.reset(), np.full(len(sequences), np.nan), np.random.default_rng(0)
    while np.isnan(util).any():
        obs, _, done, info = env.step(random_feasible_actions(obs["action_mask"], rng))
        first = done & np.isnan(util)
        util[first] = info["episode_utilization"][first]
    return float(util.mean())


@pytest.mark.parametrize("bf16", [False, True], ids=["fp32", "bf16"])
def test_short_ppo_run_beats_random_policy(bf16, monkeypatch):
    """60 updates (15k steps) on a 5x5x5 bin; greedy Uti must clear random by 5 points.

    Measured: random 0.58, trained 0.66-0.69 over seeds 1-3 (bf16 rollouts and updates:
    0.65 and 0.69 over seeds 1-2); with the reward negated (a sign bug) the same run ends
    at 0.54.
    """
    monkeypatch.setattr(ppo_module, "native_bf16", lambda device: True)  # bf16 even where it is emulated
    rng = np.random.default_rng(123)
    sequences = np.array(TINY_TYPES, np.int32)[rng.integers(0, len(TINY_TYPES), size=(64, 60))]
    trainer = PPOTrainer(tiny_config(seed=1, bf16_rollout=bf16, bf16_update=bf16))
    assert trainer.bf16_update == bf16
    for _ in range(60):
        trainer.iterate()
    trained = greedy_evaluate(trainer.net, sequences, trainer.config.env)["uti"]
    baseline = random_utilization(sequences)
    assert trained > baseline + 0.05, (trained, baseline)


def test_bf16_without_native_support_runs_fp32_and_says_so(monkeypatch):
    """On a CPU without bf16 arithmetic a bf16 preset would crawl (emulated): the trainer runs
    fp32 instead, step for step the same as an fp32 run, and carries a note saying so."""
    monkeypatch.setattr(ppo_module, "native_bf16", lambda device: False)
    asked = PPOTrainer(tiny_config(seed=3, bf16_rollout=True, bf16_update=True))
    plain = PPOTrainer(tiny_config(seed=3))
    assert not (asked.bf16_rollout or asked.bf16_update) and "fp32" in asked.precision_note
    assert plain.precision_note is None
    for _ in range(2):
        assert asked.iterate()["policy_loss"] == plain.iterate()["policy_loss"]
    for a, b in zip(asked.net.parameters(), plain.net.parameters()):
        assert torch.equal(a, b)


def test_bench_train_reports_the_precision_it_ran_in(monkeypatch, tmp_path):
    """`bench train --preset paper-bf16` on a CPU without native bf16 measures fp32 and says so;
    it starts from `--init-from`'s weights and puts its FLOP rate beside the matmul ceiling."""
    from types import SimpleNamespace

    from policy.checkpoint import save_policy
    from policy.network import GOPTNetwork
    from policy.train_benchmark import bench_train

    save_policy(tmp_path / "start.safetensors", GOPTNetwork(), {})
    monkeypatch.setattr(ppo_module, "native_bf16", lambda device: False)
    result = bench_train(SimpleNamespace(preset="paper-bf16", seconds=0.01, init_from=tmp_path / "start.safetensors"))
    assert result["steps"] == 3 * result["batch"] and result["steps_per_s"] > 0
    assert result["bf16_rollout"] is False and result["bf16_update"] is False
    assert result["init_from"] == str(tmp_path / "start.safetensors")
    assert 0 < result["rollout_token_fill"] <= 1 and 0 < result["update_token_fill"] <= 1
    assert result["achieved_gflops"] == pytest.approx(result["steps_per_s"] * result["mflop_per_step"] / 1e3)
    assert result["steps_per_s_at_matmul_peak"] == pytest.approx(1e3 * result["matmul_gflops"] / result["mflop_per_step"])
    # a forward pass alone of one Bin-10 state: at least 3 blocks x 2 streams x 6 128x128 linears on 4 tokens
    assert result["mflop_per_step"] > 3 * 2 * 6 * 2 * 128 * 128 * 4 / 1e6


def test_token_fill_counts_real_tokens_against_the_padded_batches():
    """Hand-worked: 8 envs x 4 steps, 2 item tokens, padding to multiples of 8. Every step one
    env has 9 EMSs and seven have 3: a rollout batch keeps 16 slots, (9 + 7*3 + 8*2) / (8*18).
    Minibatches of 16, bucketed: 16 threes (padded to 8: 80 of 160 tokens real), then 12
    threes and the 4 nines (padded to 16: 104 of 288)."""
    from policy.train_benchmark import token_fill

    trainer = PPOTrainer(tiny_config(num_envs=8, num_steps=4, minibatch_size=16))
    trainer.buf["n_ems"][:] = 3
    trainer.buf["n_ems"][:, 5] = 9
    rollout, update = token_fill(trainer)
    assert rollout == pytest.approx(46 / 144)
    assert update == pytest.approx((80 + 104) / (160 + 288))


def test_bench_train_rejects_a_checkpoint_of_another_network(tmp_path, capsys):
    from cell.cli import main
    from policy.checkpoint import save_policy
    from policy.network import GOPTNetwork

    save_policy(tmp_path / "wide.safetensors", GOPTNetwork(NetworkConfig(embed_dim=64)), {})
    rc = main(["bench", "train", "--seconds", "0.01", "--init-from", str(tmp_path / "wide.safetensors")])
    assert "does not match" in rejection_line(rc, capsys.readouterr().err)
