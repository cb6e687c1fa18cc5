"""`gopt-cell dataset`: write a fixed RS test file (SPEC §2 format) from a seed.

With the defaults it rewrites the shipped `rs10_test.npz` item for item. The real cell's
test file, whose 300-item sequences outlast its 80 x 52 x 30 bin:
`gopt-cell dataset --bin-size 80 52 30 --item-scale 3 --length 300 --seed 8
--out policy/data/rs_cell_test.npz`.
"""

from __future__ import annotations

import argparse

from cell.cli import int_at_most, seed_arg
from policy.dataset import MAX_FILE_SIDE, MAX_INSTANCES, MAX_ITEMS, MAX_LENGTH, sample_rs_dataset, save_dataset
from policy.errors import InputError

HELP = "write a fixed RS test file of item sequences from a seed"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="the .npz to write (replaced atomically)")
    parser.add_argument("--bin-size", type=int_at_most(MAX_FILE_SIDE), nargs=3, default=(10, 10, 10),
                        metavar=("L", "W", "H"),
                        help=f"the bin, in grid cells, sides at most {MAX_FILE_SIDE} (default 10 10 10)")
    parser.add_argument("--item-scale", type=int_at_most(MAX_FILE_SIDE), default=1,
                        help="item types {1..5}^3 times K (default 1)")
    parser.add_argument("--instances", type=int_at_most(MAX_INSTANCES), default=1000,
                        help=f"number of sequences, at most {MAX_INSTANCES} (default 1000)")
    parser.add_argument("--length", type=int_at_most(MAX_LENGTH), default=150,
                        help=f"items per sequence, at most {MAX_LENGTH} (default 150)")
    parser.add_argument("--seed", type=seed_arg, default=7, help="numpy default_rng seed (default 7, the shipped file's)")


def run(args: argparse.Namespace) -> int:
    if args.instances * args.length > MAX_ITEMS:  # each flag within its range, the file not
        raise InputError(f"--instances {args.instances} x --length {args.length} is "
                         f"{args.instances * args.length} items; at most {MAX_ITEMS} are allowed")
    dataset = sample_rs_dataset(args.instances, args.length, args.seed, args.bin_size, args.item_scale)
    try:
        save_dataset(args.out, dataset, args.seed)
    except OSError as exc:
        raise InputError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    print(f"wrote {args.out}: {dataset.description}")
    return 0
