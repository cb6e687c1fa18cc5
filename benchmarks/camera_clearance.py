"""How close the arm comes to the packing-bin cameras during an episode.

Every 10th physics step the arm's link axes (segments between consecutive robot body
origins) are measured against each camera position of `CamerasConfig.named()` whose
name starts with "packing"; the closest approach and the highest body origin are
printed. A camera must stay clear of the arm's links (UR5e links are ~0.06 m in radius).

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.camera_clearance --seed 0 --max-items 4
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from cell import episode
from cell.config import CellConfig
from cell.episode_config import EpisodeConfig
from cell.scene.compose import ROBOT_PREFIX


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-items", type=int, default=4)
    args = ap.parse_args()
    cfg = CellConfig()
    cams = {n: np.array(c.pos) for n, c in cfg.cameras.named().items() if n.startswith("packing")}
    closest = {n: np.inf for n in cams}
    highest = [0.0]
    chain: list[int] = []
    step, count = mujoco.mj_step, [0]

    def watched_step(m, d, *a, **k):
        step(m, d, *a, **k)
        count[0] += 1
        if not chain or count[0] % 10:
            return
        p = d.xpos[chain]
        a0, ab = p[:-1], p[1:] - p[:-1]
        highest[0] = max(highest[0], float(p[:, 2].max()))
        for n, c in cams.items():
            t = np.clip(((c - a0) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
            closest[n] = min(closest[n], float(np.linalg.norm(a0 + t[:, None] * ab - c, axis=1).min()))

    class Watched(episode.Episode):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            m = self.cell.model
            chain.extend(b for b in range(m.nbody) if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "").startswith(ROBOT_PREFIX))

    mujoco.mj_step, episode.Episode = watched_step, Watched
    try:
        rec = episode.run_episode(cfg, EpisodeConfig(seed=args.seed, noise="nominal", max_items=args.max_items))
    finally:
        mujoco.mj_step, episode.Episode = step, Watched.__mro__[1]
    print(f"{rec.items_packed} items; highest arm body origin {highest[0]:.3f} m")
    for n, c in cams.items():
        print(f"{n} at {tuple(float(v) for v in c)}: closest link axis {closest[n]:.3f} m")


if __name__ == "__main__":
    main()
