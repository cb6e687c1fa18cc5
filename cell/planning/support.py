"""Whether a planned box will stand on what the heightmap measured.

The policy's stability rule (SPEC §2: more than half the footprint at the resting height,
or the centre over the support's hull) is the paper's grid abstraction, with no margin.
The measured heightmap is conservative for collisions: a box edge's cell reads high
(calibration shifts it, a cell takes the highest surface over any part of it), so the
support it shows reaches up to a cell past the real edge. Plans whose centre of mass sat
on that edge toppled. The cell therefore checks the chosen placement before it moves:
on the heightmap eroded by `erosion_cells` (a plateau's rim cells do not carry), the
footprint centre must lie at least `margin_cells` inside the hull of the supporting cells'
centres.
"""

from __future__ import annotations

import cv2
import numpy as np

from policy.observation import Placement


def support_map(heightmap: np.ndarray, erosion_cells: int) -> np.ndarray:
    """The heights a box can rest on: each cell the lowest of its (2e+1)^2 neighbourhood."""
    if erosion_cells <= 0:
        return np.asarray(heightmap)
    k = np.ones((2 * erosion_cells + 1,) * 2, np.uint8)
    return cv2.erode(np.asarray(heightmap, np.float32), k, borderType=cv2.BORDER_REPLICATE)


def stands(support: np.ndarray, p: Placement, margin_cells: float, tolerance_cells: int = 0,
           box_cells: tuple[float, float] | None = None, centre: tuple[float, float] | None = None) -> bool:
    """Whether the footprint centre lies `margin_cells` inside the hull of the cells under
    the box that reach within `tolerance_cells` of the resting height `p.z` in `support` (a
    noisy heightmap reads flat surfaces a cell high in patches); the floor always carries.
    `box_cells`: the box's own footprint (l, w) in cells inside the planned one (which the
    buffer widens), at `centre` (grid cells; default the plan's centre): cells in the buffer
    ring do not carry it; default the whole plan."""
    if p.z == 0:
        return True
    l, w = box_cells or (p.l, p.w)
    centre = centre or (p.x + p.l / 2.0, p.y + p.w / 2.0)
    cx = p.x + np.arange(p.l) + 0.5  # cell centres along each axis
    cy = p.y + np.arange(p.w) + 0.5
    under = (np.abs(cx - centre[0]) <= l / 2.0)[:, None] & (np.abs(cy - centre[1]) <= w / 2.0)[None, :]
    xs, ys = np.nonzero(under & (support[p.x:p.x + p.l, p.y:p.y + p.w] >= p.z - tolerance_cells))
    if xs.size < 3:
        return False
    centres = np.stack([p.x + xs + 0.5, p.y + ys + 0.5], axis=1).astype(np.float32)
    hull = cv2.convexHull(centres)
    if cv2.contourArea(hull) <= 0.0:  # one row of cells: a ridge carries nothing with a margin
        return False
    return cv2.pointPolygonTest(hull, centre, True) >= margin_cells
