"""Offline bound per box catalog, buffer rule and pile: the seeded pile of a cell config
(`cell.scene.pile.pile_boxes`, the episode's own draw) packed in its drawn order on an empty
grid of the packing bin, each box lying on its largest face with its TRUE size, inflated by
the buffer as the episode does (`cell.episode_config.inflated`, rounded up to cells), until
the pile is used up or a box fits nowhere (the episode's rule). No physics, no sensing: what
the catalog, the pile and the planner alone allow.

    python docs/diagnosis/catalogs.py [--cell PRESET] [--catalog NAME|FILE] [--cup M] [--seeds N]
        [--policies gopt,bestfit] [--buffers 0,0.7] [--modes per_side,gap] [--fill R]
"""
import argparse
import dataclasses

import numpy as np

from cell.config import CellConfig
from cell.episode import to_cells
from cell.episode_config import inflated
from cell.scene.pile import pile_boxes
from policy.observation import build_observation, decode_action
from policy.packing import place
from policy.registry import make_policy


def pack(sizes, policy, grid, cell, buffer_cm, mode) -> tuple[int, float]:
    hm, volume, n = np.zeros(grid[:2], np.int32), 0.0, 0
    for l, w, h in sizes:
        dims = (to_cells(inflated(l, buffer_cm, mode), cell), to_cells(inflated(w, buffer_cm, mode), cell),
                to_cells(h, cell))
        obs = build_observation(hm, grid, dims)
        if not obs.action_mask.any():
            break
        p = decode_action(obs, policy.select(obs))
        place(hm, p.x, p.y, p.l, p.w, p.z, p.h)
        volume, n = volume + l * w * h, n + 1
    return n, volume


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cell")
    ap.add_argument("--catalog")
    ap.add_argument("--cup", type=float, help="cup diameter, m")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--policies", default="gopt")
    ap.add_argument("--buffers", default="0,0.7")
    ap.add_argument("--modes", default="per_side,gap")
    ap.add_argument("--fill", type=float)
    args = ap.parse_args()
    config = CellConfig.from_preset(args.cell) if args.cell else CellConfig()
    pile = dataclasses.replace(config.pile, **{k: v for k, v in (("catalog", args.catalog), ("fill_ratio", args.fill))
                                               if v is not None})
    suction = dataclasses.replace(config.suction, cup_diameter=args.cup or config.suction.cup_diameter)
    config = dataclasses.replace(config, pile=pile, suction=suction)
    catalog, grid, cell = pile.load_catalog(), config.bins.grid_size(), config.bins.grid_cell
    bin_volume = float(np.prod(config.bins.packing.inner_size))
    piles = []
    for seed in range(args.seeds):
        boxes = pile_boxes(np.random.default_rng(seed), config, catalog)
        piles.append([tuple(sorted(b.size, reverse=True)) for b in boxes])  # lying on the largest face
    pile_share = np.mean([sum(np.prod(s) for s in p) for p in piles]) / bin_volume
    print(f"catalog {catalog.name}, pile {pile.fill_ratio:g} bin volumes (drawn: {100 * pile_share:.1f}%, "
          f"{np.mean([len(p) for p in piles]):.1f} boxes), {args.seeds} seeds")
    for name in args.policies.split(","):
        policy = make_policy(name, None)
        for mode in args.modes.split(","):
            for buffer_cm in (float(b) for b in args.buffers.split(",")):
                if buffer_cm == 0 and mode != args.modes.split(",")[0]:
                    continue  # no buffer: every mode is the same
                runs = [pack(p, policy, grid, cell, buffer_cm, mode) for p in piles]
                n, v = np.mean(runs, axis=0)
                print(f"  {name} {mode} {buffer_cm:g} cm: utilization {100 * v / bin_volume:.1f}%, items {n:.1f}")


if __name__ == "__main__":
    main()
