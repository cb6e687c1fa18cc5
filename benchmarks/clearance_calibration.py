"""Is the adaptive clearance's error estimate calibrated? Predicted sigma against realised error.

Runs seeded `--buffer-cm adaptive` episodes of the default cell (or a preset) per noise
profile, into `--out` (a rerun, or a sweep folder holding the same episodes, reuses them),
and compares, for every packed item, what `cell.planning.clearance` predicted before the
move with what the simulator's truth says happened (judging only, after the fact):
- centre: the placed box's centre against its target, per axis, with the predicted centre sigma;
- sides: each side's worst end against where the plan put it (the centre's error, half the
  length's measurement error, and the yaw error's turn of the other half-extent), with that
  side's predicted sigma;
- yaw: the placed box's yaw error with the predicted yaw sigma.
For each it prints the share of realised errors beyond 3 predicted sigmas (a calibrated
Gaussian estimate: 0.27%) and the RMS of error / sigma (calibrated: 1.0). With `--noise none`
the centre's RMS error is the arm's own repeatability. The predicted sigmas come from the cell's calibration
(`gopt-cell calibrate`, `cell/calibrations/`), so this is the check of that calibration too.

    .venv/bin/python -m benchmarks.clearance_calibration [--noise nominal,high] [--episodes 20]
        [--seed 0] [--cell PRESET] [--workers 2] [--out runs/clearance_calibration] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from cell.config import CellConfig
from cell.episode import run_episode
from cell.episode_config import with_buffer
from cell.sweep import grid_jobs, run_jobs

EXPECTED_BEYOND_3_SIGMA = 2 * 0.5 * math.erfc(3 / math.sqrt(2))  # two-sided, 0.27%


def item_errors(item: dict[str, Any]) -> dict[str, list[tuple[float, float]]]:
    """(realised error, predicted sigma) pairs of one packed item, in mm and degrees."""
    s = item["sigma_mm"]
    err = np.subtract(item["final_mm"][:2], item["target_mm"][:2])
    rotated = item["plan"]["rotated"]
    measured, true = item["measured_mm"][:2], item["true_mm"][:2]
    grow = np.subtract(true, measured)[::-1 if rotated else 1]  # how much longer the box truly is, along x and y
    yaw = item["yaw_error_deg"] % 90.0  # a near-square box's long axis may swap: its error is modulo 90 deg
    yaw = min(yaw, 90.0 - yaw)
    half = np.array(measured[::-1 if rotated else 1]) / 2  # half extents along x and y
    # a side's worst end: its centre's error, half the length's, and the yaw's turn of the other half-extent
    sides = [(abs(e + sign * g / 2) + other * math.radians(yaw), s[axis])
             for e, g, axis, other in zip(err, grow, ("x", "y"), half[::-1]) for sign in (-1, 1)]
    return {"centre": [(float(e), s["centre"]) for e in err], "sides": sides, "yaw": [(yaw, s["yaw_deg"])]}


def calibration(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Share beyond 3 sigma and RMS z per quantity over every adaptive item in `records`."""
    pairs: dict[str, list[tuple[float, float]]] = {"centre": [], "sides": [], "yaw": []}
    for r in records:
        for item in r["items"]:
            if "sigma_mm" in item:
                for k, v in item_errors(item).items():
                    pairs[k] += v
    out: dict[str, Any] = {"items": sum("sigma_mm" in it for r in records for it in r["items"])}
    for k, v in pairs.items():
        e, s = (np.array([p[i] for p in v], float) for i in (0, 1))
        z = np.abs(e) / np.maximum(s, 1e-9)
        out[k] = {"n": int(len(e)), "beyond_3_sigma": float(np.mean(z > 3)) if len(e) else math.nan,
                  "rms_z": float(np.sqrt(np.mean(z**2))) if len(e) else math.nan,
                  "rms_error": float(np.sqrt(np.mean(e**2))) if len(e) else math.nan,
                  "mean_sigma": float(np.mean(s)) if len(e) else math.nan}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise", default="nominal,high")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cell", default=None, help="a cell preset (default: the default cell)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="runs/clearance_calibration")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    cell = CellConfig.from_preset(args.cell) if args.cell else CellConfig()
    base = dataclasses.replace(with_buffer(cell.episode, "adaptive"), seed=args.seed)
    noises = [n for n in args.noise.split(",") if n]
    jobs = grid_jobs(cell, base, ["adaptive"], noises, args.episodes)
    records = run_jobs(jobs, cell, Path(args.out), run_episode, workers=args.workers)
    results = {}
    print(f"{'noise':8s} {'quantity':7s} {'n':>5s} {'beyond 3 sigma':>15s} {'expected':>9s} {'RMS z':>6s} "
          f"{'RMS error':>10s} {'mean sigma':>11s}")
    for noise in noises:
        res = calibration([r for r in records if r["noise"] == noise and not r.get("error")])
        results[noise] = res
        for k in ("centre", "sides", "yaw"):
            q, unit = res[k], "deg" if k == "yaw" else "mm"
            print(f"{noise:8s} {k:7s} {q['n']:5d} {100 * q['beyond_3_sigma']:14.2f}% {100 * EXPECTED_BEYOND_3_SIGMA:8.2f}% "
                  f"{q['rms_z']:6.2f} {q['rms_error']:7.3f} {unit} {q['mean_sigma']:7.3f} {unit}")
    if args.json:
        print(json.dumps(results))


if __name__ == "__main__":
    main()
