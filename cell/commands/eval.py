"""`gopt-cell eval`: a packing policy on a fixed dataset file (Uti, Sta, Num, decision ms).

The bin: the file's own (default), `--bin-scale S` (Bin-10 S: bin and items times S, the
paper's Table II), or `--bin-size L W H` with `--item-scale K` (items times K, default 1).
The real cell's grid is `--bin-size 80 52 30 --item-scale 3`: the Bin-30 items
{3, 6, .., 15}^3 in the 80 x 52 x 30 packing bin (SPEC §4), the same 1000 sequences.
"""

from __future__ import annotations

import argparse
import sys

from cell.cli import int_at_most
from cell.commands.episode_args import DEFAULT_BUDGET_FLAG
from policy.dataset import (
    DEFAULT_DATASET, MAX_BIN_SCALE, MAX_BIN_SIDE, MAX_INSTANCES, MAX_ITEM_SCALE, Dataset, load_dataset,
)
from policy.errors import InputError
from policy.evaluate import evaluate
from policy.registry import POLICY_NAMES, make_deliberate, make_policy

HELP = "evaluate a packing policy on a dataset of item sequences"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", required=True,
                        help=f"one of {', '.join(POLICY_NAMES)}, or a plug-in package.module:Name")
    parser.add_argument("--checkpoint", default=None, help="checkpoint file for a learned policy")
    parser.add_argument("--dataset", default=str(DEFAULT_DATASET), help="dataset .npz (default: shipped rs10_test)")
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--bin-scale", type=int_at_most(MAX_BIN_SCALE), default=1,
                      help=f"multiply the bin and every item by S (Bin-10 S), at most {MAX_BIN_SCALE}")
    size.add_argument("--bin-size", type=int_at_most(MAX_BIN_SIDE), nargs=3, metavar=("L", "W", "H"),
                      help=f"another bin, sides at most {MAX_BIN_SIDE}; items scaled by --item-scale "
                           "(the real cell: 80 52 30 --item-scale 3)")
    parser.add_argument("--item-scale", type=int_at_most(MAX_ITEM_SCALE), default=None,
                        help="with --bin-size: multiply every item by K")
    parser.add_argument("--instances", type=int_at_most(MAX_INSTANCES), default=None,
                        help="evaluate the first N instances")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line")
    parser.add_argument("--deliberate", nargs="?", const=DEFAULT_BUDGET_FLAG, default=None, metavar="K,M,D[,P]",
                        help="deliberate each decision of a learned policy with Monte-Carlo rollouts: its top K "
                             "actions, M sampled futures (uniform over the dataset's item types) of depth D, "
                             "packed volume + critic value, where its top action has under P of its probability "
                             "(policy/deliberate.py); alone: the default 4,16,5,0.9")


def eval_dataset(args: argparse.Namespace) -> Dataset:
    """The dataset file in the bin the flags ask for."""
    if args.item_scale is not None and args.bin_size is None:
        raise InputError("--item-scale needs --bin-size L W H (--bin-scale S scales the bin and the items together)")
    dataset = load_dataset(args.dataset)
    if args.bin_size is not None:
        return dataset.with_bin(args.bin_size, item_scale=1 if args.item_scale is None else args.item_scale)
    return dataset.scaled(args.bin_scale)


def run(args: argparse.Namespace) -> int:
    dataset = eval_dataset(args)
    if args.instances is not None:
        if args.instances > len(dataset.items):
            raise InputError(f"--instances {args.instances} exceeds the {len(dataset.items)} in {args.dataset}")
        dataset = dataset.head(args.instances)
    if args.deliberate is None:
        policy = make_policy(args.policy, args.checkpoint)
    else:
        budget = None if args.deliberate == DEFAULT_BUDGET_FLAG else args.deliberate
        policy = make_deliberate(args.policy, args.checkpoint, budget, item_types=dataset.item_types)
    result = evaluate(policy, dataset, progress=sys.stderr.isatty() or not args.json)
    L, W, H = result.bin
    print(f"{'policy':<12}{'bin':<14}{'instances':>10}{'Uti':>9}{'Sta':>8}{'Num':>7}{'decision ms':>13}")
    print(
        f"{result.policy:<12}{f'{L}x{W}x{H}':<14}{result.instances:>10}{100 * result.uti:>8.1f}%"
        f"{result.sta:>8.3f}{result.num:>7.1f}{result.decision_ms:>13.3f}"
    )
    if args.json:
        from cell.cli import print_json

        print_json(result.summary())
    return 0
