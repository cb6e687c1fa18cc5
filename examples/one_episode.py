"""One pick-and-pack episode from Python, printing the summary of its record.

    MUJOCO_GL=egl .venv/bin/python examples/one_episode.py [--seed 0] [--max-items 3]
        [--policy gopt] [--noise nominal] [--buffer-cm 0.7] [--cell PRESET] [--config F.toml]

The Python API behind `gopt-cell run` (docs/architecture.md, "Python API"): a `CellConfig`
(the default cell, a preset, a TOML file over it), an `EpisodeConfig` (its `[episode]`
table with these flags on top) and `run_episode`, which returns the `EpisodeRecord` that
`run` writes as one line of episodes.jsonl.
"""

import argparse
import dataclasses
import json

from cell.config import CellConfig
from cell.episode import run_episode
from cell.records import format_summary, summarize
from policy.errors import InputError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0, help="seed of the pile and the sensor noise (default 0)")
    parser.add_argument("--max-items", type=int, default=3, help="stop after K items, 0: no cap (default 3)")
    parser.add_argument("--policy", default="gopt", help="gopt, a heuristic (bestfit, ...) or package.module:Name")
    parser.add_argument("--noise", default="nominal", help="sensing noise profile: none, nominal or high")
    parser.add_argument("--buffer-cm", type=float, default=0.7, help="buffer around each box, cm (default 0.7)")
    parser.add_argument("--cell", metavar="PRESET", help="cell preset to start from (default: the default cell)")
    parser.add_argument("--config", metavar="FILE.toml", help="cell configuration over the preset")
    parser.add_argument("--json", action="store_true", help="also print the whole record as one JSON line")
    args = parser.parse_args()

    try:
        cell_config = CellConfig.from_preset(args.cell) if args.cell else CellConfig()
        if args.config:
            cell_config = CellConfig.from_toml(args.config, base=cell_config)
        # the config's [episode] table, these settings on top (EpisodeConfig checks them)
        episode = dataclasses.replace(cell_config.episode, seed=args.seed, max_items=args.max_items,
                                      policy=args.policy, noise=args.noise, buffer_cm=args.buffer_cm)
        record = run_episode(cell_config, episode)
    except InputError as exc:  # bad input: one line, as the CLI says it
        parser.exit(2, f"{parser.prog}: error: {exc}\n")

    print(format_summary(summarize([record.to_dict()])))
    print(f"end: {record.end_reason}{f' ({record.end_detail})' if record.end_detail else ''}; "
          f"failures: {', '.join(f.kind for f in record.failures) or 'none'}")
    for item in record.items:
        plan = item["plan"]
        print(f"item {item['item']}: box {item['box']} measured {item['measured_mm']} mm -> cell "
              f"({plan['x']}, {plan['y']}, {plan['z']}){' rotated' if plan['rotated'] else ''}, "
              f"placed {item['placement_error_mm']:.1f} mm off its target")
    if args.json:
        print(json.dumps(record.to_dict(), sort_keys=True))


if __name__ == "__main__":
    main()
