import sys, numpy as np
for f in sys.argv[1:]:
    z = np.load(f); m, t, occ, obs = z["meas"], z["true"], z["occ"], z["observed"]
    L, W = m.shape
    ring = np.zeros((L, W), bool); ring[0] = ring[-1] = True; ring[:, 0] = ring[:, -1] = True
    hi = m > t
    print(f.split("/")[-1], "ring observed", int((ring & obs).sum()), "/", int(ring.sum()),
          "| over: ring", int((hi & ring).sum()), " nonring unobserved(fill)", int((hi & ~ring & ~obs).sum()),
          " nonring observed-but-shadowed", int((hi & ~ring & obs & occ).sum()), " other", int((hi & ~occ).sum()),
          "| mean over (cells) ring %.1f nonring %.1f" % ((m - t)[hi & ring].mean(), (m - t)[hi & ~ring].mean()),
          "| full-height(30) cells:", int((m == 30).sum()), "true full:", int((t == 30).sum()))
