"""Adaptive clearance: per item and per side, the margin the cell's own error estimate asks for.

A fixed buffer B pays B on every side of every box. Most of it buys nothing: a side that
faces free space cannot hit anything, and a box measured to half a millimetre needs less
than one measured to four. Here each side of a planned footprint that faces a wall, or a
surface above the box's resting height within reach, gets `risk_sigmas` times the predicted
error of that side's position; a side facing free space gets none.

The prediction uses only what the robot knows (never the simulator's truth, nor the noise
generator's settings):
- the cell's calibration (`cell.planning.calibration`, made by `gopt-cell calibrate`): where
  its placed boxes settled, as its packing camera saw them, against where it aimed them (the
  centre and the yaw; the arm, the in-hand offset the station's check leaves, the release);
  and the station camera's own calibration error, seen on the empty cup, which moves the
  measured in-hand offset by its shift plus its tilt times the distance from the camera to
  the box's bottom face where the station did not check itself
  (`perception.station_check`); the yaw's error moves a side's ends by half the other side;
- the measurement's own fit: the scatter of the silhouette's edge points around the fitted
  rectangle (`BoxMeasurement.edge_sigma`); a side sits half a length error off;
- the carried box's sway on the cup while it comes down (`carry_sigma_mm`);
- the packing heightmap: where its edges are, to the rim registration's accuracy
  (`registration_sigma_mm`), more on a noisy heightmap (the frame's noise coefficient
  passed `multi_median_sigma_m`: `noisy_registration_sigma_mm`).

`benchmarks/clearance_calibration.py` compares each predicted sigma with the realised
error over seeded episodes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cell.planning.calibration import Calibration, load_calibration
from perception.measure import BoxMeasurement
from policy.bounds import check_fields, within
from policy.observation import Placement


@dataclass(frozen=True)
class ClearanceConfig:
    """The `[clearance]` table: how `buffer_mode = "adaptive"` sizes each side's margin."""

    risk_sigmas: float = within(3.0, "(0, 10]")  # clearance = this many predicted sigmas (3: 0.13 % per side past it)
    # the cell's calibration file (`gopt-cell calibrate`; relative to the config file it is
    # written in); "": the shipped one of the cell preset and the noise profile (cell/calibrations/)
    calibration: str = ""
    # the carried box sways on the cup while it comes down (the weld gives): its bottom moved up
    # to 1.2 mm in the TCP frame over 4 ideal-sensing cycles of the paper preset (about 3 sigma);
    # a side's error while descending, not the settled box's (the calibration sees only that)
    carry_sigma_mm: float = within(0.4, "[0, 10]")
    registration_sigma_mm: float = within(0.5, "[0, 10]")  # a heightmap edge's position, per axis, after rim registration
    noisy_registration_sigma_mm: float = within(1.5, "[0, 10]")  # ... on a heightmap that read noisy

    def __post_init__(self) -> None:
        check_fields(self, "clearance")
        if self.calibration:
            load_calibration(self.calibration)  # a bad file is one line now, not in an episode


@dataclass(frozen=True)
class SideSigmas:
    """Predicted error (m, one sigma) of where the placed box's sides will be: `across_length`
    for the two end faces (they move along the box's length axis), `across_width` for the two
    long faces; `centre` for the box's centre, per axis (what the calibration benchmark checks);
    `registration`, where the heightmap puts an edge that no placed box explains."""

    across_length: float
    across_width: float
    centre: float
    yaw: float  # rad
    registration: float = 0.0

    def along_axes(self, rotated: bool) -> tuple[float, float]:
        """Sigmas of the sides facing -x/+x and -y/+y for a plan's orientation (rotated:
        the box's length lies along the bin's y)."""
        return (self.across_width, self.across_length) if rotated else (self.across_length, self.across_width)


def side_sigmas(m: BoxMeasurement, cal: Calibration, camera_distance_m: float, noisy_heightmap: bool,
                cfg: ClearanceConfig, station_checked: bool = False) -> SideSigmas:
    """The predicted error of each side of the measured box once placed (see the module), from
    the cell's calibration `cal`."""
    if not isinstance(cal, Calibration):
        raise TypeError(f"side_sigmas sizes from the cell's calibration (cell.planning.calibration.Calibration), "
                        f"got {type(cal).__name__}")
    registration = 1e-3 * (cfg.noisy_registration_sigma_mm if noisy_heightmap else cfg.registration_sigma_mm)
    centre = 1e-3 * cal.placed_centre_mm
    if cal.station_checked and not station_checked:  # measured with the check; this box went without it
        centre = math.hypot(centre, cal.offset_unchecked_m(camera_distance_m))
    yaw = math.radians(cal.placed_yaw_deg)
    edge = m.edge_sigma  # one side's fit; a side sits half a length error off, the length's error is two sides'
    carry = 1e-3 * cfg.carry_sigma_mm

    def side(other_half_length: float) -> float:
        return math.sqrt(centre ** 2 + edge ** 2 / 2 + (other_half_length * yaw) ** 2 + carry ** 2)

    return SideSigmas(across_length=side(m.width / 2), across_width=side(m.length / 2), centre=centre, yaw=yaw,
                      registration=registration)


@dataclass(frozen=True)
class Sides:
    """One value per side of a footprint, in the bin's grid frame: -x, +x, -y, +y."""

    x_lo: float
    x_hi: float
    y_lo: float
    y_hi: float

    def as_list(self) -> list[float]:
        return [self.x_lo, self.x_hi, self.y_lo, self.y_hi]


@dataclass(frozen=True)
class PlacedBox:
    """Where the robot believes a box it placed stands: its own target and measured size, in
    the bin's grid frame (m). The heightmap's cells say only that something stands somewhere
    in a cell; the belief says where in the cell its edge is."""

    x0: float
    x1: float
    y0: float
    y1: float
    top: float
    sigma: float = 0.0  # its sides' predicted error when it was placed (m)

    def spans(self, axis: int) -> tuple[tuple[float, float], tuple[float, float]]:
        """(its extent along `axis`, its extent across it): axis 0 is x, 1 is y."""
        return ((self.x0, self.x1), (self.y0, self.y1)) if axis == 0 else ((self.y0, self.y1), (self.x0, self.x1))


@dataclass(frozen=True)
class Facing:
    """What one side of a footprint faces: the free distance to it (m, inf: nothing within
    reach) and one sigma of where that obstacle's edge really is (m; a wall's is known)."""

    room: float = math.inf
    sigma: float = 0.0


def room(heightmap: np.ndarray, p: Placement, reach_cells: tuple[int, int], placed: Sequence[PlacedBox],
         cell: float, registration: float = 0.0) -> tuple[Facing, Facing, Facing, Facing]:
    """For each side of `p`'s footprint (-x, +x, -y, +y), the nearest thing it faces within
    `reach_cells` (along x, along y): the wall; a placed box taller than the box's resting
    height `p.z` (the box comes down from above; lower things cannot be hit), at its edge as
    the robot believes it placed it, with that box's own sigma; or a heightmap cell above
    `p.z` that no belief explains (a box that moved, noise), at the cell's edge, with the
    registration's sigma. Negative room: a believed edge reaches into the footprint (the
    heightmap can miss a few millimetres of a box top beside a tall neighbour)."""
    tall = [b for b in placed if b.top > p.z * cell + 1e-6]
    grid = heightmap.shape
    start, size = (p.x, p.y), (p.l, p.w)

    def side(axis: int, low: bool) -> Facing:
        n, r = grid[axis], max(1, int(reach_cells[axis]))
        edge = (start[axis] if low else start[axis] + size[axis]) * cell
        band = range(start[axis] - r, start[axis]) if low else range(start[axis] + size[axis], start[axis] + size[axis] + r)
        inside = [i for i in band if 0 <= i < n]
        best = Facing(edge if low else n * cell - edge) if len(inside) < r else Facing()  # the wall, within reach
        across = slice(start[1 - axis], start[1 - axis] + size[1 - axis])
        span_across = (across.start * cell, across.stop * cell)

        def meet(free: float, sigma: float) -> None:
            nonlocal best
            if free < best.room:
                best = Facing(free, sigma)

        for b in tall:  # the boxes the robot placed on this side, as it believes
            (a0, a1), (c0, c1) = b.spans(axis)
            if c0 < span_across[1] and c1 > span_across[0]:
                if low and (a0 + a1) / 2 < edge and a1 > edge - r * cell:
                    meet(edge - a1, b.sigma)
                elif not low and (a0 + a1) / 2 > edge and a0 < edge + r * cell:
                    meet(a0 - edge, b.sigma)
        if not inside:
            return best
        along = slice(inside[0], inside[-1] + 1)
        region = heightmap[along, across] if axis == 0 else heightmap[across, along].T
        for a, k in np.argwhere(region > p.z):  # raised cells no belief explains
            i, k = inside[0] + a, across.start + k
            span, span_k = (i * cell, (i + 1) * cell), (k * cell, (k + 1) * cell)
            if not any(_overlaps(b, axis, span, span_k) for b in tall):
                meet(edge - span[1] if low else span[0] - edge, registration)
        return best

    return side(0, True), side(0, False), side(1, True), side(1, False)


def _overlaps(b: PlacedBox, axis: int, along: tuple[float, float], across: tuple[float, float]) -> bool:
    """Whether the believed box covers part of the cell spanning `along` x `across` (axis: 0 x, 1 y)."""
    (a0, a1), (c0, c1) = b.spans(axis)
    return a0 < along[1] and a1 > along[0] and c0 < across[1] and c1 > across[0]


def clearance(own: float, obstacle: Facing, cfg: ClearanceConfig) -> float:
    """A side's clearance from what it faces: `risk_sigmas` of its own error and the obstacle's."""
    return cfg.risk_sigmas * math.hypot(own, obstacle.sigma)


def inflation(sigmas: SideSigmas, cfg: ClearanceConfig) -> tuple[float, float]:
    """What the planner adds to the measured (length, width) where the measured size finds no
    room: one side's clearance each from an edge the heightmap alone places (a footprint at an
    empty space's corner has its neighbours on one side per axis)."""
    edge = Facing(sigma=sigmas.registration)
    return clearance(sigmas.across_length, edge, cfg), clearance(sigmas.across_width, edge, cfg)


@dataclass(frozen=True)
class Fit:
    """Where the box goes: `centre` (x, y) in grid cells from the footprint's low corner,
    `clearance` per side (m) from the box to the footprint's edge (negative where it reaches
    into the free room beyond), `needed` per side (m) what the sides facing something asked
    for beyond the room already free there."""

    centre: tuple[float, float]
    clearance: Sides
    needed: Sides


def _axis(span: float, size: float, lo: tuple[float, float], hi: tuple[float, float], reach: float) -> float | None:
    """Where the box's low edge goes, from the footprint's low edge (m), along one axis: centred
    in the footprint where both sides then keep their clearance from what they face (`lo`, `hi`:
    (free room beyond that edge of the footprint, inf where nothing is within `reach`; the
    clearance)), else moved just far enough, into the free room beyond the footprint if need be
    (the planner's cells are whole; the room they leave is not); None where the room cannot
    give both sides theirs."""
    (room_lo, clear_lo), (room_hi, clear_hi) = lo, hi
    lowest = clear_lo - (room_lo if math.isfinite(room_lo) else reach)
    highest = span - size + (room_hi if math.isfinite(room_hi) else reach) - clear_hi
    if lowest > highest + 1e-9:
        return None
    return min(max((span - size) / 2, lowest), highest)


def fit_in_footprint(heightmap: np.ndarray, p: Placement, box_xy: tuple[float, float], sigmas: SideSigmas,
                     cfg: ClearanceConfig, cell: float, placed: Sequence[PlacedBox] = ()) -> Fit | None:
    """The box (`box_xy`: its measured extent along the bin's x and y) placed at `p` with its
    clearance from everything its sides face (looked for as far as the largest clearance
    reaches, plus the cell it ends in; the room free beyond the footprint's edges counts), or
    None where the room there is too small for it."""
    own = sigmas.along_axes(p.rotated)
    widest = max(clearance(o, Facing(sigma=max([sigmas.registration, *(b.sigma for b in placed)])), cfg) for o in own)
    reach = 1 + math.ceil(widest / cell)
    faces = room(heightmap, p, (reach, reach), placed, cell, sigmas.registration)
    clear = [clearance(own[i // 2], f, cfg) if math.isfinite(f.room) else 0.0 for i, f in enumerate(faces)]
    x = _axis(p.l * cell, box_xy[0], (faces[0].room, clear[0]), (faces[1].room, clear[1]), reach * cell)
    y = _axis(p.w * cell, box_xy[1], (faces[2].room, clear[2]), (faces[3].room, clear[3]), reach * cell)
    if x is None or y is None:
        return None
    need = Sides(*(max(0.0, c - f.room) for c, f in zip(clear, faces)))
    return Fit(((x + box_xy[0] / 2) / cell, (y + box_xy[1] / 2) / cell),
               Sides(x, p.l * cell - box_xy[0] - x, y, p.w * cell - box_xy[1] - y), need)
