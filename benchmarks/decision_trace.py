"""The policy's decision time with the eager network against its frozen trace.

`GOPTPolicy` runs a TorchScript trace of the network (`policy.gopt_agent.frozen_trace`).
This evaluates the first sequences of a test file with each forward pass in turn,
interleaved so that both see the same spell of a shared machine, and prints Uti, Num
and the median decision time of each. The two rows must agree in Uti and Num to the
last digit (the trace gives the same bits).

    .venv/bin/python -m benchmarks.decision_trace [--dataset F.npz] [--instances 200] [--repeats 3] [--json]
"""

from __future__ import annotations

import argparse
import json

from policy.dataset import DEFAULT_DATASET, load_dataset
from policy.evaluate import evaluate
from policy.gopt_agent import load_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default=str(DEFAULT_DATASET))
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--instances", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    data = load_dataset(args.dataset).head(args.instances)
    policy = load_policy(args.checkpoint)
    forwards = {"eager": policy.net, "traced": policy.inference}
    rows = []
    for repeat in range(args.repeats):
        for name, forward in forwards.items():
            policy.inference = forward
            result = evaluate(policy, data, progress=False)
            rows.append({"repeat": repeat, "forward": name, "uti": result.uti, "num": result.num,
                         "decision_ms": result.decision_ms})
            if not args.json:
                print(f"{repeat}  {name:7s} Uti {result.uti:.6f}  Num {result.num:.3f}  "
                      f"decision {result.decision_ms:.3f} ms", flush=True)
    policy.inference = forwards["traced"]  # the policy is shared within the process (load_policy)
    if args.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
