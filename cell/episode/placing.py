"""The place side of an episode: the policy's plan on the measured map, the cell's vetoes, the placement and its replans."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Callable, Generator, TypeVar

import numpy as np

from cell.episode_config import ADAPTIVE, inflated, to_cells
from cell.planning.clearance import Fit, PlacedBox, SideSigmas, Sides, fit_in_footprint, inflation, side_sigmas
from cell.planning.support import stands, support_map
from cell.robot.placing import PlaceOutcome
from perception.bin_map import RememberedBox
from perception.heightmap import HeightmapResult
from perception.measure import BoxMeasurement
from policy.observation import Observation, Placement, build_observation, decode_action

T = TypeVar("T")
# a step of the episode that asks the policy: yields each observation, is sent the action, returns T
Decisions = Generator[Observation, int, T]


def answered(steps: Decisions[T], select: Callable[[Observation], int]) -> T:
    """What `steps` returns with each observation it yields answered by `select` (a policy's)."""
    try:
        obs = next(steps)
        while True:
            obs = steps.send(select(obs))
    except StopIteration as done:
        return done.value


@dataclass(frozen=True)
class Plan:
    placement: Placement
    fit: Fit  # where the box sits in the planned footprint, and its clearance per side
    target: np.ndarray  # bottom-face centre, world
    yaw: float  # of the measured long axis, world
    decision_ms: float


@dataclass(frozen=True)
class Choice:
    """The policy's plan for one measured box on the map (`EpisodePlacing.choosing`)."""

    obs: Observation
    plan: Plan | None  # None: it fits nowhere
    size: tuple[float, float]  # the planned (buffered) length and width, m
    vetoed: int  # the policy's choices the cell's checks vetoed first


@dataclass(frozen=True)
class Placed:
    """How the box in hand was placed (`EpisodePlacing.place_chosen`): the outcome of the last
    set-down, its plan and target, the planned size, the vetoes and the slots found taken first."""

    outcome: PlaceOutcome
    plan: Plan
    target: np.ndarray  # world, the box's bottom centre as commanded
    size: tuple[float, float]  # the planned (buffered) length and width, m
    box_xy: tuple[float, float]  # the measured box along the bin's x and y
    sigmas: SideSigmas | None
    vetoed: int
    taken: list[dict[str, Any]]


class EpisodePlacing:
    """Planning and placing the measured box (a part of `Episode`): the policy plans on the
    measured map only; the cell's checks veto, the wrist's set-down may send it elsewhere."""

    def sigmas(self, m: BoxMeasurement, noisy_heightmap: bool) -> SideSigmas | None:
        """The adaptive clearance's error estimate for the box in hand (None: a fixed buffer)."""
        if self.cfg.buffer_mode != ADAPTIVE:
            return None
        assert self.calibration is not None
        # what the cell measured of itself (cell.planning.calibration), never the noise generator's settings
        return side_sigmas(m, self.calibration, self.face_distance(m), noisy_heightmap, self.cell_config.clearance,
                           station_checked=self.station is not None)

    def planned_sizes(self, m: BoxMeasurement, sigmas: SideSigmas | None) -> list[tuple[float, float]]:
        """The measured (length, width) with what the buffer adds, in metres, before rounding
        up: one size for a fixed buffer; for the adaptive one the measured size first (where
        rounding up to cells leaves the room its facing sides need) and then the size grown by
        one side's clearance per axis, where that is more cells."""
        if sigmas is None:
            b, mode = self.cfg.buffer_cm, self.cfg.buffer_mode
            return [(inflated(m.length, b, mode), inflated(m.width, b, mode))]
        grow = inflation(sigmas, self.cell_config.clearance)
        sizes = [(m.length, m.width), (m.length + grow[0], m.width + grow[1])]
        return sizes if self.item_cells(sizes[1], m) != self.item_cells(sizes[0], m) else sizes[1:]

    def item_cells(self, size: tuple[float, float], m: BoxMeasurement) -> tuple[int, int, int]:
        cell = self.frame.cell
        return to_cells(size[0], cell), to_cells(size[1], cell), to_cells(m.height, cell)

    def fit(self, heightmap: np.ndarray, p: Placement, box_xy: tuple[float, float],
            sigmas: SideSigmas | None) -> Fit | None:
        """The box in the planned footprint: centred for a fixed buffer; for the adaptive one
        with each facing side's clearance, None where the footprint lacks room for them."""
        c = self.frame.cell
        if sigmas is not None:
            return fit_in_footprint(heightmap, p, box_xy, sigmas, self.cell_config.clearance, c, self.believed)
        sx, sy = (p.l * c - box_xy[0]) / 2, (p.w * c - box_xy[1]) / 2
        return Fit((p.l / 2, p.w / 2), Sides(sx, sx, sy, sy), Sides(0.0, 0.0, 0.0, 0.0))

    def planning(self, heightmap: np.ndarray, cells: tuple[int, int, int], box_m: tuple[float, float],
                 tolerance_cells: int = 0, sigmas: SideSigmas | None = None,
                 seen: np.ndarray | None = None, taken: frozenset[tuple[int, int, bool]] = frozenset()
                 ) -> Decisions[tuple[Observation, Plan | None, int]]:
        """The policy's choice on the measured heightmap, and how many of its choices were
        vetoed first: a choice whose footprint lacks the adaptive clearance of the sides that
        face something, or that the measured support under the box itself (`box_m`, its
        measured length and width) would not carry (`cell.planning.support`, cells within
        `tolerance_cells` below carrying), is masked out and the policy asked again. No plan
        with vetoes is `no_stable_fit`, no plan without `no_fit`. The clearance looks at what
        the cameras `seen` (default `heightmap`), before the planner's gap closing. A choice at a
        corner and orientation in `taken` (where a set-down found the slot occupied) is masked
        out without counting as a veto. A generator: it yields each observation the policy
        answers (`answered`)."""
        t = time.perf_counter()
        obs = build_observation(heightmap, self.bin_size, cells)
        support = support_map(heightmap, self.cfg.support_erosion_cells)
        c = self.frame.cell
        vetoed = 0
        while obs.action_mask.any():
            action = yield obs
            p = decode_action(obs, action)
            box_xy = box_m[::-1] if p.rotated else box_m
            fit = None if (p.x, p.y, p.rotated) in taken else self.fit(heightmap if seen is None else seen, p, box_xy, sigmas)
            if fit is not None and stands(support, p, self.cfg.support_margin_cells, tolerance_cells,
                                          (box_xy[0] / c, box_xy[1] / c),
                                          (p.x + fit.centre[0], p.y + fit.centre[1])):
                decision_ms = 1000.0 * (time.perf_counter() - t)
                target = self.frame.origin + np.array([(p.x + fit.centre[0]) * c, (p.y + fit.centre[1]) * c, p.z * c])
                return obs, Plan(p, fit, target, np.pi / 2 if p.rotated else 0.0, decision_ms), vetoed
            mask = obs.action_mask.copy()
            mask.flat[action] = False
            obs, vetoed = replace(obs, action_mask=mask), vetoed + ((p.x, p.y, p.rotated) not in taken)
        return obs, None, vetoed

    def plan(self, *args: Any, **kwargs: Any) -> tuple[Observation, Plan | None, int]:
        """`planning` answered by the episode's own policy."""
        return answered(self.planning(*args, **kwargs), self.policy.select)

    def choosing(self, planned_on: np.ndarray, hm: HeightmapResult, m: BoxMeasurement, sigmas: SideSigmas | None,
                 depth: np.ndarray, taken: frozenset[tuple[int, int, bool]] = frozenset()
                 ) -> Decisions[tuple[Observation, Plan | None, tuple[float, float], int]]:
        """The plan for the measured box `m` on the map: each planned size in turn (the adaptive
        clearance's, widest first) until one has a plan; with the size and the vetoes it took.
        The video shows it over the packing camera's `depth`."""
        vetoed = 0
        for size in self.planned_sizes(m, sigmas):
            obs, plan, rejected = yield from self.planning(planned_on, self.item_cells(size, m), (m.length, m.width),
                                                           self.cfg.support_noisy_tolerance_cells if hm.noisy else 0,
                                                           sigmas, hm.heightmap, taken)
            vetoed += rejected
            if plan is not None:
                break
        self.plans_rejected += vetoed
        if self.recorder is not None:
            chosen = None if plan is None else (plan.placement.x, plan.placement.y, plan.placement.l, plan.placement.w)
            self.recorder.set_plan(depth, planned_on, self.bin_size[2], obs.ems_raw[: obs.n_ems], chosen)
        return obs, plan, size, vetoed

    def choose_for(self, m: BoxMeasurement, view: Any) -> Any:
        """`choosing` for the measured box `m` on the map of `view` (a `BinView`), answered by the
        episode's own policy: a `Choice` (the staging shelf's choices among its boxes)."""
        return answered(self.choices_for(m, view), self.policy.select)

    def choices_for(self, m: BoxMeasurement, view: Any) -> Decisions[Choice]:
        """`choosing` for the measured box `m` on the map of `view`, as a `Choice`."""
        return Choice(*(yield from self.choosing(view.planned_on, view.hm, m, self.sigmas(m, view.hm.noisy),
                                                 view.packing[0].depth)))

    def place_chosen(self, m: BoxMeasurement, choice: Choice, view: Any) -> Decisions[Placed]:
        """Place the box in hand as `choice` plans it: kept inside the planned footprint where
        something taller faces it, the set-down told the surfaces seen beside it. A slot the
        set-down finds taken or out of reach, the box still in the hand and the arm back over the
        bin, is masked out and the policy asked again, at most `[episode] place_replans` times."""
        planned_on, hm, packing = view.planned_on, view.hm, view.packing
        sigmas = self.sigmas(m, hm.noisy)
        obs, plan, size, vetoed = choice.obs, choice.plan, choice.size, choice.vetoed
        assert plan is not None
        grasp = self.grasp(m)
        taken: list[dict[str, Any]] = []  # slots found occupied or out of reach, the box brought back up
        while True:
            p = plan.placement
            bx, by = (m.width, m.length) if p.rotated else (m.length, m.width)
            target = self.in_footprint(self.cell.off_the_walls(plan.target, plan.yaw, grasp), p, planned_on, (bx, by))
            outcome = self.cell.place(target, plan.yaw, grasp, seen=self.surfaces_beside(planned_on, p))
            if not outcome.retreated:
                break
            taken.append({"plan": {k: getattr(p, k) for k in ("x", "y", "z", "rotated")}, "kind": outcome.failure,
                          **outcome.set_down, "detail": outcome.detail})
            if len(taken) > self.cfg.place_replans:
                break
            corners = frozenset((t["plan"]["x"], t["plan"]["y"], t["plan"]["rotated"]) for t in taken)
            obs, replanned, size, rejected = yield from self.choosing(planned_on, hm, m, sigmas, packing[0].depth, corners)
            vetoed += rejected
            if replanned is None:
                break
            self.carried(outcome.max_contact_force)  # the way back up with the box: a carrying move that went on
            plan = replanned
        return Placed(outcome, plan, target, size, (bx, by), sigmas, vetoed, taken)

    def remember(self, box: int, m: BoxMeasurement, done: Placed) -> None:
        """The placed box as the robot believes it stands: for the adaptive clearance, and for the
        packing-bin map's memory (`[perception.heightmap] memory`: its top checked by the next look)."""
        c, plan, sigmas, (bx, by) = self.frame.cell, done.plan, done.sigmas, done.box_xy
        self.placed.append(box)
        x, y = done.target[:2] - self.frame.origin[:2]
        self.believed.append(PlacedBox(x - bx / 2, x + bx / 2, y - by / 2, y + by / 2, plan.placement.z * c + m.height,
                                       0.0 if sigmas is None else max(sigmas.across_length, sigmas.across_width)))
        if self.heightmap_config.memory:
            self.memory.append(RememberedBox(box, (m.length, m.width, m.height), (float(x), float(y)), plan.yaw,
                                             plan.placement.z * c))

    def in_footprint(self, target: np.ndarray, p: Placement, heightmap: np.ndarray, box_xy: tuple[float, float]) -> np.ndarray:
        """`target` (world, the box's bottom centre) moved back, where the map shows something
        standing higher than the box's bottom right beyond a side of its planned footprint
        `p`, until the box is inside the footprint on that side: the wall clearance takes only
        the footprint's slack there (boxes 2 mm under whole cells held 4 mm off a wall reached
        into their neighbours' cells, and at buffer 0 came down on their top edges)."""
        c, out = self.frame.cell, np.array(target, dtype=float)
        lo = self.frame.origin[:2] + c * np.array([p.x, p.y])
        hi = lo + c * np.array([p.l, p.w])
        L, W = heightmap.shape
        beyond = {(0, -1): heightmap[p.x - 1, p.y:p.y + p.w] if p.x > 0 else None,
                  (0, 1): heightmap[p.x + p.l, p.y:p.y + p.w] if p.x + p.l < L else None,
                  (1, -1): heightmap[p.x:p.x + p.l, p.y - 1] if p.y > 0 else None,
                  (1, 1): heightmap[p.x:p.x + p.l, p.y + p.w] if p.y + p.w < W else None}
        for (axis, side), strip in beyond.items():
            if strip is None or strip.max() <= p.z:
                continue
            half = box_xy[axis] / 2
            out[axis] = max(out[axis], lo[axis] + half) if side < 0 else min(out[axis], hi[axis] - half)
        return out

    def surfaces_beside(self, heightmap: np.ndarray, p: Placement) -> list[float]:
        """World z of each surface in `heightmap` within `motion.slow_margin` of the footprint
        `p` and higher than its plan: heights where the set-down may meet something."""
        c = self.frame.cell
        grow = math.ceil(self.cell_config.motion.slow_margin / c - 1e-9)
        window = heightmap[max(p.x - grow, 0):p.x + p.l + grow, max(p.y - grow, 0):p.y + p.w + grow]
        return [float(self.frame.origin[2] + c * h) for h in np.unique(window) if h > p.z]
