"""Whole episode with the planner fed the TRUE heightmap (perfect sensing); everything else as the cell."""
import json, sys
import numpy as np
import cell.episode as E
from cell.config import CellConfig
from cell.episode_config import EpisodeConfig
from cell.ground_truth import true_heightmap
from perception.heightmap import heights_to_cells

seed, policy, buf, mode = int(sys.argv[1]), sys.argv[2], float(sys.argv[3]), sys.argv[4]
CAP = {}
_bh = E.build_heightmap
def bh(*a, **k):
    CAP["hm"] = _bh(*a, **k); return CAP["hm"]
E.build_heightmap = bh
orig_plan = E.Episode.plan
def plan(self, heightmap, cells):
    t = heights_to_cells(true_heightmap(self.cell.true_boxes(), self.frame), self.frame.cell, self.bin_size[2], 0.05).astype(np.int32)
    if mode == "oracle": hm = t
    elif mode == "ringtrue":  # measured except the outer ring of cells, which takes the truth
        hm = np.asarray(heightmap, np.int32).copy(); hm[1:-1, 1:-1] = hm[1:-1, 1:-1]; r = np.ones_like(hm, bool); r[1:-1, 1:-1] = False; hm[r] = t[r]
    elif mode == "occtrue":  # measured, except cells perception flags occluded/unseen (outside the ring): truth
        hm = np.asarray(heightmap, np.int32).copy(); r = np.zeros_like(hm, bool); r[1:-1, 1:-1] = True
        r &= np.asarray(CAP["hm"].occluded, bool); hm[r] = t[r]
    else: hm = heightmap
    return orig_plan(self, hm, cells)
E.Episode.plan = plan
rec = E.run_episode(CellConfig(), EpisodeConfig(seed=seed, policy=policy, noise="none", buffer_cm=buf))
print(json.dumps({"seed": seed, "policy": policy, "buffer": buf, "mode": mode, "end": rec.end_reason, "detail": rec.end_detail[:80],
                  "items": rec.items_packed, "util": rec.utilization, "planned": rec.planned_utilization,
                  "failures": [f.kind for f in rec.failures]}))
