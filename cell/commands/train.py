"""`gopt-cell train`: PPO training of GOPT, resumable, with CSV log, curve and checkpoints.

Configuration: the paper's defaults, then `--preset`, then `--config FILE.toml`
(sections [ppo], [env], [network], key `seed`), then the flags given explicitly.
A directory that already holds a run is resumed with its saved config; `--total-steps`
and `--learning-rate` given then move its lr schedule (the horizon and the peak of the
linear decay; without them the run keeps its own); the other config flags and an
`--init-from` given then are reported and ignored. A new run `--init-from` a checkpoint
takes that checkpoint's network (the preset's and a config file's [network] keys over it).

`--cell P` and/or `--catalog C` (with `--buffer-cm`, `--buffer-mode`, `--pick-faces`) train
on the cell's own items instead of RS ones (`cell.item_stream.ItemStream`): the bin is the
cell's grid, the item types and their chances the catalog's boxes on the faces the pick puts
up, buffered as the episode buffers them, and the evaluations pack the first
`--eval-instances` of its seeded piles from seed `EVAL_PILE_SEED` on (apart from the seeds
`eval` and `run` measure with); the checkpoints record the stream (`stream` in their JSON),
which `--checkpoint auto` matches.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from cell.cli import finite_float, int_at_most, seed_arg
from cell.commands.episode_args import STREAM_FLAGS, add_stream_arguments, item_stream
from cell.records import check_out_dir
from policy.bounds import FieldError, arg_type, read_toml
from policy.dataset import MAX_BIN_SIDE
from policy.errors import InputError

HELP = "train the GOPT policy with PPO (resumable)"

# PPOConfig fields that have a flag of the same name
PPO_FLAGS = {
    "num_envs": int, "num_steps": int, "minibatch_size": int, "update_epochs": int, "learning_rate": float,
    "ent_coef": float, "clip_coef": float, "gae_lambda": float, "max_grad_norm": float,
}
# PPOConfig switches with a --name / --no-name flag
PPO_SWITCHES = ("norm_adv", "bf16_rollout", "bf16_update")
# what a config file may hold: these tables, and the key `seed`
CONFIG_SECTIONS = ("ppo", "env", "network")
# --learning-rate: above 0 (0 trains nothing; a config file may still say 0 to freeze the
# weights) and at most policy.ppo.MAX_LEARNING_RATE, repeated so that the flags load without torch
MAX_LEARNING_RATE = 1.0
# the training run's evaluation piles start here: apart from the seeds `eval --cell` (0..199 by
# default) and the physics episodes (0..19) are measured on, so choosing `best` picks no seed
EVAL_PILE_SEED = 100_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, help="TOML file with [ppo], [env], [network] sections")
    parser.add_argument("--preset", help="named settings from policy.ppo.PRESETS (default: paper)")
    parser.add_argument("--out", type=Path, default=Path("runs/train"), help="run directory (default runs/train)")
    parser.add_argument("--total-steps", type=int, help="env steps to train for (also the lr-decay horizon)")
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"),
                        help="auto (default): CUDA when there is one, else the CPU; a run resumes on either")
    parser.add_argument("--seed", type=seed_arg)
    parser.add_argument("--threads", type=arg_type(int, "[1, 1024]"), help="torch CPU threads (e.g. 1 to leave a core free)")
    parser.add_argument("--eval-every", type=int, default=200_000, help="env steps between evaluations (0: none)")
    parser.add_argument("--eval-instances", type=int, default=100,
                        help="first N sequences of the test file (0: no evaluation)")
    parser.add_argument("--eval-dataset", type=Path, help="test file (default policy/data/rs10_test.npz)")
    parser.add_argument("--checkpoint-every", type=int, default=100_000, help="env steps between checkpoints")
    parser.add_argument("--resume", action="store_true", help="require an existing run in --out and continue it")
    parser.add_argument("--init-from", type=Path, metavar="CKPT",
                        help="start a new run from this policy checkpoint's weights (.safetensors)")
    parser.add_argument("--bin-size", type=int_at_most(MAX_BIN_SIDE), nargs=3, metavar=("L", "W", "H"),
                        help=f"the training bin, sides at most {MAX_BIN_SIDE} cells")
    parser.add_argument("--normalization", choices=("per_axis", "max_dim"))
    parser.add_argument("--transformer", choices=("pt", "none", "mlp"), help="ablation: pt | none | mlp")
    for name in PPO_SWITCHES:
        parser.add_argument(f"--{name.replace('_', '-')}", action=argparse.BooleanOptionalAction, default=None)
    for name, kind in PPO_FLAGS.items():
        if name == "learning_rate":
            kind = finite_float(0, MAX_LEARNING_RATE)
        parser.add_argument(f"--{name.replace('_', '-')}", type=kind, dest=name)
    add_stream_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON line")


def read_config(path: Path) -> dict:
    """The training config file's tables; InputError for a section or key it may not hold."""
    data = read_toml(path)
    allowed = f"{', '.join(f'[{name}]' for name in CONFIG_SECTIONS)} and the key seed"
    for key, value in data.items():
        if key in CONFIG_SECTIONS and not isinstance(value, dict):
            raise InputError(f"config {path}: {key} must be a [{key}] section, got {value!r}")
        if key not in CONFIG_SECTIONS and key != "seed":
            what = f"section [{key}]" if isinstance(value, dict) else f"key {key}"
            raise InputError(f"config {path}: unknown {what}; a training config holds {allowed}")
    return data


def build_config(args: argparse.Namespace, stream=None):
    """The run's config from the preset, the config file, the flags and `stream` (the cell's
    items, `cell.item_stream.ItemStream`)."""
    from policy.checkpoint import policy_record
    from policy.ppo import PRESETS, TrainConfig

    preset = args.preset or "paper"
    if preset not in PRESETS:
        raise InputError(f"unknown preset '{preset}'; choose from {', '.join(PRESETS)}")
    layers = [PRESETS[preset]]
    if args.init_from is not None:  # its network, under the preset's and the file's [network] keys
        layers.insert(0, {"network": policy_record(args.init_from).get("network") or {}})
    if args.config is not None:
        layers.append(read_config(args.config))
    merged: dict = {"ppo": {}, "env": {}, "network": {}}
    for layer in layers:
        for key, value in layer.items():
            if isinstance(value, dict):
                merged.setdefault(key, {}).update(value)
            else:
                merged[key] = value
    ppo = merged["ppo"]
    for name in PPO_FLAGS:
        if getattr(args, name) is not None:
            ppo[name] = getattr(args, name)
    if args.total_steps is not None:
        ppo["total_steps"] = args.total_steps
    for name in PPO_SWITCHES:
        if getattr(args, name) is not None:
            ppo[name] = getattr(args, name)
    if args.bin_size is not None and stream is not None:
        raise InputError("--bin-size: with --cell or --catalog the bin is the cell's grid")
    if args.bin_size is not None:
        merged["env"]["bin_size"] = list(args.bin_size)
    if stream is not None:
        if fixed := [key for key in ("bin_size", "item_types", "item_probs") if key in merged["env"]]:
            raise InputError(f"[env] {', '.join(fixed)}: with --cell or --catalog the bin and the items are the cell's")
        types, probabilities = stream.item_types()
        merged["env"].update(bin_size=list(stream.bin_cells), item_types=types.tolist(),
                             item_probs=probabilities.tolist())
    if args.normalization is not None:
        merged["env"]["normalization"] = args.normalization
    if args.transformer is not None:
        merged["network"]["transformer"] = args.transformer
    if args.seed is not None:
        merged["seed"] = args.seed
    try:
        return TrainConfig.from_dict(merged)  # every value checked by its field's declared bounds
    except ValueError as exc:  # InputError too
        raise InputError(f"invalid training config: {exc}") from None


def config_flags_given(args: argparse.Namespace) -> list[str]:
    """The flags given that shape what a new run learns; a resumed run keeps its saved
    config, so these do nothing there (--learning-rate and --total-steps move its schedule)."""
    names = ["config", "preset", "seed", "bin_size", "normalization", "transformer", *PPO_SWITCHES,
             *(name for name in PPO_FLAGS if name != "learning_rate"), "cell", "catalog", *STREAM_FLAGS]
    return [f"--{name.replace('_', '-')}" for name in names if getattr(args, name) is not None]


def run_options(args: argparse.Namespace):
    """How the run is driven (not what it learns): out dir, device, evals, checkpoints,
    and the lr schedule a resumed run moves to (only when --total-steps or --learning-rate is given)."""
    from policy.ppo import resolve_device
    from policy.training import RunOptions

    try:
        options = RunOptions(
            out_dir=args.out,
            device=resolve_device(args.device).type,
            eval_every=args.eval_every,
            eval_instances=args.eval_instances,
            checkpoint_every=args.checkpoint_every,
            progress=not args.no_progress,
            init_from=args.init_from,
            total_steps=args.total_steps,
            learning_rate=args.learning_rate,
        )
    except FieldError as exc:  # each field is the flag of its name
        raise InputError(f"--{exc.name.replace('_', '-')} {exc.problem}") from None
    return options if args.eval_dataset is None else replace(options, eval_dataset=args.eval_dataset)


def run(args: argparse.Namespace) -> int:
    from cell.cli import print_json
    from policy.training import TrainingRun, set_threads

    check_out_dir(args.out)  # a file, or a folder under one, fails now, not at the first checkpoint
    set_threads(args.threads)
    stream = item_stream(args)
    if stream is not None and args.eval_dataset is not None:
        raise InputError("--eval-dataset: with --cell or --catalog the evaluations pack the cell's seeded piles")
    config, options = build_config(args, stream), run_options(args)
    eval_piles = (stream.piles(options.eval_instances, EVAL_PILE_SEED)
                  if stream is not None and options.eval_every > 0 and options.eval_instances > 0 else None)
    training = TrainingRun(config, options, resume=True if args.resume else None,
                           eval_data=eval_piles, stream=None if stream is None else stream.describe())
    notes = training.notes
    if training.resumed and (ignored := config_flags_given(args)):
        notes = [*notes, f"{', '.join(ignored)}: ignored, a resumed run keeps its saved config "
                         "(--total-steps and --learning-rate move its lr schedule)"]
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    summary = training.run()
    if args.json:
        print_json(summary)
    else:
        print(f"trained to {summary['env_steps']} env steps in {summary['out']} on {summary['device']}; "
              f"best eval Uti {summary['best_eval_uti']}")
    return 0
