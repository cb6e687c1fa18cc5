"""`gopt-cell bench train`: whole-loop PPO throughput (rollout + GAE + update), env steps/s.

Runs a preset of `policy.ppo.PRESETS` (default `paper`: 128 envs x 5 steps, minibatch
128, one pass) on Bin-(10 S) after two warm-up updates. Reports wall-clock steps/s and, because the machine is
shared, also steps per CPU-second of this process (what the loop costs, whatever
else is running).
"""

from __future__ import annotations

import time
from dataclasses import replace

import torch

from policy.errors import InputError
from policy.ppo import PRESETS, EnvConfig, PPOTrainer, TrainConfig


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
    trainer = PPOTrainer(config)
    for _ in range(2):  # warm-up: numba cache, allocator, oneDNN primitives
        trainer.iterate()
    start_step = trainer.global_step
    t0, c0 = time.perf_counter(), time.process_time()
    rows = []
    while len(rows) < 3 or time.perf_counter() - t0 < seconds:
        rows.append(trainer.iterate())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = trainer.global_step - start_step
    return {
        "subject": "train",
        "preset": preset,
        "bin": list(config.env.bin_size),
        "num_envs": config.ppo.num_envs,
        "batch": config.ppo.batch_size,
        "threads": torch.get_num_threads(),
        "bf16_rollout": trainer.bf16_rollout,  # as run: a preset's bf16 falls back to fp32 without native bf16
        "bf16_update": trainer.bf16_update,
        "steps": steps,
        "seconds": wall,
        "steps_per_s": steps / wall,
        "steps_per_cpu_s": steps / cpu,
        "rollout_cpu_s_per_update": sum(r["rollout_cpu_s"] for r in rows) / len(rows),
        "update_cpu_s_per_update": sum(r["update_cpu_s"] for r in rows) / len(rows),
    }
