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
overhead camera measures it, `set_pile_top`). `cell.robot.reach.check_reach` is what the cell
checks of the arm's reach at construction (`region_seeds`, no pile needed): the CLI runs it
when the config loads.

`Cell` is composed by concept: `cell.scene.truth.SceneTruth` (the true boxes and contacts, read
only to judge and to record), `cell.ideal.IdealSensing` (the truth as perfect senses, for tests
and `run_cycles`), and the robot's tasks in `cell.robot`: `picking.Picking`, `station.Station`,
`placing.Placing`, on `execution.Execution` (trajectories, guarded moves, the hold monitors).
Each bin's geometry is `cell.scene.bins`.
"""

from __future__ import annotations

from typing import Callable

import mujoco
import numpy as np

from cell.config import CellConfig
from cell.ideal import IdealSensing
from cell.robot.force_torque import WristSensor
from cell.robot.payload import Payload
from cell.robot.lift import LiftStop
from cell.robot.picking import EMPTY_ABOVE_M, Picking
from cell.robot.placing import Placing
from cell.robot.reach import arm_ik, region_seeds
from cell.robot.station import Station
from cell.robot.suction import Suction
from cell.scene.bins import station_height, swing_top, transfer_height
from cell.scene.catalog import BoxSpec
from cell.scene.compose import compile_model, compose, robot_geoms
from cell.scene.pile import PileDropper, box_top, pile_boxes
from cell.scene.truth import SceneTruth

WRIST_STREAM = 0xF7  # the wrist sensor's noise: its own stream of the cell's seed
CONTENTS_STREAM = 0xC0  # how each box's mass and centre of mass stray from the catalog's: another


class Cell(SceneTruth, IdealSensing, Picking, Station, Placing):
    """The scene under physics: its truth (`cell.scene.truth`, judging only), ideal sensing
    (`cell.ideal`) and the robot's tasks (`cell.robot`: picking, station, placing, execution)."""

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
        # how far the next box picked may hang below the cup before the station measures it: the
        # catalog's longest edge, or less for the face seen (`set_pile_top`, cell.robot.lift)
        self.hanging = self.catalog.max_edge
        self.let_go = None
        self.gentle = 1.0  # every move with a box in the cup at this share of the speeds (`_carrying_motion`)
        self.lift_stop: LiftStop | None = None  # the wrist's reading where the last lift was stopped
        self.pile_top = pile_top  # world z, until the overhead camera has measured it (`set_pile_top`)
        self.empty_z = transfer_height(config, "source", pile_top, EMPTY_ABOVE_M)  # the empty cup's, where that is out of reach
        self.transfer_z = {"source": transfer_height(config, "source", pile_top, self.catalog.max_edge),
                           "station": station_height(config, self.catalog.max_edge)}
        if config.staging.slots:  # a box picked off the shelf is not measured again until the station
            self.transfer_z["staging"] = transfer_height(config, "staging", swing_top(config, "staging"), self.catalog.max_edge)

    @property
    def held(self) -> int | None:
        """Index of the box in the cup, None when empty (also after a drop: see `last_drop`)."""
        return self.suction.held

    def set_pile_top(self, top: float, hanging: float | None = None) -> None:
        """The source pile's top (world z) as the overhead camera measured it: transfers over the
        source bin keep the carried box `motion.clearance` above it (boxes put back on the heap
        raise it above where it settled), the box reaching `hanging` below the cup (default: the
        catalog's longest edge; less where the face seen bounds it, `cell.robot.lift`)."""
        self.hanging = self.catalog.max_edge if hanging is None else min(float(hanging), self.catalog.max_edge)
        self.pile_top = float(top)
        self.transfer_z["source"] = transfer_height(self.config, "source", top, self.hanging)
        self.empty_z = transfer_height(self.config, "source", top, EMPTY_ABOVE_M)
