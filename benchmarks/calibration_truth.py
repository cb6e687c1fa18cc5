"""Judging `gopt-cell calibrate` against the truth: what the cell measured of itself beside what happened.

Runs the calibration's own cycles (`cell.calibrate.calibrate`, the same seeds) and, for the
placements it saw, reads the simulator's truth afterwards (judging only: the estimate never
sees it): the true placed centre's and yaw's error against the commands, beside the cell's
estimate of them and the noise generator's settings (`perception.noise`) the station's shift
and tilt estimate.

    .venv/bin/python -m benchmarks.calibration_truth [--cell PRESET] [--noise nominal] [--cycles 30] [--json]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

import cell.calibrate as calibrate
from cell.config import CellConfig
from perception.noise import noise_profile


def judged(cell: CellConfig, noise: str, cycles: int) -> dict[str, float]:
    episodes = []

    class Watching(calibrate._Watching):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            episodes.append(self)

    original, calibrate._Watching = calibrate._Watching, Watching
    try:
        cal, samples, est = calibrate.calibrate(cell, noise, cycles)
    finally:
        calibrate._Watching = original
    centre, yaw, seen_minus_true = [], [], []
    for ep in episodes:
        for item, placed in zip(ep.items, ep.placements):
            if placed.seen:
                true = np.subtract(item["final_mm"][:2], item["target_mm"][:2])
                centre += list(true)
                y = item["yaw_error_deg"] % 90.0
                yaw.append(min(y, 90.0 - y))
                seen_minus_true += list(1000 * placed.error(*placed.seen[0])[0] - true)
    profile = noise_profile(noise)

    def rms(x: list[float]) -> float:
        return float(math.sqrt(np.mean(np.square(x)))) if x else math.nan

    return {"placements_seen": cal.placements_seen, "episodes": samples.episodes,
            "placed_centre_mm": cal.placed_centre_mm, "true_centre_rms_mm": round(rms(centre), 4),
            "look_error_rms_mm": round(rms(seen_minus_true), 4),
            "placed_yaw_deg": cal.placed_yaw_deg, "true_yaw_rms_deg": round(rms(yaw), 4),
            "station_shift_mm": cal.station_shift_mm, "generator_trans_mm": 1000 * profile.extrinsic_trans_sigma_m,
            "station_tilt_mm_per_m": cal.station_tilt_mm_per_m,
            "generator_rot_mm_per_m": round(1000 * math.radians(profile.extrinsic_rot_sigma_deg), 4)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell", default=None)
    parser.add_argument("--noise", default="nominal")
    parser.add_argument("--cycles", type=int, default=30)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    cell = CellConfig.from_preset(args.cell) if args.cell else CellConfig()
    result = judged(cell, args.noise, args.cycles)
    for k, v in result.items():
        print(f"{k:>24}: {v}")
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
