"""Ground truth of the packing bin from the simulator's true box poses: what every
measured or planned quantity of an episode is judged against.

- `true_heightmap`: per grid cell, the highest true box surface over any part of the
  cell's square (perception's rule), in metres above the bin floor. Exact: each box's
  footprint is the convex hull of its 8 corners projected on the floor, tested against
  each cell square with the separating-axis theorem (touching edges do not count; with
  `touch=SLIVER_M`, the truth under-reads are judged against, nor do 2 mm slivers).
- `fully_inside`: every corner of the box within the bin's inner walls, floor and rim.
- `true_utilization`: volume of the boxes fully inside / the bin's inner volume.
"""

from __future__ import annotations

import cv2
import mujoco
import numpy as np

from cell.scene.bins import BinFrame
from cell.scene.truth import TrueBox
from policy.observation import build_observation

TOUCH_M = 1e-4  # overlaps thinner than this (an edge on a cell boundary) do not count
# judging under-reads: a box edge reaching less than this into a cell's square is a sliver
# the cameras see the floor beside (with TOUCH_M, 23 % of items read an under-read of a whole
# box height from such cells), not a surface a box would be put into
SLIVER_M = 2e-3
INSIDE_TOL_M = 1e-3  # corners may touch a wall within this


def box_corners(box: TrueBox) -> np.ndarray:
    """(8, 3) world corners of a box."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, box.quat)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    return box.pos + (signs * box.size / 2) @ rot.reshape(3, 3).T


def _cells_under(hull: np.ndarray, cell: float, shape: tuple[int, int], touch: float = TOUCH_M) -> tuple[slice, slice, np.ndarray]:
    """Cells (within a bounding window) whose squares overlap the convex polygon `hull` (k, 2)
    by more than `touch` along every separating axis."""
    lo = np.clip(np.floor(hull.min(axis=0) / cell).astype(int), 0, shape)
    hi = np.clip(np.ceil(hull.max(axis=0) / cell).astype(int), 0, shape)
    win = (slice(lo[0], hi[0]), slice(lo[1], hi[1]))
    cx = (np.arange(lo[0], hi[0]) + 0.5) * cell
    cy = (np.arange(lo[1], hi[1]) + 0.5) * cell
    centres = np.stack(np.meshgrid(cx, cy, indexing="ij"), axis=-1)
    edges = np.roll(hull, -1, axis=0) - hull
    normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
    normals = normals[np.linalg.norm(normals, axis=1) > 1e-12]
    axes = np.concatenate([np.eye(2), normals / np.linalg.norm(normals, axis=1, keepdims=True)])
    overlap = np.ones(centres.shape[:2], bool)
    for a in axes:
        proj = hull @ a
        c = centres @ a
        half = 0.5 * cell * (abs(a[0]) + abs(a[1]))
        overlap &= (c + half > proj.min() + touch) & (c - half < proj.max() - touch)
    return win[0], win[1], overlap


def true_heightmap(boxes: list[TrueBox], frame: BinFrame, touch: float = TOUCH_M) -> np.ndarray:
    """(L, W) metres: the highest true surface over each cell of the packing-bin grid (of the
    boxes reaching more than `touch` into the cell's square)."""
    L, W, _ = frame.grid
    heights = np.zeros((L, W))
    for box in boxes:
        if box.location != "packing":
            continue
        corners = box_corners(box) - frame.origin
        hull = cv2.convexHull(corners[:, :2].astype(np.float32)).reshape(-1, 2).astype(float)
        sx, sy, under = _cells_under(hull, frame.cell, (L, W), touch)
        window = heights[sx, sy]
        window[under] = np.maximum(window[under], corners[:, 2].max())
    return heights


def fully_inside(box: TrueBox, frame: BinFrame) -> bool:
    local = box_corners(box) - frame.origin
    return bool(np.all(local >= -INSIDE_TOL_M) and np.all(local <= frame.inner_size + INSIDE_TOL_M))


def true_utilization(boxes: list[TrueBox], frame: BinFrame) -> float:
    inside = sum(float(np.prod(b.size)) for b in boxes if b.location == "packing" and fully_inside(b, frame))
    return inside / float(np.prod(frame.inner_size))


def fits_on_truth(heights: np.ndarray, frame: BinFrame, cells: tuple[int, int, int]) -> bool:
    """Whether an item of `cells` (l, w, h) has a feasible placement by the policy's rule
    (resting height, stability, the bin's limits, over the Placement Generator's spaces) on
    the true surface `heights` (m per cell, `true_heightmap`), rounded up to whole cells as
    the planner's map is: judging a `no_fit` end."""
    grid = np.ceil(heights / frame.cell - 1e-6).astype(np.int32)
    return bool(build_observation(grid, frame.grid, cells).action_mask.any())
