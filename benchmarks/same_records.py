"""Whether two `episodes.jsonl` files hold the same episodes, wall-clock fields aside: the check
that a speed change left every number an episode records as it was (docs/profile.md).

    .venv/bin/python -m benchmarks.same_records runs/before/episodes.jsonl runs/after/episodes.jsonl

Exit 0 where they match; else 1, with the first differing fields.
"""

from __future__ import annotations

import json
import sys
from typing import Any

# what the host's clock and the checkout put in a record, not the episode
CLOCK_FIELDS = {"wall_s", "setup_s", "decision_ms", "key", "commit"}


def strip(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: strip(v) for k, v in value.items() if k not in CLOCK_FIELDS}
    if isinstance(value, list):
        return [strip(v) for v in value]
    return value


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(a.keys() | b.keys()) for d in differences(a.get(k), b.get(k), f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def main(before: str, after: str) -> int:
    def load(path: str) -> list[Any]:
        with open(path, encoding="utf-8") as f:
            return [strip(json.loads(line)) for line in f if line.strip()]

    diff = differences(load(before), load(after))
    print("identical" if not diff else "\n".join([f"{len(diff)} fields differ:", *diff[:20]]))
    return 1 if diff else 0


if __name__ == "__main__":
    raise SystemExit(main(*sys.argv[1:3]))
