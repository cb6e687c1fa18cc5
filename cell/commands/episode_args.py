"""Arguments shared by `run`, `sweep` and `video`, and their checks before any work starts.

Precedence: a flag given on the command line, else the `[episode]` table of
`--config FILE.toml`, else the defaults of `EpisodeConfig`. Every check here runs
before an output file is touched, so bad input leaves earlier results as they were.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from cell.cli import seed_arg
from cell.config import CellConfig
from cell.episode_config import EpisodeConfig
from cell.records import check_out_dir
from cell.video import VideoSettings
from policy.errors import InputError


def add_episode_arguments(parser: argparse.ArgumentParser, grid: bool = False) -> None:
    """Flags for one episode's settings; `grid` (sweep) takes lists of buffers and noises."""
    parser.add_argument("--config", metavar="FILE.toml", help="cell configuration (every parameter)")
    parser.add_argument("--seed", type=seed_arg, help="seed of the first episode (default 0)")
    parser.add_argument("--policy", help="packing policy: gopt (default) or a heuristic name")
    parser.add_argument("--checkpoint", metavar="FILE", help="policy weights (default: the shipped ones)")
    parser.add_argument("--max-items", type=int, metavar="K", help="stop after K items (default: no cap)")
    if not grid:
        parser.add_argument("--buffer-cm", type=float, metavar="B",
                            help="buffer on every side of a box, cm (default 0.7)")
        parser.add_argument("--noise", help="sensing noise profile: none, nominal (default) or high")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line at the end")


def add_video_arguments(parser: argparse.ArgumentParser) -> None:
    d = VideoSettings()
    parser.add_argument("--fps", type=float, default=d.fps, help=f"video frame rate (default {d.fps:g})")
    parser.add_argument("--size", type=int, nargs=2, default=(d.width, d.height), metavar=("W", "H"),
                        help=f"video size in pixels (default {d.width} {d.height})")
    parser.add_argument("--video-speed", type=float, default=d.speed,
                        help=f"simulated seconds per video second (default {d.speed:g})")


def video_settings(args: argparse.Namespace) -> VideoSettings:
    return VideoSettings(fps=args.fps, width=args.size[0], height=args.size[1], speed=args.video_speed)


def load_cell_config(args: argparse.Namespace) -> CellConfig:
    return CellConfig.from_toml(args.config) if args.config else CellConfig()


def episode_config(args: argparse.Namespace, cell_config: CellConfig) -> EpisodeConfig:
    """The base episode config: config file values overridden by the flags given."""
    base = cell_config.episode
    flags: dict[str, Any] = {
        "seed": args.seed, "policy": args.policy, "checkpoint": args.checkpoint,
        "max_items": args.max_items,
        "buffer_cm": getattr(args, "buffer_cm", None), "noise": getattr(args, "noise", None),
    }
    return dataclasses.replace(base, **{k: v for k, v in flags.items() if v is not None})


def positive_episodes(n: int) -> int:
    if not 1 <= n <= 100_000:
        raise InputError(f"episodes must be between 1 and 100000, got {n}")
    return n


def video_path(path: str) -> Path:
    out = Path(path)
    if out.suffix.lower() != ".mp4":
        raise InputError(f"video output must be an .mp4 file, got {path}")
    if out.is_dir():
        raise InputError(f"video output {path} is a folder")
    check_out_dir(out.parent)
    return out
