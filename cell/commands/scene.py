"""`gopt-cell scene`: the cell's MJCF with its assets, the seed's pile settled as an episode
starts, for `python -m mujoco.viewer --mjcf=DIR/cell.xml` (see `cell.export`)."""

from __future__ import annotations

import argparse
import sys

from cell.cli import print_json, seed_arg
from cell.commands.episode_args import add_cell_arguments, load_cell_config

HELP = "export the cell's MJCF scene with its assets and the seed's settled pile"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="folder to write DIR/cell.xml and its assets to (new, empty, or an earlier export)")
    add_cell_arguments(parser)
    parser.add_argument("--seed", type=seed_arg, help="seed of the pile (default: the config's episode seed, 0)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line at the end")


def run(args: argparse.Namespace) -> int:
    from cell.export import KEYFRAME, check_scene_dir, export_scene

    config = load_cell_config(args)
    check_scene_dir(args.out)  # before the pile is built: a bad folder fails at once
    seed = config.episode.seed if args.seed is None else args.seed
    result = export_scene(config, seed, args.out)
    text = sys.stderr if args.json else sys.stdout
    print(f"wrote {result.path}: {result.boxes} boxes settled (seed {seed}), {result.assets} asset files; "
          f"view with: python -m mujoco.viewer --mjcf={result.path} (key '{KEYFRAME}': the arm at home)", file=text)
    if args.json:
        print_json({"out": str(result.path.parent), "mjcf": str(result.path), "seed": seed, "boxes": result.boxes,
                    "assets": result.assets, "keyframe": KEYFRAME})
    return 0
