"""The staging shelf's side of an episode (`[staging] slots = k`, docs/staging.md).

A measured box that fits nowhere on the map is set down on a free slot of the shelf, and the
episode goes on with the next box from the source, where without a shelf it ends. Each decision
chooses among the box in hand and the staged boxes that fit: the one whose best placement the
policy scores highest (`score(obs)`: GOPT's critic value), or the largest measured one for a
policy without a score (`[staging] choose = "volume"` asks for that rule always). A staged box
chosen over a box in hand that fits swaps with it, where a slot is free; with the shelf full
the box in hand is packed. One that fits nowhere with the shelf full goes back into the tote
where it was picked, where a staged box fits (the map is looked at anew for every box: a
staged box that fitted nowhere may fit now); else the episode ends there.

The robot knows of a staged box only what it did: where it set it down and what the station
measured of it. Picking it back is a real pick, the guarded descent onto where its top should
be; the station then measures it in the cup again (the grasp is a new one). The simulator's
truth is read only to judge (a box that left the shelf is lost, `Episode.judge_lost`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from cell.failures import OUTCOME_KINDS
from cell.records import Failure
from perception.measure import BoxMeasurement
from policy.observation import Observation
from policy.registry import PluginPolicy

if TYPE_CHECKING:
    from cell.episode import BinView, Choice, Episode

AGAIN = "again"  # the box in hand went onto the shelf: the next box comes from the source


@dataclass(frozen=True)
class Staged:
    """A box on the shelf as the robot knows it."""

    box: int  # the index the cup's seal reported (bookkeeping; the truth judges it)
    m: BoxMeasurement  # what the station measured before it was set down
    target: np.ndarray  # where its bottom centre was set down, world
    yaw: float  # its measured long axis, world, as set down


@dataclass(frozen=True)
class Candidate:
    slot: int | None  # None: the box in hand
    choice: "Choice"
    score: float


def scorer(policy: Any, rule: str) -> Callable[[Observation], float] | None:
    """The policy's own score of a state with an item to place, where it has one and `rule` asks for it."""
    if rule != "policy" or (isinstance(policy, PluginPolicy) and not policy.scores()):
        return None
    return getattr(policy, "score", None)


def volume(m: BoxMeasurement) -> float:
    return m.length * m.width * m.height


class Shelf:
    """The shelf's slots as the robot remembers them, and every staging move it made."""

    def __init__(self, ep: "Episode") -> None:
        self.ep = ep
        self.config = ep.cell_config.staging
        self.slots: list[Staged | None] = [None] * self.config.slots
        self.score = scorer(ep.policy, self.config.choose)
        self.moves: list[dict[str, Any]] = []
        # slots whose box failed its pick back (stuck, out of reach): it stays there, its slot taken
        self.left_on: set[int] = set()

    def staged(self) -> list[tuple[int, Staged]]:
        return [(i, s) for i, s in enumerate(self.slots) if s is not None]

    def free(self) -> int | None:
        return next((i for i, s in enumerate(self.slots) if s is None), None)

    def rank(self, m: BoxMeasurement, choice: "Choice") -> float:
        return self.score(choice.obs) if self.score is not None else volume(m)

    def decide(self, item: int, box: int | None, m: BoxMeasurement | None, hand: "Choice | None",
               view: "BinView") -> "tuple[int, BoxMeasurement, Choice, int | None] | str | None":
        """What to pack next: (box, measurement, its choice, the slot it came from) in the hand;
        AGAIN once the box in hand is on the shelf; an end reason (`source_empty`, a failure,
        perception's); None: nothing fits and the shelf is full, the box in hand's own end."""
        candidates = [] if hand is None or hand.plan is None else [Candidate(None, hand, self.rank(m, hand))]
        for slot, s in self.staged():
            if slot in self.left_on:
                continue
            choice = self.ep.choose_for(s.m, view)
            if choice.plan is not None:
                candidates.append(Candidate(slot, choice, self.rank(s.m, choice)))
        free = self.free()
        if not candidates:
            if box is None:
                return "source_empty"  # nothing staged fits, and the source is empty
            if free is None:
                return None
            return self.set_down(item, box, m, free, "fits nowhere") or AGAIN
        best = max(candidates, key=lambda c: c.score)  # the box in hand first on a tie: no move
        if best.slot is None or (box is not None and free is None and hand is not None and hand.plan is not None):
            return box, m, hand, None  # with the shelf full, a box in hand that fits is packed
        if box is not None and free is None:  # it fits nowhere, a staged box does: the hand's box back into the tote
            why = self.put_back(item, box, best.slot)
        elif box is not None:
            why = self.set_down(item, box, m, free, f"the policy would rather pack the box on slot {best.slot} first")
        if box is not None and why:
            return why
        picked = self.pick_up(item, best.slot)
        if isinstance(picked, str):
            return picked
        box, m = picked
        choice = self.ep.choose_for(m, view)  # measured again in the cup: planned again
        if choice.plan is None:  # the new measurement fits nowhere: back where it stood, as measured now
            return self.set_down(item, box, m, best.slot, "measured again, it fits nowhere") or AGAIN
        return box, m, choice, best.slot

    def set_down(self, item: int, box: int, m: BoxMeasurement, slot: int, why: str) -> str | None:
        """Set the box in hand down on `slot`, its measured long axis along x, by the guarded
        set-down a placement uses; "failure" where it fails (a staging move has no retry)."""
        ep, t0 = self.ep, float(self.ep.cell.data.time)
        xy = self.config.slot_xy(slot)
        target = np.array([xy[0], xy[1], self.config.height])
        outcome = ep.cell.place(target, 0.0, ep.grasp(m), region="staging")
        ep.carried(outcome.max_contact_force, failed=not outcome.ok)
        self.moves.append({"item": item, "move": "set_down", "box": box, "slot": slot, "why": why,
                           "s": round(float(ep.cell.data.time) - t0, 4), "ok": outcome.ok})
        if not outcome.ok:
            kind = OUTCOME_KINDS.get(outcome.failure or "", "dropped")
            ep.failures.append(Failure(item, kind, f"staging set-down on slot {slot}: {outcome.detail}"))
            return "failure"
        self.slots[slot] = Staged(box, m, target, 0.0)
        return None

    def put_back(self, item: int, box: int, slot: int) -> str | None:
        """The box in hand back into the source bin where it was picked (`Cell.put_back`), to
        free the cup for the staged box on `slot`; "failure" where that fails."""
        ep, t0, picked = self.ep, float(self.ep.cell.data.time), self.ep.picked
        assert picked is not None
        failure = ep.cell.put_back(picked.point, picked.tool_yaw)
        ep.carried(ep.cell.put_back_force, failed=failure is not None)
        self.moves.append({"item": item, "move": "put_back", "box": box, "slot": None,
                           "why": f"it fits nowhere, the shelf is full and the box on slot {slot} fits",
                           "s": round(float(ep.cell.data.time) - t0, 4), "ok": failure is None})
        if failure:
            kind, detail = failure
            ep.failures.append(Failure(item, OUTCOME_KINDS[kind], f"put back: {detail}"))
            return "failure"
        return "failure" if ep.judge_let_go(item) else None

    def pick_up(self, item: int, slot: int) -> tuple[int, BoxMeasurement] | str:
        """Pick the box on `slot` back (the cup onto where its top should be) and measure it at
        the station: (box, measurement), AGAIN where the pick failed with the box let go on its
        slot (it is left there, not planned again: seeds 12 and 18 of the paper cell at 0.7 cm
        with 3 slots had ended `unpickable` on a lift judged stuck), or the episode's end."""
        ep, staged, t0 = self.ep, self.slots[slot], float(self.ep.cell.data.time)
        assert staged is not None
        top = staged.target + [0.0, 0.0, staged.m.height]
        outcome = ep.cell.pick(-1, top, staged.yaw, region="staging")
        if outcome.ok:
            self.slots[slot] = None
            m = ep.measure()
        self.moves.append({"item": item, "move": "pick_up", "box": staged.box, "slot": slot,
                           "s": round(float(ep.cell.data.time) - t0, 4), "ok": outcome.ok})
        if outcome.failure == "drop" or (outcome.ok and ep.cell.held is None):
            ep.failures.append(Failure(item, "dropped", f"staging pick-up from slot {slot}: "
                                                        f"{outcome.detail or ep.cell.last_drop}"))
            return "failure"
        if ep.judge_let_go(item):  # let go over its slot
            return "failure"
        if not outcome.ok:  # the cup let go of it on its slot: it stays there and the tote goes on
            self.left_on.add(slot)
            self.moves[-1]["why"] = f"{outcome.failure}: {outcome.detail}"
            return AGAIN
        if not m.ok:
            return f"unmeasurable: the staged box from slot {slot}: {m.reason}"
        ep.tell_measured(m)
        return outcome.box, m

    def record(self) -> dict[str, Any]:
        """The record's `staging`: slots, every move with its simulated seconds, what is left."""
        return {"slots": len(self.slots), "moves": self.moves, "s": round(sum(mv["s"] for mv in self.moves), 4),
                "left": [s.box for _, s in self.staged()]}
