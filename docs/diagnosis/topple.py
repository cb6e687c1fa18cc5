"""Why a placed box topples: the measured, gap-closed and true heightmaps under its plan.

    MUJOCO_GL=egl python docs/diagnosis/topple.py SEED BUFFER_CM [NOISE]

Runs one episode, keeps every planning step, and prints for the failing item the cells
under the planned footprint (measured / planned on / true, in cells, occluded marked *)."""

import sys

import numpy as np

import cell.episode as episode
from cell.config import CellConfig
from cell.episode_config import EpisodeConfig
from cell.ground_truth import true_heightmap

steps = []
original_plan = episode.Episode.plan


def plan(self, heightmap, cells, *rest):
    obs, p = original_plan(self, heightmap, cells, *rest)
    truth = true_heightmap(self.cell.true_boxes(), self.frame) / self.frame.cell
    steps.append((heightmap.copy(), truth, cells, p))
    return obs, p


episode.Episode.plan = plan
seed, buffer_cm = int(sys.argv[1]), float(sys.argv[2])
noise = sys.argv[3] if len(sys.argv) > 3 else "nominal"
record = episode.run_episode(CellConfig(), EpisodeConfig(seed=seed, buffer_cm=buffer_cm, noise=noise))
print(record.end_reason, [(f.item, f.kind, f.detail) for f in record.failures])
for f in record.failures:
    if f.item >= len(steps) or steps[f.item][3] is None:
        continue
    planned_on, truth, cells, p = steps[f.item]
    pl = p.placement
    print(f"item {f.item}: cells {cells}, plan x {pl.x} y {pl.y} z {pl.z} l {pl.l} w {pl.w} rotated {pl.rotated}")
    x0, y0 = max(pl.x - 2, 0), max(pl.y - 2, 0)
    region = (slice(x0, pl.x + pl.l + 2), slice(y0, pl.y + pl.w + 2))
    np.set_printoptions(linewidth=250)
    print("planned-on heightmap (rows x from", x0, ", columns y from", y0, ")")
    print(planned_on[region])
    print("true heightmap (cells, float)")
    print(np.round(truth[region], 1))
    inside = (slice(pl.x, pl.x + pl.l), slice(pl.y, pl.y + pl.w))
    support = planned_on[inside] == pl.z
    true_support = np.abs(truth[inside] - pl.z) < 1.0
    print(f"planned support {support.mean():.0%}, true support within a cell of z {true_support.mean():.0%}")
