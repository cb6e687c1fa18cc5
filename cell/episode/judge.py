"""The episode's judges: each placement and its neighbours on the truth, lost boxes, the execution metrics."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cell.episode_config import describe_buffer
from cell.failures import OUTCOME_KINDS, judge_neighbours, judge_placed
from cell.ground_truth import true_utilization
from cell.records import LEFT_SOURCE, LET_GO_IN_AIR, Failure

if TYPE_CHECKING:
    from cell.episode.placing import Placed
    from cell.scene.truth import TrueBox


class EpisodeJudging:
    """Judging against the simulator's truth (a part of `Episode`): what is read here goes into
    the record, the failures and the episode's end, never into a plan or a move."""

    def carried(self, max_force: float, failed: bool = False) -> None:
        """Count a carrying move (a placement, a put-back) for the execution metrics: one whose
        box met anything harder than `judge.dangerous_force_n` and did not fail is dangerous."""
        self.moves += 1
        self.dangerous_ops += not failed and max_force > self.cell_config.judge.dangerous_force_n

    def show_status(self, item: int) -> None:
        """The video's text overlay: item count, true utilization so far, failures."""
        if self.recorder is None:
            return
        uti = true_utilization(self.cell.true_boxes(), self.frame)
        kinds = ", ".join(f.kind for f in self.failures) or "none"
        self.recorder.composer.lines = (
            f"seed {self.cfg.seed}  item {item + 1}  buffer {describe_buffer(self.cfg.buffer_cm, self.cfg.buffer_mode)}"
            f"  noise {self.cfg.noise}",
            f"packed {len(self.placed)}  utilization {100 * uti:.1f}%", f"failures: {kinds}")

    def judge_lost(self, item: int | None) -> bool:
        """A box that left the source bin other than in the cup (lifted along with the picked
        box and shaken off, or pushed over the rim) and lies in neither bin is a dropped box.
        `item` None, before the robot moves: the boxes the pile's drop left outside the source bin
        (a heap of large boxes sheds some over the rim) are noted, not judged."""
        lost = {b.index for b in self.cell.true_boxes() if b.location == "elsewhere"} - self.lost
        self.lost |= lost
        if item is None:
            self.outside_at_start = frozenset(lost)
            return False
        if lost and not any(f.item == item and f.kind == "dropped" for f in self.failures):  # not the cup's own drop
            self.failures += [Failure(item, "dropped", f"box {i} {LEFT_SOURCE} and fell outside the bins")
                              for i in sorted(lost)]
        return bool(lost)

    def judge_let_go(self, item: int) -> bool:
        """A box the cup let go of over the source bin or the shelf touching nothing, that fell
        more than `judge.put_back_fall_m` before it touched anything, was dropped (a guarded way
        down that stopped over the pile); True where so (the failure recorded). Read once the
        arm has risen again (a box still in the air then: its fall so far)."""
        let_go, self.cell.let_go = self.cell.let_go, None
        if let_go is None or let_go.touching:
            return False
        landed = let_go.landed_z if let_go.landed_z is not None else float(self.cell.true_box(let_go.box).bottom_center[2])
        fall = let_go.bottom_z - landed
        if fall <= self.cell_config.judge.put_back_fall_m:
            return False
        self.failures.append(Failure(item, "dropped", f"box {let_go.box} {LET_GO_IN_AIR}: it fell {1000 * fall:.0f} mm"))
        return True

    def judge_item(self, item: int, box: int, done: Placed, before: dict[int, np.ndarray]) -> tuple[list[Failure], TrueBox]:
        """The placed box on the truth once settled (`judge_placed`) and the earlier ones it moved
        (`judge_neighbours`, from their true positions `before`): the item's failures, and the
        box's true pose."""
        outcome, plan = done.outcome, done.plan
        final = self.cell.true_box(box)
        failures = [Failure(item, OUTCOME_KINDS[outcome.failure], outcome.detail)] if outcome.failure else []
        neighbours = {j: self.cell.true_box(j) for j in before}
        hurt = judge_neighbours(item, before, neighbours, self.cfg)
        failures += judge_placed(item, final, self.frame, self.cfg, (done.target, plan.yaw), self.cell_config.judge) + hurt
        self.collapsed += bool(hurt)  # an earlier box moved or tilted past the limits by this placement (RoboBPP)
        self.failures += failures
        return failures, final
