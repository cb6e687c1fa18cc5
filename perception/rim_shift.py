"""Per-frame bin registration in x and y from its rim: where the seen rim lies sideways.

Levelling on the rim (perception.rim) takes out the calibration's height and tilt error,
not its sideways one: a 3 mm / 0.3 deg calibration moves every point of a frame 1 m away
up to ~10 mm sideways, and on a face tilted 35 deg that puts a pick point 5 mm off the
face along its normal. The rim's top is a band of known width (the wall thickness) just
outside the inner footprint; both its edges are depth steps, so dropouts and mixed pixels
eat it alike from either side and the median position of its points across the band is
the wall's centre line. The shift of those centre lines from where the bin says they are
is the frame's sideways error.

A box top at rim height against the wall (late in an episode, a 206 mm box in a 210 mm bin)
widens the band inwards where it stands; along most of a wall it moved every median, and so
the whole map, 7 mm inwards. A piece of the band wider than the wall is such a piece: its
outer edge (the rim's outside, a step down to what lies beyond the bin) is still the wall's,
so it counts as that edge plus the outer edge's distance to the centre line in the clean
pieces (half the wall where no piece is clean).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.fitting import percentiles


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
    # a piece whose points spread wider than the wall by more than this (5th to 95th
    # percentile across) has something at rim height against it: its outer edge counts
    max_spread_m: float = 0.004


def _wall_centre(across: np.ndarray, along: np.ndarray, outward: float, cfg: RimShiftConfig) -> float:
    """Median over the wall's pieces of each piece's median across-wall position (`outward`: the
    sign of the across axis out of the bin); a piece wider than the wall gives its outer edge
    instead, moved in by the outer edges' distance to the centre in the clean pieces."""
    piece = np.floor(along / cfg.piece_m).astype(np.int64)
    order = np.argsort(piece, kind="stable")
    piece, across = piece[order], across[order]
    starts = np.flatnonzero(np.r_[True, piece[1:] != piece[:-1]])
    ends = np.r_[starts[1:], len(piece)]
    clean, outer_clean, wide = [], [], []
    for a, b in zip(starts, ends):
        if b - a < cfg.min_points:
            continue
        lo, mid, hi = percentiles(across[a:b], (5, 50, 95))
        outer = hi if outward > 0 else lo
        if hi - lo <= cfg.wall_thickness_m + cfg.max_spread_m:
            clean.append(mid)
            outer_clean.append(outer - mid)
        else:
            wide.append(outer)
    to_centre = float(np.median(outer_clean)) if len(outer_clean) >= 5 else outward * cfg.wall_thickness_m / 2
    centres = clean + [o - to_centre for o in wide]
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
        walls = ((along_y, x, y, -c, -1.0), (along_y, x, y, L + c, 1.0), (along_x, y, x, -c, -1.0),
                 (along_x, y, x, W + c, 1.0))
        shifts = []
        for on, across, along, centre, outward in walls:
            near = on & (np.abs(across - centre) < cfg.window_m)
            shift = _wall_centre(across[near], along[near], outward, cfg) - centre
            shifts.append(shift if abs(shift) <= cfg.max_shift_m else np.nan)
    out = np.zeros(2)
    for axis, pair in enumerate((shifts[:2], shifts[2:])):
        seen = [s for s in pair if np.isfinite(s)]
        out[axis] = float(np.mean(seen)) if seen else 0.0
    return out
