"""Scratch diagnosis: why episodes end no_fit early. Patches Episode in-process; edits nothing."""
import json, sys, time
import numpy as np
import cell.episode as E
from cell.config import CellConfig
from cell.episode_config import EpisodeConfig
from cell.ground_truth import true_heightmap
from perception.heightmap import heights_to_cells
from policy.observation import build_observation, decode_action
from policy.registry import make_policy

seed, policy = int(sys.argv[1]), sys.argv[2]
captured = {}
orig_bh = E.build_heightmap
def bh(*a, **k):
    r = orig_bh(*a, **k); captured["hm"] = r; return r
E.build_heightmap = bh
orig_pick = E.Episode.pick
def pick(self):
    box, why = orig_pick(self); captured["box"] = box; return box, why
E.Episode.pick = pick
orig_plan = E.Episode.plan
def plan(self, heightmap, cells):
    obs, p = orig_plan(self, heightmap, cells)
    if p is None:
        captured["nofit"] = analyse(self, heightmap, cells)
    return obs, p
E.Episode.plan = plan

def fits(hm, bs, cells):
    return bool(build_observation(hm, bs, cells).action_mask.any())

def analyse(ep, hm_meas, cells):
    f, bs = ep.frame, ep.bin_size
    L, W, H = bs
    hres = captured["hm"]
    true_m = true_heightmap(ep.cell.true_boxes(), f)
    true_c = heights_to_cells(true_m, f.cell, H, hres.round_margin_m / f.cell).astype(np.int32)
    meas = np.asarray(hm_meas, np.int32)
    ring = np.zeros((L, W), bool); ring[0, :] = ring[-1, :] = ring[:, 0] = ring[:, -1] = True
    occ = np.asarray(hres.occluded, bool)
    hi = meas > true_c
    lo = meas < true_c
    d = (meas - true_c)
    out = {"cells": list(cells), "fit_true": fits(true_c, bs, cells), "fit_meas": fits(meas, bs, cells)}
    # ablations: replace one class of over-estimated cells with the truth
    def repl(mask):
        m = meas.copy(); m[mask] = true_c[mask]; return fits(m, bs, cells)
    out["fit_if_ring_true"] = repl(ring)
    out["fit_if_occl_true(nonring)"] = repl(occ & ~ring)
    out["fit_if_ring+occl_true"] = repl(ring | occ)
    out["fit_true_buffer0"] = fits(true_c, bs, E.Episode.item_cells(type("o", (), {"cfg": type("c", (), {"buffer_cm": 0.0})(), "frame": f})(), captured["m"])) if "m" in captured else None
    out["fit_meas_buffer0"] = fits(meas, bs, E.Episode.item_cells(type("o", (), {"cfg": type("c", (), {"buffer_cm": 0.0})(), "frame": f})(), captured["m"])) if "m" in captured else None
    n = L * W
    out["over_cells_frac"] = {"all": hi.mean(), "ring": (hi & ring).sum() / n, "occluded_nonring": (hi & occ & ~ring).sum() / n,
                              "other": (hi & ~occ & ~ring).sum() / n}
    out["over_cells_count"] = {"all": int(hi.sum()), "ring": int((hi & ring).sum()), "occluded_nonring": int((hi & occ & ~ring).sum()),
                               "other": int((hi & ~occ & ~ring).sum()), "ring_total": int(ring.sum()), "occluded_total": int(occ.sum())}
    out["over_volume_cells"] = {"ring": int(d[hi & ring].sum()), "occluded_nonring": int(d[hi & occ & ~ring].sum()), "other": int(d[hi & ~occ & ~ring].sum())}
    out["under_cells"] = int(lo.sum()); out["max_over_mm"] = float(d.max() * f.cell * 1000)
    out["mean_meas_h_cells"] = float(meas.mean()); out["mean_true_h_cells"] = float(true_c.mean())
    # remaining boxes in the source bin, their current up extents (true)
    tb = ep.cell.true_boxes()
    held = ep.cell.true_box(captured["box"])
    out["held_true_lwh_mm"] = [round(1000 * max(held.footprint), 1), round(1000 * min(held.footprint), 1), round(1000 * held.size[held.up_axis], 1)]
    out["rest"] = [[float(max(b.footprint)), float(min(b.footprint)), float(b.size[b.up_axis])] for b in tb
                   if b.location not in ("packing",) and b.index != captured["box"]]
    out["rest_locations"] = sorted({b.location for b in tb})
    np.savez(f"/tmp/diag/hm_seed{seed}_{policy}.npz", meas=meas, true=true_c, occ=occ, observed=hres.observed)
    return out

orig_measure = E.Episode.measure
def measure(self):
    m = orig_measure(self); captured["m"] = m; return m
E.Episode.measure = measure

t = time.time()
rec = E.run_episode(CellConfig(), EpisodeConfig(seed=seed, policy=policy, noise="none"))
res = {"seed": seed, "policy": policy, "end": rec.end_reason, "items": rec.items_packed, "util": rec.utilization,
       "planned_util": rec.planned_utilization, "wall_s": round(time.time() - t, 1),
       "packed_true_mm": [it["true_mm"] for it in rec.items], "packed_cells": [it["cells"] for it in rec.items],
       "nofit": captured.get("nofit")}
json.dump(res, open(f"/tmp/diag/res_seed{seed}_{policy}.json", "w"), default=float, indent=1)
print(json.dumps({k: v for k, v in res.items() if k not in ("packed_true_mm",)}, default=float))
