"""Judging a placement against the simulator's truth, after the bin has settled.

The cell itself reports what happened while carrying (`collision` above the contact
force limit, `dropped`, `ik`); this module judges the settled result: the placed box
tilted (`toppled`), a corner past a wall or above the rim (`outside`), and a box placed
earlier that moved or fell over (`displaced`, `toppled`).
"""

from __future__ import annotations

import numpy as np

from cell.episode_config import EpisodeConfig
from cell.ground_truth import box_corners
from cell.records import Failure
from cell.sim import BinFrame, TrueBox

# what `Cell.pick` / `Cell.place` outcomes call a failure -> the record's kind
OUTCOME_KINDS = {"collision": "collision", "drop": "dropped", "not_holding": "dropped", "ik": "ik"}


def judge_placement(
    item: int, placed: TrueBox, before: dict[int, np.ndarray], neighbours: dict[int, TrueBox],
    frame: BinFrame, cfg: EpisodeConfig,
) -> list[Failure]:
    """Failures of one settled placement. `before`: earlier boxes' centres before it,
    `neighbours`: the same boxes now."""
    out = []
    if placed.tilt_deg > cfg.tilt_limit_deg:
        out.append(Failure(item, "toppled", f"tilted {placed.tilt_deg:.1f} deg"))
    margin = cfg.rim_margin_mm / 1000.0
    local = box_corners(placed) - frame.origin
    past = max(float(-local.min()), float((local - frame.inner_size).max()))
    if placed.location != "packing" or past > margin:
        out.append(Failure(item, "outside", f"{placed.location}, a corner {1000 * past:.1f} mm past the walls or rim"))
    for j, p0 in before.items():
        now = neighbours[j]
        moved = float(np.linalg.norm(now.pos - p0))
        if moved > cfg.displacement_limit_mm / 1000.0:
            out.append(Failure(item, "displaced", f"box {j} moved {1000 * moved:.1f} mm"))
        if now.tilt_deg > cfg.tilt_limit_deg:
            out.append(Failure(item, "toppled", f"box {j} knocked over, tilted {now.tilt_deg:.1f} deg"))
    return out
