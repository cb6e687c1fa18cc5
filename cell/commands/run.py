"""`gopt-cell run`: full pick-and-pack episodes headless -> DIR/episodes.jsonl (+ videos)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from functools import partial
from pathlib import Path

from cell.cli import all_crashed, print_json
from cell.commands.episode_args import (
    add_episode_arguments, add_video_arguments, episode_config, episodes_arg, load_cell_config, positive_episodes,
    video_flags_given, video_settings,
)
from cell.item_stream import resolve_checkpoint
from cell.records import check_out_dir, format_summary, summarize
from cell.sweep import Job, episode_key, run_jobs

HELP = "run pick-and-pack episodes in the digital twin and record them"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--episodes", type=episodes_arg, default=1, help="episodes, seeds seed .. seed+N-1 (default 1)")
    parser.add_argument("--out", default="runs/latest", help="output folder (default runs/latest)")
    parser.add_argument("--video", action="store_true", help="also film each episode to DIR/episode_seed<S>.mp4")
    add_episode_arguments(parser)
    add_video_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from cell.episode import EpisodeWithVideo, check_episode_inputs, run_episode, video_file

    positive_episodes(args.episodes)
    cell_config = load_cell_config(args)
    base = resolve_checkpoint(cell_config, episode_config(args, cell_config))
    check_episode_inputs(base)
    settings = video_settings(args) if args.video else None
    out = check_out_dir(args.out)
    if not args.video and (ignored := video_flags_given(args)):  # after the checks: a warning, then the work
        print(f"gopt-cell run: warning: {', '.join(ignored)} ignored without --video", file=sys.stderr)
    jobs = []
    for i in range(args.episodes):
        cfg = dataclasses.replace(base, seed=base.seed + i)
        jobs.append(Job(i, cfg, episode_key(cell_config, cfg)))
    episode_fn = EpisodeWithVideo(out, settings) if settings else partial(run_episode, progress=True)
    records = run_jobs(jobs, cell_config, out, episode_fn)
    summary = summarize(records)
    text = sys.stderr if args.json else sys.stdout
    print(format_summary(summary), file=text)
    print(f"records: {Path(out) / 'episodes.jsonl'}", file=text)
    for r in records if settings else ():
        print(f"video: {video_file(out, r['seed'])}", file=text)
    if args.json:
        print_json(summary)
    return all_crashed("run", records)
