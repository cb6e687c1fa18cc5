"""Upper bound: pack TRUE item dims (buffer-inflated, rounded up to 7 mm cells) on an empty
80x52x30 grid with a heuristic via policy.observation until the first item that fits nowhere."""
import json, math, sys
import numpy as np
from policy.observation import build_observation, decode_action
from policy.packing import place
from policy.registry import make_policy

CELL, BIN = 0.007, (80, 52, 30)
VOL = 0.56 * 0.365 * 0.21
def cells(l, w, h, b):
    c = lambda v: int(math.ceil(v / CELL - 1e-6))
    return c(l + 2 * b), c(w + 2 * b), c(h)

def pack(items, policy, b, stop_at_first=True):
    hm = np.zeros(BIN[:2], np.int32); vol = 0.0; n = 0; skipped = 0
    pol = make_policy(policy, None)
    for l, w, h in items:
        obs = build_observation(hm, BIN, cells(l, w, h, b))
        if not obs.action_mask.any():
            if stop_at_first: break
            skipped += 1; continue
        p = decode_action(obs, pol.select(obs))
        place(hm, p.x, p.y, p.l, p.w, p.z, p.h); vol += l * w * h; n += 1
    return n, vol / VOL, skipped

for f in sys.argv[1:]:
    r = json.load(open(f)); nf = r["nofit"] or {}
    seq = [[v / 1000 for v in it] for it in r["packed_true_mm"]]
    if nf: seq.append([v / 1000 for v in nf["held_true_lwh_mm"]])
    rest = nf.get("rest", [])
    full = seq + rest
    out = {"seed": r["seed"], "twin_items": r["items"], "twin_util": r["util"], "n_seq_prefix": len(seq), "n_all": len(full),
           "sum_vol_all": round(sum(np.prod(x) for x in full) / VOL, 3),
           "h_gt_10.5cm": sum(x[2] > 0.105 for x in full)}
    flat = [sorted(x, reverse=True) for x in full]
    for tag, items in (("", full), ("flat_", flat)):
     for pol in ("bestfit", "gopt"):
        for b in (0.0, 0.007):
            n, u, _ = pack(items, pol, b)
            n2, u2, sk = pack(items, pol, b, stop_at_first=False)
            out[f"{tag}{pol}_b{b*100:g}"] = {"stop_first": [n, round(u, 3)], "skip_nofit": [n2, round(u2, 3), sk]}
    print(json.dumps(out))
