"""Several views of the packing bin fused into one conservative height per cell.

A view says one of three things about a cell (`ViewEvidence`):
- seen: it has points on the cell's surface and no part of the cell lies in its shadow
  (no ray extended past an occluding edge crosses the cell higher than those points,
  beyond the rounding margin): its highest point is the cell's height;
- bounded: some or all of the cell is hidden; the highest extended ray over the cell
  (or its points, if higher) bounds the height from above, never below the truth;
- unknown: neither points nor rays (missing pixels, the masked wall band).

Fused: a cell some view sees takes the readings of the views that see it: midway
between the lowest and the highest where they agree within twice the rounding margin
(each is the highest of its noisy points on the same surface; the highest of all
would add up every view's upward noise, 2-3 mm next to a side camera's missing
pixels, and midway is never more than the margin below any of them), the highest
where they do not (a box edge within a view's calibration offset of the cell's edge,
in one view and not the other: the higher reading is the safe one). Any other cell
takes the lowest bound of all views, raised to the points the views saw in it, read as on a
seen cell (midway where they agree: the highest of one view's noisy floor points beside a box's
foot read 3-4 mm, a cell up, in a gap the planner needed).
A view that does not see a cell never overrides one that does: its points there may
be another surface's edge shifted by its own sideways calibration error (a few mm
between cameras after the rim levelling), and its bound is only as tight as its
shadow. Each reading is safe in its own view's frame, so the fused one is never lower
than the truth beyond the views' offsets (at cell edges) and the rounding margin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np


@dataclass(frozen=True)
class ViewEvidence:
    """One view's per-cell evidence on the bin grid (bin frame, metres above the floor)."""

    measured: np.ndarray  # (L, W) highest top-surface point in the cell; -inf: no point
    shadow: np.ndarray  # (L, W) highest extended occlusion ray over the cell; -inf: none
    coverage: float  # fraction of cells with points
    noise_m: float  # depth noise (std) on the rim; 0 when the rim was not fitted
    noisy: bool = False  # floor noise past `HeightmapConfig.multi_median_sigma_m`: cells may read a cell high
    # the same view without its points within `memory_sliver_m` of a cell's sides, where asked
    # (`perception.bin_map.remembered_edges`)
    edge_free: ViewEvidence | None = None

    @property
    def bound(self) -> np.ndarray:
        """Upper bound on the cell's height (-inf: unknown)."""
        return np.maximum(self.measured, self.shadow)

    def sees(self, margin: float) -> np.ndarray:
        """Cells with points and no shadow higher than them by more than `margin`."""
        return np.isfinite(self.measured) & (self.shadow <= self.measured + margin)


@dataclass(frozen=True)
class FusedHeights:
    heights: np.ndarray  # (L, W) fused conservative height; NaN where nothing explains the cell
    observed: np.ndarray  # (L, W) some view has points in the cell
    seen: np.ndarray  # (L, W) some view sees the cell (the complement is occluded)
    points: np.ndarray  # (L, W) the views' points in the cell read as on a seen one (midway where they agree); -inf: none
    tolerance: float  # readings this close are one surface seen through the views' noise


UNKNOWN_BELOW = -1e30  # m: a filled height this low is none
AGREE_NOISE = 2.0  # views agree on a cell within this many of the noisiest view's rim depth noise


def fill_unseen(heights: np.ndarray, known: np.ndarray, iterations: int) -> np.ndarray:
    """Unknown cells take the highest known 8-neighbour, repeatedly; NaN where none is
    within `iterations` cells."""
    h = np.where(known, heights, -np.inf).astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(iterations):
        h = np.where(np.isfinite(h), h, cv2.dilate(h, kernel))
    # the dilation turns -inf into float32's lowest at the image border: unknown all the same
    return np.where(h > UNKNOWN_BELOW, h, np.nan).astype(np.float64)


def _read(highest: np.ndarray, lowest: np.ndarray, tolerance: float) -> np.ndarray:
    """Several views' readings of a cell: midway where they agree within `tolerance`, the
    highest where they do not (or where no view has one: -inf)."""
    with np.errstate(invalid="ignore"):
        agree = np.isfinite(highest) & (highest - lowest <= tolerance)
        return np.where(agree, (highest + lowest) / 2.0, highest)


def fuse_views(views: Sequence[ViewEvidence], margin: float, fill_iterations: int) -> FusedHeights:
    """Cell-wise fusion (module docstring); `margin` is the rounding margin: a shadow that
    much above a cell's points does not make it hidden, and readings twice that close agree.
    A cell without points or rays in a view (its masked wall band, missing pixels) takes
    that view's seen neighbours' heights there, up to `fill_iterations` cells away; a cell
    without points in any view is also at least as high as its fused neighbours."""
    bounds = np.array([v.bound for v in views])
    sees = np.array([v.sees(margin) for v in views])
    highest_seen = np.max(np.where(sees, bounds, -np.inf), axis=0)
    lowest_seen = np.min(np.where(sees, bounds, np.inf), axis=0)
    # readings of one surface differ by the views' noise, under `high` by more than twice the margin
    tolerance = max(2.0 * margin, AGREE_NOISE * max(v.noise_m for v in views))
    seen_height = _read(highest_seen, lowest_seen, tolerance)
    filled = [np.where(np.isfinite(b), b, fill_unseen(b, np.isfinite(v.measured), fill_iterations))
              for v, b in zip(views, bounds)]
    with np.errstate(invalid="ignore"):
        lowest_bound = np.nanmin(np.where(np.isnan(filled), np.inf, filled), axis=0)
    points = np.array([v.measured for v in views])
    highest_point = np.max(points, axis=0)
    lowest_point = np.min(np.where(np.isfinite(points), points, np.inf), axis=0)
    point_height = _read(highest_point, lowest_point, tolerance)  # the views' points on a hidden cell, as on a seen one
    hidden_height = np.maximum(lowest_bound, point_height)
    seen = sees.any(axis=0)
    heights = np.where(seen, seen_height, np.where(np.isfinite(hidden_height), hidden_height, np.nan))
    observed = np.isfinite(highest_point)
    near = fill_unseen(np.where(np.isnan(heights), -np.inf, heights), observed, fill_iterations)
    heights = np.where(observed, heights, np.fmax(heights, near))
    return FusedHeights(heights, observed, seen, point_height, tolerance)
