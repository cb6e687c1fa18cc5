"""Where a placed box settled, as a depth frame of the packing bin sees it.

The cell's calibration (`gopt-cell calibrate`) compares this with where it aimed the box.
The frame's points are referred to the bin's rim as the heightmap's are (its height and tilt,
`perception.rim`; sideways, `perception.rim_shift`) and further by the rim's own drawing
(`rim_registration`): a camera turned about its axis, or seen too near or too far by its
calibration, puts each wall's centre line at a slope or its opposite walls too far apart or
too close, where a shift alone leaves 0.5-1 mm over the bin (`high`'s 0.3 deg turn at 0.2 m).
The box's top is the connected patch of seen points at its top's height around the target;
its yaw is the minimum-area rectangle's around them, and its centre the middle between a low
and a high percentile of the points along the rectangle's axes (the outermost noisy points do
not pull it). A top partly hidden, or another box of its height against it, gives the wrong
size: the caller compares it with the measured one.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from perception.camera import DepthFrame
from perception.fitting import min_area_rect, robust_sigma
from perception.heightmap import BinGrid, HeightmapConfig
from perception.measure import wrap_half_turn
from perception.rim import RimConfig, level_to_rim
from perception.rim_shift import RimShiftConfig, rim_shift
from perception.surface import stereo_noise_coefficient, surface_points

EDGE_PERCENTILE = 1.0  # the patch's extent along an axis: from this percentile of its points to 100 minus it
BAND_M = 0.003  # top points lie within this of the top's median height (or 3 robust sigmas of it)
CORE_M = 0.01  # the top's height is read within this of the target
MIN_PIECES = 10  # a wall's line needs this many pieces (`RimShiftConfig.piece_m` long each) on it, each ...
BAND_SLACK_M = 0.003  # ... and wider than the wall by more than this (the band's noisy edges)
PIECE_TOL_M = 0.0015  # a piece this far off its wall's line is something else against the wall
# larger turns and scales than a calibration makes are a misread rim (`high`: 0.3 deg per axis,
# 3 mm along a 1.5-1.8 m view, 0.2 %): left alone
MAX_TURN_RAD = 0.02
MAX_SCALE_ERROR = 0.01


@dataclass(frozen=True)
class PlacedView:
    """A placed box's top as seen (bin frame)."""

    center: np.ndarray  # (2,) m
    yaw: float  # rad, the long side's angle from the bin's x axis, in (-pi/2, pi/2]
    length: float  # m, the patch's extent along its long side (between the percentiles, scaled to the whole patch)
    width: float
    top: float  # m, median height
    points: int


def registered_points(frame: DepthFrame, grid: BinGrid, wall_m: float,
                      cfg: HeightmapConfig = HeightmapConfig()) -> np.ndarray:
    """(3, H, W) points of `frame` in the bin frame, registered on its rim (NaN where missing),
    median-filtered as the heightmap filters them (more passes on a noisy frame)."""
    cam_height = float(grid.pose.inverse().apply(frame.pose.t)[2])
    floor_sigma = stereo_noise_coefficient(frame.depth, row_step=16) * cam_height**2
    passes = 3 if cfg.median_px and floor_sigma > cfg.multi_median_sigma_m else 1
    xyz, steep, raw_z = surface_points(frame, grid.pose, cfg.median_px, cfg.steep_slope, cfg.median_max_change_m,
                                       passes)
    _, levelled, rim = level_to_rim(frame, grid.pose, grid.inner_size, xyz, steep, raw_z)
    if rim.points >= RimConfig().min_points:
        xyz = levelled
    rim_cfg = RimShiftConfig(wall_thickness_m=wall_m)
    turn, scale, shift = rim_registration(xyz, steep, grid.inner_size, rim_cfg)
    centre = np.array(grid.inner_size[:2]) / 2
    x, y = xyz[0] - centre[0] - np.nan_to_num(shift[0]), xyz[1] - centre[1] - np.nan_to_num(shift[1])
    c, s = np.cos(-turn), np.sin(-turn)
    xyz[0], xyz[1] = centre[0] + (c * x - s * y) / scale[0], centre[1] + (s * x + c * y) / scale[1]
    if not np.isfinite(shift).all():  # an axis with no wall line: the sideways registration's median
        rest = rim_shift(xyz, steep, grid.inner_size, rim_cfg)
        for axis in np.flatnonzero(~np.isfinite(shift)):
            xyz[axis] -= rest[axis]
    return xyz


def rim_registration(xyz: np.ndarray, steep: np.ndarray, inner_size: tuple[float, float, float],
                     cfg: RimShiftConfig) -> tuple[float, tuple[float, float], np.ndarray]:
    """The frame's turn about the vertical (rad, counter-clockwise), scale along x and y and
    shift (m) as its levelled rim shows them: seen = centre + turn(scale (true - centre)) + shift.

    Each wall's centre line is fitted through its pieces' median across-wall positions (the
    pieces of `perception.rim_shift`) where a piece's band is as wide as the wall (a box top
    near rim height against the wall widens it: `rim_shift`'s median of the pieces moved a
    frame 10 mm in y where three boxes 205 mm tall stood along the 210 mm wall, paper cell,
    `high`), refitted without the pieces off the line. A turned frame tilts
    the lines along the walls (those along x rise by the turn, those along y fall by it), a
    frame seen too near or too far moves opposite walls apart or together, and the middle of
    two opposite walls is the shift. The turn is the median of the walls' slopes (0 where no
    wall shows one); a scale is 1 and a shift NaN where an axis's walls are not both seen (one
    wall: its offset is the shift). A turn or scale larger than a calibration makes is a misread
    rim and left out."""
    L, W, H = inner_size
    c = cfg.wall_thickness_m / 2
    with np.errstate(invalid="ignore"):
        at_rim = np.flatnonzero(~steep & (np.abs(xyz[2] - H) < cfg.band_m))
    x, y = xyz[0].ravel()[at_rim], xyz[1].ravel()[at_rim]
    along_x = (x > cfg.corner_m) & (x < L - cfg.corner_m)
    along_y = (y > cfg.corner_m) & (y < W - cfg.corner_m)
    slopes, offsets = [], []
    # (points on the wall, across-wall coordinate, along-wall coordinate, its centre line, the
    # turn's sign on its slope, the middle of the wall along it)
    walls = ((along_y, x, y, -c, -1.0, W / 2), (along_y, x, y, L + c, -1.0, W / 2),
             (along_x, y, x, -c, 1.0, L / 2), (along_x, y, x, W + c, 1.0, L / 2))
    for on, across, along, centre, sign, middle in walls:
        near = on & (np.abs(across - centre) < cfg.window_m)
        piece = np.floor(along[near] / cfg.piece_m).astype(np.int64)
        a, b = across[near], along[near]
        rows = []
        for k in np.unique(piece):
            band = a[piece == k]
            # a piece whose band is wider than the wall has something else at rim height against it
            wide = np.ptp(np.percentile(band, [5, 95])) if len(band) else np.inf
            if len(band) >= cfg.min_points and wide < cfg.wall_thickness_m + BAND_SLACK_M:
                rows.append((np.median(b[piece == k]), np.median(band)))
        line = _wall_line(np.array(rows).reshape(-1, 2), middle)
        offsets.append(np.nan)
        if line is not None:
            slopes.append(sign * line[0])
            if abs(line[1] - centre) <= cfg.max_shift_m:
                offsets[-1] = line[1] - centre
    scale, shift = [1.0, 1.0], np.full(2, np.nan)
    for axis, (lo, hi, span) in enumerate(((offsets[0], offsets[1], L + 2 * c), (offsets[2], offsets[3], W + 2 * c))):
        if np.isfinite(lo) and np.isfinite(hi):
            s = 1.0 + (hi - lo) / span
            scale[axis] = s if abs(s - 1.0) <= MAX_SCALE_ERROR else 1.0
            shift[axis] = (lo + hi) / 2
        elif np.isfinite(lo) or np.isfinite(hi):
            shift[axis] = lo if np.isfinite(lo) else hi
    turn = float(np.median(slopes)) if slopes else 0.0
    return (turn if abs(turn) <= MAX_TURN_RAD else 0.0), (scale[0], scale[1]), shift


def _wall_line(rows: np.ndarray, middle: float) -> tuple[float, float] | None:
    """(slope, across-wall position at `middle`) of a line through a wall's pieces (along,
    across), refitted without the pieces off it, or None with too few pieces."""
    keep = np.ones(len(rows), dtype=bool)
    for _ in range(3):
        if keep.sum() < MIN_PIECES:
            return None
        slope, at = np.polyfit(rows[keep, 0] - middle, rows[keep, 1], 1)
        off = np.abs(rows[:, 1] - (at + slope * (rows[:, 0] - middle)))
        keep = off < max(PIECE_TOL_M, 3.0 * robust_sigma(off[keep]))
    return (float(slope), float(at)) if keep.sum() >= MIN_PIECES else None


def find_placed(xyz: np.ndarray, target: np.ndarray, top: float, reach: float) -> PlacedView | None:
    """The box whose top should be at height `top` around `target` (2,), within `reach` of it,
    in the registered points `xyz` (`registered_points`); None where nothing of that height is seen there."""
    x, y, z = xyz
    with np.errstate(invalid="ignore"):
        near = (np.abs(x - target[0]) < reach) & (np.abs(y - target[1]) < reach) & (np.abs(z - top) < 0.02)
        core = near & (np.hypot(x - target[0], y - target[1]) < CORE_M)
    if core.sum() < 10:
        return None
    level = float(np.median(z[core]))
    band = max(BAND_M, 3.0 * robust_sigma(z[core]))
    with np.errstate(invalid="ignore"):
        on = near & (np.abs(z - level) < band)
    n, labels = cv2.connectedComponents(on.astype(np.uint8), connectivity=4)
    ids = labels[core & on]
    if n < 2 or ids.size == 0:
        return None
    patch = labels == np.bincount(ids).argmax()
    pts = np.stack([x[patch], y[patch]], axis=1).astype(np.float64)
    if len(pts) < 50:
        return None
    _, e1, _ = min_area_rect(pts.astype(np.float32))
    yaw = wrap_half_turn(float(np.arctan2(e1[1], e1[0])))
    axes = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    local = pts @ axes.T
    lo, hi = np.percentile(local, [EDGE_PERCENTILE, 100.0 - EDGE_PERCENTILE], axis=0)
    centre = ((lo + hi) / 2) @ axes
    scale = 1.0 - 2.0 * EDGE_PERCENTILE / 100.0  # the percentiles of a uniform patch lie that far inside its edges
    return PlacedView(centre, yaw, float(hi[0] - lo[0]) / scale, float(hi[1] - lo[1]) / scale, level, int(len(pts)))
