"""Arguments shared by `run`, `sweep` and `video`, and their checks before any work starts.

Precedence: a flag given on the command line, else the `[episode]` table of
`--config FILE.toml`, else the defaults of `EpisodeConfig`. Every check here runs
before an output file is touched, so bad input leaves earlier results as they were.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from cell.cli import seed_arg
from cell.config import CellConfig, preset_names, with_staging
from cell.episode_config import ADAPTIVE, FIXED_BUFFER_MODES, MAX_ITEMS_CAP, EpisodeConfig, with_buffer
from cell.planning.futures import PICK_FACES
from cell.scene.catalog import catalog_names
from cell.records import check_out_dir
from cell.video import FPS_RANGE, PIXELS_RANGE, SPEED_RANGE, VideoSettings
from policy.bounds import arg_type
from policy.errors import InputError

DEFAULT_BUDGET_FLAG = "default"  # `--deliberate` alone
MAX_EPISODES = 100_000


def count_arg(hi: int):
    """argparse type for a count (episodes, items, workers): an integer in [1, hi], so 0 or
    below is a one-line error naming the flag, exit 2."""
    return arg_type(int, f"[1, {hi}]")


episodes_arg = count_arg(MAX_EPISODES)
max_items_arg = count_arg(MAX_ITEMS_CAP)  # the flag has no 0: leave it out for no cap


def add_preset_and_catalog(parser: argparse.ArgumentParser | argparse._ArgumentGroup, config: bool = True) -> None:
    """--cell and --catalog (and, with `config`, --config FILE.toml between them)."""
    parser.add_argument("--cell", metavar="PRESET",
                        help=f"cell preset to start from: {', '.join(preset_names())} (default: the default cell)")
    if config:
        parser.add_argument("--config", metavar="FILE.toml", help="cell configuration over the preset (every parameter)")
    parser.add_argument("--catalog", metavar="NAME|FILE.csv",
                        help=f"box catalog of the pile: {', '.join(catalog_names())} or a CSV file (default: the config's)")


def add_buffer_mode(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    parser.add_argument("--buffer-mode", choices=FIXED_BUFFER_MODES,
                        help="per_side: the buffer on every side of a box; gap: neighbours stand the buffer apart "
                             "(default: the config's, per_side)")


def add_cell_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """Flags that choose the cell: a preset, a config file over it, the box catalog."""
    add_preset_and_catalog(parser)
    add_buffer_mode(parser)
    parser.add_argument("--calibration", metavar="FILE.toml",
                        help="the cell's calibration for --buffer-cm adaptive, made by `gopt-cell calibrate` "
                             "(default: the config's [clearance] calibration, else the shipped one of the cell "
                             "preset and noise profile, cell/calibrations/)")


def buffer_arg(text: str) -> float | str:
    """`--buffer-cm`: a number of cm, or `adaptive` (the range is checked by EpisodeConfig)."""
    if text.strip() == ADAPTIVE:
        return ADAPTIVE
    try:
        return float(text) + 0.0  # + 0.0: -0 is 0
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of cm or {ADAPTIVE}, got {text!r}") from None


def add_buffer_cm(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    parser.add_argument("--buffer-cm", type=buffer_arg, metavar="B|adaptive",
                        help="buffer around each box, cm, or adaptive: per side from the cell's error estimate "
                             "(default 0.7)")


def add_stream_arguments(parser: argparse.ArgumentParser) -> None:
    """`train` and `eval`: the cell's own item stream (cell/item_stream.py) instead of RS items."""
    group = parser.add_argument_group("the cell's own items (cell/item_stream.py)")
    add_preset_and_catalog(group, config=False)
    add_buffer_cm(group)
    add_buffer_mode(group)
    group.add_argument("--pick-faces", choices=PICK_FACES,
                       help="the face each box comes up on: area, as often as the face is large (default; what the "
                            "picker's records show), or all, each axis up equally")


def add_episode_arguments(parser: argparse.ArgumentParser, grid: bool = False) -> None:
    """Flags for one episode's settings; `grid` (sweep) takes lists of buffers, noises and policies."""
    add_cell_arguments(parser)
    parser.add_argument("--seed", type=seed_arg, help="seed of the first episode (default 0)")
    parser.add_argument("--policy", help="packing policy: gopt (default), a heuristic name or a plug-in package.module:Name")
    parser.add_argument("--checkpoint", metavar="FILE|auto|shipped",
                        help="policy weights; auto (the default): the ones fine-tuned for this cell, catalog and "
                             "buffer where policy/checkpoints/ holds them, else the shipped ones; shipped: the shipped ones")
    parser.add_argument("--max-items", type=max_items_arg, metavar="K",
                        help="stop after K items, K at least 1 (default: the config's, no cap)")
    parser.add_argument("--deliberate", nargs="?", const=DEFAULT_BUDGET_FLAG, default=None, metavar="K,M,D[,P]",
                        help="deliberate each decision of a learned policy with Monte-Carlo rollouts: its top K "
                             "actions, M futures of depth D drawn from the pile's catalog, where its top action's "
                             "probability is under P (policy/deliberate.py, cell/planning/futures.py); alone: "
                             "the default budget")
    if not grid:
        add_buffer_cm(parser)
        parser.add_argument("--noise", help="sensing noise profile: none, nominal (default) or high")
        parser.add_argument("--staging", type=int, metavar="K",
                            help="slots of the staging shelf: a box that fits nowhere is set aside there and the "
                                 "next decision chooses among the box in hand and the staged ones (default: the "
                                 "config's [staging] slots, 0: no shelf)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line at the end")


# the video flags' dests; their defaults are None, so `run` can tell which were given
VIDEO_FLAGS = {"fps": "--fps", "size": "--size", "video_speed": "--video-speed"}


def add_video_arguments(parser: argparse.ArgumentParser) -> None:
    d = VideoSettings()
    parser.add_argument("--fps", type=arg_type(float, FPS_RANGE),
                        help=f"video frame rate in {FPS_RANGE.text} (default {d.fps:g})")
    parser.add_argument("--size", type=arg_type(int, PIXELS_RANGE), nargs=2, metavar=("W", "H"),
                        help=f"video size in pixels, even, each in {PIXELS_RANGE.text} (default {d.width} {d.height})")
    parser.add_argument("--video-speed", type=arg_type(float, SPEED_RANGE),
                        help=f"simulated seconds per video second, in {SPEED_RANGE.text} (default {d.speed:g})")


def video_settings(args: argparse.Namespace) -> VideoSettings:
    """The video flags given over `VideoSettings`' defaults (checked there)."""
    d = VideoSettings()
    width, height = args.size if args.size is not None else (d.width, d.height)
    return VideoSettings(fps=d.fps if args.fps is None else args.fps, width=width, height=height,
                         speed=d.speed if args.video_speed is None else args.video_speed)


def video_flags_given(args: argparse.Namespace) -> list[str]:
    """The video flags on the command line (what `run` without --video ignores)."""
    return [flag for dest, flag in VIDEO_FLAGS.items() if getattr(args, dest, None) is not None]


def compose_cell_config(cell: str | None, config_file: str | None = None, catalog: str | None = None,
                        calibration: str | None = None) -> CellConfig:
    """The preset (`--cell`), the config file over it, then `--catalog` and `--calibration` over both."""
    config = CellConfig.from_preset(cell) if cell else CellConfig()
    if config_file:
        config = CellConfig.from_toml(config_file, base=config)
    if catalog is not None:  # the pile's catalog checked against this cell's bin and cup
        config = dataclasses.replace(config, pile=dataclasses.replace(config.pile, catalog=catalog))
    if calibration is not None:  # read and checked here (ClearanceConfig): a bad file is one line, exit 2
        config = dataclasses.replace(config, clearance=dataclasses.replace(config.clearance, calibration=calibration))
    return config


def load_cell_config(args: argparse.Namespace) -> CellConfig:
    """The cell the flags ask for (`compose_cell_config`), its reach checked."""
    config = compose_cell_config(getattr(args, "cell", None), getattr(args, "config", None),
                                 getattr(args, "catalog", None), getattr(args, "calibration", None))
    note = config.cup_note  # the cup fitted to the catalog, or one that holds its heaviest boxes only near their centre
    staging = getattr(args, "staging", None)
    if isinstance(staging, int):  # run's one shelf (sweep's list of them is its axis, cell.sweep.grid_jobs)
        config = with_staging(config, staging)
    from cell.robot.reach import check_reach  # MuJoCo: only once the flags are checked

    check_reach(config)  # a box the arm can never carry where the cell needs it: one line, exit 2
    if note:
        print(f"gopt-cell: {note}", file=sys.stderr)
    return config


def episode_config(args: argparse.Namespace, cell_config: CellConfig) -> EpisodeConfig:
    """The base episode config: config file values overridden by the flags given."""
    base = cell_config.episode
    names = ("seed", "policy", "checkpoint", "max_items", "noise")
    flags: dict[str, Any] = {name: getattr(args, name, None) for name in names}
    cfg = dataclasses.replace(base, **{k: v for k, v in flags.items() if v is not None})
    if getattr(args, "deliberate", None) is not None:
        from policy.deliberate import DEFAULT_BUDGET, parse_budget  # torch: only when asked for

        budget = parse_budget(DEFAULT_BUDGET if args.deliberate == DEFAULT_BUDGET_FLAG else args.deliberate)
        cfg = dataclasses.replace(cfg, deliberate=str(budget))
    cfg = buffered(cfg, getattr(args, "buffer_cm", None), getattr(args, "buffer_mode", None))
    if cfg.buffer_mode == ADAPTIVE:  # its calibration (the file given or the shipped one) must be there
        from cell.planning.calibration import calibration_path, load_calibration

        load_calibration(calibration_path(cell_config.clearance.calibration, cell_config.preset, cfg.noise))
    return cfg


def buffered(cfg: EpisodeConfig, buffer: float | str | None, mode: str | None) -> EpisodeConfig:
    """`cfg` with `--buffer-cm` and `--buffer-mode` where given."""
    if buffer is not None:
        return with_buffer(cfg, buffer, mode)
    if mode is not None:
        if cfg.buffer_mode == ADAPTIVE:
            raise InputError(f"the config's buffer is adaptive; --buffer-mode {mode} needs --buffer-cm too")
        return dataclasses.replace(cfg, buffer_mode=mode)
    return cfg


STREAM_FLAGS = {"buffer_cm": "--buffer-cm", "buffer_mode": "--buffer-mode", "pick_faces": "--pick-faces"}


def item_stream(args: argparse.Namespace):
    """The cell's item stream the flags ask for (`cell.item_stream.ItemStream`), None without
    --cell or --catalog; InputError for a buffer or face flag without either."""
    from cell.item_stream import ItemStream

    if args.cell is None and args.catalog is None:
        if given := [flag for dest, flag in STREAM_FLAGS.items() if getattr(args, dest) is not None]:
            raise InputError(f"{', '.join(given)} needs --cell PRESET or --catalog NAME|FILE (the cell's own items)")
        return None
    config = compose_cell_config(args.cell, catalog=args.catalog)
    cfg = buffered(config.episode, args.buffer_cm, args.buffer_mode)
    return ItemStream(config, cfg.buffer_cm, cfg.buffer_mode, args.pick_faces or PICK_FACES[0])


def positive_episodes(n: int) -> int:
    if not 1 <= n <= MAX_EPISODES:
        raise InputError(f"episodes must be between 1 and {MAX_EPISODES}, got {n}")
    return n


def output_file(path: str, suffix: str, what: str) -> Path:
    """InputError unless `path` is a `suffix` file that can be written; creates nothing."""
    out = Path(path)
    if out.suffix.lower() != suffix:
        raise InputError(f"{what} output must be a{'n' if suffix[1] in 'aeiom' else ''} {suffix} file, got {path}")
    if out.is_dir():
        raise InputError(f"{what} output {path} is a folder")
    check_out_dir(out.parent)
    return out


def video_path(path: str) -> Path:
    return output_file(path, ".mp4", "video")
