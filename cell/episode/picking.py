"""The pick side of an episode: candidate faces in tier order, one retry policy, put-backs, the item's attempts."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np

from cell.episode_config import to_cells
from cell.failures import OUTCOME_KINDS
from cell.records import Failure
from cell.robot.lift import HEAVY_LIFT_SCALE, HOLD_SHARE, SLOW_SHARE, face_candidates, judge_stop, peel_share
from perception.camera import DepthFrame
from perception.measure import BoxMeasurement
from perception.picking import PickTarget, Tier, TopFace, choose_pick, pile_top, point_toward

# attempts for one item (a face tried, an approach refused, a box put back unmeasured) before the
# pile counts as unpickable: a tote of 30-40 boxes shows more faces (8 ended seed 4 of the
# 2026-12-23 run after eight stuck lifts on eight boxes in a row)
PICK_ATTEMPTS = 16
# pick failures that leave the whole face for later: stuck in the pile, out of the arm's
# reach, a descent that met something above the face (another point on it meets it too), or
# a lift that something came along with
LEAVE_FACE = ("stuck", "ik", "blocked", "carried")
RETRY_DISTANCE_M = 0.03  # a retry picks at least this far from a point that did not seal
# a face the cup did not seal on this many times in one item is left like a stuck one: the face
# seen is no single box's (two boxes' tops level with each other: e-commerce seed 18 tried one
# five times, `cup footprint not on the face` each time)
UNSEALED_FACE = 2
MAX_DETAIL = 300  # characters of perception's explanation kept in a record


@dataclass(frozen=True)
class Picked:
    """Where the box in hand was picked: to put it back there, and to leave its face out after."""

    point: np.ndarray  # world, the cup's point on the face
    tool_yaw: float
    face: tuple[np.ndarray, float]  # (face point, radius) covering the face in plan view


class EpisodePicking:
    """Picking a box and measuring it (a part of `Episode`): `pick_and_measure` is the loop."""

    def remembered(self, failed: list[tuple[np.ndarray, float]]) -> Callable[[np.ndarray], Tier | None]:
        """Where the cell has left faces, as `choose_pick` orders them: the latest tier of the
        faces left for later (`self.later`) and those failed in this item (`failed`: (point,
        radius)) that cover a world point; None for none."""
        disks = self.later + [(p, r, Tier.FAILED) for p, r in failed]
        if not disks:
            return lambda point: None
        # one array operation a point: `choose_pick` asks for every candidate point of every
        # face, 165 000 times in the bench's episode, which a loop over the disks made a third of it
        centres = np.array([p[:2] for p, _, _ in disks], dtype=float)
        radii = np.array([r for _, r, _ in disks], dtype=float)
        tiers = [t for _, _, t in disks]

        def tier_at(point: np.ndarray) -> Tier | None:
            inside = np.flatnonzero(np.linalg.norm(point[:2] - centres, axis=1) <= radii)
            return max((tiers[k] for k in inside), default=None)

        return tier_at

    def pick_and_measure(self) -> tuple[int | None, BoxMeasurement | None, str]:
        """Pick a box and measure it at the station: (held box, its measurement, "") or
        (None, None, why the episode ends). The pick side's one retry policy: each attempt
        looks at the pile and tries the first of perception's candidate faces (`choose_pick`,
        in `Tier` order), a face that fails moves down that order (`pick`), and the item has
        `PICK_ATTEMPTS` attempts. A box hanging too askew on the cup to be measured, or
        standing taller than the packing bin is deep, is put back where it was and another
        face tried, as a re-grasp."""
        failed: list[tuple[np.ndarray, float]] = []  # (point, radius) where a pick failed in this item
        self.unsealed: list[np.ndarray] = []  # where the cup did not seal in this item
        self.attempts, went_over, why, box = [], False, "", None
        self.retry = None  # a retry left by the last item's last attempt is not this item's
        for _ in range(PICK_ATTEMPTS):
            retry, self.retry = self.retry, None
            if retry is not None:  # a heavy box put back into its own nest: the same look, over its centre of mass
                frame, target = retry
            else:
                frame = self.look("source", self_filter=self.cell_config.motion.step_aside)  # the arm may stand beside the bin
                top = pile_top(frame, self.source_grid, self.pile_reach())
                if top is not None:  # transfers, and the lift out that `can_reach` checks, keep above the pile as measured now
                    self.cell.set_pile_top(top)
                result = choose_pick(frame, self.source_grid, self.pick_config, lambda p: self.cell.can_reach(p, 0.0),
                                     remembered=self.remembered(failed), catalog=self.pick_catalog,
                                     hold=lambda face, point: self.peel(face, point) <= HOLD_SHARE)
                if not result.ok:
                    return None, None, "source_empty" if not result.faces else f"unpickable: {result.reason}"
                target = result.target
                # the boxes the face seen can be bound how far it hangs and what it weighs (cell.robot.lift)
                self.candidates = face_candidates(self.cell.catalog, target.face.length, target.face.width,
                                                  self.cell_config.pile.density)
                if top is not None:
                    self.cell.set_pile_top(top, self.candidates.hanging)
            if target.tier == Tier.FAILED:
                # every face seen failed in this item: the put-backs have moved the pile since,
                # so each is tried once more (seed 4 at 0.7 cm ended here after 11 items)
                if went_over:
                    return None, None, f"unpickable: every face seen failed in this item, twice; the last: {why}"
                failed.clear()
                went_over = True
            slow = retry is not None or self.peel(target.face, self.source_grid.pose.inverse().apply(target.position)) > SLOW_SHARE
            # a heavy box is carried gently from the lift on, until it leaves the cup (Cell._carrying_motion)
            self.cell.gentle, self.retrying = (HEAVY_LIFT_SCALE if slow else 1.0), retry is not None
            box, picked, kind, why = self.pick(frame, target, failed)
            if box is not None:
                m, kind, why = self.measure_held()
                if not kind:
                    self.picked = picked
                    return box, m, ""
            if kind != "failure":
                self.attempts.append({"kind": kind, "tier": str(target.tier), "detail": why[:MAX_DETAIL]})
            if kind == "failure" or (box is not None and not self.put_back(picked, failed, later=kind == "too_tall")):
                return None, None, "failure"
        return None, None, why if box is not None else f"unpickable: {why}"

    def pick(self, frame: DepthFrame, target: PickTarget,
             failed: list[tuple[np.ndarray, float]]) -> tuple[int | None, Picked | None, str, str]:
        """Pick `target`, chosen on `frame`: (held box, where, "", "") or (None, None, the
        attempt's kind, why); kind "failure" for a drop, which ends the episode.

        A face that fails moves down the candidates' order: one the tool reaches only through
        the pile seen to `TUBE_BLOCKED`; one stuck in the pile, out of the arm's or the wrist's
        reach, blocked or carried to `FAILED`, and to `LATER` for the next items (`self.later`,
        until a pick there succeeds: the pile changes around it); one that did not seal is
        tried elsewhere on it first, and left like a stuck one after `UNSEALED_FACE` misses. A
        face of `TUBE_BLOCKED` or after (nothing earlier is left) is approached without the
        tube's check."""
        err = self.noise.pick()
        point = target.position + [err.dx, err.dy, 0.0]
        whole_face = RETRY_DISTANCE_M + max(target.face.length, target.face.width) / 2
        yaw = target.yaw + err.dyaw
        checked = target.tier < Tier.TUBE_BLOCKED
        axis = self.cell.approach(point, yaw, -target.approach, clear=self.tube_clear(frame, point) if checked else None)
        if axis is None and checked and self.cell.approach(point, yaw, -target.approach) is not None:
            self.later.append((target.position, whole_face, Tier.TUBE_BLOCKED))
            return None, None, "approach", (f"the tool would meet the pile seen approaching the face at "
                                            f"{np.round(point, 3).tolist()}; left for later")
        if axis is None:  # a tilted face whose normal the wrist cannot follow
            failed.append((target.position, whole_face))
            self.later.append((target.position, whole_face, Tier.LATER))
            return None, None, "approach", (f"the arm cannot approach the face at {np.round(point, 3).tolist()} "
                                            "close enough to its normal")
        outcome = self.cell.pick(-1, point, yaw, normal=axis,
                                 look=functools.partial(self.look_after_lift, frame, target.face),
                                 look_again_at=self.look_again_at(point, target.higher_at))
        if outcome.ok:
            self.pick_load = {"pull_n": round(outcome.max_pull, 3), "moment_nm": round(outcome.max_moment, 3)}
            self.pick_tier = str(target.tier)
            self.later = [(p, r, t) for p, r, t in self.later if np.linalg.norm(target.position[:2] - p[:2]) > r]
            return outcome.box, Picked(point, yaw, (target.position, whole_face)), "", ""
        if outcome.failure == "drop":
            self.failures.append(Failure(len(self.items), "dropped", f"pick: {outcome.detail}"))
            return None, None, "failure", ""
        if self.judge_let_go(len(self.items)):  # a box put back into its nest over it
            return None, None, "failure", ""
        kind, detail = outcome.failure, outcome.detail
        if kind == "stuck" and self.cell.lift_stop is not None:  # the wrist against what the face's box can weigh
            kind, why = judge_stop(self.cell.lift_stop, self.candidates)
            detail = f"{detail}: {why}"
            if kind == "heavy":
                self.retry = self.heavy_retry(frame, target, detail)
                if self.retry is not None:
                    if not self.cell_config.motion.step_aside:  # (the retry reuses its look)
                        self.cell.park()
                    return None, None, kind, f"{detail}; picked again over it, lifted slower"
                kind = "stuck"  # no second try there: left as a stuck face
        # out of reach (the box, if sealed, put back) is a face to leave out, like a stuck box; so
        # is a heavy box's face whose retry failed in any way (it went round heavy, no seal, heavy, ...)
        unsealed_face = False
        if kind == "no_seal":
            self.unsealed.append(target.position)
            on_face = sum(1 for p in self.unsealed if np.linalg.norm(target.position[:2] - p[:2]) <= whole_face)
            unsealed_face = on_face >= UNSEALED_FACE
        leave = kind in LEAVE_FACE or self.retrying or unsealed_face
        failed.append((target.position, whole_face if leave else RETRY_DISTANCE_M))
        if leave:
            self.later.append((target.position, whole_face, Tier.LATER))
        self.clear_the_view()
        return None, None, kind, detail

    def clear_the_view(self) -> None:
        """The empty arm out of the source camera's view before the next look at the pile: over
        the station, or turned aside no further than it must (`motion.step_aside`)."""
        if self.cell_config.motion.step_aside:
            self.cell.step_aside(self.source_clear)
        else:
            self.cell.park()

    def peel(self, face: TopFace, point: np.ndarray) -> float:
        """The share of the lift guard's moment the heaviest box `face` (bin frame) can be would
        peel the cup with, sealed at `point` (bin frame) (`cell.robot.lift.peel_share`)."""
        stop = self.cell_config.motion.lift_abort_load * self.cell_config.suction.moment_limit
        return peel_share(self.cell.catalog, (face.length, face.width), float(np.hypot(*(point[:2] - face.center[:2]))),
                          face.tilt_deg, self.cell_config.pile.density, stop)

    def heavy_retry(self, frame: DepthFrame, target: PickTarget, detail: str) -> tuple[DepthFrame, PickTarget] | None:
        """The retry of a heavy box held off its centre of mass: the same face, the cup over
        where the wrist put that centre (`perception.picking.point_toward`); None where the box
        let go on the way back into its nest (it lies elsewhere now), where this already was the
        retry, or where no point of the face lies nearer."""
        if "let go" in detail or self.retrying or self.cell.lift_stop is None:
            return None
        offset = self.cell.lift_stop.centre_offset()
        moved = point_toward(target, np.asarray(target.position[:2]) + offset, self.source_grid, self.pick_config)
        return None if moved is None else (frame, moved)

    def measure_held(self) -> tuple[BoxMeasurement, str, str]:
        """Measure the box in the cup at the station: (measurement, "", "") where it can be
        packed, else (measurement, the attempt's kind, why); kind "failure" where the cup let
        go on the way, a failure as any drop."""
        m = self.measure()
        if self.cell.held is None:
            self.failures.append(Failure(len(self.items), "dropped", f"carried to the station: {self.cell.last_drop}"))
            return m, "failure", ""
        if m.ok:
            self.tell_measured(m)
        if not m.ok:
            return m, "unmeasurable", f"unmeasurable: {m.reason}"
        if to_cells(m.height, self.frame.cell) > self.bin_size[2]:  # a long box on its end
            return m, "too_tall", (f"too_tall: the box stands {1000 * m.height:.0f} mm tall, the packing bin is "
                                   f"{1000 * self.frame.inner_size[2]:.0f} mm deep")
        return m, "", ""

    def put_back(self, picked: Picked, failed: list[tuple[np.ndarray, float]], later: bool = False) -> bool:
        """Put the held box back where it was picked, its face left out for this item, and with
        `later` for the next items too (a box standing taller than the packing bin on the face
        it was picked by lies back on that face: e-commerce seed 5 began five items in a row
        with the same bottle box picked by its end); False (a failure recorded) where that failed."""
        failure = self.cell.put_back(picked.point, picked.tool_yaw)
        self.carried(self.cell.put_back_force)
        if failure:
            kind, detail = failure
            self.failures.append(Failure(len(self.items), OUTCOME_KINDS[kind], f"put back: {detail}"))
            return False
        if self.judge_let_go(len(self.items)):
            return False
        self.clear_the_view()
        failed.append(picked.face)
        if later:
            self.later.append((*picked.face, Tier.LATER))
        return True
