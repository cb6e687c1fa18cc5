"""Robot execution: joint and straight-line trajectories, guarded moves and holds under physics, the hold monitors."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import mujoco
import numpy as np

from cell.robot.force_torque import norm3
from cell.robot.motion import ArmIK, IKFailure, TcpPose, Trajectory, time_scale
from cell.scene.bins import regions

if TYPE_CHECKING:
    from cell.config import CellConfig, MotionConfig
    from cell.robot.force_torque import WristSensor
    from cell.robot.payload import Payload
    from cell.robot.suction import Suction
    from cell.scene.compose import SceneNames

REST_SPEED = 0.001  # m/s: a box is at rest below this
REST_WATCH_S = 1.0  # a released box must be at rest within this ...
REST_WINDOW_S = 0.1  # ... and counts as at rest once it stayed below REST_SPEED this long
MONITOR_EVERY = 5  # physics steps between checks of the carried box's contact forces
UNWRAP_MARGIN = np.pi / 2  # rad a transfer leaves a joint from its range limit
IN_POSITION_POLL_S = 0.02  # how often the in-position check reads the TCP
ZERO_DWELL_S = 0.05  # standing still before the sensor is zeroed: the stop's ringing decays
# a guarded stop counts once the still arm reads it after this long (`_guarded_line`), at most
# after this many stops that faded: then it counts as it is
CONFIRM_S = 0.05
MAX_UNCONFIRMED = 3
# a guarded move with a box in the cup starts gently: its joints accelerate no harder than would
# load the wrist, through the told payload's inertia on a lever of `GUARD_LEVER_M` (about the
# arm's reach over the bins), with this share of `ft_sensor.touch_force_n`. At full acceleration
# the sensor read a 1 kg box's start down as a 7 N push with nothing under it, four stops that
# faded in a row, and the box was let go 28 cm over the heap (e-commerce seeds 21 and 43,
# docs/big-boxes.md); a box lighter than 0.3 kg starts as before
GUARD_INERTIA_SHARE = 0.5
GUARD_LEVER_M = 0.8
# the empty arm's guarded stops decelerate at this many times a planned move's joint
# acceleration (`_brake`); with a box in the cup, at a planned move's
EMPTY_BRAKE_SHARE = 4.0


@dataclass
class LetGo:
    """A box the cup let go of over the source bin or the shelf, as the truth had it then and
    where it first touched something after: for the judge only (`EpisodeJudging.judge_let_go`),
    never for a move."""

    box: int
    bottom_z: float  # m, world: its bottom face's centre
    touching: bool  # whether it touched anything but the cup
    # bottom_z when it first touched anything but the cup, set by `_execute` (None: not yet);
    # its fall: one let go a hair over a box's edge that then tumbled down beside it is not a drop
    landed_z: float | None = None


@dataclass
class _Monitor:
    max_force: float = 0.0
    max_force_with: str = ""
    dropped: str | None = None
    speeds: list[float] = field(default_factory=list)
    max_pull: float = 0.0  # cup load, as `Suction.check_hold` judges it
    max_moment: float = 0.0


class Execution:
    """How the arm moves (a part of `cell.sim.Cell`): its position actuators track time-scaled
    trajectories, velocity feed-forward and gravity compensation of arm and told payload folded
    in; guarded moves stop on the wrist sensor; `on_step` observers see every physics step."""

    config: CellConfig
    model: mujoco.MjModel
    data: mujoco.MjData
    names: SceneNames
    suction: Suction
    wrist: WristSensor
    payload: Payload | None
    ik: ArmIK
    seeds: dict[str, np.ndarray]
    q_ref: np.ndarray
    on_step: list[Callable[[], None]]
    let_go: LetGo | None  # the last box let go of over the source bin or the shelf (`_put_down`), truth for the judge
    gentle: float  # every move with a box in the cup at this share of the speeds (`_carrying_motion`)

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.site_xpos[self.tcp_site].copy(), self.data.site_xmat[self.tcp_site].reshape(3, 3).copy()

    def settle(self, max_s: float) -> float:
        """Run physics with the arm holding still until every box rests; returns the seconds run."""
        t0, chunk = self.data.time, 0.05
        while self.data.time - t0 < max_s:
            self._hold(chunk, _Monitor())
            if max(self.true_box(i).speed for i in range(len(self.box_bodies))) < REST_SPEED:
                break
        return self.data.time - t0

    def tell_payload(self, payload: Payload) -> None:
        """What the controller compensates and the wrist sensor expects for the held box
        (URScript set_payload), e.g. once the station has measured it."""
        if self.suction.held is None:
            raise RuntimeError("tell_payload: no box is held")
        self.payload = payload

    def _guard(self, monitor: _Monitor | None, any_direction: bool = False) -> Callable[[], bool]:
        """Stand still, zero the wrist sensor, and return a guarded move's stop: the cup pushed
        back (beyond the told payload's weight) past `ft_sensor.touch_force_n`, as the
        controller reads it (filtered, late), or the sensor at the end of its range; with
        `any_direction`, also a sideways force past `side_touch_force_n` (a carried box pressed
        by a neighbour's side)."""
        self._hold(ZERO_DWELL_S, monitor)
        self.wrist.zero(self.payload)
        ft = self.config.robot.ft_sensor
        limit = ft.touch_force_n
        if any_direction:
            return lambda: (self.wrist.saturated or self.wrist.push(self.payload) > limit
                            or self.wrist.side_force(self.payload) > ft.side_touch_force_n)
        return lambda: self.wrist.saturated or self.wrist.push(self.payload) > limit

    def _wait_in_position(self, target: TcpPose, monitor: _Monitor) -> None:
        """Hold until the TCP (from the joint encoders) is within `motion.in_position_tol` of
        `target`, at most `motion.in_position_max_s`: a robot's in-position check."""
        mc = self.config.motion
        give_up = self.data.time + mc.in_position_max_s
        while np.linalg.norm(self.tcp_pose()[0] - target.pos) > mc.in_position_tol and self.data.time < give_up:
            self._hold(IN_POSITION_POLL_S, monitor)

    def _put_down(self) -> None:
        """Let go of the box in the cup over the source bin or the shelf, noting for the judge
        where it was (`let_go`)."""
        box = self.suction.held
        if box is not None:
            z, touching = float(self.true_box(box).bottom_center[2]), self._held_touches(box)
            self.let_go = LetGo(box, z, touching, z if touching else None)
        self.suction.release()

    def _held_touches(self, box: int) -> bool:
        d = self.data
        if not d.ncon:
            return False
        geoms = d.contact.geom[: d.ncon]
        mine = (geoms == self.box_geoms[box]).any(axis=1) & ~(geoms == self.suction.cup_geom).any(axis=1)
        return bool(mine.any())

    def _current_pose(self) -> TcpPose:
        return TcpPose.from_matrix(*self.tcp_pose())

    def _transfer(self, pose: TcpPose, region: str, monitor: _Monitor | None = None,
                  toward: TcpPose | None = None) -> str | None:
        """Joint-space move to `pose`, solved from the region's seed posture, or from the
        solution at `toward` (where the next straight descent ends) when there is one:
        the descent then starts in the arm configuration that reaches its end."""
        seed = self.seeds[region]
        if toward is not None:
            q_end = self.ik.solve(toward, seed, seed)
            seed = seed if isinstance(q_end, IKFailure) else q_end
        q = self.ik.solve(pose, seed, seed)
        if isinstance(q, IKFailure):
            return q.message()
        q = self._unwrap_near(q, self.q_ref)
        self._execute(time_scale([self.q_ref, q], self.model.opt.timestep, self._carrying_motion()), monitor)
        return None

    def _line(self, start: TcpPose, end: TcpPose, speed: float, monitor: _Monitor | None = None,
              stop: Callable[[], bool] | None = None, watch: int | None = None, accel: float = 1.0) -> str | None:
        """Straight TCP segment start -> end at most `speed` m/s, the joints' accelerations
        scaled by `accel`; `stop` ends it early (guarded move)."""
        region = self._region_of(end.pos)
        path = self.ik.line(self.q_ref, start, end, self.seeds[region])
        if isinstance(path, IKFailure):
            return path.message()
        motion = self._carrying_motion()
        speed = speed if motion is self.config.motion else speed * self.gentle
        if accel < 1.0:
            motion = dataclasses.replace(motion, max_joint_accel=motion.max_joint_accel * accel)
        traj = time_scale(path, self.model.opt.timestep, motion, float(np.linalg.norm(end.pos - start.pos)), speed)
        self._execute(traj, monitor, stop, watch)
        return None

    def _guarded_line(self, start: TcpPose, end: TcpPose, speed: float, monitor: _Monitor,
                      stop: Callable[[], bool]) -> tuple[str | None, bool]:
        """`_line` to `end` guarded by `stop`: (failure, whether it stopped). A stop counts where
        the arm, standing still, still reads it `CONFIRM_S` later; one that fades goes on down (a
        1.2 kg box swinging on the cup after a transfer read a passing 7.6 N push with nothing
        under it, and was let go 25 cm over the heap: e-commerce seed 7, docs/big-boxes.md), at
        no more than `approach_speed`: a box put back at 0.5 m/s struck a neighbour's edge,
        bounced off it four times and was let go 9 cm over the pile (default cell, seed 24)."""
        accel = 1.0
        if self.payload is not None and self.suction.held is not None and self.payload.mass > 0:
            touch, mc = self.config.robot.ft_sensor.touch_force_n, self.config.motion
            accel = min(1.0, GUARD_INERTIA_SHARE * touch / (self.payload.mass * mc.max_joint_accel * GUARD_LEVER_M))
        for _ in range(MAX_UNCONFIRMED + 1):
            t0 = self.data.time
            failure = self._line(start, end, speed, monitor=monitor, stop=stop, accel=accel)
            if failure or monitor.dropped or self.stopped_at is None or self.stopped_at < t0:
                return failure, False
            self._hold(CONFIRM_S, monitor)
            if monitor.dropped or stop():
                return None, True
            start = self._current_pose()
            speed = min(speed, self.config.motion.approach_speed)
        return None, True

    def _carrying_motion(self) -> MotionConfig:
        """The motion limits of the next move: `motion`'s, or with a box in the cup that the
        episode judged heavy for the cup (`gentle` < 1, `cell.robot.lift`) its speeds scaled by
        `gentle` and its accelerations by its square, until the box leaves the cup."""
        if self.gentle >= 1.0 or self.suction.held is None:
            return self.config.motion
        mc, g = self.config.motion, self.gentle
        return dataclasses.replace(mc, max_joint_speed=mc.max_joint_speed * g, max_joint_accel=mc.max_joint_accel * g * g,
                                   max_tcp_speed=mc.max_tcp_speed * g)

    def _hold(self, seconds: float, monitor: _Monitor | None, watch: int | None = None) -> None:
        n = max(1, int(round(seconds / self.model.opt.timestep)))
        traj = Trajectory(q=np.repeat(self.q_ref[None], n, axis=0), qd=np.zeros((n, len(self.q_ref))))
        self._execute(traj, monitor, None, watch)

    def _execute(self, traj: Trajectory, monitor: _Monitor | None, stop: Callable[[], bool] | None = None, watch: int | None = None) -> None:
        m, d = self.model, self.data
        ctrl = traj.q + traj.qd * self.ff_gain
        jacp = np.zeros((3, m.nv))
        # views of `d`'s buffers, found once: mj_step writes into them in place
        d_ctrl, qfrc, qvel = d.ctrl, d.qfrc_applied, d.qvel
        tcp, rot = d.site_xpos[self.tcp_site], d.site_xmat[self.tcp_site].reshape(3, 3)
        compensate = self.config.robot.gravity_compensation
        act, vadr = _as_slice(self.arm_act), _as_slice(self.arm_vadr)
        falling = self.let_go if self.let_go is not None and self.let_go.landed_z is None else None
        for k in range(traj.duration_steps):
            d_ctrl[act] = ctrl[k]
            self.q_ref = traj.q[k]
            held = self.suction.held
            if held is None:
                self.payload = None  # the vacuum switch tells the controller the cup is empty
            if self.payload is not None and compensate:
                mujoco.mj_jac(m, d, jacp, None, tcp + rot @ self.payload.com, self.suction.tool_body)
                qfrc[vadr] = -jacp[:, self.arm_vadr].T @ (self.payload.mass * m.opt.gravity)
            else:
                qfrc[vadr] = 0.0
            x, y, z = tcp.tolist()
            mujoco.mj_step(m, d)
            x1, y1, z1 = tcp.tolist()
            self.tcp_path_m += math.sqrt((x1 - x) ** 2 + (y1 - y) ** 2 + (z1 - z) ** 2)
            self.wrist.step()
            if held is not None:
                self.suction.track_load()
            for observer in self.on_step:
                observer()
            if falling is not None and self._held_touches(falling.box):
                falling.landed_z, falling = float(self.true_box(falling.box).bottom_center[2]), None
            if watch is not None and monitor is not None:
                v = self.box_vadr[watch]
                monitor.speeds.append(norm3(qvel[v: v + 3]))
            if monitor is not None and held is not None:
                if k % MONITOR_EVERY == 0 and self._held_touches(held):
                    for name, force in self.box_contacts(held):
                        if name != self.names.cup_geom and force > monitor.max_force:
                            monitor.max_force, monitor.max_force_with = force, name
                pull, moment = self.suction.load
                monitor.max_pull = max(monitor.max_pull, pull)
                monitor.max_moment = max(monitor.max_moment, moment if pull > 0 else 0.0)
                why = self.suction.check_hold()
                if why:
                    monitor.dropped = self.last_drop = f"box {held}: {why}"
                    return
            if stop is not None and stop():  # guarded move: stop, do not push on
                self.stopped_at = d.time
                self._brake(monitor, watch)
                return

    def _brake(self, monitor: _Monitor | None, watch: int | None) -> None:
        """Stop the arm as a robot's controller stops a guarded move: every joint decelerates
        together from its speed now to rest, the empty arm at `EMPTY_BRAKE_SHARE` times
        `motion.max_joint_accel` (a pick's descent stops on the face within a step or two, as it
        did at once), with a box in the cup at `max_joint_accel` itself, whatever the box (at a
        heavy box's gentle share of it, `_carrying_motion`, three e-commerce set-downs pressed the
        packing bin's floor with 41-43 N; at 4x it, 6 of 30 e-commerce episodes peeled the cup,
        5b56aa4: 8). A stop that held the joints where they stood at once asked the elbow's
        drive for more than its 150 N m whenever the elbow turned faster than 0.38 rad/s: the
        clipped torque flipped sign every physics step and never settled, and the wrist read
        +-24 N of a box in the air (default cell, 0 cm, seed 20, docs/wrist-sensing.md)."""
        q0, v0 = self.data.qpos[self.arm_qadr].copy(), self.data.qvel[self.arm_vadr].copy()
        dt = self.model.opt.timestep
        accel = self.config.motion.max_joint_accel * (EMPTY_BRAKE_SHARE if self.suction.held is None else 1.0)
        duration = max(float(np.abs(v0).max()) / accel, dt)
        t = np.minimum(dt * np.arange(1, math.ceil(duration / dt) + 1), duration)[:, None]
        q = q0 + v0 * t - 0.5 * (v0 / duration) * t ** 2
        self._execute(Trajectory(q=q, qd=v0 * (1.0 - t / duration)), monitor, None, watch)

    def _region_of(self, pos: np.ndarray) -> str:
        centres = regions(self.config)
        return min(centres, key=lambda r: float(np.linalg.norm(centres[r] - pos[:2])))

    @staticmethod
    def _unwrap_near(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """Same pose, joint angles shifted by 2 pi where that is closer to `ref`, unless that
        leaves less than `UNWRAP_MARGIN` to the +-2 pi range: a joint parked at its limit
        cannot follow the next Cartesian segment past it (a base wound to -2 pi over the
        source bin could not descend there)."""
        out = q.copy()
        for j in range(len(q)):
            k = np.round((ref[j] - q[j]) / (2 * np.pi))
            if abs(q[j] + 2 * np.pi * k) <= 2 * np.pi - UNWRAP_MARGIN:
                out[j] = q[j] + 2 * np.pi * k
        return out


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """`index` as a slice where it is a run of consecutive indices (the arm's joints and
    actuators are): assigning through one costs a third of a fancy index, every physics step."""
    if len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        return slice(int(index[0]), int(index[0]) + len(index))
    return index
