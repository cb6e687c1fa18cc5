"""`gopt-cell video`: one rollout as an H.264 mp4 (overview, depth and heightmap insets)."""

from __future__ import annotations

import argparse
import contextlib
import sys

from cell.cli import print_json
from cell.item_stream import resolve_checkpoint
from cell.records import make_out_dir
from cell.commands.episode_args import (
    add_episode_arguments, add_video_arguments, episode_config, load_cell_config, video_path, video_settings,
)

HELP = "export a video of one pick-and-pack rollout"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="F.mp4", help="video file to write")
    add_episode_arguments(parser)
    add_video_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from cell.episode import VideoOutput, check_episode_inputs, run_episode

    out = video_path(args.out)
    settings = video_settings(args)
    cell_config = load_cell_config(args)
    cfg = resolve_checkpoint(cell_config, episode_config(args, cell_config))
    check_episode_inputs(cfg)
    created = [p for p in (out.parent, *out.parent.parents) if not p.exists()]  # deepest first
    make_out_dir(out.parent)
    try:
        record = run_episode(cell_config, cfg, video=VideoOutput(out, settings), progress=True)
    except BaseException:  # a failed or interrupted video leaves no empty folder behind
        for folder in created:
            with contextlib.suppress(OSError):  # not empty: something else was put there
                folder.rmdir()
        raise
    result = {
        "out": str(out), "seed": cfg.seed, "items_packed": record.items_packed,
        "utilization": record.utilization, "success": record.success, "sim_s": record.sim_s,
        "fps": settings.fps, "size": [settings.width, settings.height],
    }
    print(f"wrote {out}: {record.items_packed} items, utilization {100 * record.utilization:.1f}%, "
          f"{'success' if record.success else 'failed'}", file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print_json(result)
    return 0
