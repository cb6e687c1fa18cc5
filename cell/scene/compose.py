"""Composes the cell's MJCF with `dm_control.mjcf` from the parts in `assets/`.

The room (floor, lights), two tables, the robot pedestal, the arm from its MJCF with our
suction tool attached at its flange site (`mjcf` attach: the tool becomes part of the
arm's kinematic tree, no weld), the packing and source bins, one free body per box
(inactive suction welds to each), the cameras and pinned visual/statistic settings.

`compose(config, boxes)` builds the full scene; `compose(config, None)` the arm-only
model used for IK (same arm, tool and static geometry, no free bodies, so a mink solve
stays cheap). `compile_model` sets the collision groups:

- static (tables, bins, floor, station post) collides with boxes and robot,
- boxes collide with everything,
- robot and tool collide with boxes and static, not with themselves.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import mujoco
import numpy as np
from dm_control import mjcf

from cell.scene.catalog import BoxSpec
from cell.config import ASSETS_DIR, BinConfig, CameraConfig, CellConfig
from policy.errors import InputError

STATIC, BOX, ROBOT = 1, 2, 4
ROBOT_PREFIX = "robot/"
TOOL_NAME = "suction"
FORCE_SENSOR, TORQUE_SENSOR = "wrist_force", "wrist_torque"  # the flange's sensors in assets/suction_tool.xml


@dataclass(frozen=True)
class SceneNames:
    """Names of compiled-model elements the rest of the cell looks up."""

    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    tcp_site: str
    tool_body: str
    cup_geom: str
    tube_geom: str  # the tool's extension between the flange and the bellows
    wrist_sensors: tuple[str, str]  # the flange's force and torque sensors
    boxes: tuple[str, ...]  # body name == geom name == f"box_{i:02d}"
    welds: tuple[str, ...]
    packing_bin_geoms: tuple[str, ...]
    source_bin_geoms: tuple[str, ...]
    cameras: tuple[str, ...]  # every camera of CamerasConfig: "packing", "packing_left", ..., "overview"


def camera_xyaxes(cam: CameraConfig) -> np.ndarray:
    """MuJoCo camera axes (x right, y up, looking along -z) for a look-at camera."""
    forward = np.subtract(cam.target, cam.pos, dtype=float)
    forward /= np.linalg.norm(forward)
    x = np.cross(forward, cam.up)
    if np.linalg.norm(x) < 1e-6:
        raise InputError(f"camera up {cam.up} is parallel to its viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(x, forward)
    return np.concatenate([x, y])


def _load_robot(config: CellConfig) -> mjcf.RootElement:
    path = config.robot.mjcf_path
    try:
        robot = mjcf.from_path(path)
    except Exception as exc:  # noqa: BLE001 - any parse failure is a bad user file
        raise InputError(f"cannot load robot MJCF {path}: {str(exc).splitlines()[0]}") from None
    robot.model = ROBOT_PREFIX.rstrip("/")
    if robot.find("site", config.robot.flange_site) is None:
        raise InputError(f"robot MJCF {path} has no site {config.robot.flange_site!r} to attach the tool to")
    actuators = robot.find_all("actuator")
    if len(actuators) != len(config.robot.home_qpos):
        raise InputError(
            f"robot home_qpos has {len(config.robot.home_qpos)} values but the MJCF has {len(actuators)} actuators"
        )
    if any(a.joint is None for a in actuators):
        raise InputError("every robot actuator must drive a joint (position actuators expected)")
    for key in robot.find_all("key"):  # the scene's qpos layout differs; keep home in config
        key.remove()
    if config.robot.gravity_compensation:
        for body in robot.find_all("body"):
            body.gravcomp = 1.0
    return robot


# the parts of the tool drawn around the 40 mm cup whose radius follows the cup's diameter
CUP_PARTS = ("cup_lip", "cup", "bellows_0", "bellows_1", "bellows_2", "bellows_3", "bellows_4")


def _attach_tool(robot: mjcf.RootElement, config: CellConfig) -> mjcf.RootElement:
    tool = mjcf.from_path(str(ASSETS_DIR / "suction_tool.xml"))
    tool.model = TOOL_NAME
    scale = config.suction.scale
    for name in CUP_PARTS:  # radii (and the pad's half sides) scale, lengths along the axis stay
        geom = tool.find("geom", name)
        geom.size = [v * scale for v in geom.size[:2]] + list(geom.size[2:])
    if config.robot.gravity_compensation:
        for body in tool.find_all("body"):
            body.gravcomp = 1.0
    robot.find("site", config.robot.flange_site).attach(tool)
    return tool


def _add_bin(arena: mjcf.RootElement, name: str, b: BinConfig, table_height: float) -> list[str]:
    part = mjcf.from_path(str(ASSETS_DIR / "bin.xml"))
    part.model = name
    L, W, H = b.inner_size
    t, f = b.wall_thickness, b.floor_thickness
    geoms = {
        "floor": ((0, 0, f / 2), (L / 2 + t, W / 2 + t, f / 2)),
        "wall_front": ((0, -(W + t) / 2, f + H / 2), (L / 2 + t, t / 2, H / 2)),
        "wall_back": ((0, (W + t) / 2, f + H / 2), (L / 2 + t, t / 2, H / 2)),
        "wall_left": ((-(L + t) / 2, 0, f + H / 2), (t / 2, W / 2, H / 2)),
        "wall_right": ((((L + t) / 2), 0, f + H / 2), (t / 2, W / 2, H / 2)),
    }
    for geom_name, (pos, size) in geoms.items():
        g = part.find("geom", geom_name)
        g.pos, g.size = pos, size
    frame = arena.attach(part)
    frame.pos = (b.center_xy[0], b.center_xy[1], table_height)
    arena.worldbody.add(
        "geom", name=f"{name}_table", type="box", material="tabletop",
        size=(L / 2 + t + 0.05, W / 2 + t + 0.05, table_height / 2),
        pos=(b.center_xy[0], b.center_xy[1], table_height / 2),
    )
    return [f"{name}/{g}" for g in geoms]


def _add_shelf(arena: mjcf.RootElement, config: CellConfig) -> None:
    """The staging shelf (`[staging]`): a table, a painted outline per slot. Static, like the
    bins' tables: boxes set on it collide with it and the arm's IK keeps clear of it."""
    st = config.staging
    part = mjcf.from_path(str(ASSETS_DIR / "shelf.xml"))
    part.model = "shelf"
    top = part.find("geom", "top")
    top.size = (st.depth / 2, st.slots * st.slot_pitch / 2, st.height / 2)
    top.pos = (0.0, 0.0, st.height / 2)
    paint = part.find("material", "slot_paint")
    for slot in range(st.slots):  # 1 cm wide lines just above the top, where each slot's box goes
        y = st.slot_xy(slot)[1] - st.center_xy[1]
        half = (st.slot_pitch - 0.03) / 2
        for name, pos, size in (("x", (0.0, y - half, 0), (half, 0.005, 1e-4)), ("X", (0.0, y + half, 0), (half, 0.005, 1e-4)),
                                ("y", (-half, y, 0), (0.005, half, 1e-4)), ("Y", (half, y, 0), (0.005, half, 1e-4))):
            part.worldbody.add("geom", name=f"slot{slot}_{name}", type="box", contype=0, conaffinity=0, group=2,
                               density=0, size=size, pos=(pos[0], pos[1], st.height + 1e-4), material=paint)
    frame = arena.attach(part)
    frame.pos = (st.center_xy[0], st.center_xy[1], 0.0)


def _add_box(arena: mjcf.RootElement, i: int, box: BoxSpec, config: CellConfig, looks: mjcf.RootElement) -> None:
    phys = config.physics
    half = box.half_size
    body = arena.worldbody.add("body", name=f"box_{i:02d}")
    body.add("freejoint", name=f"box_{i:02d}")
    # a uniform box's inertia about its centre, with the mass where its contents put it
    edges = np.asarray(box.size)
    inertia = box.mass / 12 * (np.sum(edges ** 2) - edges ** 2)
    body.add("inertial", pos=box.com, mass=box.mass, diaginertia=inertia)
    body.add(
        "geom", name=f"box_{i:02d}", type="box", size=half, mass=box.mass,
        friction=(box.friction, 0.005, 0.0001), condim=phys.condim,
        solref=phys.contact_solref, solimp=phys.contact_solimp,
        material=looks.find("material", f"box_{box.look}"), contype=BOX, conaffinity=STATIC | BOX | ROBOT,
    )
    body.add(  # parcel tape across the top face, visual only
        "geom", name=f"box_{i:02d}_tape", type="box", contype=0, conaffinity=0, group=2, density=0,
        size=(half[0] + 2e-4, min(0.025, half[1] * 0.4), 2e-4), pos=(0, 0, half[2]),
        material=looks.find("material", "tape"),
    )


def _add_cameras(arena: mjcf.RootElement, config: CellConfig) -> list[str]:
    names = []
    for name, cam in config.cameras.named().items():
        arena.worldbody.add(
            "camera", name=name, pos=cam.pos, xyaxes=camera_xyaxes(cam), fovy=cam.fovy_deg,
            resolution=(cam.width, cam.height),
        )
        names.append(name)
    station = config.cameras.station
    post_top = station.pos[2] - 0.02
    arena.worldbody.add(  # the measurement station: a post carrying the up-looking camera
        "geom", name="station_post", type="cylinder", size=(0.03, post_top / 2),
        pos=(station.pos[0], station.pos[1], post_top / 2), material="steel",
    )
    arena.worldbody.add(
        "geom", name="station_housing", type="box", size=(0.04, 0.04, 0.01), contype=0, conaffinity=0,
        group=1, pos=(station.pos[0], station.pos[1], station.pos[2] - 0.011), material="camera_housing",
    )
    return names


def compose(config: CellConfig, boxes: Sequence[BoxSpec] | None) -> tuple[mjcf.RootElement, SceneNames]:
    """The cell as an MJCF model; `boxes=None` gives the arm-only model for IK."""
    arena = mjcf.from_path(str(ASSETS_DIR / "cell_room.xml"))
    arena.model = "cell"
    phys = config.physics
    arena.option.timestep = phys.timestep
    arena.option.integrator = phys.integrator
    arena.option.solver = phys.solver
    arena.option.cone = phys.cone
    arena.option.iterations = phys.iterations
    arena.option.ls_iterations = phys.ls_iterations
    arena.option.sleep_tolerance = phys.sleep_tolerance
    arena.option.flag.sleep = "enable" if phys.sleep else "disable"
    arena.statistic.extent = phys.scene_extent
    arena.statistic.center = (0.0, 0.0, 0.75)
    arena.visual.map.znear = 0.003  # fractions of the pinned extent: near 7.5 mm, far 10 m
    arena.visual.map.zfar = 4.0
    cams = list(config.cameras.named().values())
    offscreen = getattr(arena.visual, "global")  # `global` is a Python keyword
    offscreen.offwidth = max(640, *(c.width for c in cams))
    offscreen.offheight = max(480, *(c.height for c in cams))

    robot = _load_robot(config)
    tool = _attach_tool(robot, config)
    base = config.robot
    pedestal_h = base.base_pos[2]
    arena.worldbody.add(
        "geom", name="pedestal", type="cylinder", size=(base.pedestal_radius, pedestal_h / 2 - 0.001),
        pos=(base.base_pos[0], base.base_pos[1], pedestal_h / 2 - 0.001), material="steel",
    )
    frame = arena.attach(robot)
    frame.pos = base.base_pos
    frame.euler = (0.0, 0.0, np.deg2rad(base.base_yaw_deg))

    tb = config.bins.table_height
    packing_geoms = _add_bin(arena, "packing_bin", config.bins.packing, tb)
    source_geoms = _add_bin(arena, "source_bin", config.bins.source, tb)
    cameras = _add_cameras(arena, config)
    if config.staging.slots:  # no shelf at all without slots: the scene of every figure before it
        _add_shelf(arena, config)

    box_names: list[str] = []
    weld_names: list[str] = []
    if boxes is not None:
        looks = mjcf.from_path(str(ASSETS_DIR / "cardboard.xml"))
        arena.attach(looks)
        tool_body = tool.find("body", "tool")
        for i, box in enumerate(boxes):
            _add_box(arena, i, box, config, looks)
            box_names.append(f"box_{i:02d}")
            arena.equality.add(
                "weld", name=f"suction_{i:02d}", body1=tool_body, body2=f"box_{i:02d}", active="false",
                solref=phys.weld_solref, solimp=(0.99, 0.999, 0.0005),
            )
            weld_names.append(f"suction_{i:02d}")

    joints = [a.joint for a in robot.find_all("actuator")]
    names = SceneNames(
        arm_joints=tuple(j.full_identifier for j in joints),
        arm_actuators=tuple(ROBOT_PREFIX + a.name if a.name else "" for a in robot.find_all("actuator")),
        tcp_site=f"{ROBOT_PREFIX}{TOOL_NAME}/tcp",
        tool_body=f"{ROBOT_PREFIX}{TOOL_NAME}/tool",
        cup_geom=f"{ROBOT_PREFIX}{TOOL_NAME}/cup",
        tube_geom=f"{ROBOT_PREFIX}{TOOL_NAME}/tube",
        wrist_sensors=(f"{ROBOT_PREFIX}{TOOL_NAME}/{FORCE_SENSOR}", f"{ROBOT_PREFIX}{TOOL_NAME}/{TORQUE_SENSOR}"),
        boxes=tuple(box_names),
        welds=tuple(weld_names),
        packing_bin_geoms=tuple(packing_geoms),
        source_bin_geoms=tuple(source_geoms),
        cameras=tuple(cameras),
    )
    return arena, names


def compile_model(arena: mjcf.RootElement, names: SceneNames) -> mujoco.MjModel:
    """Compile the MJCF and assign the collision groups of the module docstring."""
    try:
        model = mujoco.MjModel.from_xml_string(arena.to_xml_string(), arena.get_assets())
    except ValueError as exc:
        raise InputError(f"the cell does not compile: {str(exc).splitlines()[0]}") from None
    robot_root = _robot_root(model)
    for g in range(model.ngeom):
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue
        body = model.geom_bodyid[g]
        if _in_subtree(model, body, robot_root):
            model.geom_contype[g], model.geom_conaffinity[g] = ROBOT, STATIC | BOX
        elif model.body_dofnum[body] == 0 and model.body_weldid[body] == 0:
            model.geom_contype[g], model.geom_conaffinity[g] = STATIC, BOX | ROBOT
    return model


def robot_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Every geom of the robot, links, tool and cup: what its self-filter knows of its shape."""
    root = _robot_root(model)
    return np.array([g for g in range(model.ngeom) if _in_subtree(model, model.geom_bodyid[g], root)], dtype=int)


def _robot_root(model: mujoco.MjModel) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROBOT_PREFIX.rstrip("/") + "/")


def _in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False
