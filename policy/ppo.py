"""PPO with action masking for GOPT, CleanRL style: config, rollout, GAE, update.

One `PPOTrainer` owns everything a run needs to continue exactly after a stop: the
network, Adam, the batched environment, the current observation, the step counters and
two RNGs (torch for action sampling, numpy for minibatch order). The learning-rate
schedule is a pure function of the update count (CleanRL's linear anneal), so it
needs no state of its own.

Speed on CPU: every tensor is padded only to the longest EMS list it holds
(`n_ems.max()`, rounded up to a multiple of 8), rollouts run under
`torch.inference_mode`, with `bucket_minibatches` each minibatch takes samples of
similar EMS count (random order within equal counts, minibatch order shuffled), which
roughly halves the padded tokens, and `bf16_rollout` / `bf16_update` run the network
under bf16 autocast (AMX matmuls; weights, Adam and the loss stay fp32) where the
hardware has bf16 arithmetic (`native_bf16`); elsewhere the run uses fp32 and says so.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields

import numpy as np
import torch

from policy.env import BatchedPackingEnv
from policy.bounds import SEEDS, check_fields, one_of, within
from policy.dataset import MAX_BIN_SIDE
from policy.errors import InputError
from policy.network import GOPTNetwork, NetworkConfig, masked_entropy, masked_log_softmax
from policy.observation import N_EMS, NORMALIZATIONS, reindex_action

PAD_MULTIPLE = 8  # batches are padded to a multiple of this many EMSs: oneDNN then meets few matrix shapes
OBS_KEYS = ("ems", "ems_mask", "item", "action_mask", "n_ems")
# Adam's step size: at most 1 (the paper's is 7e-5); 0 is allowed here, it freezes the weights
# (`gopt-cell train --learning-rate` asks for more than 0)
MAX_LEARNING_RATE = 1.0
MAX_TOTAL_STEPS = 10**12


@dataclass(frozen=True)
class PPOConfig:
    """Defaults are the paper's (Tianshou PPO in the reference implementation)."""

    num_envs: int = within(128, "[1, 4096]")
    num_steps: int = within(5, "[1, 10000]")  # steps per env per update: 5 x 128 = 640 samples
    minibatch_size: int = within(128, "[1, 1048576]")
    update_epochs: int = within(1, "[1, 1000]")
    learning_rate: float = within(7e-5, f"[0, {MAX_LEARNING_RATE:g}]")  # 0 freezes the weights
    anneal_lr: bool = True  # linear decay to 0 at total_steps
    total_steps: int = within(40_000_000, f"[1, {MAX_TOTAL_STEPS}]")
    gamma: float = within(1.0, "[0, 1]")
    gae_lambda: float = within(0.96, "[0, 1]")
    clip_coef: float = within(0.3, "[0, 10]")
    ent_coef: float = within(0.001, "[0, 10]")
    vf_coef: float = within(0.5, "[0, 100]")
    max_grad_norm: float = within(0.0, "[0, 1000000]")  # 0: no clipping (the paper)
    norm_adv: bool = False
    adam_eps: float = within(1e-5, "(0, 1]")
    bucket_minibatches: bool = True
    bf16_rollout: bool = False  # bf16 autocast for rollout inference
    bf16_update: bool = False  # bf16 autocast for the update's forward and backward (fp32 weights, Adam)
    rollout_chunks: int = within(1, "[1, 4096]")  # rollout forward passes per step, envs grouped by EMS count

    def __post_init__(self) -> None:
        check_fields(self, "ppo")
        if self.rollout_chunks > self.num_envs:
            raise InputError(f"ppo.rollout_chunks {self.rollout_chunks} is more than the {self.num_envs} envs it groups")

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps


def resolve_device(name: str) -> torch.device:
    """'auto' -> CUDA when there is one, else the CPU; InputError for a device this machine lacks."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in ("cpu", "cuda"):
        raise InputError(f"unknown device '{name}'; choose auto, cpu or cuda")
    if name == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA device available")
    return torch.device(name)


def native_bf16(device: torch.device) -> bool:
    """Whether bf16 autocast is fast on `device`: a CUDA GPU with bf16, or a CPU with AMX or
    AVX512-BF16. Elsewhere bf16 is emulated: on an AVX2-only AMD EPYC, `paper-bf16` trained
    at about 25 env steps/s against 554 in fp32."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        return torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()
    return False


@dataclass(frozen=True)
class EnvConfig:
    bin_size: tuple[int, int, int] = within((10, 10, 10), f"[1, {MAX_BIN_SIDE}]")
    item_types: tuple[tuple[int, int, int], ...] | None = within(None, f"[1, {MAX_BIN_SIDE}]")  # None: RS types for the bin
    # the chance of each of item_types (None: all alike); the cell's stream (`gopt-cell train --cell`) sets both
    item_probs: tuple[float, ...] | None = within(None, "[0, 1]")
    normalization: str = one_of("per_axis", NORMALIZATIONS)
    n_ems: int = within(N_EMS, "[1, 1000]")

    def __post_init__(self) -> None:
        check_fields(self, "env")
        if self.item_probs is not None and (self.item_types is None or len(self.item_probs) != len(self.item_types)
                                            or sum(self.item_probs) <= 0):
            raise InputError("env.item_probs needs env.item_types, one probability for each type, not all 0")


@dataclass(frozen=True)
class TrainConfig:
    ppo: PPOConfig = field(default_factory=PPOConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    seed: int = within(0, SEEDS)

    def __post_init__(self) -> None:
        check_fields(self, "")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        return cls(  # lists (TOML, JSON) become the fields' tuples in their checks
            ppo=PPOConfig(**_known(PPOConfig, d.get("ppo", {}), "ppo")),
            env=EnvConfig(**_known(EnvConfig, d.get("env", {}), "env")),
            network=NetworkConfig(**_known(NetworkConfig, d.get("network", {}), "network")),
            seed=d.get("seed", 0),
        )


def _known(cls, d: dict, section: str) -> dict:
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise InputError(f"unknown config key {section}.{unknown[0]} (known: {', '.join(names)})")
    return dict(d)


PRESETS: dict[str, dict] = {
    # The paper: 128 envs x 5 steps, minibatch 128, one pass, lr 7e-5.
    "paper": {},
    # The same, with bf16 autocast for rollout inference.
    "paper-bf16-rollout": {"ppo": {"bf16_rollout": True}},
    # The same, bf16 autocast in rollouts and updates (AMX matmuls; weights and Adam in fp32).
    "paper-bf16": {"ppo": {"bf16_rollout": True, "bf16_update": True}},
    # paper-bf16 with the reference implementation's unscaled score map and orthogonal init.
    "reference-bf16": {"ppo": {"bf16_rollout": True, "bf16_update": True},
                       "network": {"scaled_scores": False, "init": "orthogonal"}},
    # The same, minibatches drawn at random (no bucketing by EMS count): the naive loop.
    "paper-unbucketed": {"ppo": {"bucket_minibatches": False}},
}


def padded_length(longest: int, n_max: int) -> int:
    """EMS slots a batch keeps: its longest list rounded up to a multiple of `PAD_MULTIPLE`,
    at least one, at most the env's N."""
    return min(-(-max(longest, 1) // PAD_MULTIPLE) * PAD_MULTIPLE, n_max)


def batch_to_device(obs: dict[str, np.ndarray | torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    """Numpy or torch observation arrays -> tensors on `device`, padded to `padded_length`."""
    t = {k: torch.as_tensor(obs[k]) for k in OBS_KEYS}
    n = padded_length(int(t["n_ems"].max()), t["ems"].shape[1])
    return {
        "ems": t["ems"][:, :n].to(device),
        "ems_mask": t["ems_mask"][:, :n].to(device),
        "item": t["item"].to(device),
        "action_mask": t["action_mask"][:, :, :n].to(device),
    }


def gae(
    rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, next_value: torch.Tensor, gamma: float, lam: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE(lambda) over (T, B) arrays -> (advantages, returns). `dones[t]`: the action at
    t ended the episode, a true termination (the value after it is 0)."""
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(next_value)
    for t in reversed(range(rewards.shape[0])):
        nonterminal = 1.0 - dones[t]
        following = next_value if t == rewards.shape[0] - 1 else values[t + 1]
        delta = rewards[t] + gamma * following * nonterminal - values[t]
        last = delta + gamma * lam * nonterminal * last
        adv[t] = last
    return adv, adv + values


class PPOTrainer:
    """Collect `num_steps` x `num_envs` transitions, then one PPO update; repeat."""

    def __init__(self, config: TrainConfig, device: str = "cpu"):
        self.config = config
        self.device = torch.device(device)
        ppo, envc = config.ppo, config.env
        bf16 = native_bf16(self.device)
        self.bf16_rollout, self.bf16_update = ppo.bf16_rollout and bf16, ppo.bf16_update and bf16
        self.precision_note = (
            None if bf16 or not (ppo.bf16_rollout or ppo.bf16_update)
            else f"bf16 autocast asked for, but this {self.device.type} has no native bf16: running fp32"
        )
        torch.manual_seed(config.seed)  # network initialization
        self.net = GOPTNetwork(config.network).to(self.device)
        fused = self.device.type in ("cpu", "cuda")
        self.optimizer = torch.optim.Adam(
            self.net.parameters(), lr=ppo.learning_rate, eps=ppo.adam_eps, fused=fused
        )
        item_types = None if envc.item_types is None else np.array(envc.item_types, np.int32)
        self.env = BatchedPackingEnv(
            ppo.num_envs, bin_size=envc.bin_size, item_types=item_types, seed=config.seed,
            n_ems=envc.n_ems, normalization=envc.normalization, item_probs=envc.item_probs,
        )
        self.obs = self.env.reset()
        self.torch_rng = torch.Generator(device=self.device).manual_seed(config.seed + 1)
        self.np_rng = np.random.default_rng(config.seed + 2)
        self.global_step = 0
        self.updates = 0
        T, B, N = ppo.num_steps, ppo.num_envs, envc.n_ems
        self.buf = {
            "ems": torch.zeros(T, B, N, 6),
            "ems_mask": torch.zeros(T, B, N, dtype=torch.bool),
            "item": torch.zeros(T, B, 2, 3),
            "action_mask": torch.zeros(T, B, 2, N, dtype=torch.bool),
            "n_ems": torch.zeros(T, B, dtype=torch.int64),
        }
        self.actions = torch.zeros(T, B, dtype=torch.int64)
        self.logprobs = torch.zeros(T, B)
        self.values = torch.zeros(T, B)
        self.rewards = torch.zeros(T, B)
        self.dones = torch.zeros(T, B)

    def autocast(self, enabled: bool):
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=enabled)

    def act(self, t: int, idx: torch.Tensor) -> None:
        """Sample actions for envs `idx` at rollout step t; log action, log-prob and value."""
        x = batch_to_device({k: self.buf[k][t, idx] for k in OBS_KEYS}, self.device)
        n = x["ems"].shape[1]
        with self.autocast(self.bf16_rollout):
            logits, value = self.net(**x)
        logp = masked_log_softmax(logits.float())
        local = torch.multinomial(logp.exp(), 1, generator=self.torch_rng).squeeze(1)
        self.actions[t, idx] = reindex_action(local, n, self.config.env.n_ems).cpu()
        self.logprobs[t, idx] = logp.gather(1, local[:, None]).squeeze(1).cpu()
        self.values[t, idx] = value.float().cpu()

    # ------------------------------------------------------------------ schedule
    def total_updates(self) -> int:
        return max(1, self.config.ppo.total_steps // self.config.ppo.batch_size)

    def learning_rate(self) -> float:
        ppo = self.config.ppo
        if not ppo.anneal_lr:
            return ppo.learning_rate
        return ppo.learning_rate * max(0.0, 1.0 - self.updates / self.total_updates())

    # ------------------------------------------------------------------ rollout
    def rollout_groups(self, n_ems: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Env indices of one rollout step's forward passes: sorted by EMS count into
        `rollout_chunks` groups, each padded to its own longest list."""
        return torch.argsort(n_ems, stable=True).tensor_split(self.config.ppo.rollout_chunks)

    @torch.inference_mode()
    def collect(self) -> dict[str, list[float]]:
        """Fill the rollout buffer; returns the utilization and item counts of episodes that ended."""
        utils, items = [], []
        for t in range(self.config.ppo.num_steps):
            for k in OBS_KEYS:
                self.buf[k][t] = torch.from_numpy(np.asarray(self.obs[k]))
            for idx in self.rollout_groups(self.buf["n_ems"][t]):
                self.act(t, idx)
            action = self.actions[t]
            self.obs, reward, done, info = self.env.step(action.numpy())
            self.rewards[t] = torch.from_numpy(reward)
            self.dones[t] = torch.from_numpy(done.astype(np.float32))
            ended = np.flatnonzero(done)
            utils += info["episode_utilization"][ended].tolist()
            items += info["episode_items"][ended].tolist()
        self.global_step += self.config.ppo.batch_size
        return {"utilization": utils, "items": items}

    @torch.inference_mode()
    def advantages(self) -> tuple[torch.Tensor, torch.Tensor]:
        with self.autocast(self.bf16_rollout):
            _, next_value = self.net(**batch_to_device(self.obs, self.device))
        ppo = self.config.ppo
        return gae(self.rewards, self.values, self.dones, next_value.float().cpu(), ppo.gamma, ppo.gae_lambda)

    # ------------------------------------------------------------------ update
    def minibatches(self, n_ems: np.ndarray) -> list[np.ndarray]:
        """Index sets for one epoch; bucketed by EMS count when configured."""
        ppo = self.config.ppo
        order = self.np_rng.permutation(len(n_ems))
        if ppo.bucket_minibatches:
            order = order[np.argsort(n_ems[order], kind="stable")]
        chunks = [order[i : i + ppo.minibatch_size] for i in range(0, len(order), ppo.minibatch_size)]
        if ppo.bucket_minibatches:
            chunks = [chunks[i] for i in self.np_rng.permutation(len(chunks))]
        return chunks

    def update(self, adv: torch.Tensor, returns: torch.Tensor) -> dict[str, float]:
        ppo = self.config.ppo
        N = self.config.env.n_ems
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate()
        flat = {k: v.flatten(0, 1) for k, v in self.buf.items()}
        b_actions, b_logprobs = self.actions.flatten(), self.logprobs.flatten()
        b_adv, b_returns = adv.flatten(), returns.flatten()
        stats: dict[str, list[float]] = {k: [] for k in ("policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac")}
        for _ in range(ppo.update_epochs):
            for idx_np in self.minibatches(flat["n_ems"].numpy()):
                idx = torch.from_numpy(idx_np)
                x = batch_to_device({k: v[idx] for k, v in flat.items()}, self.device)
                n = x["ems"].shape[1]
                with self.autocast(self.bf16_update):
                    logits, value = self.net(**x)
                logp_all = masked_log_softmax(logits.float())
                local = reindex_action(b_actions[idx], N, n).to(self.device)
                new_logp = logp_all.gather(1, local[:, None]).squeeze(1)
                entropy = masked_entropy(logp_all).mean()
                log_ratio = new_logp - b_logprobs[idx].to(self.device)
                ratio = log_ratio.exp()
                mb_adv = b_adv[idx].to(self.device)
                if ppo.norm_adv:
                    mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(
                    -mb_adv * ratio, -mb_adv * ratio.clamp(1 - ppo.clip_coef, 1 + ppo.clip_coef)
                ).mean()
                v_loss = (value.float() - b_returns[idx].to(self.device)).pow(2).mean()
                loss = pg_loss + ppo.vf_coef * v_loss - ppo.ent_coef * entropy
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if ppo.max_grad_norm > 0:
                    torch.nn.utils.clip_grad_norm_(self.net.parameters(), ppo.max_grad_norm)
                self.optimizer.step()
                with torch.no_grad():
                    stats["policy_loss"].append(pg_loss.item())
                    stats["value_loss"].append(v_loss.item())
                    stats["entropy"].append(entropy.item())
                    stats["approx_kl"].append(((ratio - 1) - log_ratio).mean().item())
                    stats["clipfrac"].append(((ratio - 1.0).abs() > ppo.clip_coef).float().mean().item())
        self.updates += 1
        return {k: float(np.mean(v)) for k, v in stats.items()}

    def iterate(self) -> dict[str, float]:
        """One rollout + one update; returns the log row for it."""
        t0, c0 = time.perf_counter(), time.process_time()
        episodes = self.collect()
        adv, returns = self.advantages()
        c1 = time.process_time()
        row = self.update(adv, returns)
        dt = time.perf_counter() - t0
        row.update(
            env_steps=self.global_step,
            updates=self.updates,
            lr=self.learning_rate(),
            episodes=len(episodes["utilization"]),
            episode_uti=float(np.mean(episodes["utilization"])) if episodes["utilization"] else float("nan"),
            episode_num=float(np.mean(episodes["items"])) if episodes["items"] else float("nan"),
            steps_per_s=self.config.ppo.batch_size / dt,
            rollout_cpu_s=c1 - c0,
            update_cpu_s=time.process_time() - c1,
        )
        return row


@torch.inference_mode()
def greedy_evaluate(net: GOPTNetwork, sequences: np.ndarray, env_config: EnvConfig, device: str = "cpu") -> dict:
    """Deterministic (argmax) evaluation, all instances stepped as one batch.

    Each env b packs sequence b once; returns mean final utilization (Uti), its std
    across instances (Sta) and the mean number of packed items (Num).
    """
    n = len(sequences)
    env = BatchedPackingEnv(
        n, bin_size=env_config.bin_size, sequences=sequences, seed=0,
        n_ems=env_config.n_ems, normalization=env_config.normalization,
    )
    obs = env.reset()
    util = np.full(n, np.nan)
    items = np.zeros(n, np.int64)
    N = env_config.n_ems
    was_training = net.training
    net.eval()
    while np.isnan(util).any():
        x = batch_to_device(obs, torch.device(device))
        logits, _ = net(**x)
        local = logits.flatten(1).argmax(1)
        obs, _, done, info = env.step(reindex_action(local, x["ems"].shape[1], N).cpu().numpy())
        first = done & np.isnan(util)
        util[first] = info["episode_utilization"][first]
        items[first] = info["episode_items"][first]
    net.train(was_training)
    return {"uti": float(util.mean()), "sta": float(util.std()), "num": float(items.mean()), "instances": n}
