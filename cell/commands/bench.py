"""`gopt-cell bench SUBJECT`: throughput benchmarks, each living next to the code it measures."""

from __future__ import annotations

import argparse
import importlib

from cell.cli import finite_float, int_at_most, seed_arg
from cell.commands.episode_args import add_cell_arguments, buffer_arg, episodes_arg, max_items_arg
from policy.dataset import MAX_BIN_SCALE
from policy.errors import InputError

HELP = "benchmark a subject (env, train, cell, episode, perception, video)"

# subject -> (module, function); imported only when asked for
SUBJECTS: dict[str, tuple[str, str]] = {
    "env": ("policy.benchmark", "bench_env"),
    "train": ("policy.train_benchmark", "bench_train"),
    "cell": ("cell.benchmark", "bench_cell"),
    "episode": ("cell.benchmark_episode", "bench_episode"),
    "perception": ("perception.benchmark", "bench_perception"),
    "video": ("cell.video", "bench_video"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("subject", help=f"one of {', '.join(SUBJECTS)}")
    parser.add_argument("--bin-scale", type=int_at_most(MAX_BIN_SCALE), default=1,
                        help=f"Bin-10 S: a (10 S)^3 bin with RS items x S (S at most {MAX_BIN_SCALE})")
    parser.add_argument("--num-envs", type=int_at_most(4096), default=64, help="parallel environments, at most 4096")
    parser.add_argument("--seconds", type=finite_float(0, 86_400), default=3.0,
                        help="measured duration, more than 0 and at most a day (default 3)")
    parser.add_argument("--preset", help="train: training preset (default paper)")
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"),
                        help="train: where the network runs (default auto: CUDA when there is one)")
    parser.add_argument("--init-from", metavar="CKPT",
                        help="train: start from this policy checkpoint's weights (its EMS counts set the batch shapes)")
    episode = parser.add_argument_group("episode")
    episode.add_argument("--episodes", type=episodes_arg, help="episodes, seeds seed .. seed+N-1 (default 1)")
    add_cell_arguments(episode)
    episode.add_argument("--policy", help="packing policy (default: the config's, gopt)")
    episode.add_argument("--noise", help="sensing noise profile (default: the config's, nominal)")
    episode.add_argument("--buffer-cm", type=buffer_arg, metavar="B|adaptive",
                         help="buffer around each box, cm, or adaptive (default: the config's)")
    episode.add_argument("--seed", type=seed_arg, help="seed of the first episode (default 0)")
    episode.add_argument("--max-items", type=max_items_arg, metavar="K",
                         help="stop after K items, K at least 1 (default: the config's, no cap)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line")


def _bench_function(subject: str):
    if subject not in SUBJECTS:
        raise InputError(f"unknown bench subject '{subject}'; choose from {', '.join(SUBJECTS)}")
    module, name = SUBJECTS[subject]
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        raise InputError(f"bench subject {subject} not available") from None


def run(args: argparse.Namespace) -> int:
    function = _bench_function(args.subject)
    for flag, value in (("--bin-scale", args.bin_scale), ("--num-envs", args.num_envs)):
        if value < 1:  # every subject: one that does not use the flag would take 0 silently
            raise InputError(f"{flag} must be at least 1, got {value}")
    result = function(args)
    for key, value in result.items():
        shown = f"{value:,.1f}" if isinstance(value, float) and abs(value) >= 100 else (
            f"{value:.4g}" if isinstance(value, float) else value
        )
        print(f"{key:>14}: {shown}")
    if args.json:
        from cell.cli import print_json

        print_json(result)
    return 0
