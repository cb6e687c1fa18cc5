"""Robot placing: into the packing bin or onto a shelf slot by the guarded set-down, release, settle watch, retreat."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from cell.robot.execution import REST_SPEED, REST_WATCH_S, REST_WINDOW_S, Execution, _Monitor
from cell.robot.motion import IKFailure, TcpPose
from cell.scene.bins import footprint_extent_xy, packing_bin_frame, rim_z, swing_top, transfer_height
from cell.scene.truth import TrueBox
from policy.errors import InputError

if TYPE_CHECKING:
    from cell.scene.bins import BinFrame


@dataclass(frozen=True)
class Grasp:
    """Box in the hand: bottom-face centre in the TCP frame and yaw relative to the tool."""

    offset: np.ndarray  # (3,): x, y in the tool frame; z = box height below the cup
    yaw: float  # box yaw - tool yaw, rad
    footprint: tuple[float, float]  # edges along the box's yaw axis and across it, m

    @property
    def height(self) -> float:
        return float(self.offset[2])


@dataclass(frozen=True)
class PlaceOutcome:
    ok: bool
    box: int | None
    failure: str | None  # "ik", "drop", "collision", "not_holding", "set_down"
    detail: str = ""
    max_contact_force: float = 0.0  # N, carried box against anything while placing
    rest_time_s: float | None = None  # after release, until the box stays below 1 mm/s
    final: TrueBox | None = None
    duration_s: float = 0.0
    # how the set-down went (`Cell._set_down`): where the wrist felt the support against the
    # plan (above_plan_mm, from the encoders), and after a touch too high the retry's shift
    set_down: dict[str, Any] = field(default_factory=dict)
    # a failure with the box still in the cup and the arm back over the packing bin (or never in
    # it): another placement can start from here
    retreated: bool = False


class Placing(Execution):
    """Placements (a part of `cell.sim.Cell`): the box's bottom centre to a target, felt down by
    the wrist, let go only on a support; a failed set-down lifts the box back over the bin."""

    def packing_bin_frame(self) -> BinFrame:
        return packing_bin_frame(self.config)

    def off_the_walls(self, target: np.ndarray, yaw: float, grasp: Grasp) -> np.ndarray:
        """`target` moved, where it is closer, to `motion.wall_clearance` from the packing
        bin's walls: a box lowered flush against a wall scrapes down it (hundreds of N) at
        the slightest placement or measurement error. A plan's footprint touches a wall
        whenever it starts in the first cell (the grid spans the whole inner bin)."""
        frame = self.packing_bin_frame()
        half = 0.5 * footprint_extent_xy(grasp.footprint, yaw) + self.config.motion.wall_clearance
        lo, hi = frame.origin[:2] + half, frame.origin[:2] + frame.inner_size[:2] - half
        out = np.array(target, dtype=float)
        out[:2] = np.where(lo <= hi, np.clip(out[:2], lo, hi), out[:2])
        return out

    def place(self, target: np.ndarray, yaw: float, grasp: Grasp, seen: Sequence[float] = (),
              region: str = "packing") -> PlaceOutcome:
        """Put the held box's bottom-face centre at `target` (world) with box yaw `yaw`, release, retreat.

        Fast down to the rim, then guarded by the wrist sensor all the way (`_set_down`): at
        `in_bin_speed` while the box's bottom is over everything the robot saw around the
        footprint (`seen`: the world z of each surface there higher than the target) by
        `slow_distance`, feeling past each of those heights, until the wrist feels the support.
        No support, or one met twice too high, is a `set_down` outcome with the box still in
        the hand, lifted back over the bin (the episode may plan it elsewhere): never a blind release.
        `region` "staging": the same set-down onto a slot of the shelf (no walls there)."""
        t0, mc = self.data.time, self.config.motion
        box = self.suction.held
        if box is None:
            return PlaceOutcome(False, None, "not_holding", "no box in the hand")
        target = np.asarray(target, dtype=float)
        if region == "packing":
            self._check_target(target, yaw, grasp)
        tool_yaw = self._placing_yaw(target, yaw - grasp.yaw, grasp, region)
        reach = TcpPose(target, tool_yaw).rotation() @ grasp.offset  # TCP -> the box's bottom centre, world
        levels = sorted({float(z) for z in seen if z > target[2]}, reverse=True)
        slow_z = (levels[0] if levels else float(target[2])) + mc.slow_distance
        rim = TcpPose(np.array([*target[:2], max(slow_z, rim_z(self.config, region) + mc.clearance)]) - reach, tool_yaw)
        # the box's bottom `clearance` over the rim, from its measured height below the cup
        above = TcpPose(np.array([rim.pos[0], rim.pos[1], transfer_height(self.config, region, swing_top(self.config, region),
                                                                          grasp.height)]), tool_yaw)
        mon, set_down = _Monitor(), {}
        unreachable = self._transfer(above, region, monitor=mon) or self._line(above, rim, mc.max_tcp_speed, monitor=mon)
        entered = unreachable is None  # the box is in the packing bin, over its target
        failure: tuple[str, str] | None = None if entered else ("ik", unreachable)
        if entered and not mon.dropped:
            self._wait_in_position(rim, mon)
            failure = self._set_down(target, yaw, grasp, reach, tool_yaw, slow_z, levels, mon, set_down, region)
        if not failure and not mon.dropped:
            self._hold(mc.in_position_dwell, mon)
        # still in the cup: straight back up over the bin, from where another placement can start
        retreated = bool(failure) and (not entered or mon.dropped or self._back_up(above, region, mon))
        if mon.dropped:
            return self._place_outcome(box, False, "drop", mon.dropped, mon, None, t0, set_down)
        if failure:
            return dataclasses.replace(self._place_outcome(box, False, *failure, mon, None, t0, set_down), retreated=retreated)
        self.suction.release()
        after = _Monitor()
        release_time = self.data.time
        self._hold(mc.release_dwell, after, watch=box)
        self._line(self._current_pose(), above, mc.max_tcp_speed, monitor=after, watch=box)
        dt = self.model.opt.timestep
        still = int(round(REST_WINDOW_S / dt))
        while self.data.time - release_time < REST_WATCH_S and not (
                len(after.speeds) >= still and max(after.speeds[-still:]) < REST_SPEED):
            self._hold(min(0.05, REST_WATCH_S - (self.data.time - release_time)), after, watch=box)
        speeds = np.array(after.speeds)
        moving = np.flatnonzero(speeds >= REST_SPEED)
        rest = 0.0 if moving.size == 0 else float((moving[-1] + 1) * dt) if moving[-1] + 1 < len(speeds) else None
        kind = "collision" if mon.max_force > mc.max_placement_force else None
        detail = f"carried box pressed against {mon.max_force_with} with {mon.max_force:.0f} N" if kind else ""
        return self._place_outcome(box, kind is None, kind, detail, mon, rest, t0, set_down)

    def _back_up(self, above: TcpPose, region: str, mon: _Monitor) -> bool:
        """The box still in the cup, straight up to `above` from where a set-down stopped; where
        the IK finds no straight way (stopped against a wall's margin: paper seed 7 at 0 cm), a
        joint move there, the hold watched. Whether the arm got there."""
        return (self._line(self._current_pose(), above, self.config.motion.approach_speed, monitor=mon) is None
                or self._transfer(above, region, monitor=mon) is None)

    def _placing_yaw(self, target: np.ndarray, tool_yaw: float, grasp: Grasp, region: str) -> float:
        """The tool yaw to set the box down with: a box looks the same turned half round, so of
        `tool_yaw` and it plus a half turn the one with the least wrist travel from where the arm
        is, unless the IK reaches the box's target pose only with the other (paper seed 13 at 0 cm:
        by a far wall the way down stopped 1.1 mm short of a target the turned wrist reaches)."""
        _, rot = self.tcp_pose()
        current = float(np.arctan2(rot[1, 0], rot[0, 0]))
        near = tool_yaw + np.pi * np.round((current - tool_yaw) / np.pi)
        for candidate in (near, near + (np.pi if current >= near else -np.pi)):
            pose = TcpPose(target - TcpPose(target, candidate).rotation() @ grasp.offset, candidate)
            if not isinstance(self.ik.solve(pose, self.seeds[region], self.seeds[region]), IKFailure):
                return candidate
        return near

    def _set_down(self, target: np.ndarray, yaw: float, grasp: Grasp, reach: np.ndarray, tool_yaw: float,
                  slow_z: float, levels: list[float], mon: _Monitor, log: dict[str, Any],
                  region: str = "packing") -> tuple[str, str] | None:
        """Lower the held box from where the arm stands (over `target`) until the wrist feels
        it touch: its bottom (from the encoders and the measured grasp, `reach`) then within
        `set_down_tolerance` over the plan, or lower (the map read the support too high), is on
        its support and the arm stands there. A touch higher met something else: the box goes
        up `slow_distance`, `set_down_shift` away from where the wrist felt the contact, and
        down once more, slowly from there. (failure kind, detail) for no support down to `set_down_search` below
        the plan (or the bin's floor) and for a second touch too high; `log` gets what happened."""
        mc = self.config.motion
        floor = self.packing_bin_frame().origin[2] if region == "packing" else rim_z(self.config, region)
        lowest = max(target[2] - mc.set_down_search, floor - mc.slow_distance)
        aim = np.array(target, dtype=float)
        for attempt in range(2):
            felt, touched = self._guard(mon, any_direction=True), []

            def stop() -> bool:
                if felt():
                    touched.append(True)
                return bool(touched)

            here = self._current_pose()
            for bottom, speed in self._descent(float(target[2]), slow_z, levels, lowest):
                end = TcpPose(np.array([*aim[:2], bottom]) - reach, tool_yaw)
                if end.pos[2] > here.pos[2] - 1e-4:
                    continue
                failure = self._line(here, end, speed, monitor=mon, stop=stop)
                if failure or mon.dropped:
                    return ("ik", failure) if failure else None
                if touched:
                    break
                here = self._current_pose()  # the next segment starts where the encoders say the arm is
            if not touched:
                return "set_down", f"no support felt down to {1000 * (target[2] - lowest):.0f} mm below the plan"
            bottom = self.tcp_pose()[0] + reach  # where the encoders put the box's bottom
            high = float(bottom[2] - target[2])
            log["above_plan_mm"] = round(1000 * high, 3)
            if high <= mc.set_down_tolerance:
                return None
            away = self.wrist.away_from_contact(self.payload, below=float(reach[2]))  # felt at the box's bottom
            if attempt == 1:
                return "set_down", (f"met something {1000 * high:.0f} mm above the plan again, "
                                    f"{1000 * mc.set_down_shift:.0f} mm away from the first")
            log.update(retried=True, blocked_mm=round(1000 * high, 3), shift_mm=[round(1000 * mc.set_down_shift * v, 3) for v in away])
            up = TcpPose(self._current_pose().pos + [0.0, 0.0, mc.slow_distance], tool_yaw)
            levels = sorted({*levels, float(target[2]) + high}, reverse=True)  # something stands there: feel past it again
            slow_z = max(slow_z, levels[0] + mc.slow_distance)
            failure = self._line(self._current_pose(), up, mc.approach_speed, monitor=mon)
            aim = aim + [*(mc.set_down_shift * away), 0.0]
            aim = self.off_the_walls(aim, yaw, grasp) if region == "packing" else aim
            moved = TcpPose(np.array([*(aim[:2] - reach[:2]), up.pos[2]]), tool_yaw)
            failure = failure or self._line(up, moved, mc.approach_speed, monitor=mon)
            if failure or mon.dropped:
                return ("ik", failure) if failure else None
        return None

    def _descent(self, plan: float, slow_z: float, levels: list[float], lowest: float) -> list[tuple[float, float]]:
        """A set-down's way down as (box bottom z, speed to it), world: fast to `slow_z`, and
        feeling (`touch_speed`) past each height where the box may meet something: each surface
        seen beside the footprint (`levels`, highest first, from `touch_distance` over it to twice
        that under it: a cell's rounding) and the plan, from `touch_distance` over it down to
        `lowest`; `approach_speed` between. An edge met at `approach_speed` loaded the box with 99 N."""
        mc = self.config.motion
        way = [(slow_z, mc.in_bin_speed)]
        for level in levels:
            top, bottom = level + mc.touch_distance, max(level - 2 * mc.touch_distance, plan + mc.touch_distance)
            if top <= plan + mc.touch_distance:
                break
            if top < way[-1][0] - mc.touch_distance:
                way.append((top, mc.approach_speed))
            way.append((min(bottom, way[-1][0]), mc.touch_speed))
        return way + [(plan + mc.touch_distance, mc.approach_speed), (lowest, mc.touch_speed)]

    def _place_outcome(self, box: int, ok: bool, kind: str | None, detail: str, mon: _Monitor, rest: float | None,
                       t0: float, set_down: dict[str, Any]) -> PlaceOutcome:
        return PlaceOutcome(ok, box, kind, detail, mon.max_force, rest, self.true_box(box), self.data.time - t0, set_down)

    def _check_target(self, target: np.ndarray, yaw: float, grasp: Grasp) -> None:
        frame = self.packing_bin_frame()
        half = 0.5 * footprint_extent_xy(grasp.footprint, yaw)
        lo, hi = frame.origin[:2] + half - 1e-3, frame.origin[:2] + frame.inner_size[:2] - half + 1e-3
        if np.any(target[:2] < lo) or np.any(target[:2] > hi) or target[2] < frame.origin[2] - 1e-3:
            raise InputError(f"placement target {np.round(target, 3).tolist()} puts the box outside the packing bin")
        if target[2] + grasp.height > frame.origin[2] + frame.inner_size[2] + 0.1:
            raise InputError(f"placement target {np.round(target, 3).tolist()} is far above the packing bin")
