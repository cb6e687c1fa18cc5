"""The measurement station sees every box of the catalog whole: the extreme sizes, yaws
and in-hand offsets a seal allows, rendered in the simulator with the arm at the
station, judged against the box's true pose."""

from __future__ import annotations

import dataclasses
import itertools

import mujoco
import numpy as np
import pytest

from cell.cameras import CameraRenderer
from cell.config import CellConfig
from cell.sim import Cell
from perception.camera import Pose, pixel_rays, valid_depth
from perception.measure import measure_box

MARGIN_PX = 10  # every box pixel at least this far inside the image border
LO, HI = 0.05, 0.16  # catalog edges (the default pile's min_edge and max_edge)


def _cases() -> list[tuple[tuple[float, float, float], float, tuple[float, float]]]:
    """(box size along its x, y, z; yaw in the tool frame; offset of its centre from the
    cup along its own x, y). A seal needs the cup's footprint on the face, so the offset
    reaches half an edge minus the cup radius (0.02 m) along each box axis."""
    cases = []
    for size in ((HI, HI, HI), (HI, LO, LO), (HI, LO, HI), (HI, HI, LO), (LO, LO, HI), (LO, LO, LO)):
        reach = [max(0.0, s / 2 - 0.02) for s in size[:2]]
        for yaw, sx, sy in itertools.product((0.0, np.pi / 4, np.pi / 2, -np.pi / 3), (-1, 1), (-1, 1)):
            cases.append((size, yaw, (sx * reach[0], sy * reach[1])))
    return cases


@pytest.fixture(scope="module")
def station():
    cfg = CellConfig()
    # a few boxes (box 0 is the one shown); sleeping off so a moved box's pose is recomputed
    cfg = dataclasses.replace(cfg, pile=dataclasses.replace(cfg.pile, min_boxes=2, fill_ratio=0.0),
                              physics=dataclasses.replace(cfg.physics, sleep=False))
    cell = Cell(cfg, seed=0)
    cell.present_at_station()  # the arm really moves there under physics (empty cup)
    renderer = CameraRenderer(cell.model)
    yield cell, renderer
    renderer.close()


def _hold(cell: Cell, size: tuple[float, float, float], yaw: float, offset: tuple[float, float]) -> None:
    """Put box 0 (resized) under the cup as a seal would hold it: top face on the cup plane."""
    m, d = cell.model, cell.data
    geom, body = cell.box_geoms[0], cell.box_bodies[0]
    m.geom_size[geom] = np.array(size) / 2
    m.geom_rbound[geom] = float(np.linalg.norm(size)) / 2
    tcp, rot = cell.tcp_pose()
    world_yaw = float(np.arctan2(rot[1, 0], rot[0, 0])) + yaw
    c, s = np.cos(world_yaw), np.sin(world_yaw)
    centre = tcp + np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1], 0.0]) - [0, 0, size[2] / 2]
    adr = m.jnt_qposadr[m.body_jntadr[body]]
    d.qpos[adr : adr + 3] = centre
    d.qpos[adr + 3 : adr + 7] = [np.cos(world_yaw / 2), 0.0, 0.0, np.sin(world_yaw / 2)]
    mujoco.mj_forward(m, d)


def _box_pixels(frame, cell: Cell) -> np.ndarray:
    """Pixels whose depth point lies on box 0 (its true pose, 1 mm tolerance)."""
    u, v = pixel_rays(frame.intrinsics)
    depth = np.where(valid_depth(frame.depth), frame.depth, np.nan)
    cam = np.stack([u[None, :] * depth, v[:, None] * depth, depth], axis=-1)
    world = cam @ frame.pose.R.T + frame.pose.t
    body = cell.box_bodies[0]
    local = (world - cell.data.xpos[body]) @ cell.data.xmat[body].reshape(3, 3)
    with np.errstate(invalid="ignore"):
        return np.all(np.abs(local) <= cell.model.geom_size[cell.box_geoms[0]] + 1e-3, axis=-1)


@pytest.mark.parametrize("size,yaw,offset", _cases())
def test_station_sees_the_whole_box_and_measures_it(station, size, yaw, offset):
    cell, renderer = station
    _hold(cell, size, yaw, offset)
    cam = cell.config.cameras.station
    frame = renderer.render(cell.data, "station", cam.width, cam.height)
    on_box = _box_pixels(frame, cell)
    rows, cols = np.nonzero(on_box)
    assert rows.size > 0
    border = min(rows.min(), cols.min(), cam.height - 1 - rows.max(), cam.width - 1 - cols.max())
    assert border >= MARGIN_PX, f"box pixels {border} px from the image border"
    tcp, rot = cell.tcp_pose()
    m = measure_box(frame, Pose(rot, tcp))
    assert m.ok, m.reason
    true = (max(size[:2]), min(size[:2]), size[2])
    assert np.allclose((m.length, m.width, m.height), true, atol=0.002), (m.length, m.width, m.height)
