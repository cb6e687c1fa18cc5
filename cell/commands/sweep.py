"""`gopt-cell sweep`: buffers x noise profiles x seeded episodes -> jsonl, csv and plot."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from cell.cli import all_crashed, print_json
from cell.commands.episode_args import (
    MAX_EPISODES, add_episode_arguments, count_arg, episode_config, episodes_arg, load_cell_config, positive_episodes,
)
from cell.episode_config import ADAPTIVE
from cell.records import check_out_dir
from cell.sweep import BACKENDS, grid_jobs, run_jobs
from cell.sweep_report import sweep_rows, write_csv, write_markdown, write_plot
from policy.errors import InputError

HELP = "sweep buffer sizes and noise profiles over many seeded episodes (local pool or Ray)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--buffers", required=True, metavar="B1,B2,...", help="buffers in cm, or adaptive, e.g. 0,0.35,0.7,adaptive")
    parser.add_argument("--noise", default="nominal", metavar="N1,N2,...", help="noise profiles (default nominal)")
    parser.add_argument("--policies", metavar="P1,P2,...",
                        help="packing policies, each on the same seeds (default: the config's, gopt)")
    parser.add_argument("--staging", metavar="K1,K2,...",
                        help="staging shelves to sweep, in slots, e.g. 0,1,3 (default: the config's [staging] slots)")
    parser.add_argument("--episodes", type=episodes_arg, required=True, help="seeded episodes per buffer x noise")
    parser.add_argument("--workers", type=count_arg(MAX_EPISODES), default=os.cpu_count() or 1,
                        help="parallel episodes (default: cores)")
    parser.add_argument("--oversubscribe", action="store_true",
                        help="run --workers as given even above this machine's cores (default: capped, with a warning)")
    parser.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool or Ray")
    parser.add_argument("--ray-address", metavar="HOST:PORT", help="join this Ray cluster (default: start a local one)")
    parser.add_argument("--out", required=True, help="output folder; a rerun skips finished episodes")
    add_episode_arguments(parser, grid=True)


def parse_buffers(text: str) -> list[float | str]:
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise InputError("--buffers needs at least one value, e.g. 0,0.35,0.7,adaptive")
    try:
        # + 0.0: -0 is 0 (IEEE -0.0 + 0.0 == +0.0), shown as 0
        values = [p if p == ADAPTIVE else float(p) + 0.0 for p in parts]
    except ValueError:
        raise InputError(f"--buffers must be numbers in cm or {ADAPTIVE}, separated by commas, got {text!r}") from None
    if len(set(values)) != len(values):
        raise InputError(f"--buffers lists a value twice: {text!r}")
    if any(isinstance(v, float) and not math.isfinite(v) for v in values):
        raise InputError(f"--buffers must be finite numbers, got {text!r}")
    return values


def parse_slots(text: str) -> list[int]:
    """`--staging 0,1,3`: distinct whole numbers of slots (each checked by StagingConfig)."""
    try:
        slots = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise InputError(f"--staging must be whole numbers of slots separated by commas, got {text!r}") from None
    if not slots or len(set(slots)) != len(slots):
        raise InputError(f"--staging needs distinct numbers of slots separated by commas, got {text!r}")
    return slots


def parse_names(text: str, flag: str) -> list[str]:
    names = [p.strip() for p in text.split(",") if p.strip()]
    if not names or len(set(names)) != len(names):
        raise InputError(f"{flag} needs distinct names separated by commas, got {text!r}")
    return names


def capped_workers(workers: int, local: bool, forced: bool = False) -> int:
    """`--workers`, at most this machine's cores when the episodes run on it (a local pool or
    a local Ray), with a one-line warning: more processes than cores only contend (`forced`:
    as given, still warned about)."""
    cores = os.cpu_count() or 1
    if local and workers > cores and forced:
        print(f"gopt-cell sweep: warning: --workers {workers} is more than the {cores} cores (--oversubscribe)",
              file=sys.stderr)
        return workers
    if local and workers > cores:
        print(f"gopt-cell sweep: warning: --workers {workers} is more than the {cores} cores; using {cores}",
              file=sys.stderr)
        return cores
    return workers


def run(args: argparse.Namespace) -> int:
    from cell.episode import check_episode_inputs, run_episode

    buffers, noises = parse_buffers(args.buffers), parse_names(args.noise, "--noise")
    policies = parse_names(args.policies, "--policies") if args.policies is not None else []
    if policies and args.policy:
        raise InputError("give --policy or --policies, not both")
    positive_episodes(args.episodes)
    if args.backend == "local" and args.ray_address:
        raise InputError("--ray-address needs --backend ray")
    cell_config = load_cell_config(args)
    base = episode_config(args, cell_config)
    stagings = parse_slots(args.staging) if args.staging is not None else []
    jobs = grid_jobs(cell_config, base, buffers, noises, args.episodes, policies, stagings)  # checks every buffer and shelf
    from cell.robot.reach import check_reach  # MuJoCo: only once the flags are checked

    for cell in {job.cell.staging.slots: job.cell for job in jobs if job.cell is not None}.values():
        check_reach(cell)  # each shelf's slots within the arm's reach: one line, exit 2
    for cfg in {(j.config.policy, j.config.noise, j.config.checkpoint): j.config for j in jobs}.values():
        check_episode_inputs(cfg)
    out = check_out_dir(args.out)
    workers = capped_workers(args.workers, local=args.ray_address is None, forced=args.oversubscribe)  # after the checks
    records = run_jobs(jobs, cell_config, out, run_episode, workers=workers, backend=args.backend,
                       address=args.ray_address)
    rows = sweep_rows(records)
    write_csv(rows, Path(out) / "sweep.csv")
    write_plot(rows, Path(out) / "sweep.png")
    write_markdown(rows, records, Path(out) / "sweep.md")
    text = sys.stderr if args.json else sys.stdout
    for row in rows:
        uti = row["utilization_success_mean"]
        shelf = f" staging {row['staging']}" if "staging" in row else ""
        print(f"{row['policy']:8s} noise {row['noise']:8s} buffer {row['buffer']:>8s}{shelf}: {row['episodes']} episodes, "
              f"success {100 * row['success_rate']:5.1f}%, utilization of successful "
              f"{'-' if math.isnan(uti) else f'{100 * uti:.1f}%'}", file=text)
    print(f"wrote {out}/episodes.jsonl, sweep.csv, sweep.png, sweep.md", file=text)
    if args.json:
        finite = [{k: None if isinstance(v, float) and math.isnan(v) else v for k, v in r.items()} for r in rows]
        print_json({"out": str(out), "episodes": len(records), "crashed": sum(1 for r in records if r.get("error")),
                    "rows": finite})
    return all_crashed("sweep", records)
