"""Would the tool, lowered onto a tilted face, meet what the camera saw? A face tilted t is
approached along its normal, so the tool's tube leans with it: 25 cm of tube lean 14 cm
sideways at t = 33 deg, over the pile beside the face. The pick's checks look only around
the cup (nothing higher over the cup's head); the tube swept a box off a tower and over the
wall on seed 27 of the 2026-12-23 run. So: points filling the tube's volume (widened by
`margin_m`) at the pick pose, and the pile as seen from above, the highest seen point in
each raster cell (what a box's top is seen at, the box fills below); a tube point under
the surface seen is inside something. The face itself lies below the tube by the tube's
distance from the cup."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.camera import DepthFrame
from perception.heightmap import BinGrid
from perception.picking import bin_points, raster_cells
from policy.bounds import check_fields, within


@dataclass(frozen=True)
class ToolPathConfig:
    check: bool = True
    margin_m: float = within(0.01, "[0, 0.1]")  # kept between the tube and what was seen (depth noise, tracking)
    min_points: int = within(3, "[1, 10000]")  # tube points inside something, beyond a noise spike
    cell_m: float = within(0.005, "[0.001, 0.05]")  # the raster of seen heights
    step_m: float = within(0.01, "[0.002, 0.05]")  # spacing of the tube's points along its axis

    def __post_init__(self) -> None:
        check_fields(self, "perception.tool_path")


@dataclass(frozen=True)
class Tube:
    """The tool's tube along its axis: radius, and where it starts and ends measured from
    the cup's face (m)."""

    radius: float
    near: float
    far: float


class SeenSurface:
    """The highest point seen in each raster cell of the bin (bin frame), NaN where none."""

    def __init__(self, frame: DepthFrame, grid: BinGrid, cell: float):
        local = bin_points(frame, grid)[1]
        self.grid, self.cell = grid, cell
        self.shape = tuple(int(v) for v in np.ceil(np.asarray(grid.inner_size[:2]) / cell))
        ij, ok = raster_cells(local[:, :2], np.zeros(2), self.shape, cell)
        top = np.full(self.shape[0] * self.shape[1], -np.inf)
        np.maximum.at(top, np.ravel_multi_index((ij[ok, 0], ij[ok, 1]), self.shape), local[ok, 2])
        self.top = np.where(np.isfinite(top), top, np.nan).reshape(self.shape)

    def covers(self, points: np.ndarray) -> np.ndarray:
        """Which `points` (N, 3, bin frame) lie under the surface seen (False off the raster
        or where nothing was seen)."""
        ij, ok = raster_cells(points[:, :2], np.zeros(2), self.shape, self.cell)
        under = np.zeros(len(points), dtype=bool)
        with np.errstate(invalid="ignore"):
            under[ok] = self.top[ij[ok, 0], ij[ok, 1]] > points[ok, 2]
        return under


def tube_points(cup: np.ndarray, axis: np.ndarray, tube: Tube, margin: float, step: float) -> np.ndarray:
    """(N, 3) points filling the tube, widened by `margin`, with its cup face at `cup` and its
    axis `axis` (unit, from the cup towards the flange), in the frame of both."""
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    side = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    other = np.cross(axis, side)
    r = tube.radius + margin
    angles = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    disk = np.concatenate([[[0.0, 0.0]], *[f * r * np.stack([np.cos(angles), np.sin(angles)], 1) for f in (0.5, 1.0)]])
    along = np.arange(tube.near, tube.far + 1e-9, step)
    offsets = disk[:, 0, None] * side + disk[:, 1, None] * other  # (K, 3)
    return (np.asarray(cup, dtype=float) + along[:, None, None] * axis + offsets[None]).reshape(-1, 3)


def tube_meets(surface: SeenSurface, cup_world: np.ndarray, axis_world: np.ndarray, tube: Tube,
               cfg: ToolPathConfig = ToolPathConfig()) -> int:
    """How many of the tube's points (`tube_points`, the cup at `cup_world`, the tool axis
    `axis_world` from the cup up) lie under the surface seen; `min_points` or more: the tube
    would meet something there."""
    R, t = surface.grid.pose.R, surface.grid.pose.t
    pts = tube_points((np.asarray(cup_world) - t) @ R, np.asarray(axis_world) @ R, tube, cfg.margin_m, cfg.step_m)
    return int(surface.covers(pts).sum())
