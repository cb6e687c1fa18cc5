"""Per-frame bin registration in x and y from its rim: where the seen rim lies sideways.

Levelling on the rim (perception.rim) takes out the calibration's height and tilt error,
not its sideways one: a 3 mm / 0.3 deg calibration moves every point of a frame 1 m away
up to ~10 mm sideways, and on a face tilted 35 deg that puts a pick point 5 mm off the
face along its normal. The rim's top is a band of known width (the wall thickness) just
outside the inner footprint; both its edges are depth steps, so dropouts and mixed pixels
eat it alike from either side and the median position of its points across the band is
the wall's centre line. The shift of those centre lines from where the bin says they are
is the frame's sideways error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RimShiftConfig:
    wall_thickness_m: float = 0.008  # the bin's wall (its drawing), the rim band's width
    band_m: float = 0.006  # rim-top points lie within this of the rim height (after levelling)
    window_m: float = 0.025  # ... and within this of the wall's centre line
    corner_m: float = 0.03  # points this close to a corner are left out (two walls meet there)
    piece_m: float = 0.01  # each wall is cut into pieces this long along it ...
    min_points: int = 5  # ... with at least this many points each; a wall needs 5 such pieces
    # a band centred farther than this from the wall's drawing is not the wall (a box top at
    # rim height near a wall the camera does not see: 21 mm off in 3 of 100 report scenes);
    # calibration moves a frame 1-2 m away at most ~10 mm sideways under `high`
    max_shift_m: float = 0.015


def _wall_centre(across: np.ndarray, along: np.ndarray, cfg: RimShiftConfig) -> float:
    """Median over the wall's pieces of each piece's median across-wall position: a box top at
    rim height against the wall widens the band only where it stands."""
    piece = np.floor(along / cfg.piece_m).astype(np.int64)
    order = np.argsort(piece, kind="stable")
    piece, across = piece[order], across[order]
    starts = np.flatnonzero(np.r_[True, piece[1:] != piece[:-1]])
    ends = np.r_[starts[1:], len(piece)]
    centres = [np.median(across[a:b]) for a, b in zip(starts, ends) if b - a >= cfg.min_points]
    return float(np.median(centres)) if len(centres) >= 5 else np.nan


def rim_shift(xyz: np.ndarray, steep: np.ndarray, inner_size: tuple[float, float, float],
              cfg: RimShiftConfig = RimShiftConfig()) -> np.ndarray:
    """(dx, dy) by which the frame's levelled work-frame points (3, H, W) sit beside the
    true rim (inner bottom corner frame); 0 along an axis where neither wall is seen."""
    L, W, H = inner_size
    c = cfg.wall_thickness_m / 2
    with np.errstate(invalid="ignore"):
        at_rim = np.flatnonzero(~steep & (np.abs(xyz[2] - H) < cfg.band_m))  # a few % of the frame
        x, y = xyz[0].ravel()[at_rim], xyz[1].ravel()[at_rim]
        along_x = (x > cfg.corner_m) & (x < L - cfg.corner_m)  # on the walls at y = 0 and y = W
        along_y = (y > cfg.corner_m) & (y < W - cfg.corner_m)  # on the walls at x = 0 and x = L
        walls = ((along_y, x, y, -c), (along_y, x, y, L + c), (along_x, y, x, -c), (along_x, y, x, W + c))
        shifts = []
        for on, across, along, centre in walls:
            near = on & (np.abs(across - centre) < cfg.window_m)
            shift = _wall_centre(across[near], along[near], cfg) - centre
            shifts.append(shift if abs(shift) <= cfg.max_shift_m else np.nan)
    out = np.zeros(2)
    for axis, pair in enumerate((shifts[:2], shifts[2:])):
        seen = [s for s in pair if np.isfinite(s)]
        out[axis] = float(np.mean(seen)) if seen else 0.0
    return out
