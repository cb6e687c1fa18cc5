"""`gopt-cell bench env`: BatchedPackingEnv steps per second on one core.

Random feasible actions; one step = place + next item + Placement Generator + mask
(+ auto-reset). JIT compilation happens in a warm-up before the clock starts. The
process runs on one thread; `steps_per_cpu_s` divides by its CPU time, so it stays
meaningful when other jobs share the machine.
"""

from __future__ import annotations

import time

import numpy as np

from policy.env import BatchedPackingEnv
from policy.errors import InputError


def random_feasible_actions(action_mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniformly random feasible action per env from a (B, 2, N) mask."""
    flat = action_mask.reshape(len(action_mask), -1)
    return (rng.random(flat.shape) * flat).argmax(1)


def bench_env(args) -> dict:
    scale = int(getattr(args, "bin_scale", 1))
    num_envs = int(getattr(args, "num_envs", 64))
    seconds = float(getattr(args, "seconds", 3.0))
    if scale <= 0 or num_envs <= 0 or seconds <= 0:
        raise InputError("--bin-scale, --num-envs and --seconds must be positive")
    env = BatchedPackingEnv(num_envs, bin_size=(10 * scale,) * 3, seed=0)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    obs = env.reset()
    for _ in range(5):  # warm-up: JIT compile or load the numba cache
        obs, *_ = env.step(random_feasible_actions(obs["action_mask"], rng))
    warmup_s = time.perf_counter() - t0
    steps = 0
    episodes = []
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    while time.perf_counter() - t0 < seconds:
        obs, _, done, info = env.step(random_feasible_actions(obs["action_mask"], rng))
        steps += num_envs
        episodes.extend(info["episode_utilization"][done].tolist())
    elapsed = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    return {
        "subject": "env",
        "bin": list(env.bin_size),
        "num_envs": num_envs,
        "steps": steps,
        "seconds": elapsed,
        "steps_per_s": steps / elapsed,
        "steps_per_cpu_s": steps / cpu,  # the one-core rate even when other jobs share the core
        "warmup_s": warmup_s,
        "episodes": len(episodes),
        "random_uti": float(np.mean(episodes)) if episodes else float("nan"),
        "ems_max": int(obs["n_ems"].max()),
    }
