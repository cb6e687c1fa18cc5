"""Small MuJoCo scenes with known box poses, and their ground truth, for perception.

Tests and the error report render these with `cell.cameras` and compare what
perception measures with the poses MuJoCo reports (data.geom_xpos / geom_xmat), so
perception is checked against the simulator, independently of the full cell scene.
Boxes are static geoms: the truth is exact, nothing drifts while a frame renders.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from perception.camera import Pose
from perception.heightmap import BinGrid

WIDTH, HEIGHT = 640, 480


@dataclass(frozen=True)
class SceneBox:
    """An upright box: centre (world), yaw about z (rad), half sizes (m)."""

    center: np.ndarray
    yaw: float
    half: np.ndarray

    @property
    def top(self) -> float:
        return float(self.center[2] + self.half[2])


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def mat_to_quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, dtype=np.float64).reshape(9))
    return q


def look_at_gl(pos: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """MuJoCo camera rotation (columns x right, y up, z backwards) looking at `target`."""
    back = np.asarray(pos, float) - np.asarray(target, float)
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    return np.column_stack([right, np.cross(back, right), back])


def _fmt(a) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.ravel(a))


def _box_geoms(boxes: list[SceneBox]) -> str:
    return "\n".join(
        f'<geom name="box{i}" type="box" size="{_fmt(b.half)}" pos="{_fmt(b.center)}" '
        f'quat="{_fmt(mat_to_quat(yaw_matrix(b.yaw)))}" rgba="0.75 0.6 0.4 1"/>'
        for i, b in enumerate(boxes)
    )


def _scene(body: str, extent: float = 2.0) -> str:
    return f"""
<mujoco>
  <statistic extent="{extent}" center="0 0 0.5"/>
  <visual><global offwidth="{WIDTH}" offheight="{HEIGHT}"/><map znear="0.01" zfar="20"/>
    <quality offsamples="0"/></visual>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    {body}
  </worldbody>
</mujoco>"""


# ---------------------------------------------------------------- bins -------------


@dataclass(frozen=True)
class BinScene:
    xml: str
    grid: BinGrid
    boxes: list[SceneBox]
    camera: str = "overhead"


def bin_walls(grid: BinGrid, wall: float = 0.01) -> str:
    """Bin floor and four walls around the inner volume of `grid` (world frame)."""
    L, W, H = grid.inner_size
    parts = [((L / 2, W / 2, -wall / 2), (L / 2 + wall, W / 2 + wall, wall / 2))]
    parts += [((-wall / 2, W / 2, H / 2), (wall / 2, W / 2 + wall, H / 2)),
              ((L + wall / 2, W / 2, H / 2), (wall / 2, W / 2 + wall, H / 2)),
              ((L / 2, -wall / 2, H / 2), (L / 2, wall / 2, H / 2)),
              ((L / 2, W + wall / 2, H / 2), (L / 2, wall / 2, H / 2))]
    quat = mat_to_quat(grid.pose.R)
    return "\n".join(
        f'<geom type="box" size="{_fmt(s)}" pos="{_fmt(grid.pose.apply(np.array(c)))}" '
        f'quat="{_fmt(quat)}" rgba="0.3 0.4 0.5 1"/>'
        for c, s in parts
    )


def footprint_overlap(centers: np.ndarray, yaw: float, half_xy: np.ndarray, grid_xy: tuple, cell: float,
                      eps: float = 0.0) -> np.ndarray:
    """(L, W) bool: cells whose square overlaps the rotated rectangle with positive area.

    Separating-axis test on the cell axes and the rectangle axes; `eps` grows (>0) or
    shrinks (<0) the rectangle, for judging cells an edge barely touches."""
    L, W = grid_xy
    cx = (np.arange(L) + 0.5) * cell
    cy = (np.arange(W) + 0.5) * cell
    dx = centers[0] - cx[:, None]
    dy = centers[1] - cy[None, :]
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    hx, hy = half_xy[0] + eps, half_xy[1] + eps
    half_cell = cell / 2
    ex = c * hx + s * hy
    ey = s * hx + c * hy
    a = np.cos(yaw) * dx + np.sin(yaw) * dy
    b = -np.sin(yaw) * dx + np.cos(yaw) * dy
    cell_ext = (c + s) * half_cell
    return ((np.abs(dx) < half_cell + ex) & (np.abs(dy) < half_cell + ey)
            & (np.abs(a) < hx + cell_ext) & (np.abs(b) < hy + cell_ext))


def true_heights(boxes_bin: list[SceneBox], grid: BinGrid, eps: float = 0.0) -> np.ndarray:
    """Ground truth (L, W) heights (m): highest box top over any part of each cell."""
    L, W, _ = grid.shape
    h = np.zeros((L, W))
    for b in boxes_bin:
        cover = footprint_overlap(b.center, b.yaw, b.half[:2], (L, W), grid.cell, eps)
        h = np.where(cover, np.maximum(h, b.top), h)
    return h


def boxes_from_sim(model: mujoco.MjModel, data: mujoco.MjData, frame: Pose | None = None) -> list[SceneBox]:
    """The boxes as MuJoCo has them now (optionally expressed in `frame`)."""
    inv = frame.inverse() if frame is not None else Pose()
    out = []
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if not name.startswith("box"):
            continue
        R = inv.R @ data.geom_xmat[g].reshape(3, 3)
        if R[2, 2] < 1 - 1e-9:
            raise ValueError(f"{name} is not upright; the truth rule here needs upright boxes")
        out.append(SceneBox(inv.apply(data.geom_xpos[g]), float(np.arctan2(R[1, 0], R[0, 0])),
                            model.geom_size[g].copy()))
    return out


def random_bin_boxes(rng: np.random.Generator, grid: BinGrid, n: int, wall_gap: float = 0.002,
                     edge_range=(0.05, 0.16), existing: tuple[SceneBox, ...] = ()) -> list[SceneBox]:
    """`n` upright boxes (bin frame) at random yaws, each resting on what is below it
    (`existing` boxes included, and returned first)."""
    L, W, H = grid.inner_size
    boxes: list[SceneBox] = list(existing)
    for _ in range(200 * n):
        if len(boxes) == n + len(existing):
            break
        half = rng.uniform(*edge_range, size=3) / 2
        half[2] = min(half[2], 0.06)
        yaw = float(rng.uniform(-np.pi / 2, np.pi / 2))
        R = yaw_matrix(yaw)[:2, :2]
        corners = np.array([[sx * half[0], sy * half[1]] for sx in (-1, 1) for sy in (-1, 1)]) @ R.T
        lo = -corners.min(axis=0) + wall_gap
        hi = np.array([L, W]) - corners.max(axis=0) - wall_gap
        if np.any(hi <= lo):
            continue
        xy = rng.uniform(lo, hi)
        base = max([b.top for b in boxes if _rects_overlap(b, xy, yaw, half)] + [0.0])
        if base + 2 * half[2] > H:
            continue
        box = SceneBox(np.array([xy[0], xy[1], base + half[2]]), yaw, half)
        boxes.append(box)
    return boxes


def _rects_overlap(b: SceneBox, xy: np.ndarray, yaw: float, half: np.ndarray) -> bool:
    """Separating-axis test of two rotated rectangles in the plane."""
    rects = [(b.center[:2], b.yaw, b.half[:2]), (np.asarray(xy), yaw, half[:2])]
    d = rects[1][0] - rects[0][0]
    for _, ang, _ in rects:
        for axis in (np.array([np.cos(ang), np.sin(ang)]), np.array([-np.sin(ang), np.cos(ang)])):
            reach = sum(abs(np.cos(a) * axis[0] + np.sin(a) * axis[1]) * h[0]
                        + abs(-np.sin(a) * axis[0] + np.cos(a) * axis[1]) * h[1] for _, a, h in rects)
            if abs(d @ axis) >= reach:
                return False
    return True


def bin_scene(grid: BinGrid, boxes_bin: list[SceneBox], cam_height: float = 0.85, fovy: float = 35.0,
              cameras: dict[str, tuple[float, float]] | None = None) -> BinScene:
    """Bin with the boxes and overhead cameras `name: (dx, dy)` (bin frame offsets from
    above the centre, default one camera "overhead" right above it). A camera looks
    at the bin centre, image x along the bin's x."""
    L, W, _ = grid.inner_size
    center = np.array([L / 2, W / 2, 0.0])
    world_boxes = [SceneBox(grid.pose.apply(b.center), b.yaw + _yaw_of(grid.pose.R), b.half) for b in boxes_bin]
    body = bin_walls(grid) + "\n" + _box_geoms(world_boxes)
    for name, (dx, dy) in (cameras or {"overhead": (0.0, 0.0)}).items():
        pos_bin = center + np.array([dx, dy, cam_height])
        R = grid.pose.R @ look_at_gl(pos_bin, center, np.array([0.0, 1.0, 0.0]))
        body += (f'\n<camera name="{name}" pos="{_fmt(grid.pose.apply(pos_bin))}" '
                 f'quat="{_fmt(mat_to_quat(R))}" fovy="{fovy}"/>')
    return BinScene(_scene(body), grid, world_boxes)


def _yaw_of(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def default_grid(yaw: float = 0.0, origin=(0.3, -0.2, 0.05)) -> BinGrid:
    return BinGrid(Pose(yaw_matrix(yaw), np.asarray(origin, float)))


# ---------------------------------------------------------- measurement ------------


@dataclass(frozen=True)
class StationScene:
    """A box held under a suction cup above an up-looking camera."""

    xml: str
    box: SceneBox  # world
    tcp: Pose  # cup frame: origin on the box's top face, z pointing down into the box
    camera: str = "station"


def station_scene(half: np.ndarray, box_yaw: float, offset_xy=(0.0, 0.0), tcp_yaw: float = 0.0,
                  tcp_pos=(0.0, 0.0, 0.6), cam_pos=(0.0, 0.0, 0.1), fovy: float = 50.0,
                  cup_radius: float = 0.02) -> StationScene:
    """Box hanging from the cup at `offset_xy` (cup frame) and yaw `box_yaw` relative to it."""
    tcp_R = yaw_matrix(tcp_yaw) @ np.diag([1.0, -1.0, -1.0])  # z down, x along the tool yaw
    tcp = Pose(tcp_R, np.asarray(tcp_pos, float))
    center = tcp.apply(np.array([offset_xy[0], offset_xy[1], half[2]]))
    # the cup frame's x is at +tcp_yaw in world; its y is flipped, so a yaw measured in the
    # cup frame is the opposite of the world yaw relative to the cup
    box = SceneBox(center, tcp_yaw - box_yaw, np.asarray(half, float))
    tool = (f'<geom type="cylinder" size="{cup_radius} 0.01" pos="{_fmt(tcp.apply(np.array([0, 0, -0.01])))}" '
            f'rgba="0.2 0.2 0.2 1"/>'
            f'<geom type="cylinder" size="0.03 0.1" pos="{_fmt(tcp.apply(np.array([0, 0, -0.12])))}" '
            f'rgba="0.5 0.5 0.5 1"/>')
    cam_R = np.diag([1.0, -1.0, -1.0])  # MuJoCo camera looking up (+z world)
    body = (_box_geoms([box]) + tool
            + f'<camera name="station" pos="{_fmt(cam_pos)}" quat="{_fmt(mat_to_quat(cam_R))}" fovy="{fovy}"/>')
    return StationScene(_scene(body), box, tcp)
