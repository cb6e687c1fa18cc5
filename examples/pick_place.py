"""Pick-and-place cycles with ideal sensing, printing what the simulation did.

    MUJOCO_GL=egl .venv/bin/python examples/pick_place.py [--seed 0] [--cycles 3] [--max-edge 0.16]
"""

import argparse
import dataclasses

import numpy as np

from cell.config import CellConfig
from cell.ideal import run_cycles
from cell.sim import Cell

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--cycles", type=int, default=3)
parser.add_argument("--max-edge", type=float, default=None, help="largest box edge in the pile, m (default: config)")
args = parser.parse_args()

config = CellConfig()
if args.max_edge is not None:
    config = dataclasses.replace(config, pile=dataclasses.replace(config.pile, max_edge=args.max_edge))
cell = Cell(config, seed=args.seed)
print(f"{len(cell.boxes_spec)} boxes in the source pile; packing bin grid {cell.packing_bin_frame().grid}")
cycles = run_cycles(cell, args.cycles)
for c in cycles:
    final = c.place.final
    print(
        f"box {c.box:2d} {np.round(final.size * 100, 1)} cm -> bottom centre {np.round(final.bottom_center, 4)} m, "
        f"error {c.position_error * 1e3:.2f} mm, yaw error {c.yaw_error_deg:.3f} deg, "
        f"at rest {c.place.rest_time_s:.2f} s after release, cycle {c.pick.duration_s + c.place.duration_s:.1f} s"
    )
errors = np.array([c.position_error for c in cycles]) * 1e3
print(
    f"placed {sum(c.place.ok for c in cycles)}/{len(cycles)}; position error mean {errors.mean():.3f} mm, max {errors.max():.3f} mm; "
    f"yaw error mean {np.mean([c.yaw_error_deg for c in cycles]):.4f} deg; "
    f"max rest time {max(c.place.rest_time_s for c in cycles):.3f} s; max penetration {max(c.penetration for c in cycles) * 1e3:.2f} mm; "
    f"largest placing force {max(c.place.max_contact_force for c in cycles):.1f} N; failed picks {list(cycles[-1].failed_picks)}"
)
sim, wall = cell.data.time, sum(c.cell_wall_s for c in cycles)
print(f"simulated {sim:.1f} s in {wall:.1f} s of cell wall time: {sim / wall:.1f}x real time")
