"""`gopt-cell eval`: a packing policy on a fixed dataset file (Uti, Sta, Num, decision ms).

The bin: the file's own (default), `--bin-scale S` (Bin-10 S: bin and items times S, the
paper's Table II), or `--bin-size L W H` with `--item-scale K` (items times K, default 1).
The real cell's grid is `--bin-size 80 52 30 --item-scale 3`: the Bin-30 items
{3, 6, .., 15}^3 in the 80 x 52 x 30 packing bin (SPEC §4), the same 1000 sequences.

`--cell P` and/or `--catalog C` (with `--buffer-cm`, `--buffer-mode`, `--pick-faces`, as
`train` takes them) pack the cell's own seeded piles instead (`cell.item_stream`): `--instances`
piles (default 200) of seeds `--seed` (default 0) on, each the boxes of the physics episode of
that seed on the faces the pick rule puts up, in the cell's grid cells; `--deliberate` then
draws its futures from the same stream. `--checkpoint auto` takes the checkpoint fine-tuned
for that cell, catalog and buffer where there is one (else the shipped one) and says which.
"""

from __future__ import annotations

import argparse
import sys

from cell.cli import int_at_most, seed_arg
from cell.commands.episode_args import DEFAULT_BUDGET_FLAG, add_stream_arguments, item_stream
from policy.dataset import (
    DEFAULT_DATASET, MAX_BIN_SCALE, MAX_BIN_SIDE, MAX_INSTANCES, MAX_ITEM_SCALE, Dataset, load_dataset,
)
from policy.errors import InputError
from policy.evaluate import evaluate
from policy.registry import DEFAULT_CHECKPOINTS, POLICY_NAMES, checkpoint_sha256, make_deliberate, make_policy

HELP = "evaluate a packing policy on a dataset of item sequences, or on the cell's own seeded piles"
DEFAULT_PILES = 200  # `--cell`/`--catalog` without --instances


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", required=True,
                        help=f"one of {', '.join(POLICY_NAMES)}, or a plug-in package.module:Name")
    parser.add_argument("--checkpoint", default=None, metavar="FILE|auto",
                        help="checkpoint file for a learned policy; auto: the one fine-tuned for --cell/--catalog "
                             "and the buffer where policy/checkpoints/ holds one, else the shipped one")
    parser.add_argument("--dataset", default=None, help="dataset .npz (default: shipped rs10_test)")
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--bin-scale", type=int_at_most(MAX_BIN_SCALE), default=None,
                      help=f"multiply the bin and every item by S (Bin-10 S), at most {MAX_BIN_SCALE}")
    size.add_argument("--bin-size", type=int_at_most(MAX_BIN_SIDE), nargs=3, metavar=("L", "W", "H"),
                      help=f"another bin, sides at most {MAX_BIN_SIDE}; items scaled by --item-scale "
                           "(the real cell: 80 52 30 --item-scale 3)")
    parser.add_argument("--item-scale", type=int_at_most(MAX_ITEM_SCALE), default=None,
                        help="with --bin-size: multiply every item by K")
    parser.add_argument("--instances", type=int_at_most(MAX_INSTANCES), default=None,
                        help=f"evaluate the first N instances (the cell's piles: N piles, default {DEFAULT_PILES})")
    parser.add_argument("--seed", type=seed_arg, default=None, help="the cell's piles: the first pile's seed (default 0)")
    add_stream_arguments(parser)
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
    if args.seed is not None:
        raise InputError("--seed: a dataset file's sequences are fixed; the seeded piles need --cell or --catalog")
    dataset = load_dataset(args.dataset or DEFAULT_DATASET)
    if args.bin_size is not None:
        dataset = dataset.with_bin(args.bin_size, item_scale=1 if args.item_scale is None else args.item_scale)
    else:
        dataset = dataset.scaled(1 if args.bin_scale is None else args.bin_scale)
    if args.instances is not None:
        if args.instances > len(dataset.items):
            raise InputError(f"--instances {args.instances} exceeds the {len(dataset.items)} in {args.dataset}")
        dataset = dataset.head(args.instances)
    return dataset


def checkpoint_of(args: argparse.Namespace, stream) -> str | None:
    """`--checkpoint`, with `auto` made the file for the stream's cell (None: the policy's own)."""
    if args.checkpoint != "auto":
        return args.checkpoint
    if args.policy not in DEFAULT_CHECKPOINTS:
        return None
    from cell.item_stream import auto_checkpoint

    return str(auto_checkpoint(stream))


def run(args: argparse.Namespace) -> int:
    stream = item_stream(args)
    if stream is None:
        dataset, futures = eval_dataset(args), {}
    else:
        given = [flag for flag, value in (("--dataset", args.dataset), ("--bin-scale", args.bin_scale),
                                          ("--bin-size", args.bin_size), ("--item-scale", args.item_scale))
                 if value is not None]
        if given:
            raise InputError(f"{', '.join(given)}: with --cell or --catalog the items are the cell's seeded piles")
        dataset = stream.piles(DEFAULT_PILES if args.instances is None else args.instances,
                               0 if args.seed is None else args.seed)
        types, probabilities = stream.item_types()
        futures = {"item_types": types, "probabilities": probabilities}
    checkpoint = checkpoint_of(args, stream)
    if args.deliberate is None:
        policy = make_policy(args.policy, checkpoint)
    else:
        budget = None if args.deliberate == DEFAULT_BUDGET_FLAG else args.deliberate
        policy = make_deliberate(args.policy, checkpoint, budget, **(futures or {"item_types": dataset.item_types}))
    result = evaluate(policy, dataset, progress=sys.stderr.isatty() or not args.json)
    L, W, H = result.bin
    print(f"{'policy':<12}{'bin':<14}{'instances':>10}{'Uti':>9}{'Sta':>8}{'Num':>7}{'decision ms':>13}")
    print(
        f"{result.policy:<12}{f'{L}x{W}x{H}':<14}{result.instances:>10}{100 * result.uti:>8.1f}%"
        f"{result.sta:>8.3f}{result.num:>7.1f}{result.decision_ms:>13.3f}"
    )
    if stream is not None:
        print(f"items: {dataset.description}")
    if args.json:
        from cell.cli import print_json

        made_by = {"checkpoint_sha256": checkpoint_sha256(args.policy, checkpoint)}
        print_json({**result.summary(), **made_by, **({} if stream is None else {"stream": stream.describe()})})
    return 0
