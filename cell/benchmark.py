"""`bench_cell(args)`: real-time factor of the cell over full pick-and-place cycles.

Headless, one core, the seeded 30+ box pile (>= one packing-bin volume) in the scene, ideal sensing (`cell.ideal`):
simulated seconds per wall-clock second spent in the cell (IK + physics, failed picks
included) over `cycles` pick -> station -> place cycles. The ideal-sensing chooser and
packer are test scaffolding, not the cell; the factor with them is reported too.
Scene construction (pile drop) is timed separately.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from cell.config import CellConfig
from cell.ideal import run_cycles
from cell.sim import Cell


def bench_cell(args: Any) -> dict:
    cycles = int(getattr(args, "cycles", 5) or 5)
    seed = int(getattr(args, "seed", 0) or 0)
    path = getattr(args, "config", None)
    config = CellConfig.from_toml(path) if path else CellConfig()
    t0 = time.perf_counter()
    cell = Cell(config, seed)
    build_s = time.perf_counter() - t0
    sim0, t1 = cell.data.time, time.perf_counter()
    cycles_done = run_cycles(cell, cycles)
    wall = time.perf_counter() - t1
    cell_wall = sum(c.cell_wall_s for c in cycles_done)
    sim = cell.data.time - sim0
    return {
        "subject": "cell",
        "boxes": len(cell.boxes_spec),
        "cycles": cycles,
        "sim_s": round(sim, 3),
        "cell_wall_s": round(cell_wall, 3),
        "realtime_factor": round(sim / cell_wall, 2),
        "realtime_factor_with_planner": round(sim / wall, 2),
        "cycle_sim_s": round(sim / cycles, 2),
        # simulated seconds of a cycle's parts: pick (to above the pile, down, seal, lift out),
        # place (to the packing bin, down, release, retreat); the rest is the station stop
        "pick_sim_s": round(float(np.mean([c.pick.duration_s for c in cycles_done])), 2),
        "place_sim_s": round(float(np.mean([c.place.duration_s for c in cycles_done])), 2),
        "pile_volume_bins": round(sum(b.volume for b in cell.boxes_spec) / float(np.prod(config.bins.packing.inner_size)), 3),
        "build_wall_s": round(build_s, 2),
        "failed_picks": len(cycles_done[-1].failed_picks),
        "placement_error_mm_mean": round(float(np.mean([c.position_error for c in cycles_done])) * 1e3, 3),
        "timestep": config.physics.timestep,
    }
