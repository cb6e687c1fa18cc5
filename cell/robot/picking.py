"""Robot picking: the guarded descent onto a face, the seal, the lift out with its looks, the put-back."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from cell.robot.execution import Execution, _Monitor
from cell.robot.lift import LiftStop
from cell.robot.motion import IKFailure, TcpPose
from cell.robot.payload import nominal_payload
from cell.scene.bins import source_interior
from perception.tool_path import Tube

if TYPE_CHECKING:
    from cell.scene.catalog import Catalog

# a cup axis up to this far from the face normal still seals (SuctionConfig.max_tilt_deg is
# 12): the approach turns towards vertical in these steps when the wrist cannot follow the normal
APPROACH_TILT_TOLERANCE_DEG = 8.0
EMPTY_ABOVE_M = 0.1  # m the empty cup's approach keeps over the pile (besides `clearance`) where a box's is out of reach
APPROACH_TILT_STEP_DEG = 4.0
# m: a descent stopped this far above the face it was sent to met something else (measured
# faces come within ~2 mm under `nominal`, 5 under `high`; the touch itself stops within 1)
BLOCKED_SHORT_M = 0.01


@dataclass(frozen=True)
class PickOutcome:
    ok: bool
    box: int | None  # the box actually held (the cup seals on what it touches)
    # "ik", "no_contact", "no_seal", "blocked" (the descent stopped short of the face), "stuck"
    # (ik and stuck: put back, try another), "drop"
    failure: str | None
    detail: str = ""
    duration_s: float = 0.0
    max_pull: float = 0.0  # N, largest pull on the cup while lifting the box out
    max_moment: float = 0.0  # N m, largest peel moment on the cup (while pulled) then


class Picking(Execution):
    """Picks (a part of `cell.sim.Cell`): from the source bin or the staging shelf, the lift
    guarded by the wrist's reading of the cup's load, and the box put back where it was."""

    catalog: Catalog
    transfer_z: dict[str, float]
    put_back_force: float
    hanging: float  # m the next box picked may hang below the cup (`Cell.set_pile_top`, cell.robot.lift)
    empty_z: float  # the empty cup's transfer height over the source bin, where a box's is out of reach
    lift_stop: LiftStop | None  # the wrist's reading where the last lift was stopped

    def pick(self, box: int, point: np.ndarray, yaw: float, normal: np.ndarray | None = None,
             look: Callable[[np.ndarray], str] | None = None, look_again_at: np.ndarray | None = None,
             region: str = "source") -> PickOutcome:
        """Suction pick at `point` on the box's top face, tool yaw `yaw`, approaching along the
        face `normal` (default straight down; a tilted face is approached square-on). `look`,
        called with the box lifted clear of where it lay and the arm still, says what came
        along with it ("" for nothing), given how far the cup has moved the box sideways since
        the first look (world, m); anything puts the box back ("carried"). With `look_again_at`
        (world xy), a box the first look passed is looked at once more, held still there at
        the transfer height. `region`: where the box lies, the source bin or the staging shelf."""
        t0, mc = self.data.time, self.config.motion
        point = np.asarray(point, dtype=float)
        if self.suction.held is not None:
            return PickOutcome(False, self.suction.held, "no_seal", "already holding a box")
        self.suction.enable_pad()
        up = np.array([0.0, 0.0, 1.0]) if normal is None else np.asarray(normal, dtype=float) / np.linalg.norm(normal)
        above = TcpPose(np.array([point[0], point[1], self.transfer_z[region]]), yaw)
        slow = TcpPose(point + mc.slow_distance * up, yaw, -up)
        below = TcpPose(point - mc.slow_distance * up, yaw, -up)
        failure = self._transfer(above, region, toward=slow)
        if failure and region == "source" and self.empty_z < above.pos[2]:
            # out of reach as high as a box needs over the heap: the empty cup comes down from
            # `EMPTY_ABOVE_M` over it (a heap of large boxes under a 30 cm catalog, 1.46 m up)
            above = TcpPose(np.array([point[0], point[1], self.empty_z]), yaw)
            failure = self._transfer(above, region, toward=slow)
        if not failure:
            failure = self._line(above, slow, mc.max_tcp_speed)
            if not failure:
                pressed, t_down = self._guard(None), self.data.time
                failure = self._line(slow, below, mc.approach_speed, stop=pressed)
            if failure:  # back up out of the pile before anything else moves the arm
                self._rise_empty(point, yaw, region)
        if failure:
            return PickOutcome(False, None, "ik", failure, self.data.time - t0)
        touched = self.stopped_at is not None and self.stopped_at >= t_down  # the wrist stopped the descent
        seal = self.suction.try_seal()
        if seal.box is None:
            # where the encoders say the descent stopped: well short of the face, the tool met
            # something else on the way (a neighbour over the face's edge, a wall)
            short = float((self.tcp_pose()[0] - point) @ up)
            self._rise_empty(point, yaw, region)
            if touched and short > BLOCKED_SHORT_M:
                return PickOutcome(False, None, "blocked", f"the descent met something {1000 * short:.0f} mm above the face",
                                   self.data.time - t0)
            return PickOutcome(False, None, "no_seal" if touched else "no_contact", seal.reason, self.data.time - t0)
        self.payload = nominal_payload(self.catalog, self.config.pile.density)  # until the station has measured it
        # the vacuum builds while the arm stands with the cup pressed on the face: nothing
        # pulls on the seal yet, so it is judged from the lift on (the weld taking over the
        # pad's contact load rings for ~40 ms here, at up to 6 N m, none of it a real peel)
        self._hold(mc.attach_dwell, None)
        mon = _Monitor()
        failure = self._lift_out(point, up, yaw, mon, look, look_again_at, region)
        detail = f"requested box {box}, sealed box {seal.box}" if 0 <= box != seal.box else ""
        load = (mon.max_pull, mon.max_moment)
        if mon.dropped:
            return PickOutcome(False, None, "drop", mon.dropped, self.data.time - t0, *load)
        if failure:
            kind, why = failure
            return PickOutcome(False, None, kind, why, self.data.time - t0, *load)
        return PickOutcome(True, seal.box, None, detail, self.data.time - t0, *load)

    def _lift_out(self, point: np.ndarray, up: np.ndarray, yaw: float, mon: _Monitor,
                  look: Callable[[np.ndarray], str] | None = None,
                  look_again_at: np.ndarray | None = None, region: str = "source") -> tuple[str, str] | None:
        """Take a sealed box out of the pile: slowly (`unstick_speed`) straight out along the
        face normal (a nested box slides out of its neighbours instead of levering them),
        then up at `lift_speed` until its bottom is above where its top was (its height
        is not known yet, at most `pile.max_edge`), turning the tool upright on the way (at most
        `lift_turn_speed`); then fast to the transfer pose.

        The lift is guarded by the cup's load as the wrist force-torque sensor reads it: a
        box wedged in the pile that loads the cup past `lift_abort_load` of its rating is
        put back down and let go ("stuck"), before the seal would break; so is one that
        `look`, from the still arm over the pile once the box is clear (and from over
        `look_again_at`), sees carrying something ("carried"). Returns (failure
        kind, detail) or None; a drop is left in `mon`."""
        mc = self.config.motion
        start = self._current_pose()
        unstuck, clear = self._lift_poses(start.pos, up, yaw, region)
        lifted = TcpPose(np.array([point[0], point[1], self.transfer_z[region]]), yaw)
        rating = self.config.suction
        loads: list[tuple[float, float]] = []

        last = [0.0, 0.0]

        def overloaded() -> bool:  # the wrist sensor, read every physics step
            pull, moment = self.wrist.cup_load()
            # one reading ahead: a load rising this fast passes the limit before the next one
            # (a wedged box loaded the cup by up to 0.6 N m per 4 ms step). Not further: the
            # extrapolated sensor noise (the cup moment carries the force noise times the 28 cm
            # tool) would abort lifts that nothing holds back
            pull_ahead, moment_ahead = pull + max(0.0, pull - last[0]), moment + max(0.0, moment - last[1])
            last[:] = pull, moment
            if self.wrist.saturated or pull_ahead > mc.lift_abort_load * rating.force_limit or (
                    pull > 0 and moment_ahead > mc.lift_abort_load * rating.moment_limit):
                loads.append((pull, moment))
                rot = self.data.site_xmat[self.tcp_site].reshape(3, 3)  # the tool's axes, from the joint encoders
                force, torque = self.wrist.external(None)
                self.lift_stop = LiftStop(rot @ force, rot @ torque)  # what the box loads the tool with, world
            return bool(loads)

        # the tool turns back upright over the rise (`clear` is upright), no faster than
        # `lift_turn_speed`; the default rise (`pile.max_edge` + `slow_distance`, 0.19 m) is
        # over 0.2 m per radian for faces up to 45 deg, more than the farthest point of the
        # largest box lies from the cup, so no part of the box swings down into the pile
        turn = float(np.arccos(np.clip(start.axis @ clear.axis, -1.0, 1.0)))
        rise = float(np.linalg.norm(clear.pos - unstuck.pos))
        rise_speed = min(mc.lift_speed, rise * mc.lift_turn_speed / turn) if turn > 1e-6 else mc.lift_speed
        failure, carried, first_look = None, "", []

        def look_still(where: TcpPose) -> str:  # the camera's exposures of the still arm
            self._wait_in_position(where, mon)
            self._hold(mc.look_dwell, mon)
            first_look[:] = first_look or [self._current_pose().pos]
            return look(self._current_pose().pos - first_look[0]) if self.suction.held is not None else ""

        # guarded while the box can still be caught in the pile; the fast move once it is clear
        # is not: the tool's inertia there reads as up to 1.8 N m at the cup
        self.lift_stop = None
        for a, b, speed, stop in ((start, unstuck, mc.unstick_speed, overloaded), (unstuck, clear, rise_speed, overloaded),
                                  (clear, lifted, mc.max_tcp_speed, None)):
            failure = self._line(a, b, speed, monitor=mon, stop=stop)
            if failure and b is lifted and not mon.dropped:
                # the transfer height is out of reach over the pick (the far side of the bin, a
                # box that may hang 25 cm): the box, clear of its nest, rises over the bin's middle
                # instead, nearer the arm's base. Put back, two such boxes were pushed onto the
                # wall's top and over it (e-commerce seeds 8 and 15, docs/big-boxes.md)
                lo, hi = source_interior(self.config)
                middle = TcpPose(np.array([*(lo + hi) / 2, lifted.pos[2]]), yaw)
                if self._transfer(middle, region, monitor=mon) is None:
                    failure, lifted = None, middle
            if failure or loads or mon.dropped:
                break
            if b is clear and look is not None:
                carried = look_still(clear)
                if carried:
                    break
        shown = look is not None and look_again_at is not None and not (failure or loads or carried or mon.dropped)
        if shown:
            again = TcpPose(np.array([*self._over_source(look_again_at), lifted.pos[2]]), yaw)
            # where the arm cannot hold it there (no IK path: it stays where it is) it goes on
            shown = self._line(lifted, again, mc.max_tcp_speed, monitor=mon) is None
            if shown and not mon.dropped:
                carried = look_still(again)
            if carried and not mon.dropped:  # back over where the box came from
                self._line(self._current_pose(), lifted, mc.max_tcp_speed, monitor=mon)
        if (loads or failure or carried) and not mon.dropped:
            box = self.suction.held
            # a box stuck in the pile or one the arm cannot lift along this path goes back down
            # into its own nest, its hold watched: a seal that breaks on the way (the load that
            # stopped the lift is near the cup's rating) lets it fall back where it lay, which the
            # record says; where it ends is judged like any box's (`Episode.judge_lost`)
            back = _Monitor()
            if carried:  # what came along may have fallen into the nest: down until the pile carries
                # the box (pressed straight into it, two tipped over the wall 8-10 cm away:
                # e-commerce seeds 26 and 32, docs/big-boxes.md)
                self._guarded_line(self._current_pose(), start, mc.lift_speed, back, self._guard(back))
            else:
                self._line(self._current_pose(), start, mc.lift_speed, monitor=back)
            lost = f"; it let go on the way back down ({back.dropped})" if back.dropped else ""
            self._put_down()
            self._hold(mc.release_dwell, _Monitor())
            self._rise_empty(point, yaw, region)
            if failure:
                return "ik", f"lifting box {box}: {failure}; put back{lost}"
            if carried:
                return "carried", f"box {box} lifted{' and held up again' if shown else ''}: {carried}; put back{lost}"
            return "stuck", (f"box {box} loaded the cup with {loads[0][0]:.0f} N, {loads[0][1]:.2f} N m lifting it; "
                             f"put back{lost}")
        return None

    def _lift_poses(self, start: np.ndarray, up: np.ndarray, yaw: float, region: str = "source") -> tuple[TcpPose, TcpPose]:
        """Where a lift out of the pile goes from the cup at `start`: `lift_distance` out
        along the face normal (`unstuck`), then up until the box's bottom is above where its
        top was (`clear`; its height is not known yet, at most `pile.max_edge`), turning the
        tool back upright on the way: a box lifted off a steep face hangs upright from there on.

        Turning upright swings the box, hanging off the cup, towards where its face leans; where
        a source-bin wall on that side is nearer the cup than the upright box can reach (half
        the diagonal of a `pile.max_edge` square), the rise keeps the face's tilt instead and
        the tool turns on the way to the transfer height (one leaning on a wall turned about
        the cup was swung into it)."""
        mc = self.config.motion
        unstuck = TcpPose(start + mc.lift_distance * self._away_from_walls(start, up), yaw, -up)
        clear_z = min(self.transfer_z[region], max(unstuck.pos[2], start[2] + self.hanging + mc.slow_distance))
        lo, hi = source_interior(self.config)
        reach = self.catalog.max_edge / np.sqrt(2.0)
        lean = np.asarray(up, dtype=float)[:2]
        walled = any((lean[k] < -1e-3 and unstuck.pos[k] - lo[k] < reach) or (lean[k] > 1e-3 and hi[k] - unstuck.pos[k] < reach)
                     for k in range(2))
        axis = -np.asarray(up, dtype=float) if walled else np.array([0.0, 0.0, -1.0])
        return unstuck, TcpPose(np.array([*unstuck.pos[:2], clear_z]), yaw, axis)

    def _over_source(self, xy: np.ndarray) -> np.ndarray:
        """`xy` (world, plan view) moved into the source bin's interior, if outside it."""
        lo, hi = source_interior(self.config)
        return np.clip(np.asarray(xy, dtype=float), lo, hi)

    def _away_from_walls(self, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """The face normal without the horizontal part that points into a source-bin wall
        closer than the largest box: a box leaning on a wall is tilted towards it, and
        lifting it along its normal would drag it up the wall, levering the cup."""
        lo, hi = source_interior(self.config)
        near = self.catalog.max_edge
        d = np.array(normal, dtype=float)
        for k in range(2):
            if (d[k] < 0 and point[k] - lo[k] < near) or (d[k] > 0 and hi[k] - point[k] < near):
                d[k] = 0.0
        return d / np.linalg.norm(d)

    def can_reach(self, point: np.ndarray, yaw: float, normal: np.ndarray | None = None) -> bool:
        """Whether the IK finds every pose of a pick at `point` along `normal` (default
        straight down): above the face, on it, and the first two poses of the lift out."""
        up = np.array([0.0, 0.0, 1.0]) if normal is None else np.asarray(normal, dtype=float) / np.linalg.norm(normal)
        point, mc = np.asarray(point, dtype=float), self.config.motion
        slow = TcpPose(point + mc.slow_distance * up, yaw, -up)
        unstuck, clear = self._lift_poses(point, up, yaw)
        q = self.seeds["source"]
        for pose in (slow, TcpPose(point, yaw, -up), unstuck, clear):
            q = self.ik.solve(pose, q, self.seeds["source"])
            if isinstance(q, IKFailure):
                return False
        return True

    def approach(self, point: np.ndarray, yaw: float, normal: np.ndarray,
                 clear: Callable[[np.ndarray], bool] | None = None) -> np.ndarray | None:
        """A cup axis the arm can follow to pick at `point`: the face `normal`, else the
        normal turned towards vertical by up to `APPROACH_TILT_TOLERANCE_DEG` (less than the
        angle the cup seals at: the bellows takes up the rest); None if none is reachable
        (and `clear(axis)`, where given). A face tilted towards a wall often cannot be
        approached square-on by the wrist."""
        normal = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
        tilt = float(np.arccos(np.clip(normal[2], -1.0, 1.0)))
        for turn in np.deg2rad(np.arange(0.0, APPROACH_TILT_TOLERANCE_DEG + 1e-9, APPROACH_TILT_STEP_DEG)):
            if turn > tilt + 1e-9:
                break
            axis = _tilt_towards_vertical(normal, tilt, turn)
            if (clear is None or clear(axis)) and self.can_reach(point, yaw, axis):
                return axis
        return None

    def tube(self) -> Tube:
        """The tool's tube as the model has it, measured from the cup's face along the tool axis."""
        m = self.model
        g = m.geom(self.names.tube_geom).id
        tcp = float(m.site_pos[self.tcp_site][2])  # the tool frame's z runs from the flange to the cup
        centre, half = float(m.geom_pos[g][2]), float(m.geom_size[g][1])
        return Tube(radius=float(m.geom_size[g][0]), near=tcp - (centre + half), far=tcp - (centre - half))

    def put_back(self, point: np.ndarray, yaw: float) -> tuple[str, str] | None:
        """Lower the held box back into the pile where it was picked (the cup down to `point`,
        tool yaw `yaw`, but at least the largest box's edge from the walls: the box hangs
        askew, up to half its diagonal off the cup, and one set down on the heap next to a
        wall slid over the rim) until the pile carries it, let go and rise again: a re-grasp,
        when the box hangs too askew on the cup to be measured. The hold is watched all the
        way, as on every carrying move. Returns (failure kind "ik" or "drop", detail), or None."""
        mc, box = self.config.motion, self.suction.held
        if box is None:
            return None
        point = np.array([*away_from_walls(point[:2], *source_interior(self.config), self.catalog.max_edge + 0.01), point[2]])
        above = TcpPose(np.array([point[0], point[1], self.transfer_z["source"]]), yaw)
        down = TcpPose(point + [0.0, 0.0, mc.slow_distance], yaw)
        mon = _Monitor()
        failure = self._transfer(above, "source", monitor=mon, toward=down)
        if not (failure or mon.dropped):  # down until the pile pushes back: it carries the box
            set_down = self._guard(mon)
            failure, stopped = self._guarded_line(above, down, mc.in_bin_speed, mon, set_down)
            if not (failure or mon.dropped or stopped):
                failure, _ = self._guarded_line(down, TcpPose(point - [0.0, 0.0, mc.slow_distance], yaw),
                                                mc.approach_speed, mon, set_down)
        self.put_back_force = mon.max_force
        if mon.dropped:
            return "drop", mon.dropped
        if failure:
            return "ik", failure
        self._put_down()
        self._hold(mc.release_dwell, None)
        failure = self._rise_empty(point, yaw, "source")
        return None if failure is None else ("ik", failure)

    def _rise_empty(self, point: np.ndarray, yaw: float, region: str) -> str | None:
        """The empty cup straight up out of the pile over `point` (world xy) to the transfer
        height, or where that is out of reach to the empty cup's (`empty_z`), before anything
        else moves the arm: the turn that leaves the bin (`_leave_source`) swings the arm at the
        height it is, and after a lift whose transfer height was out of reach it swept three
        boxes over the rim from the nest (e-commerce seed 5, docs/big-boxes.md)."""
        heights = [self.transfer_z[region]] + ([self.empty_z] if region == "source" and self.empty_z < self.transfer_z[region] else [])
        failure = None
        for z in heights:
            failure = self._line(self._current_pose(), TcpPose(np.array([point[0], point[1], z]), yaw), self.config.motion.max_tcp_speed)
            if failure is None:
                return None
        return failure


def away_from_walls(xy: np.ndarray, lo: np.ndarray, hi: np.ndarray, keep: float) -> np.ndarray:
    """`xy` moved at least `keep` from the walls of the interior `lo`..`hi`, or to its middle
    along an axis narrower than twice that (clipped to crossed bounds, every e-commerce
    re-grasp went down 19 cm from one wall and 31 cm from the other)."""
    centre = (lo + hi) / 2
    return np.clip(np.asarray(xy, dtype=float), np.minimum(lo + keep, centre), np.maximum(hi - keep, centre))


def _tilt_towards_vertical(normal: np.ndarray, tilt: float, turn: float) -> np.ndarray:
    """`normal` (tilted `tilt` rad from vertical) turned `turn` rad back towards vertical."""
    if tilt < 1e-9:
        return normal
    horizontal = normal[:2] / np.linalg.norm(normal[:2])
    t = max(tilt - turn, 0.0)
    return np.array([*(np.sin(t) * horizontal), np.cos(t)])
