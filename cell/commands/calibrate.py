"""`gopt-cell calibrate`: the cell measures its own errors -> FILE.toml for `--buffer-cm adaptive`."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from cell.cli import int_at_most, print_json, seed_arg
from cell.commands.episode_args import load_cell_config
from cell.config import preset_names
from policy.errors import InputError

HELP = "measure the cell's own placement errors over pick-and-place cycles, for the adaptive clearance"
MAX_CYCLES = 10_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from cell.planning.calibration import CALIBRATION_SEED, CYCLES_PER_EPISODE

    parser.add_argument("--out", required=True, metavar="FILE.toml", help="calibration file to write")
    parser.add_argument("--cell", metavar="PRESET",
                        help=f"cell preset: {', '.join(preset_names())} (default: the default cell)")
    parser.add_argument("--config", metavar="FILE.toml", help="cell configuration over the preset")
    parser.add_argument("--catalog", metavar="NAME|FILE.csv", help="box catalog of the pile (default: the config's)")
    parser.add_argument("--noise", default="nominal",
                        help="sensing noise profile the cell runs under (default nominal)")
    parser.add_argument("--cycles", type=int_at_most(MAX_CYCLES), default=100,
                        help=f"pick-and-place cycles to measure, {CYCLES_PER_EPISODE} per seeded episode "
                             f"(default 100, at most {MAX_CYCLES})")
    parser.add_argument("--seed", type=seed_arg, default=CALIBRATION_SEED,
                        help=f"seed of the first episode (default {CALIBRATION_SEED})")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line at the end")


def calibration_out(path: str) -> Path:
    """InputError unless `path` is a .toml file that can be written; creates nothing."""
    from cell.commands.episode_args import output_file

    return output_file(path, ".toml", "calibration")


def run(args: argparse.Namespace) -> int:
    from cell.calibrate import calibrate, header, summary
    from cell.planning.calibration import to_toml
    from perception.noise import noise_profile
    from policy.files import atomic_write_text

    if args.cycles < 1:
        raise InputError(f"--cycles must be between 1 and {MAX_CYCLES}, got {args.cycles}")
    noise_profile(args.noise)
    out = calibration_out(args.out)
    cell_config = load_cell_config(args)
    # the calibration runs a fixed buffer: an adaptive one in the config is not what it measures with
    cell_config = dataclasses.replace(cell_config,
                                      clearance=dataclasses.replace(cell_config.clearance, calibration=""))
    cell = cell_config.preset or "default"
    cal, samples, est = calibrate(cell_config, args.noise, args.cycles, args.seed, progress=True)
    if not cal.placements_seen:
        raise InputError(f"no placed box was seen whole in {samples.placements} cycles; give more --cycles")
    argv = [*(["--cell", args.cell] if args.cell else []), *(["--config", args.config] if args.config else []),
            *(["--catalog", args.catalog] if args.catalog else []),
            "--noise", args.noise, "--cycles", str(args.cycles), "--seed", str(args.seed), "--out", str(args.out)]
    text = to_toml(cal, header(argv, cell, args.noise, args.cycles, args.seed, samples.episodes))
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, text)
    result = {"out": str(out), "cell": cell, "noise": args.noise, "cycles": args.cycles, **summary(cal, est, samples)}
    print(f"wrote {out}: placed centre {cal.placed_centre_mm:.3f} mm, yaw {cal.placed_yaw_deg:.3f} deg, station "
          f"shift {cal.station_shift_mm:.3f} mm, tilt {cal.station_tilt_mm_per_m:.3f} mm/m "
          f"({cal.placements_seen} placements seen in {samples.episodes} episodes)",
          file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print_json(result)
    return 0
