"""`gopt-cell bench train`: whole-loop PPO throughput (rollout + GAE + update), env steps/s.

Runs a preset of `policy.ppo.PRESETS` (default `paper`: 128 envs x 5 steps, minibatch
128, one pass) on Bin-(10 S) after two warm-up updates. Reports wall-clock steps/s and, because the machine is
shared, also steps per CPU-second of this process (what the loop costs, whatever
else is running).

It also counts the FLOPs of one more iteration (`torch.utils.flop_counter`: the matmuls of
rollout, GAE and update) and times a large fp32 matmul on the same threads, so the
result says how far the loop is from this machine's arithmetic limit:
`steps_per_s_at_matmul_peak` is the rate if every FLOP ran as fast as that matmul.
The EMS counts, and with them the padded batch shapes and the FLOPs, depend on the
policy, so `--init-from CKPT` starts from a trained checkpoint's weights.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from policy.errors import InputError
from policy.ppo import PRESETS, EnvConfig, PPOTrainer, TrainConfig, padded_length, resolve_device
from policy.training import start_from_checkpoint


def matmul_gflops(device: torch.device, n: int = 1024, seconds: float = 0.3) -> float:
    """fp32 GFLOP/s of an n x n x n matmul on `device` (a CPU: on the current threads):
    the arithmetic ceiling."""
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    a @ b  # warm-up
    sync()
    reps, t0 = 0, time.perf_counter()
    while reps < 3 or time.perf_counter() - t0 < seconds:
        a @ b
        reps += 1
        sync()
    return 2 * n**3 * reps / (time.perf_counter() - t0) / 1e9


def token_fill(trainer: PPOTrainer) -> tuple[float, float]:
    """Share of the EMS and item tokens in the last rollout's batches (rollout chunks, then
    update minibatches) that are real rather than padding."""
    n_ems = trainer.buf["n_ems"]
    n_items, n_max = trainer.buf["item"].shape[2], trainer.config.env.n_ems

    def fill(batches: list[np.ndarray]) -> float:
        real = sum(int(b.sum()) + n_items * len(b) for b in batches)
        return real / sum((padded_length(int(b.max()), n_max) + n_items) * len(b) for b in batches)

    chunks = [row[idx].numpy() for row in n_ems for idx in trainer.rollout_groups(row)]
    flat = n_ems.reshape(-1).numpy()
    return fill(chunks), fill([flat[idx] for idx in trainer.minibatches(flat)])


def flops_per_step(trainer: PPOTrainer) -> float:
    """FLOPs of one more iteration (rollout + GAE + update) per env step."""
    before = trainer.global_step
    with FlopCounterMode(display=False) as counter:
        trainer.iterate()
    return counter.get_total_flops() / (trainer.global_step - before)


def bench_train(args) -> dict:
    scale = int(getattr(args, "bin_scale", 1))
    seconds = float(getattr(args, "seconds", 3.0))
    preset = str(getattr(args, "preset", None) or "paper")
    if scale <= 0 or seconds <= 0:
        raise InputError("--bin-scale and --seconds must be positive")
    if preset not in PRESETS:
        raise InputError(f"unknown preset '{preset}'; choose from {', '.join(PRESETS)}")
    base = TrainConfig.from_dict(PRESETS[preset])
    config = replace(base, env=EnvConfig(bin_size=(10 * scale,) * 3))
    device = resolve_device(getattr(args, "device", None) or "auto")
    trainer = PPOTrainer(config, device=device.type)
    init_from = getattr(args, "init_from", None)
    if init_from is not None:
        start_from_checkpoint(trainer, Path(init_from))
    for _ in range(2):  # warm-up: numba cache, allocator, oneDNN primitives
        trainer.iterate()
    start_step = trainer.global_step
    t0, c0 = time.perf_counter(), time.process_time()  # iterate() ends on the host (.item()): no sync needed
    rows = []
    while len(rows) < 3 or time.perf_counter() - t0 < seconds:
        rows.append(trainer.iterate())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = trainer.global_step - start_step
    rollout_fill, update_fill = token_fill(trainer)
    mflop = flops_per_step(trainer) / 1e6
    peak = matmul_gflops(device)
    return {
        "subject": "train",
        "preset": preset,
        "bin": list(config.env.bin_size),
        "num_envs": config.ppo.num_envs,
        "batch": config.ppo.batch_size,
        "device": device.type,
        "threads": torch.get_num_threads(),
        "init_from": None if init_from is None else str(init_from),
        "bf16_rollout": trainer.bf16_rollout,  # as run: a preset's bf16 falls back to fp32 without native bf16
        "bf16_update": trainer.bf16_update,
        "steps": steps,
        "seconds": wall,
        "steps_per_s": steps / wall,
        "steps_per_cpu_s": steps / cpu,
        "rollout_cpu_s_per_update": sum(r["rollout_cpu_s"] for r in rows) / len(rows),
        "update_cpu_s_per_update": sum(r["update_cpu_s"] for r in rows) / len(rows),
        "rollout_token_fill": rollout_fill,  # real / padded tokens in the last rollout's batches
        "update_token_fill": update_fill,
        "mflop_per_step": mflop,
        "achieved_gflops": steps / wall * mflop / 1e3,
        "matmul_gflops": peak,
        "steps_per_s_at_matmul_peak": peak * 1e3 / mflop,
    }
