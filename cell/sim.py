"""`Cell`: the simulated robot cell, with physics (`mj_step`) running throughout.

    cell = Cell(CellConfig(), seed=0)        # scene + seeded pile, dropped and settled
    boxes = cell.true_boxes()                # ground truth: poses, sizes, velocities
    pick = cell.pick(box, point, yaw, normal)  # -> PickOutcome (guarded descent, seal, lift)
    tcp = cell.present_at_station()          # -> TcpPose over the up-looking camera
    grasp = cell.true_grasp()                # ideal in-hand pose (perception measures its own)
    cell.tell_payload(payload)               # what the controller compensates (cell.robot.payload)
    place = cell.place(target_xyz, yaw, grasp)  # -> PlaceOutcome (descend, release, retreat)
    cell.settle(max_s)                       # let physics run until boxes rest
    frame = cell.packing_bin_frame()         # planner grid <-> world
    cell.true_pick_candidates()              # ideal sensing's pickable boxes; cell.can_reach(...)
    cell.box_contacts(i), cell.max_penetration(), cell.held, cell.last_drop
    cell.on_step.append(fn)                  # fn() after every physics step (video frames)

`place` targets are the box's bottom-face centre in the world and its yaw (the yaw of
the box's first footprint axis; boxes are symmetric, so yaw counts modulo 180 deg).
`grasp` (`Grasp(offset, yaw, footprint)`) says where the box sits in the hand, from
perception at the station or `true_grasp()` for ideal sensing; motion never reads the
in-hand truth on its own. The controller compensates the payload it was told
(`tell_payload`; a nominal box until then), and the guarded moves (the descent onto a face,
the set-down, the lift's abort) act on the wrist force-torque sensor (`cell.robot`), filtered
and late as a real one is, never on MuJoCo's contact flags. Outcomes report
what the simulation did: the final true pose, the largest contact force on the carried
box while placing (`collision` above `motion.max_placement_force`), drops, IK failures.

The arm moves only by its position actuators tracking `motion.time_scale` trajectories
(velocity feed-forward folded into the position command, gravity compensation of arm
and payload); boxes move only by contact, gravity and the suction weld. With
`physics.sleep`, resting boxes sleep (MuJoCo islands) and wake on contact, which keeps
a still pile nearly free. Transfers keep the carried box `motion.clearance` above the rims
and the pile: over the packing bin from the box's measured height below the cup (the grasp
`place` is given), over the source bin and to the station, where the box is not measured yet,
from the catalog's longest edge (`transfer_z`, over the source bin from the pile's top as the
overhead camera measures it, `set_pile_top`). `check_reach` is what the cell checks of the
arm's reach at construction (`region_seeds`, no pile needed): the CLI runs it when the config loads.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import mujoco
import numpy as np

from cell.config import CellConfig
from cell.robot.motion import ArmIK, IKFailure, TcpPose, Trajectory, time_scale
from cell.robot.force_torque import WristSensor
from cell.robot.payload import Payload, nominal_payload
from cell.scene.catalog import BoxSpec, Catalog, box_label
from cell.scene.pile import PileDropper, box_top, pile_boxes
from cell.scene.compose import SceneNames, compile_model, compose, robot_geoms
from cell.robot.suction import Suction
from perception.tool_path import Tube
from policy.errors import InputError

REST_SPEED = 0.001  # m/s: a box is at rest below this
REST_WATCH_S = 1.0  # a released box must be at rest within this ...
REST_WINDOW_S = 0.1  # ... and counts as at rest once it stayed below REST_SPEED this long
MONITOR_EVERY = 5  # physics steps between checks of the carried box's contact forces
UNWRAP_MARGIN = np.pi / 2  # rad a transfer leaves a joint from its range limit
IN_POSITION_POLL_S = 0.02  # how often the in-position check reads the TCP
# a cup axis up to this far from the face normal still seals (SuctionConfig.max_tilt_deg is
# 12): the approach turns towards vertical in these steps when the wrist cannot follow the normal
APPROACH_TILT_TOLERANCE_DEG = 8.0
APPROACH_TILT_STEP_DEG = 4.0
# `Cell.physics_warnings` kinds for NaN or huge positions, velocities or accelerations: the
# simulation went unstable and MuJoCo reset it, so what followed is no episode
UNSTABLE_WARNINGS = ("badqpos", "badqvel", "badqacc")
WRIST_STREAM = 0xF7  # the wrist sensor's noise: its own stream of the cell's seed
CONTENTS_STREAM = 0xC0  # how each box's mass and centre of mass stray from the catalog's: another
# m: a descent stopped this far above the face it was sent to met something else (measured
# faces come within ~2 mm under `nominal`, 5 under `high`; the touch itself stops within 1)
BLOCKED_SHORT_M = 0.01
RIDER_ACCEL = 2.0  # m/s^2: under half of what cardboard's friction (0.5 g) holds on a carried box's top
ZERO_DWELL_S = 0.05  # standing still before the sensor is zeroed: the stop's ringing decays


def footprint_extent_xy(footprint: tuple[float, float], yaw: float) -> np.ndarray:
    """World-axis extent of a (length, width) footprint turned by `yaw`."""
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    l, w = footprint
    return np.array([l * c + w * s, l * s + w * c])


@dataclass(frozen=True)
class TrueBox:
    """Ground truth for one box. `size` is along the box frame's axes."""

    index: int
    pos: np.ndarray  # centre, world
    quat: np.ndarray  # wxyz
    size: np.ndarray  # full edges (3,)
    up_axis: int  # box axis closest to world up
    footprint: tuple[float, float]  # edges along the other two axes, in axis order
    height: float
    yaw: float  # rad, of the first footprint axis, in [-pi/2, pi/2)
    tilt_deg: float  # angle between up_axis and world z
    speed: float  # m/s of the centre
    location: str  # "source", "packing", "held", "staging" (on the shelf), "elsewhere"

    @property
    def up(self) -> np.ndarray:
        """Outward normal of the top face (world)."""
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, self.quat)
        axis = rot.reshape(3, 3)[:, self.up_axis]
        return axis if axis[2] > 0 else -axis

    @property
    def extent_xy(self) -> np.ndarray:
        """World-axis footprint of the box seen from above (its yaw taken into account)."""
        return footprint_extent_xy(self.footprint, self.yaw)

    @property
    def top_center(self) -> np.ndarray:
        """Centre of the top face (on the face, also when the box is tilted)."""
        return self.pos + self.up * self.height / 2

    @property
    def bottom_center(self) -> np.ndarray:
        """Centre of the bottom face (opposite the top face)."""
        return self.pos - self.up * self.height / 2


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
class BinFrame:
    """Packing bin: grid origin at the front-left-bottom inner corner, axes = world axes."""

    origin: np.ndarray  # (3,) world
    inner_size: np.ndarray  # (3,) m
    cell: float  # m
    grid: tuple[int, int, int]

    def to_world(self, cell_xyz: np.ndarray) -> np.ndarray:
        return self.origin + np.asarray(cell_xyz, dtype=float) * self.cell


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


@dataclass
class _Monitor:
    max_force: float = 0.0
    max_force_with: str = ""
    dropped: str | None = None
    speeds: list[float] = field(default_factory=list)
    max_pull: float = 0.0  # cup load, as `Suction.check_hold` judges it
    max_moment: float = 0.0


class Cell:
    def __init__(self, config: CellConfig, seed: int):
        self.config, self.seed = config, seed
        rng = np.random.default_rng(seed)
        bins = config.bins
        self.catalog = config.pile.load_catalog()
        self.boxes_spec: list[BoxSpec] = pile_boxes(rng, config, self.catalog, np.random.default_rng((seed, CONTENTS_STREAM)))
        arena, self.names = compose(config, self.boxes_spec)
        self.model = compile_model(arena, self.names)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.arm_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in self.names.arm_joints])
        self.arm_vadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in self.names.arm_joints])
        self.arm_act = np.array([m.actuator(a).id for a in self.names.arm_actuators])
        kp = m.actuator_gainprm[self.arm_act, 0]
        self.ff_gain = -m.actuator_biasprm[self.arm_act, 2] / kp  # velocity feed-forward
        self.box_bodies = np.array([m.body(n).id for n in self.names.boxes])
        self.box_vadr = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in self.box_bodies])
        self.box_geoms = np.array([m.geom(n).id for n in self.names.boxes])
        self.robot_geoms = robot_geoms(m)
        self.tcp_site = m.site(self.names.tcp_site).id
        self.suction = Suction(m, self.data, self.names, config.suction)
        self.wrist = WristSensor(m, self.data, self.names.wrist_sensors, self.suction.tool_body, self.tcp_site,
                                 config.robot.ft_sensor, np.random.default_rng((seed, WRIST_STREAM)))
        self.payload: Payload | None = None  # what the controller was told hangs on the cup
        self.stopped_at: float | None = None  # sim time the last guarded move stopped
        self.home = np.array(config.robot.home_qpos, dtype=float)
        self.data.qpos[self.arm_qadr] = self.home
        self.data.ctrl[self.arm_act] = self.home
        self.q_ref = self.home.copy()
        self.last_drop: str | None = None
        self.put_back_force = 0.0  # N, the largest contact force on the box of the last put-back (truth: judging)
        self.tcp_path_m = 0.0  # how far the TCP has travelled, from the joint encoders (an execution metric)
        # called after every physics step of the cell's motions (not of the pile drop):
        # observers such as the video recorder, without MuJoCo's global callbacks
        self.on_step: list[Callable[[], None]] = []
        mujoco.mj_forward(m, self.data)
        PileDropper(m, self.data, config, list(self.box_bodies)).drop(rng)
        self.data.time = 0.0

        self.ik = arm_ik(config)
        self.seeds = region_seeds(self.ik, config, self.catalog)
        # the settled pile's true top here (the cell's layout); `set_pile_top` follows the pile
        # as the overhead camera measures it
        pile_top = max(box_top(self.model, self.data, b, g) for b, g in zip(self.box_bodies, self.box_geoms))
        self.transfer_z = {"source": transfer_height(config, "source", pile_top, self.catalog.max_edge),
                           "station": station_height(config, self.catalog.max_edge)}
        if config.staging.slots:  # a box picked off the shelf is not measured again until the station
            self.transfer_z["staging"] = transfer_height(config, "staging", swing_top(config, "staging"), self.catalog.max_edge)

    # ------------------------------------------------------------------ ground truth
    def true_boxes(self) -> list[TrueBox]:
        return [self.true_box(i) for i in range(len(self.box_bodies))]

    def true_box(self, i: int) -> TrueBox:
        d = self.data
        body = self.box_bodies[i]
        rot = d.xmat[body].reshape(3, 3)
        size = 2 * self.model.geom_size[self.box_geoms[i]].copy()
        up = int(np.argmax(np.abs(rot[2])))
        a1, a2 = [k for k in range(3) if k != up]
        axis = rot[:, a1]
        yaw = float((np.arctan2(axis[1], axis[0]) + np.pi / 2) % np.pi - np.pi / 2)
        v = self.box_vadr[i]
        return TrueBox(
            index=i, pos=d.xpos[body].copy(), quat=d.xquat[body].copy(), size=size, up_axis=up,
            footprint=(float(size[a1]), float(size[a2])), height=float(size[up]), yaw=yaw,
            tilt_deg=float(np.rad2deg(np.arccos(min(1.0, abs(rot[2, up]))))),
            speed=float(np.linalg.norm(d.qvel[v : v + 3])), location=self._location(i),
        )

    def _location(self, i: int) -> str:
        if self.suction.held == i:
            return "held"
        p = self.data.xpos[self.box_bodies[i]]
        for name in ("source", "packing"):
            b = getattr(self.config.bins, name)
            if np.all(np.abs(p[:2] - b.center_xy) < np.array(b.inner_size[:2]) / 2) and p[2] > self.config.bins.table_height:
                return name
        st = self.config.staging
        if st.slots and p[2] > st.height and abs(p[0] - st.center_xy[0]) < st.depth / 2 and \
                abs(p[1] - st.center_xy[1]) < st.slots * st.slot_pitch / 2:
            return "staging"
        return "elsewhere"

    def true_pick_candidates(self, max_tilt_deg: float = 30.0) -> list[TrueBox]:
        """Ideal sensing's choice of pickable boxes in the source bin, best first.

        Top face within `max_tilt_deg` of level (picked along its normal, `TrueBox.up`) and
        nothing above the cup's footprint; boxes with nothing over them at all first, then
        those without side contacts (not wedged against walls or neighbours), then by how
        much lies under other boxes, then the highest.
        """
        d = self.data
        wedged = set()
        for k in range(d.ncon):
            c = d.contact[k]
            if abs(c.frame[2]) < 0.7:
                wedged.update(int(i) for i in np.flatnonzero(np.isin(self.box_geoms, (c.geom1, c.geom2))))
        scored = []
        for b in self.true_boxes():
            if b.location != "source" or b.tilt_deg > max_tilt_deg:
                continue
            cup_covered, face_covered = self._covered(b)
            if not cup_covered:
                scored.append(((face_covered > 0, b.index in wedged, face_covered, -b.top_center[2]), b))
        return [b for _, b in sorted(scored, key=lambda sb: sb[0])]

    def _covered(self, box: TrueBox) -> tuple[bool, int]:
        """(cup footprint covered, other points covered): rays cast down that hit another body
        above the point first.

        The cup's footprint is its centre and four points on the lip; the other points are
        a 3 x 3 grid over the top face and the bottom face's corners (inset 1 cm), so a
        neighbour lying over the low side of a tilted box counts too.
        """
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, box.quat)
        rot = rot.reshape(3, 3)
        a1, a2 = [rot[:, k] for k in range(3) if k != box.up_axis]
        half = np.maximum(np.array(box.footprint) / 2 - 0.01, 0.0)
        r, up = self.suction.lip_radius, box.up
        top, bottom = box.pos + up * box.height / 2, box.pos - up * box.height / 2
        cup = [top + du * a1 + dv * a2 for du, dv in ((0, 0), (r, 0), (-r, 0), (0, r), (0, -r))]
        face = [top + u * half[0] * a1 + v * half[1] * a2 for u in (-1, 0, 1) for v in (-1, 0, 1)]
        low = [bottom + u * half[0] * a1 + v * half[1] * a2 for u in (-1, 1) for v in (-1, 1)]
        blocked = [self._blocked(box, p, up) for p in cup]  # along the cup's approach
        blocked += [self._blocked(box, p, np.array([0.0, 0.0, 1.0])) for p in face + low]
        return any(blocked[: len(cup)]), sum(blocked[len(cup) :])

    def _blocked(self, box: TrueBox, point: np.ndarray, up: np.ndarray) -> bool:
        """Whether a ray coming down along -up onto `point` hits another body before it."""
        geomid = np.zeros(1, dtype=np.int32)
        dist = mujoco.mj_ray(self.model, self.data, point + up, -up, None, 1, -1, geomid)
        if geomid[0] < 0 or self.model.geom_bodyid[geomid[0]] == self.box_bodies[box.index]:
            return False
        return dist < 1.0 - 1e-3

    def box_contacts(self, i: int) -> list[tuple[str, float]]:
        """(other geom name, normal force N) for every contact of box i now."""
        d, out, wrench = self.data, [], np.zeros(6)
        g = self.box_geoms[i]
        for k in range(d.ncon):
            c = d.contact[k]
            if g in (c.geom1, c.geom2):
                mujoco.mj_contactForce(self.model, d, k, wrench)
                other = c.geom2 if c.geom1 == g else c.geom1
                out.append((self.model.geom(other).name, float(abs(wrench[0]))))
        return out

    def max_penetration(self) -> float:
        """Deepest interpenetration (m) between a box and anything, now.

        Sleeping bodies skip collision detection, so the contacts are recomputed on a
        scratch copy of the state with sleeping off; the simulation is not touched.
        """
        m, scratch = self.model, copy.copy(self.data)
        flags = m.opt.enableflags
        m.opt.enableflags = flags & ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        try:
            mujoco.mj_kinematics(m, scratch)
            mujoco.mj_collision(m, scratch)
        finally:
            m.opt.enableflags = flags
        geoms = scratch.contact.geom[: scratch.ncon]
        involves_box = np.isin(geoms, self.box_geoms).any(axis=1)
        dist = scratch.contact.dist[: scratch.ncon][involves_box]
        return float(max(0.0, -dist.min())) if dist.size else 0.0

    def physics_warnings(self) -> dict[str, int]:
        """MuJoCo's warnings (`mjData.warning`) since the cell was built, by kind, only those
        that fired: e.g. {"contactfull": 3}. The bad-value kinds (UNSTABLE_WARNINGS) mean the
        simulation went unstable and MuJoCo reset it, which also cleared the earlier counts."""
        return {mujoco.mjtWarning(i).name.removeprefix("mjWARN_").lower(): int(w.number)
                for i, w in enumerate(self.data.warning) if w.number}

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.site_xpos[self.tcp_site].copy(), self.data.site_xmat[self.tcp_site].reshape(3, 3).copy()

    def true_grasp(self) -> Grasp:
        """Ideal sensing: the held box's true pose in the hand."""
        if self.suction.held is None:
            raise RuntimeError("true_grasp: no box is held")
        box = self.true_box(self.suction.held)
        pos, rot = self.tcp_pose()
        tool_yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
        return Grasp(offset=rot.T @ (box.bottom_center - pos), yaw=box.yaw - tool_yaw, footprint=box.footprint)

    def true_payload(self) -> Payload:
        """Ideal sensing: the held box's true mass and centre of mass (TCP frame)."""
        if self.suction.held is None:
            raise RuntimeError("true_payload: no box is held")
        pos, rot = self.tcp_pose()
        body = self.box_bodies[self.suction.held]
        return Payload(float(self.model.body_mass[body]), rot.T @ (self.data.xipos[body] - pos))

    def packing_bin_frame(self) -> BinFrame:
        return packing_bin_frame(self.config)

    # ------------------------------------------------------------------ actions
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
        if not failure:
            failure = self._line(above, slow, mc.max_tcp_speed)
            if not failure:
                pressed = self._guard(None)
                failure = self._line(slow, below, mc.approach_speed, stop=pressed)
            if failure:  # back up out of the pile before anything else moves the arm
                self._line(self._current_pose(), above, mc.max_tcp_speed)
        if failure:
            return PickOutcome(False, None, "ik", failure, self.data.time - t0)
        touched = pressed()
        seal = self.suction.try_seal()
        if seal.box is None:
            # where the encoders say the descent stopped: well short of the face, the tool met
            # something else on the way (a neighbour over the face's edge, a wall)
            short = float((self.tcp_pose()[0] - point) @ up)
            self._line(self._current_pose(), above, mc.max_tcp_speed)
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
        for a, b, speed, stop in ((start, unstuck, mc.unstick_speed, overloaded), (unstuck, clear, rise_speed, overloaded),
                                  (clear, lifted, mc.max_tcp_speed, None)):
            failure = self._line(a, b, speed, monitor=mon, stop=stop)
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
            self._line(self._current_pose(), start, mc.lift_speed, monitor=back)
            let_go = f"; it let go on the way back down ({back.dropped})" if back.dropped else ""
            self.suction.release()
            self._hold(mc.release_dwell, _Monitor())
            self._line(self._current_pose(), lifted, mc.max_tcp_speed)
            if failure:
                return "ik", f"lifting box {box}: {failure}; put back{let_go}"
            if carried:
                return "carried", f"box {box} lifted{' and held up again' if shown else ''}: {carried}; put back{let_go}"
            return "stuck", (f"box {box} loaded the cup with {loads[0][0]:.0f} N, {loads[0][1]:.2f} N m lifting it; "
                             f"put back{let_go}")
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
        clear_z = min(self.transfer_z[region], max(unstuck.pos[2], start[2] + self.catalog.max_edge + mc.slow_distance))
        lo, hi = self._source_interior()
        reach = self.catalog.max_edge / np.sqrt(2.0)
        lean = np.asarray(up, dtype=float)[:2]
        walled = any((lean[k] < -1e-3 and unstuck.pos[k] - lo[k] < reach) or (lean[k] > 1e-3 and hi[k] - unstuck.pos[k] < reach)
                     for k in range(2))
        axis = -np.asarray(up, dtype=float) if walled else np.array([0.0, 0.0, -1.0])
        return unstuck, TcpPose(np.array([*unstuck.pos[:2], clear_z]), yaw, axis)

    def _source_interior(self) -> tuple[np.ndarray, np.ndarray]:
        """The source bin's inner walls in plan view: (x, y) low and high."""
        b = self.config.bins.source
        lo = np.array(b.center_xy) - np.array(b.inner_size[:2]) / 2
        return lo, lo + np.array(b.inner_size[:2])

    def _over_source(self, xy: np.ndarray) -> np.ndarray:
        """`xy` (world, plan view) moved into the source bin's interior, if outside it."""
        lo, hi = self._source_interior()
        return np.clip(np.asarray(xy, dtype=float), lo, hi)

    def _away_from_walls(self, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """The face normal without the horizontal part that points into a source-bin wall
        closer than the largest box: a box leaning on a wall is tilted towards it, and
        lifting it along its normal would drag it up the wall, levering the cup."""
        lo, hi = self._source_interior()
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

    @property
    def held(self) -> int | None:
        """Index of the box in the cup, None when empty (also after a drop: see `last_drop`)."""
        return self.suction.held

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
        pos = self.tcp_pose()[0]
        lo, hi = self._source_interior()
        margin = self.catalog.max_edge / np.sqrt(2.0) + self.config.motion.clearance  # a held box's reach
        if np.any(pos[:2] < lo - margin) or np.any(pos[:2] > hi + margin):
            return
        base = np.array(self.config.robot.base_pos[:2], dtype=float)
        heading = lambda xy: float(np.arctan2(xy[1] - base[1], xy[0] - base[0]))  # noqa: E731
        turn = (heading(toward_xy) - heading(pos[:2]) + np.pi) % (2 * np.pi) - np.pi
        axis = self.data.xaxis[self.model.joint(self.names.arm_joints[0]).id]
        if abs(axis[2]) < 0.999:  # an arm whose first joint is no vertical base joint
            return
        q = self.q_ref.copy()
        q[0] += turn * np.sign(axis[2])
        if abs(q[0]) > 2 * np.pi - UNWRAP_MARGIN:
            return
        # gently: a box riding on the carried one (it lay on it in the pile) stays on while the
        # TCP's acceleration, tangential and centripetal, stays under RIDER_ACCEL (at the arm's
        # full 12 rad/s^2 the turn threw riders over the rim, 5 of 100 episodes)
        radius = max(float(np.linalg.norm(pos[:2] - base)), 0.1)
        gentle = dataclasses.replace(self.config.motion, max_joint_speed=min(self.config.motion.max_joint_speed, np.sqrt(RIDER_ACCEL / radius)),
                                     max_joint_accel=min(self.config.motion.max_joint_accel, RIDER_ACCEL / radius))
        self._execute(time_scale([self.q_ref, q], self.model.opt.timestep, gentle), monitor)

    def park(self) -> None:
        """Move the arm over the measurement station, out of both overhead cameras' views:
        after a pick that did not end with a box on its way, the next look at the source
        bin must see the pile, not the arm above it."""
        self._to_station(None)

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
        keep = self.catalog.max_edge + 0.01
        lo, hi = self._source_interior()
        point = np.array([*np.clip(np.asarray(point[:2], dtype=float), lo + keep, hi - keep), point[2]])
        above = TcpPose(np.array([point[0], point[1], self.transfer_z["source"]]), yaw)
        down = TcpPose(point + [0.0, 0.0, mc.slow_distance], yaw)
        mon = _Monitor()
        failure = self._transfer(above, "source", monitor=mon, toward=down)
        if not (failure or mon.dropped):  # down until the pile pushes back: it carries the box
            set_down = self._guard(mon)
            failure = self._line(above, down, mc.in_bin_speed, monitor=mon, stop=set_down)
        if not (failure or mon.dropped or set_down()):
            failure = self._line(down, TcpPose(point - [0.0, 0.0, mc.slow_distance], yaw), mc.approach_speed,
                                 monitor=mon, stop=set_down)
        self.put_back_force = mon.max_force
        if mon.dropped:
            return "drop", mon.dropped
        if failure:
            return "ik", failure
        self.suction.release()
        self._hold(mc.release_dwell, None)
        failure = self._line(self._current_pose(), above, mc.max_tcp_speed)
        return None if failure is None else ("ik", failure)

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

    def settle(self, max_s: float) -> float:
        """Run physics with the arm holding still until every box rests; returns the seconds run."""
        t0, chunk = self.data.time, 0.05
        while self.data.time - t0 < max_s:
            self._hold(chunk, _Monitor())
            if max(self.true_box(i).speed for i in range(len(self.box_bodies))) < REST_SPEED:
                break
        return self.data.time - t0

    # ------------------------------------------------------------------ execution
    def _place_outcome(self, box: int, ok: bool, kind: str | None, detail: str, mon: _Monitor, rest: float | None,
                       t0: float, set_down: dict[str, Any]) -> PlaceOutcome:
        return PlaceOutcome(ok, box, kind, detail, mon.max_force, rest, self.true_box(box), self.data.time - t0, set_down)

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

    def _held_touches(self, box: int) -> bool:
        d = self.data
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
        self._execute(time_scale([self.q_ref, q], self.model.opt.timestep, self.config.motion), monitor)
        return None

    def _line(self, start: TcpPose, end: TcpPose, speed: float, monitor: _Monitor | None = None,
              stop: Callable[[], bool] | None = None, watch: int | None = None) -> str | None:
        """Straight TCP segment start -> end at most `speed` m/s; `stop` ends it early (guarded move)."""
        region = self._region_of(end.pos)
        path = self.ik.line(self.q_ref, start, end, self.seeds[region])
        if isinstance(path, IKFailure):
            return path.message()
        traj = time_scale(path, self.model.opt.timestep, self.config.motion, float(np.linalg.norm(end.pos - start.pos)), speed)
        self._execute(traj, monitor, stop, watch)
        return None

    def _hold(self, seconds: float, monitor: _Monitor | None, watch: int | None = None) -> None:
        n = max(1, int(round(seconds / self.model.opt.timestep)))
        traj = Trajectory(q=np.repeat(self.q_ref[None], n, axis=0), qd=np.zeros((n, len(self.q_ref))))
        self._execute(traj, monitor, None, watch)

    def _execute(self, traj: Trajectory, monitor: _Monitor | None, stop: Callable[[], bool] | None = None, watch: int | None = None) -> None:
        m, d = self.model, self.data
        ctrl = traj.q + traj.qd * self.ff_gain
        jacp = np.zeros((3, m.nv))
        for k in range(traj.duration_steps):
            d.ctrl[self.arm_act] = ctrl[k]
            self.q_ref = traj.q[k]
            held = self.suction.held
            if held is None:
                self.payload = None  # the vacuum switch tells the controller the cup is empty
            if self.payload is not None and self.config.robot.gravity_compensation:
                pos, rot = d.site_xpos[self.tcp_site], d.site_xmat[self.tcp_site].reshape(3, 3)
                mujoco.mj_jac(m, d, jacp, None, pos + rot @ self.payload.com, self.suction.tool_body)
                d.qfrc_applied[self.arm_vadr] = -jacp[:, self.arm_vadr].T @ (self.payload.mass * m.opt.gravity)
            else:
                d.qfrc_applied[self.arm_vadr] = 0.0
            tcp = d.site_xpos[self.tcp_site]
            x, y, z = tcp[0], tcp[1], tcp[2]
            mujoco.mj_step(m, d)
            self.tcp_path_m += math.sqrt((tcp[0] - x) ** 2 + (tcp[1] - y) ** 2 + (tcp[2] - z) ** 2)
            self.wrist.step()
            if held is not None:
                self.suction.track_load()
            for observer in self.on_step:
                observer()
            if watch is not None and monitor is not None:
                v = self.box_vadr[watch]
                monitor.speeds.append(float(np.linalg.norm(d.qvel[v : v + 3])))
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
            if stop is not None and stop():  # guarded move: stop where the arm is, do not push on
                self.stopped_at = d.time
                self.q_ref = d.qpos[self.arm_qadr].copy()
                d.ctrl[self.arm_act] = self.q_ref
                return

    # ------------------------------------------------------------------ set-up helpers
    def _region_of(self, pos: np.ndarray) -> str:
        regions = _regions(self.config)
        return min(regions, key=lambda r: float(np.linalg.norm(regions[r] - pos[:2])))

    def set_pile_top(self, top: float) -> None:
        """The source pile's top (world z) as the overhead camera measured it: transfers over the
        source bin keep the largest carried box `motion.clearance` above it (boxes put back on
        the heap raise it above where it settled)."""
        self.transfer_z["source"] = transfer_height(self.config, "source", top, self.catalog.max_edge)

    def _check_target(self, target: np.ndarray, yaw: float, grasp: Grasp) -> None:
        frame = self.packing_bin_frame()
        half = 0.5 * footprint_extent_xy(grasp.footprint, yaw)
        lo, hi = frame.origin[:2] + half - 1e-3, frame.origin[:2] + frame.inner_size[:2] - half + 1e-3
        if np.any(target[:2] < lo) or np.any(target[:2] > hi) or target[2] < frame.origin[2] - 1e-3:
            raise InputError(f"placement target {np.round(target, 3).tolist()} puts the box outside the packing bin")
        if target[2] + grasp.height > frame.origin[2] + frame.inner_size[2] + 0.1:
            raise InputError(f"placement target {np.round(target, 3).tolist()} is far above the packing bin")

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


def packing_bin_frame(config: CellConfig) -> BinFrame:
    b = config.bins.packing
    inner = np.array(b.inner_size)
    origin = np.array([b.center_xy[0] - inner[0] / 2, b.center_xy[1] - inner[1] / 2, config.bins.table_height + b.floor_thickness])
    return BinFrame(origin=origin, inner_size=inner, cell=config.bins.grid_cell, grid=config.bins.grid_size())


def rim_z(config: CellConfig, name: str) -> float:
    """World z of the rim of bin `name` ("source" or "packing"); of the staging shelf, its top."""
    if name == "staging":
        return config.staging.height
    b = getattr(config.bins, name)
    return config.bins.table_height + b.floor_thickness + b.inner_size[2]


def swing_top(config: CellConfig, region: str) -> float:
    """World z a box carried to `region` keeps clear of besides that region's own rim: none for
    a bin; for the shelf beside the bins, their rims (the arm swings a box over them on its way)."""
    return max(rim_z(config, "source"), rim_z(config, "packing")) if region == "staging" else 0.0


def transfer_height(config: CellConfig, region: str, top: float, hanging: float) -> float:
    """TCP height over bin `region` that keeps a box reaching `hanging` below the cup
    `motion.clearance` above its rim and above `top` (world z)."""
    return float(max(rim_z(config, region), top) + hanging + config.motion.clearance)


def station_height(config: CellConfig, hanging: float) -> float:
    """TCP height over the station camera that holds a box reaching `hanging` below the cup
    `motion.station_box_gap` from it."""
    return float(config.cameras.station.pos[2] + config.motion.station_box_gap + hanging)


def _regions(config: CellConfig) -> dict[str, np.ndarray]:
    regions = {
        "source": np.array(config.bins.source.center_xy),
        "packing": np.array(config.bins.packing.center_xy),
        "station": np.array(config.cameras.station.pos[:2]),
    }
    if config.staging.slots:
        regions["staging"] = np.array(config.staging.center_xy)
    return regions


def arm_ik(config: CellConfig) -> ArmIK:
    """The IK on the cell's arm-only model (arm, tool and static geometry, no boxes)."""
    arena, names = compose(config, None)
    model = compile_model(arena, names)
    return ArmIK(model, names.tcp_site, config.motion, _avoid_pairs(model, names))


def region_seeds(ik: ArmIK, config: CellConfig, catalog: Catalog) -> dict[str, np.ndarray]:
    """The seed posture of each region (source, packing, station) at the height its transfers
    need with no pile above the rims (the cell's layout: a pile heaped higher makes picks the
    arm cannot reach, an outcome), and the reach every placement needs: the packing bin's
    corners with the lowest box (`Catalog.standing_extremes`) on its floor and with the
    tallest at its transfer height; a box not yet measured hangs up to the catalog's longest
    edge below the cup over the source bin and the station. InputError naming the box the arm
    cannot carry there."""
    inner = config.bins.packing.inner_size
    (lowest, low_box), (tallest, tall_box) = catalog.standing_extremes(inner)
    longest = box_label(catalog, max((size for size, _ in catalog.extremes()), key=max))
    unmeasured = f"{longest}, which may hang {1000 * catalog.max_edge:g} mm below the cup until the station measures it,"
    needs = {"source": (transfer_height(config, "source", 0.0, catalog.max_edge), f"lift {unmeasured} out of the source bin"),
             "packing": (transfer_height(config, "packing", 0.0, tallest),
                         f"carry {tall_box}, standing {1000 * tallest:g} mm tall in the cup, over the packing bin"),
             "station": (station_height(config, catalog.max_edge), f"hold {unmeasured} over the station camera"),
             "staging": (transfer_height(config, "staging", swing_top(config, "staging"), tallest),
                         f"carry {tall_box}, standing {1000 * tallest:g} mm tall in the cup, to the staging shelf")}
    home, base = np.array(config.robot.home_qpos, dtype=float), np.array(config.robot.base_pos[:2], dtype=float)
    seeds = {}
    for region, xy in _regions(config).items():
        z, what = needs[region]
        q = ik.region_seed(home, base, xy, z)
        if isinstance(q, IKFailure):
            raise InputError(f"catalog {catalog.name}: the arm cannot {what}: {q.message()}")
        seeds[region] = q
    frame, inset = packing_bin_frame(config), catalog.min_edge / 2
    for z, what in ((frame.origin[2] + lowest, f"{low_box} on the floor"), (needs["packing"][0], f"{tall_box} over it")):
        for corner in ((0, 0), (1, 0), (0, 1), (1, 1)):
            xy = frame.origin[:2] + inset + np.array(corner) * (frame.inner_size[:2] - 2 * inset)
            q = ik.solve(TcpPose(np.array([xy[0], xy[1], z]), 0.0), seeds["packing"], seeds["packing"])
            if isinstance(q, IKFailure):
                raise InputError(f"catalog {catalog.name}: packing bin placement unreachable for the robot, "
                                 f"{what} at a corner: {q.message()}")
    for slot in range(config.staging.slots):  # the lowest box set down on each slot of the shelf
        xy = config.staging.slot_xy(slot)
        q = ik.solve(TcpPose(np.array([xy[0], xy[1], config.staging.height + lowest]), 0.0), seeds["staging"], seeds["staging"])
        if isinstance(q, IKFailure):
            raise InputError(f"catalog {catalog.name}: staging slot {slot} unreachable for the robot, "
                             f"{low_box} on the shelf: {q.message()}")
    return seeds


def check_reach(config: CellConfig) -> None:
    """What `Cell` checks of the arm's reach at construction (`region_seeds`), without building
    a pile: InputError naming the box."""
    region_seeds(arm_ik(config), config, config.pile.load_catalog())


def instability(warnings: dict[str, int]) -> str:
    """What an episode's end detail says of `Cell.physics_warnings()` that went unstable ("" if none did)."""
    bad = [f"{kind} x{n}" for kind, n in warnings.items() if kind in UNSTABLE_WARNINGS]
    return f"physics went unstable ({', '.join(bad)}): MuJoCo reset the simulation" if bad else ""


def _tilt_towards_vertical(normal: np.ndarray, tilt: float, turn: float) -> np.ndarray:
    """`normal` (tilted `tilt` rad from vertical) turned `turn` rad back towards vertical."""
    if tilt < 1e-9:
        return normal
    horizontal = normal[:2] / np.linalg.norm(normal[:2])
    t = max(tilt - turn, 0.0)
    return np.array([*(np.sin(t) * horizontal), np.cos(t)])


def _avoid_pairs(model: mujoco.MjModel, names: SceneNames) -> list[tuple[list[int], list[int]]]:
    """Tool and the last arm links (those that go down into a bin) against the bin walls."""
    walls = [model.geom(n).id for n in (*names.packing_bin_geoms, *names.source_bin_geoms) if "wall" in n]
    chain, body = [], model.body(names.tool_body).id
    for _ in range(4):
        chain.append(body)
        body = model.body_parentid[body]
    arm = [g for g in range(model.ngeom) if model.geom_contype[g] and model.geom_bodyid[g] in chain]
    return [(arm, walls)]
