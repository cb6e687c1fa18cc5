"""Real-cell states for perception checks: a packing bin with boxes, a pile as it empties.

Test fixtures, not episodes: boxes are moved by setting their free joints (the state a
real cell reaches by picking and placing), then physics settles them (mj_step, boxes
woken first), and perception is judged against the simulator's poses afterwards.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from cell.cameras import CameraRenderer
from cell.config import CellConfig
from cell.ground_truth import true_heightmap
from cell.scene import bins
from cell.sim import Cell
from perception.camera import DepthFrame
from perception.heightmap import BinGrid

PARK_XY = (-1.6, 1.6)  # boxes taken out of the cell wait on the floor here, in a row


def packing_grid(cell: Cell) -> BinGrid:
    """The packing bin as the episode sees it (`cell.scene.bins.bin_grid`)."""
    return bins.bin_grid(cell.config, "packing")


def source_grid(cell: Cell) -> BinGrid:
    """The source bin as the episode sees it (`cell.scene.bins.bin_grid`)."""
    return bins.bin_grid(cell.config, "source")


def render(cell: Cell, renderer: CameraRenderer, camera: str) -> DepthFrame:
    c = getattr(cell.config.cameras, camera)
    return renderer.render(cell.data, camera, c.width, c.height)


def _set_pose(cell: Cell, i: int, pos: np.ndarray, yaw: float) -> None:
    m, d = cell.model, cell.data
    body = cell.box_bodies[i]
    q, v = m.jnt_qposadr[m.body_jntadr[body]], m.jnt_dofadr[m.body_jntadr[body]]
    d.qpos[q : q + 3] = pos
    d.qpos[q + 3 : q + 7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    d.qvel[v : v + 6] = 0.0


def settle(cell: Cell, seconds: float = 3.0) -> None:
    """Physics with sleeping off (a box moved by hand must not stay asleep in mid-air)."""
    m = cell.model
    flags = m.opt.enableflags
    m.opt.enableflags = flags & ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    cell.data.tree_asleep[:] = -(1 + mujoco.mjMINAWAKE)
    try:
        for _ in range(int(seconds / m.opt.timestep)):
            mujoco.mj_step(m, cell.data)
    finally:
        m.opt.enableflags = flags


def fill_packing_bin(cell: Cell, n: int, rng: np.random.Generator) -> list[int]:
    """Lower up to `n` of the pile's boxes, flat, at random yaws, onto slots of a 4 x 3 grid in the
    packing bin (boxes bigger than a slot overlap and stack on their neighbours), each let
    go 1 cm above what is under it and settled; the boxes that ended in the bin, lying flat."""
    fr = cell.packing_bin_frame()
    L, W, H = fr.inner_size
    slots = [(x, y) for x in (0.125, 0.375, 0.625, 0.875) for y in (1 / 6, 0.5, 5 / 6)]
    for k in range(n):
        box = cell.true_box(k)
        sx, sy = slots[k % len(slots)]
        yaw = rng.uniform(-0.3, 0.3) + (np.pi / 2 if rng.random() < 0.5 else 0.0)
        c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
        ext = np.array([box.size[0] * c + box.size[1] * s, box.size[0] * s + box.size[1] * c]) / 2 + 0.003
        xy = np.clip(np.array([sx * L, sy * W]), ext, np.array([L, W]) - ext)
        lo, hi = np.floor((xy - ext) / fr.cell).astype(int), np.ceil((xy + ext) / fr.cell).astype(int)
        under = float(true_heightmap(cell.true_boxes(), fr)[lo[0] : hi[0], lo[1] : hi[1]].max())
        if under + box.size[2] > H:
            continue  # would stand above the rim
        _set_pose(cell, k, np.array([*(fr.origin[:2] + xy), fr.origin[2] + under + box.size[2] / 2 + 0.01]), yaw)
        settle(cell, 0.3)
    settle(cell, 1.0)
    # cell.ground_truth.true_heightmap gives a tilted box's highest corner to its whole
    # footprint (conservative, not the surface): keep the bin to boxes lying flat
    for b in cell.true_boxes():
        if b.location == "packing" and b.tilt_deg > 1.0:
            take_out(cell, b.index)
    return [b.index for b in cell.true_boxes() if b.location == "packing"]


def take_out(cell: Cell, i: int) -> None:
    """Take box `i` out of the cell (as a pick would) and let the rest settle."""
    parked = sum(1 for b in cell.true_boxes() if b.location == "elsewhere")
    _set_pose(cell, i, np.array([PARK_XY[0] + 0.2 * parked, PARK_XY[1], 0.1]), 0.0)
    settle(cell, 1.0)


def make_cell(seed: int) -> Cell:
    """The default cell with boxes exactly as their catalog says (no `pile.mass_spread` or
    `com_spread`): the scene this benchmark's figures were measured on; what is inside the
    boxes is no matter of perception's."""
    config = CellConfig()
    return Cell(dataclasses.replace(config, pile=dataclasses.replace(config.pile, mass_spread=0.0, com_spread=0.0)), seed)
