"""The episode's records: each item's (SPEC section 7, docs/records.md) and the episode's, with what made them."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from cell.failures import axis_yaw_error
from cell.ground_truth import true_utilization
from cell.records import EpisodeRecord, Failure, Stat, provenance
from cell.scene.truth import instability

if TYPE_CHECKING:
    from cell.episode.placing import Placed
    from cell.episode.sensing import BinView
    from cell.robot.payload import Payload
    from cell.scene.truth import TrueBox
    from perception.measure import BoxMeasurement

NORMAL_ENDS = ("source_empty", "no_fit", "no_stable_fit", "max_items")
MAX_DETAIL = 300  # characters of perception's explanation kept in a record


def mm(x: float) -> float:
    return round(1000.0 * float(x), 3)


def heightmap_errors(error: np.ndarray, below_deep: np.ndarray) -> dict[str, float]:
    """A measured map against the truth (`error`: measured - true, m per cell), in mm: the
    absolute error's mean and max, and over- and under-reads apart (cells read too high lose
    space; cells read too low put boxes into what is there: `below_deep`, measured - the truth
    of boxes reaching more than `ground_truth.SLIVER_M` into a cell)."""
    over, under = np.maximum(error, 0.0), np.maximum(-below_deep, 0.0)
    return {"mean": mm(np.abs(error).mean()), "max": mm(np.abs(error).max()), "over_mean": mm(over.mean()),
            "over_p95": mm(np.percentile(over, 95)), "over_max": mm(over.max()), "under_max": mm(under.max())}


class EpisodeRecording:
    """The records (a part of `Episode`): what the robot did and measured beside the truth."""

    def item_record(self, item: int, box: int, m: BoxMeasurement, view: BinView, done: Placed,
                    in_hand: tuple[TrueBox, Payload, Payload], failures: list[Failure], final: TrueBox,
                    from_slot: int | None) -> dict[str, Any]:
        """The placed item's record: measured and true sizes, the plan and where the box went, the
        map's error, the payload told against the true one, the pick, the times and the failures."""
        truth_in_hand, told, true_payload = in_hand
        plan, target, sigmas, outcome = done.plan, done.target, done.sigmas, done.outcome
        size, taken, vetoed, memory_record = done.size, done.taken, done.vetoed, view.memory_record
        hm_err = view.hm.heightmap * self.frame.cell - view.truth  # signed: over-reads cost space, under-reads boxes
        below_deep = view.hm.heightmap * self.frame.cell - view.deep
        cells = self.item_cells(size, m)
        true_dims = (max(truth_in_hand.footprint), min(truth_in_hand.footprint), truth_in_hand.height)
        return {
            "item": item, "box": box,
            "measured_mm": [mm(m.length), mm(m.width), mm(m.height)],
            "true_mm": [mm(v) for v in true_dims],
            "dim_error_mm": mm(max(abs(a - b) for a, b in zip((m.length, m.width, m.height), true_dims))),
            "cells": list(cells),
            "planned_mm": [mm(v) for v in size],
            "clearance_mm": [mm(v) for v in plan.fit.clearance.as_list()],  # -x, +x, -y, +y in the bin
            **({} if sigmas is None else {
                "needed_mm": [mm(v) for v in plan.fit.needed.as_list()],
                "sigma_mm": dict(zip("xy", (mm(v) for v in sigmas.along_axes(plan.placement.rotated))),
                                 centre=mm(sigmas.centre), yaw_deg=round(math.degrees(sigmas.yaw), 4))}),
            "plan": {k: getattr(plan.placement, k) for k in ("x", "y", "z", "rotated")},
            "target_mm": [mm(v) for v in target], "final_mm": [mm(v) for v in final.bottom_center],
            "placement_error_mm": mm(np.linalg.norm(final.bottom_center[:2] - target[:2])),
            "yaw_error_deg": axis_yaw_error(plan.yaw, final, self.cell_config.judge.misplaced_mm),
            "set_down": outcome.set_down,  # where the wrist felt the support against the plan; a retry's shift
            "replanned": taken,  # plans whose slot the set-down found occupied or the arm could not reach, before this one
            "heightmap_error_mm": heightmap_errors(hm_err, below_deep),
            "max_contact_n": round(outcome.max_contact_force, 3),
            # what the controller was told hangs on the cup against the truth (cell.robot.payload)
            "payload": {"told_kg": round(told.mass, 4), "true_kg": round(true_payload.mass, 4),
                        "com_error_mm": mm(np.linalg.norm(told.com - true_payload.com))},
            "pick_load": self.pick_load,
            "pick_tier": self.pick_tier,
            "pick_attempts_failed": self.attempts,  # stuck, blocked, no seal, ... before this box was picked
            "decision_ms": round(plan.decision_ms, 3),
            "cycle_s": round(float(self.cell.data.time) - self.item_started[0], 4),  # simulated, pick to settled
            "trajectory_m": round(self.cell.tcp_path_m - self.item_started[1], 4),  # the TCP's path
            "plans_rejected": vetoed,
            **({} if self.shelf is None else {"from_slot": from_slot}),  # the shelf's slot it was picked back from
            "failures": [f.kind for f in failures],
            **({} if memory_record is None else {"memory": memory_record}),
        }

    def record(self, end_reason: str, wall_s: float, setup_s: float) -> EpisodeRecord:
        cfg, packed = self.cfg, self.items
        reason, _, detail = end_reason.partition(": ")
        warnings = self.cell.physics_warnings()
        detail = "; ".join(filter(None, [detail, instability(warnings)]))
        planned_cells = sum(int(np.prod(it["cells"])) for it in packed)
        inflated_m3 = sum(it["planned_mm"][0] * it["planned_mm"][1] * it["measured_mm"][2] for it in packed) / 1e9
        loss = (planned_cells * self.frame.cell**3 - inflated_m3) / float(np.prod(self.frame.inner_size))
        return EpisodeRecord(
            episode=0, seed=cfg.seed, policy=cfg.policy, buffer_cm=cfg.buffer_cm, noise=cfg.noise,
            items_packed=len(packed),
            utilization=round(true_utilization(self.cell.true_boxes(), self.frame), 6),
            success=not self.failures and reason in NORMAL_ENDS, failures=list(self.failures),
            placement_error_mm=Stat.of(it["placement_error_mm"] for it in packed),
            dim_error_mm=Stat.of(it["dim_error_mm"] for it in packed),
            heightmap_error_mm=Stat(
                Stat.of(it["heightmap_error_mm"]["mean"] for it in packed).mean,
                Stat.of(it["heightmap_error_mm"]["max"] for it in packed).max),
            wall_s=round(wall_s, 3), setup_s=round(setup_s, 3), sim_s=round(float(self.cell.data.time), 4),
            planned_utilization=round(planned_cells / float(np.prod(self.bin_size)), 6),
            discretization_loss=round(float(loss), 6),
            boxes_lost=sum(b.location == "elsewhere" and b.index not in self.outside_at_start for b in self.cell.true_boxes()),
            boxes_outside_at_start=len(self.outside_at_start),
            end_pick_attempts_failed=self.end_attempts,
            end_reason=reason, end_detail=detail[:MAX_DETAIL],
            decision_ms=round(float(np.mean([it["decision_ms"] for it in packed])), 3) if packed else None,
            false_no_fit=self.false_no_fit if reason == "no_fit" else None,
            collapsed=self.collapsed, dangerous_ops=self.dangerous_ops, carrying_moves=self.moves,
            trajectory_m=round(self.cell.tcp_path_m, 3),
            cycle_s=round(float(self.cell.data.time) / len(packed), 4) if packed else None,
            plans_rejected=self.plans_rejected,
            station_check=self.station_check,
            staging=None if self.shelf is None else self.shelf.record(),
            physics_warnings=warnings,
            items=packed,
            **provenance(self.cell_config, cfg, getattr(self.policy, "checkpoint_sha256", "")),
        )
