"""Evaluate a policy on a dataset file: Uti, Sta, Num and decision time (SPEC §2 metrics).

Each instance is packed one item at a time, exactly as the robot loop does: one state,
batch of one. The decision time is build_observation + policy.select, the latency the
cell sees per item. An action that is not a feasible int (a plug-in's bug) is an
InputError naming the policy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from policy.dataset import Dataset
from policy.env import apply_action
from policy.observation import build_observation
from policy.registry import Policy, check_action


@dataclass(frozen=True)
class EvalResult:
    policy: str
    bin: tuple[int, int, int]
    instances: int
    uti: float  # mean final volume ratio
    sta: float  # standard deviation of the final ratio across instances
    num: float  # mean number of packed items
    decision_ms: float  # median per-decision latency
    decision_ms_mean: float  # mean per-decision latency (what a policy that thinks longer on some decisions costs)
    exhausted: float  # fraction of instances whose whole sequence was packed (the bin never filled)
    utilizations: np.ndarray
    items_packed: np.ndarray

    def summary(self) -> dict:
        """The `gopt-cell eval --json` record."""
        return {
            "policy": self.policy,
            "bin": list(self.bin),
            "instances": self.instances,
            "uti": self.uti,
            "sta": self.sta,
            "num": self.num,
            "decision_ms": self.decision_ms,
            "decision_ms_mean": self.decision_ms_mean,
            "exhausted": self.exhausted,
        }


def pack_instance(policy: Policy, bin_size, sequence: np.ndarray, times: list[float]) -> tuple[float, int]:
    """Pack one sequence until an item fits nowhere or it ends (a row of zeros ends a sequence
    shorter than the file's length); returns (utilization, items packed)."""
    L, W, H = bin_size
    hm = np.zeros((L, W), np.int32)
    volume = 0
    packed = 0
    for item in sequence:
        if item[0] <= 0:
            break
        t0 = time.perf_counter()
        obs = build_observation(hm, bin_size, item)
        if not obs.action_mask.any():
            break
        action = policy.select(obs)
        times.append(time.perf_counter() - t0)
        volume += apply_action(hm, obs, check_action(obs, action, policy.name))[1]
        packed += 1
    return volume / float(L * W * H), packed


def evaluate(policy: Policy, dataset: Dataset, progress: bool = True) -> EvalResult:
    # the first observation compiles the Placement Generator's kernels: not a decision time (the
    # policy is not asked, so a seeded one's choices stay as they were)
    build_observation(np.zeros(dataset.bin_size[:2], np.int32), dataset.bin_size, dataset.items[0, 0])
    times: list[float] = []
    utis = np.zeros(len(dataset.items))
    nums = np.zeros(len(dataset.items), np.int64)
    bar = tqdm(dataset.items, desc=f"eval {policy.name}", unit="inst", disable=not progress)
    try:
        for i, seq in enumerate(bar):
            utis[i], nums[i] = pack_instance(policy, dataset.bin_size, seq, times)
    except BaseException:
        bar.leave = False  # a failed evaluation leaves its error alone on the terminal, no half bar
        raise
    finally:
        bar.close()
    return EvalResult(
        policy=policy.name,
        bin=dataset.bin_size,
        instances=len(dataset.items),
        uti=float(utis.mean()),
        sta=float(utis.std()),
        num=float(nums.mean()),
        decision_ms=float(np.median(times) * 1e3) if times else float("nan"),
        decision_ms_mean=float(np.mean(times) * 1e3) if times else float("nan"),
        exhausted=float((nums == (dataset.items[..., 0] > 0).sum(1)).mean()),
        utilizations=utis,
        items_packed=nums,
    )
