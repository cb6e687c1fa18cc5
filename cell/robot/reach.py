"""The arm's reach: its IK model, each region's seed posture, and the reach check a cell config must pass."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from cell.robot.motion import ArmIK, IKFailure, TcpPose
from cell.scene.bins import packing_bin_frame, regions, station_height, swing_top, transfer_height
from cell.scene.catalog import Catalog, box_label
from cell.scene.compose import SceneNames, compile_model, compose
from policy.errors import InputError

if TYPE_CHECKING:
    from cell.config import CellConfig


def arm_ik(config: CellConfig) -> ArmIK:
    """The IK on the cell's arm-only model (arm, tool and static geometry, no boxes)."""
    model, names = _arm_model(config)
    return ArmIK(model, names.tcp_site, config.motion, _avoid_pairs(model, names))


@functools.lru_cache(maxsize=8)
def _arm_model(config: CellConfig) -> tuple[mujoco.MjModel, SceneNames]:
    """The arm-only model, compiled once per config and process: the CLI's reach check and every
    episode's cell would each compile the same one (0.34 s). Shared: the IK only reads it."""
    arena, names = compose(config, None)
    return compile_model(arena, names), names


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
    for region, xy in regions(config).items():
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
    """What `cell.sim.Cell` checks of the arm's reach at construction (`region_seeds`), without building
    a pile: InputError naming the box."""
    region_seeds(arm_ik(config), config, config.pile.load_catalog())


def _avoid_pairs(model: mujoco.MjModel, names: SceneNames) -> list[tuple[list[int], list[int]]]:
    """Tool and the last arm links (those that go down into a bin) against the bin walls."""
    walls = [model.geom(n).id for n in (*names.packing_bin_geoms, *names.source_bin_geoms) if "wall" in n]
    chain, body = [], model.body(names.tool_body).id
    for _ in range(4):
        chain.append(body)
        body = model.body_parentid[body]
    arm = [g for g in range(model.ngeom) if model.geom_contype[g] and model.geom_bodyid[g] in chain]
    return [(arm, walls)]
