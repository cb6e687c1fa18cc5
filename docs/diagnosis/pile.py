"""The default source pile per seed: boxes, volume in packing-bin volumes, heap top vs rim.

    MUJOCO_GL=egl python docs/diagnosis/pile.py FIRST_SEED LAST_SEED
"""
import sys

import numpy as np

from cell.config import CellConfig
from cell.sim import Cell

config = CellConfig()
bin_volume = float(np.prod(config.bins.packing.inner_size))
src = config.bins.source
rim = config.bins.table_height + src.floor_thickness + src.inner_size[2]
for seed in range(int(sys.argv[1]), int(sys.argv[2]) + 1):
    boxes = Cell(config, seed=seed).true_boxes()
    outside = [b.index for b in boxes if b.location != "source"]
    top = max(b.top_center[2] for b in boxes)
    volume = sum(float(np.prod(b.size)) for b in boxes) / bin_volume
    print(f"seed {seed}: {len(boxes)} boxes, {volume:.2f} bin volumes, heap top {100 * (top - rim):+.1f} cm from the rim, outside the tote: {outside}")
