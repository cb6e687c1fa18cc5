"""Judging a placement against the simulator's truth, after the bin has settled.

The cell itself reports what happened while carrying (`collision` above the contact
force limit, `dropped`, `ik`); this module judges the settled result: the placed box
tilted (`toppled`), a corner past a wall or above the rim (`outside`), one that settled far
from where the robot aimed it or turned (`misplaced`: it slid off its support), and a box
placed earlier that moved or fell over (`displaced`, `toppled`).
"""

from __future__ import annotations

import numpy as np

from cell.config import JudgeConfig
from cell.episode_config import EpisodeConfig
from cell.ground_truth import box_corners
from cell.records import Failure
from cell.scene.bins import BinFrame
from cell.scene.truth import TrueBox

# what `Cell.pick` / `Cell.place` / `Cell.put_back` outcomes call a failure -> the record's kind
OUTCOME_KINDS = {"collision": "collision", "drop": "dropped", "not_holding": "dropped", "ik": "ik", "set_down": "set_down"}


def axis_yaw_error(planned: float, box: TrueBox, square_mm: float = 0.0) -> float:
    """Degrees between the planned yaw of the box's long footprint axis and its true one;
    modulo 90 deg where the footprint's edges differ by `square_mm` or less (turned a quarter,
    such a box covers nearly the same footprint, and which edge was measured longer is noise)."""
    true_long = box.yaw + (0.0 if box.footprint[0] >= box.footprint[1] else np.pi / 2)
    d = abs((true_long - planned + np.pi / 2) % np.pi - np.pi / 2)
    if abs(box.footprint[0] - box.footprint[1]) <= square_mm / 1000.0:
        d = min(d, np.pi / 2 - d)
    return round(float(np.rad2deg(d)), 3)


def judge_placement(
    item: int, placed: TrueBox, before: dict[int, np.ndarray], neighbours: dict[int, TrueBox],
    frame: BinFrame, cfg: EpisodeConfig, aimed: tuple[np.ndarray, float] | None = None,
    judge: JudgeConfig | None = None,
) -> list[Failure]:
    """Failures of one settled placement: the placed box's (`judge_placed`), then the earlier
    boxes' (`judge_neighbours`; `before`: their centres before it, `neighbours`: the same boxes now)."""
    return judge_placed(item, placed, frame, cfg, aimed, judge) + judge_neighbours(item, before, neighbours, cfg)


def judge_placed(item: int, placed: TrueBox, frame: BinFrame, cfg: EpisodeConfig,
                 aimed: tuple[np.ndarray, float] | None = None, judge: JudgeConfig | None = None) -> list[Failure]:
    """Failures of the placed box itself; `aimed`: where the robot sent its bottom-face centre
    (world) and the yaw of its long axis, against which it is `misplaced`."""
    out = []
    if aimed is not None:
        judge = judge or JudgeConfig()
        target, yaw = aimed
        off = 1000.0 * float(np.linalg.norm(placed.bottom_center[:2] - np.asarray(target)[:2]))
        turned = axis_yaw_error(yaw, placed, judge.misplaced_mm)
        if off > judge.misplaced_mm or turned > judge.misplaced_yaw_deg:
            out.append(Failure(item, "misplaced", f"settled {off:.0f} mm from where it was aimed, turned {turned:.1f} deg "
                                                  f"({1000 * (placed.bottom_center[2] - target[2]):+.0f} mm in height)"))
    if placed.tilt_deg > cfg.tilt_limit_deg:
        out.append(Failure(item, "toppled", f"tilted {placed.tilt_deg:.1f} deg"))
    margin = cfg.rim_margin_mm / 1000.0
    local = box_corners(placed) - frame.origin
    past = max(float(-local.min()), float((local - frame.inner_size).max()))
    if placed.location != "packing" or past > margin:
        out.append(Failure(item, "outside", f"{placed.location}, a corner {1000 * past:.1f} mm past the walls or rim"))
    return out


def judge_neighbours(item: int, before: dict[int, np.ndarray], neighbours: dict[int, TrueBox],
                     cfg: EpisodeConfig) -> list[Failure]:
    """Failures of the earlier boxes by one placement (moved or knocked over): any of them is
    a collapse in RoboBPP's sense."""
    out = []
    for j, p0 in before.items():
        now = neighbours[j]
        moved = float(np.linalg.norm(now.pos - p0))
        if moved > cfg.displacement_limit_mm / 1000.0:
            out.append(Failure(item, "displaced", f"box {j} moved {1000 * moved:.1f} mm"))
        if now.tilt_deg > cfg.tilt_limit_deg:
            out.append(Failure(item, "toppled", f"box {j} knocked over, tilted {now.tilt_deg:.1f} deg"))
    return out
