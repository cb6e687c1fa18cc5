"""Did anything come along with the box in the cup? A look down into the source bin after the
lift, compared with the look the pick was chosen on.

A box lying across the picked one, or leaning between it and a wall, rises with it and is
shaken off over the rim on the way to the station (seeds 13 and 21 of the 2026-12-23 run).
From above, before the pick, such a box looks like a taller neighbour; once the picked box
is lifted it is the one surface outside the cup's box that stands higher than it did, and
higher than the picked face stood (a neighbour that tips into the gap the box left raises
cells over the gap too, but not over the pile). So: both frames as mean heights on a raster
over the bin (and a band beyond its walls, where a box dragged onto the rim shows); a patch
of cells outside the held box's region that rose by more than `rise_m` to over the picked
face's old top, or one that stands above the cup inside that region, came along. The robot's
own pixels are missing in the second frame (its self-filter: it knows its joints and its
model); the held box's region is the picked face's points widened by `margin_m`, by the side
a tilted box shows from above, and by how far turning a tilted face upright moves its rim. Cells seen in only one of the frames say
nothing. Both frames carry the same calibration error, so their difference does not.
The arm hides the far side of the cup from the camera over the lift; a face picked with
something higher against it is looked at again with the box held where the arm's shadow
falls away from that side, the held region moved with the cup.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from perception.camera import DepthFrame
from perception.heightmap import BinGrid
from perception.picking import TopFace, bin_points, raster_cells, raster_mask
from policy.bounds import check_fields, within


@dataclass(frozen=True)
class CarryConfig:
    # a surface that rose this much since the pick's look came along: the lift raised the box
    # by its longest edge and more, a neighbour that only tipped as its support left rose less
    rise_m: float = within(0.05, "(0, 0.5]")
    min_cells: int = within(30, "[1, 100000]")  # ... over a patch of this many raster cells (what rose with a lift: 44-296; artefacts at the robot's silhouette and the bin's corners: 12-26)
    cell_m: float = within(0.005, "[0.001, 0.05]")  # the raster's cell
    margin_m: float = within(0.03, "[0, 0.2]")  # around the picked face: the held box's own sides and rim
    beyond_walls_m: float = within(0.05, "[0, 0.5]")  # the raster reaches this far past the bin's inner walls
    self_padding_px: int = within(4, "[0, 50]")  # the robot's silhouette widened by this (its self-filter's padding)
    # a box picked with something higher against its face is looked at again from where the
    # arm hides least of that side: the arm's shadow in the overhead frame falls away from the
    # camera's nadir, so the cup is held `again_offset_m` from the nadir away from that side (at
    # the transfer height). The first look, straight over the pick, had the tool and the wrist
    # hide a box lying across the far side (seed 21 of the 2026-12-23 run)
    look_again: bool = True
    again_offset_m: float = within(0.12, "[0, 0.5]")

    def __post_init__(self) -> None:
        check_fields(self, "perception.carry")


@dataclass(frozen=True)
class CarryCheck:
    ok: bool  # nothing came along
    cells: int  # raster cells that rose (or stand over the cup)
    reason: str = ""


def _mean_heights(frame: DepthFrame, grid: BinGrid, lo: np.ndarray, shape: tuple[int, int], cell: float) -> np.ndarray:
    """(shape) mean height above the bin floor of the frame's points in each raster cell; NaN
    where none."""
    local = bin_points(frame, grid)[1]
    ij, ok = raster_cells(local[:, :2], lo, shape, cell)
    flat = np.ravel_multi_index((ij[ok, 0], ij[ok, 1]), shape)
    total = np.bincount(flat, weights=local[ok, 2], minlength=shape[0] * shape[1])
    count = np.bincount(flat, minlength=shape[0] * shape[1])
    with np.errstate(invalid="ignore", divide="ignore"):
        return (total / count).reshape(shape)


def held_region(face: TopFace, lo: np.ndarray, shape: tuple[int, int], cell: float, margin: float,
                max_edge: float, moved: np.ndarray = np.zeros(2)) -> np.ndarray:
    """(shape) bool: the raster cells the held box may show in, moved `moved` (m, bin frame)
    sideways since it was picked: those within `margin` of the face's points, plus what a
    tilted box adds seen from above: its side (as tall as `max_edge`, the catalog's longest,
    at most: its height is measured only at the station), and its face turned upright (a face
    tilted t is cos t of its size seen from above)."""
    tilt = np.radians(face.tilt_deg)
    reach = margin + max_edge * np.sin(tilt) + max(face.length, face.width) * (1.0 / np.cos(tilt) - 1.0)
    away = cv2.distanceTransform(1 - raster_mask(face.points[:, :2] + moved, lo, shape, cell), cv2.DIST_L2, 5) * cell
    return away <= reach


def came_along(before: DepthFrame, after: DepthFrame, grid: BinGrid, face: TopFace, cup_z: float,
               max_edge: float, cfg: CarryConfig = CarryConfig(), moved: np.ndarray = np.zeros(2)) -> CarryCheck:
    """Compare the source bin seen before the pick (`before`) with the look after the lift
    (`after`, the robot's own pixels missing); `face` is the picked face (bin frame), `cup_z`
    the cup's height above the bin floor now (from the joints), `max_edge` the longest box
    edge the cell expects, `moved` how far the cup has carried the box sideways since the
    look over the lift (m, bin frame x and y, from the joints: a second look from elsewhere)."""
    cell, pad = cfg.cell_m, cfg.beyond_walls_m
    lo = np.array([-pad, -pad])
    shape = tuple(int(v) for v in np.ceil((np.asarray(grid.inner_size[:2]) + 2 * pad) / cell))
    was, now = _mean_heights(before, grid, lo, shape, cell), _mean_heights(after, grid, lo, shape, cell)
    seen = np.isfinite(was) & np.isfinite(now)
    held = held_region(face, lo, shape, cell, cfg.margin_m, max_edge, np.asarray(moved, dtype=float)[:2])
    # a neighbour that tips or slides into the gap the box left also raises cells there (over
    # what was the gap), but no higher than the pile stood: what came along stands over the
    # picked face's old top
    above_face = float(face.points[:, 2].max()) + cfg.rise_m
    with np.errstate(invalid="ignore"):
        rose = seen & ~held & (now - was > cfg.rise_m) & (now > above_face)
        over_cup = held & np.isfinite(now) & (now > cup_z + cfg.rise_m)
    blob, cells = _largest_patch(rose | over_cup)
    if cells < cfg.min_cells:
        return CarryCheck(True, cells)
    where = np.argwhere(blob).mean(axis=0) * cell + lo
    return CarryCheck(False, cells, f"something rose with it ({cells} cells of {1000 * cell:.0f} mm around "
                                    f"{np.round(1000 * where).astype(int).tolist()} mm in the bin)")


def _largest_patch(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """The largest connected patch of `mask` after an opening (3 x 3 cells), and its size: a
    surface that rose is a patch, a step edge's cells that a few pixels more or less on
    either side moved are scattered cells and thin lines."""
    opened = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    if n <= 1:
        return np.zeros_like(mask), 0
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return labels == k, int(stats[k, cv2.CC_STAT_AREA])
