"""Motion: mink IK on the arm-only model, Cartesian paths, time-scaled joint trajectories.

IK runs on `scene.compose(config, None)` (arm, tool and static geometry, no free boxes:
a solve there is ~10x cheaper than in the full scene) with a FrameTask on the TCP
site, a PostureTask (cost 1e-3) towards a seed posture suited to the target's region,
configuration and velocity limits, and collision avoidance between the wrist/tool
and the bin walls. The tool points straight down except when a pick approaches a
slightly tilted top face along its normal.

A path is a list of joint vectors; `time_scale` turns it into one joint reference per
physics step with a trapezoidal profile that respects joint speed and acceleration
limits (and a TCP speed limit on Cartesian paths). Failures are returned as `IKFailure`,
never raised: an unreachable target is an outcome of the cell, not a bug.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mink
import mujoco
import numpy as np

from cell.config import MotionConfig

IK_DT = 0.05  # s per IK iteration: with the velocity limit it bounds each step
# a path's largest joint step past this many times its median one is timed by the joints' travel (`time_scale`)
STEP_JUMP = 2.0


DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class TcpPose:
    """TCP position, approach axis (the tool z axis, straight down unless a pick tilts it) and yaw."""

    pos: np.ndarray  # (3,) world
    yaw: float  # rad: direction of the tool x axis, projected on the world xy plane
    axis: np.ndarray = field(default_factory=lambda: DOWN.copy())

    def rotation(self) -> np.ndarray:
        z = self.axis / np.linalg.norm(self.axis)
        x = np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])
        x = x - (x @ z) * z
        x /= np.linalg.norm(x)
        return np.column_stack([x, np.cross(z, x), z])

    def toward(self, end: "TcpPose", s: float) -> "TcpPose":
        """The pose a fraction s of the way to `end` (linear position, axis and yaw)."""
        axis = self.axis + s * (end.axis - self.axis)
        return TcpPose(self.pos + s * (end.pos - self.pos), self.yaw + s * (end.yaw - self.yaw), axis / np.linalg.norm(axis))

    @staticmethod
    def from_matrix(pos: np.ndarray, rot: np.ndarray) -> "TcpPose":
        return TcpPose(np.array(pos, dtype=float), float(np.arctan2(rot[1, 0], rot[0, 0])), rot[:, 2].copy())


@dataclass(frozen=True)
class IKFailure:
    target: TcpPose
    reason: str
    position_error: float
    orientation_error: float

    def message(self) -> str:
        p = np.round(self.target.pos, 3).tolist()
        return f"{self.reason}: TCP target {p} yaw {np.rad2deg(self.target.yaw):.1f} deg (residual {self.position_error * 1e3:.1f} mm)"


class ArmIK:
    """mink IK for the TCP site on the arm-only model."""

    def __init__(self, model: mujoco.MjModel, tcp_site: str, config: MotionConfig, avoid: list[tuple[list[int], list[int]]]):
        self.model, self.config = model, config
        self.configuration = mink.Configuration(model)
        self.frame = mink.FrameTask(tcp_site, "site", position_cost=1.0, orientation_cost=0.5, lm_damping=1e-4)
        self.posture = mink.PostureTask(model, cost=1e-3)
        joint_names = [model.joint(j).name for j in range(model.njnt)]
        self.limits = [
            mink.ConfigurationLimit(model),
            mink.VelocityLimit(model, {n: config.max_joint_speed for n in joint_names}),
        ]
        if avoid:
            self.limits.append(
                mink.CollisionAvoidanceLimit(
                    model, geom_pairs=avoid, minimum_distance_from_collisions=config.collision_margin,
                    collision_detection_distance=config.collision_margin + 0.04,
                )
            )
        self.site_id = model.site(tcp_site).id
        self._data = mujoco.MjData(model)

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self._data)
        return self._data.site_xpos[self.site_id].copy(), self._data.site_xmat[self.site_id].reshape(3, 3).copy()

    def _errors(self, q: np.ndarray, target: TcpPose, target_quat: np.ndarray) -> tuple[float, float]:
        pos, rot = self.fk(q)
        err_rot = np.zeros(3)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rot.ravel())
        mujoco.mju_subQuat(err_rot, target_quat, quat)
        return float(np.linalg.norm(pos - target.pos)), float(np.linalg.norm(err_rot))

    def solve(self, target: TcpPose, seed: np.ndarray, posture: np.ndarray) -> np.ndarray | IKFailure:
        cfg = self.config
        self.configuration.update(np.array(seed, dtype=float))
        self.posture.set_target(posture)
        rotation = target.rotation()  # once a solve: every iteration compares with it
        target_quat = np.zeros(4)
        mujoco.mju_mat2Quat(target_quat, rotation.ravel())
        self.frame.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(rotation), target.pos))
        tasks = [self.frame, self.posture]
        for _ in range(cfg.ik_max_iterations):
            try:
                vel = mink.solve_ik(self.configuration, tasks, IK_DT, solver="daqp", damping=1e-3, limits=self.limits)
            except mink.NoSolutionFound:  # the limits admit no step (the tool already against a wall's margin)
                err_p, err_r = self._errors(self.configuration.q, target, target_quat)
                return IKFailure(target, "no feasible step", err_p, err_r)
            self.configuration.integrate_inplace(vel, IK_DT)
            err_p, err_r = self._errors(self.configuration.q, target, target_quat)
            if err_p < cfg.ik_position_tolerance and err_r < cfg.ik_orientation_tolerance:
                return self.configuration.q.copy()
        err_p, err_r = self._errors(self.configuration.q, target, target_quat)
        return IKFailure(target, "unreachable", err_p, err_r)

    def region_seed(self, home: np.ndarray, base_xy: np.ndarray, xy: np.ndarray, z: float) -> np.ndarray | IKFailure:
        """A seed posture for a work region: home turned about the base (first joint) towards
        `xy`, refined by IK to the top-down pose over `xy` at height `z`."""
        home_pos, _ = self.fk(home)
        turn = np.arctan2(*(np.asarray(xy) - base_xy)[::-1]) - np.arctan2(*(home_pos[:2] - base_xy)[::-1])
        seed = np.array(home, dtype=float)
        seed[0] += (turn + np.pi) % (2 * np.pi) - np.pi
        return self.solve(TcpPose(np.array([xy[0], xy[1], z]), 0.0), seed, seed)

    def line(self, q_start: np.ndarray, start: TcpPose, end: TcpPose, posture: np.ndarray) -> list[np.ndarray] | IKFailure:
        """Joint path whose TCP follows the straight segment start -> end (yaw interpolated)."""
        n = max(1, int(np.ceil(np.linalg.norm(end.pos - start.pos) / self.config.path_step)))
        path, q = [np.array(q_start, dtype=float)], np.array(q_start, dtype=float)
        for k in range(1, n + 1):
            s = k / n
            q = self.solve(start.toward(end, s), q, posture)
            if isinstance(q, IKFailure):
                return q
            path.append(q)
        return path


@dataclass(frozen=True)
class Trajectory:
    """Joint references and velocities, one row per physics step."""

    q: np.ndarray  # (n, nq)
    qd: np.ndarray  # (n, nq)

    @property
    def duration_steps(self) -> int:
        return len(self.q)


def time_scale(
    path: list[np.ndarray], dt: float, config: MotionConfig, tcp_length: float | None = None, tcp_speed: float | None = None
) -> Trajectory:
    """Trapezoidal profile along a piecewise-linear joint path, sampled every `dt`.

    Corners are not blended: paths here are two-point joint moves or dense IK samples
    along a straight line, whose direction barely changes from sample to sample.

    The path parameter u runs over the waypoint index; its speed and acceleration are
    bounded so that no joint exceeds the limits on any segment, and, for Cartesian
    paths of total TCP length `tcp_length` (in equal TCP steps), the TCP stays below
    `tcp_speed`. Where the joint steps grow abruptly along the path (the arm nearing a
    singularity: a lift whose last centimetre stretched the elbow 0.14 rad against 0.02 per
    centimetre before), a constant pace per waypoint would step the joints' speed up
    five-fold at one waypoint, and the velocity feed-forward would jerk the box off the cup
    (e-commerce seed 8, docs/big-boxes.md): u runs over the joints' travel there instead, and
    the TCP slows where the joints must move more for it.
    """
    pts = np.asarray(path, dtype=float)
    if len(pts) == 1:
        pts = np.vstack([pts, pts])
    deltas = np.abs(np.diff(pts, axis=0)).max(axis=1)
    peak = max(float(deltas.max()), 1e-9)
    # (not `peak`, floored for the division: a path that stands still is timed per waypoint)
    by_travel = len(deltas) > 2 and float(deltas.max()) > STEP_JUMP * float(np.median(deltas))
    speed = tcp_speed or config.max_tcp_speed
    if by_travel:  # u in radians of the joints' travel: every joint within 1 rad per unit of u
        steps = np.maximum(deltas, 1e-12)
        vmax, amax = config.max_joint_speed, config.max_joint_accel
        if tcp_length is not None and tcp_length > 1e-9:  # the TCP is fastest where the joints move least
            vmax = min(vmax, speed * float(steps[deltas > 1e-9].min()) * len(deltas) / tcp_length)
    else:  # u in waypoints
        steps = np.ones(len(deltas))
        vmax, amax = config.max_joint_speed / peak, config.max_joint_accel / peak
        if tcp_length is not None and tcp_length > 1e-9:
            vmax = min(vmax, speed * len(deltas) / tcp_length)
    u, ud = _trapezoid(float(steps.sum()), vmax, amax, dt)
    ends = np.concatenate([[0.0], np.cumsum(steps)])
    idx = np.minimum(np.searchsorted(ends, u, side="right") - 1, len(pts) - 2)
    frac = ((u - ends[idx]) / steps[idx])[:, None]
    q = pts[idx] + frac * (pts[idx + 1] - pts[idx])
    qd = (pts[idx + 1] - pts[idx]) * (ud / steps[idx])[:, None]
    return Trajectory(q=q, qd=qd)


def _trapezoid(length: float, vmax: float, amax: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(u, du/dt) every `dt` of a rest-to-rest move over `length` at most `vmax` and `amax`."""
    t_acc = vmax / amax
    if amax * t_acc**2 > length:  # triangular profile
        t_acc = np.sqrt(length / amax)
        vmax = amax * t_acc
    t_total = 2 * t_acc + (length - amax * t_acc**2) / vmax
    t = np.arange(1, int(np.ceil(t_total / dt)) + 1) * dt
    t = np.minimum(t, t_total)
    u = np.where(
        t < t_acc, 0.5 * amax * t**2,
        np.where(t > t_total - t_acc, length - 0.5 * amax * (t_total - t) ** 2, 0.5 * amax * t_acc**2 + vmax * (t - t_acc)),
    )
    ud = np.where(t < t_acc, amax * t, np.where(t > t_total - t_acc, amax * (t_total - t), vmax))
    return u, ud
