"""Deliberate decisions (`policy/deliberate.py`) against the greedy policy, paired per sequence.

Packs the first N sequences of a test file with the greedy GOPT policy and with each
deliberation budget K,M,D[,P] (top-K candidates, M sampled futures, depth D; only where the
policy's top action has under P of its probability), and prints Uti, Num, the median and
mean decision time, and the paired difference of each budget's per-sequence
final utilization against greedy's, mean +- its standard error (std of the differences,
ddof 1, / sqrt(N)). The network runs on one thread (`torch.set_num_threads(1)`), as in
the cell.

    .venv/bin/python -m benchmarks.deliberate [--dataset F.npz] [--instances 50] [--skip 0]
        [--budgets 3,16,3 4,16,5 4,16,5,0.9] [--seed 0] [--checkpoint C] [--json]
        [--bin-scale 10 | --bin-size 80 52 30 --item-scale 3] [--switch-z 0 1] [--progress]

`--skip S` starts at sequence S; `--switch-z` runs each budget with each switch rule
(`DeliberatePolicy(switch_z=Z)`: a candidate replaces the greedy action only where its paired
advantage over it exceeds Z standard errors; 0, the default, is the shipped best-mean rule).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np
import torch

from policy.dataset import DEFAULT_DATASET, load_dataset
from policy.deliberate import deliberate, parse_budget
from policy.evaluate import evaluate
from policy.gopt_agent import load_policy


def paired_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean of a - b and its standard error (nan for a single pair)."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
    return float(d.mean()), se


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default=str(DEFAULT_DATASET))
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--bin-scale", type=int, default=1, help="Bin-10 x S (10: Bin-100)")
    parser.add_argument("--bin-size", type=int, nargs=3, metavar=("L", "W", "H"),
                        help="another bin (the cell's: 80 52 30)")
    parser.add_argument("--item-scale", type=int, default=1, help="with --bin-size: every item x K (the cell's: 3)")
    parser.add_argument("--instances", type=int, default=50)
    parser.add_argument("--budgets", nargs="+", default=["3,16,3", "4,16,5", "4,16,5,0.9"],
                        metavar="K,M,D[,P]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip", type=int, default=0, help="experiment: leave out the first S sequences")
    parser.add_argument("--switch-z", type=float, nargs="+", default=[0.0], metavar="Z",
                        help="experiment: leave the greedy action only for a paired advantage > Z standard "
                             "errors; each budget is run with each Z")
    parser.add_argument("--json", action="store_true", help="also print the rows as one JSON line")
    parser.add_argument("--progress", action="store_true", help="a progress bar per budget on stderr")
    args = parser.parse_args()
    budgets = [parse_budget(b) for b in args.budgets]
    torch.set_num_threads(1)
    data = load_dataset(args.dataset)
    data = (data.with_bin(args.bin_size, item_scale=args.item_scale) if args.bin_size else data.scaled(args.bin_scale))
    if args.skip:
        data = dataclasses.replace(data, items=data.items[args.skip:])
    data = data.head(args.instances)
    base = load_policy(args.checkpoint)
    greedy = evaluate(base, data, progress=False)
    rows = [{"policy": base.name, "budget": None, "uti": greedy.uti, "num": greedy.num,
             "decision_ms": greedy.decision_ms, "decision_ms_mean": greedy.decision_ms_mean, "diff": 0.0,
             "diff_se": 0.0, "seconds": None, "utilizations": greedy.utilizations.tolist()}]
    header = f"{'policy':<24}{'Uti':>8}{'Num':>7}{'median ms':>11}{'mean ms':>9}{'paired diff (pts)':>22}{'run s':>8}"
    print(f"{len(data.items)} sequences of {data.description}", flush=True)
    print(header)
    print(f"{base.name:<24}{100 * greedy.uti:>7.2f}%{greedy.num:>7.2f}{greedy.decision_ms:>11.2f}"
          f"{greedy.decision_ms_mean:>9.2f}", flush=True)
    for budget, z in [(b, z) for b in budgets for z in args.switch_z]:
        policy = deliberate(base, budget, data.item_types, args.seed, switch_z=z)
        t0 = time.perf_counter()
        result = evaluate(policy, data, progress=args.progress)
        seconds = time.perf_counter() - t0
        diff, se = paired_difference(result.utilizations, greedy.utilizations)
        rows.append({"policy": policy.name, "budget": str(budget), "switch_z": z, "uti": result.uti, "num": result.num,
                     "decision_ms": result.decision_ms, "decision_ms_mean": result.decision_ms_mean, "diff": diff,
                     "diff_se": se, "seconds": seconds, "utilizations": result.utilizations.tolist()})
        print(f"{policy.name:<24}{100 * result.uti:>7.2f}%{result.num:>7.2f}{result.decision_ms:>11.2f}"
              f"{result.decision_ms_mean:>9.2f}{f'{100 * diff:+.2f} +- {100 * se:.2f}':>22}{seconds:>8.0f}", flush=True)
    if args.json:
        sys.stdout.write(json.dumps({"dataset": args.dataset, "bin": list(data.bin_size), "instances": len(data.items), "skip": args.skip,
                                     "seed": args.seed,
                                     "rows": rows}) + "\n")


if __name__ == "__main__":
    main()
