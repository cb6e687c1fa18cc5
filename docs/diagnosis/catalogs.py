"""Offline bound per box catalog: pack TRUE sizes (lying on their largest face with
probability FLAT, else on a random face; footprint inflated by the buffer on every side
and rounded up to 7 mm cells) on an empty 80 x 52 x 30 grid, stopping at the first item
that fits nowhere (the episode's rule). No physics, no sensing: what the catalog and the
planner alone allow.

    python docs/diagnosis/catalogs.py CATALOG [FLAT] [SEQUENCES]

CATALOG: twin (edges 5-16 cm, the cell's default), paper ({3,6,9,12,15} cells = 2.1-10.5
cm, the paper's Table II real-cell item set), small (5-12 cm).
"""
import math
import sys

import numpy as np

from policy.observation import build_observation, decode_action
from policy.packing import place
from policy.registry import make_policy

CELL, BIN = 0.007, (80, 52, 30)
BIN_VOLUME = 0.56 * 0.365 * 0.21
CATALOGS = {
    "twin": lambda rng: rng.integers(10, 33, 3) * 0.005,
    "paper": lambda rng: rng.choice([3, 6, 9, 12, 15], 3) * CELL,
    "small": lambda rng: rng.integers(10, 25, 3) * 0.005,
}


def cells(l: float, w: float, h: float, buffer: float) -> tuple[int, int, int]:
    up = lambda v: int(math.ceil(v / CELL - 1e-6))  # noqa: E731
    return up(l + 2 * buffer), up(w + 2 * buffer), up(h)


def pack(items, policy, buffer: float) -> tuple[int, float]:
    hm, volume, n = np.zeros(BIN[:2], np.int32), 0.0, 0
    for l, w, h in items:
        obs = build_observation(hm, BIN, cells(l, w, h, buffer))
        if not obs.action_mask.any():
            break
        p = decode_action(obs, policy.select(obs))
        place(hm, p.x, p.y, p.l, p.w, p.z, p.h)
        volume, n = volume + l * w * h, n + 1
    return n, volume / BIN_VOLUME


def main() -> None:
    catalog = CATALOGS[sys.argv[1]]
    flat = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
    sequences = int(sys.argv[3]) if len(sys.argv) > 3 else 6
    for name in ("bestfit", "gopt"):
        policy = make_policy(name, None)
        for buffer in (0.0, 0.007):
            runs = []
            for seed in range(sequences):
                rng = np.random.default_rng(seed)
                items = []
                for _ in range(200):
                    size = np.sort(catalog(rng))[::-1]
                    items.append(size if rng.random() < flat else rng.permutation(size))
                runs.append(pack(items, policy, buffer))
            n, u = np.mean(runs, axis=0)
            print(f"{sys.argv[1]} flat {flat:g} {name} buffer {100 * buffer:g} cm: utilization {100 * u:.1f}%, items {n:.1f}")


if __name__ == "__main__":
    main()
