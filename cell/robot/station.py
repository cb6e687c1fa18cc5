"""The held box (or the empty cup) shown to the up-looking station camera; the arm parked there;
the arm's own links, which the station's view takes out by depth (`arm_links`)."""

from __future__ import annotations

import dataclasses
from typing import Callable

import mujoco
import numpy as np

from cell.robot.execution import UNWRAP_MARGIN, Execution, _Monitor
from cell.robot.motion import TcpPose, time_scale
from cell.scene.bins import source_interior

RIDER_ACCEL = 2.0  # m/s^2: under half of what cardboard's friction (0.5 g) holds on a carried box's top
ASIDE_STEP_RAD = np.radians(5.0)  # the base turns of `Station.step_aside` tried, in these steps


class Station(Execution):
    """Moves to the station (a part of `cell.sim.Cell`): out of the source bin by the base joint
    alone, then over the camera at the station's transfer height."""

    transfer_z: dict[str, float]
    robot_geoms: np.ndarray
    _arm_links: np.ndarray | None = None  # `arm_links`, once found
    _kinematics: mujoco.MjData | None = None  # the arm's model at joint angles it may take (`step_aside`)

    def arm_links(self) -> np.ndarray:
        """The robot's geoms but the tool's (the cup and tube hang over the box, and the empty
        cup's lip is what the station's check looks at): what the station's self-filter renders
        at the arm's joints (`cell.cameras.CameraRenderer.own_depth`)."""
        if self._arm_links is None:
            m, tool = self.model, self.suction.tool_body

            def in_tool(body: int) -> bool:
                while body > 0:
                    if body == tool:
                        return True
                    body = int(m.body_parentid[body])
                return False

            self._arm_links = np.array([g for g in self.robot_geoms if not in_tool(int(m.geom_bodyid[g]))], dtype=int)
        return self._arm_links

    def present_at_station(self, lower_m: float = 0.0) -> TcpPose:
        """Hold the box (or the empty cup, `lower_m` below the usual height) over the up-looking
        camera; returns the TCP pose there (known to the cell).

        If the cup lets go on the way, `held` is None afterwards and `last_drop` says why."""
        mon = _Monitor()
        pose = self._to_station(mon, lower_m)
        self._hold(self.config.motion.station_dwell, mon)
        return pose

    def _to_station(self, monitor: _Monitor | None, lower_m: float = 0.0) -> TcpPose:
        cam = self.config.cameras.station
        pose = TcpPose(np.array([cam.pos[0], cam.pos[1], self.transfer_z["station"] - lower_m]), 0.0)
        self._leave_source(pose.pos[:2], monitor)
        failure = self._transfer(pose, "station", monitor=monitor)
        if failure:
            raise RuntimeError(f"measurement station unreachable: {failure}")  # checked at construction
        return pose

    def _leave_source(self, toward_xy: np.ndarray, monitor: _Monitor | None) -> None:
        """From over the source bin, turn the arm's base joint alone until the TCP faces
        `toward_xy`: the arm and what it carries turn rigidly about the vertical base axis,
        at the height they are. A joint-space transfer straight from over the pile sagged
        8-11 cm on its way, and a box hanging under the cup swept a box off the top of the
        heap over the rim (4 of 31 episodes); a straight line out at that height reconfigured
        the arm and swung the box into it. No turn if the TCP is not over the bin, or if the
        base joint would pass its range."""
        turn = self._turn_out(toward_xy)
        if turn is not None:
            self._turn_base(turn, monitor)

    def _turn_out(self, toward_xy: np.ndarray) -> float | None:
        """The base joint's turn (rad) that makes the TCP, over the source bin, face `toward_xy`;
        None where the TCP is not over the bin (a held box's reach around it), the first joint
        is no vertical base joint, or the turn would pass the base's range."""
        pos = self.tcp_pose()[0]
        lo, hi = source_interior(self.config)
        margin = self.catalog.max_edge / np.sqrt(2.0) + self.config.motion.clearance  # a held box's reach
        if np.any(pos[:2] < lo - margin) or np.any(pos[:2] > hi + margin):
            return None
        base = np.array(self.config.robot.base_pos[:2], dtype=float)
        heading = lambda xy: float(np.arctan2(xy[1] - base[1], xy[0] - base[0]))  # noqa: E731
        turn = (heading(toward_xy) - heading(pos[:2]) + np.pi) % (2 * np.pi) - np.pi
        axis = self.data.xaxis[self.model.joint(self.names.arm_joints[0]).id]
        if abs(axis[2]) < 0.999:  # an arm whose first joint is no vertical base joint
            return None
        turn *= float(np.sign(axis[2]))
        return None if abs(self.q_ref[0] + turn) > 2 * np.pi - UNWRAP_MARGIN else turn

    def _turn_base(self, turn: float, monitor: _Monitor | None) -> None:
        """The base joint alone by `turn` rad, gently: a box riding on the carried one (it lay
        on it in the pile) stays on while the TCP's acceleration, tangential and centripetal,
        stays under RIDER_ACCEL (at the arm's full 12 rad/s^2 the turn threw riders over the
        rim, 5 of 100 episodes)."""
        q = self.q_ref.copy()
        q[0] += turn
        base = np.array(self.config.robot.base_pos[:2], dtype=float)
        radius = max(float(np.linalg.norm(self.tcp_pose()[0][:2] - base)), 0.1)
        gentle = dataclasses.replace(self.config.motion, max_joint_speed=min(self.config.motion.max_joint_speed, np.sqrt(RIDER_ACCEL / radius)),
                                     max_joint_accel=min(self.config.motion.max_joint_accel, RIDER_ACCEL / radius))
        self._execute(time_scale([self.q_ref, q], self.model.opt.timestep, gentle), monitor)

    def park(self) -> None:
        """Move the arm over the measurement station, out of both overhead cameras' views: before
        a look into the packing bin where the arm was over it, and where no shorter turn clears
        the source camera's (`step_aside`)."""
        self._to_station(None)

    def step_aside(self, clear: Callable[[np.ndarray], bool]) -> None:
        """Clear the source camera's view of the bin for the next look at the pile, the cup
        empty: the base joint turns towards the station no further than `clear` (arm joint
        angles -> whether the arm leaves that view clear) asks, tried every `ASIDE_STEP_RAD`
        (not at all where the arm, high over the bin's edge, is already out of the view);
        where no turn short of the station's heading is clear, the arm parks over the station
        (`park`). Going all the way there and back took e-commerce picks about 2 s more per
        failed attempt."""
        station = np.asarray(self.config.cameras.station.pos[:2], dtype=float)
        turn = self._turn_out(station)
        if turn is not None:
            for step in np.arange(0.0, abs(turn), ASIDE_STEP_RAD):
                q = self.q_ref.copy()
                q[0] += np.sign(turn) * step
                if clear(q):
                    if step > 0:
                        self._turn_base(q[0] - self.q_ref[0], None)
                    return
        self.park()

    def arm_at(self, q: np.ndarray) -> mujoco.MjData:
        """The model's kinematics with the arm at joint angles `q` and everything else where it
        is: for the robot's own model rendered at a pose it may take (a scratch copy, reused)."""
        if self._kinematics is None:
            self._kinematics = mujoco.MjData(self.model)
        self._kinematics.qpos[:] = self.data.qpos
        self._kinematics.qpos[self.arm_qadr] = q
        mujoco.mj_kinematics(self.model, self._kinematics)
        return self._kinematics
