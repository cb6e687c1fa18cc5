"""`gopt-cell calibrate`: the cell measures its own placement errors, from its own sensors.

The adaptive clearance (`cell.planning.clearance`) needs one sigma of where a placed box's
centre and yaw end up, and of the station camera's calibration error. A real cell does not
know its noise; it measures what it does. Here it runs `cycles` ordinary pick -> station ->
place cycles (`cell.episode.Episode.step`, a fixed buffer so that each box's top face is
seen whole, `CYCLES_PER_EPISODE` per seeded episode from `CALIBRATION_SEED`, so several
station calibrations are drawn) and estimates, only from what it commanded and what its
cameras saw:

- the placed centre and yaw: the packing cameras' next look (taken while the next box is at
  the station, the arm out of view; the mean of the views that see it whole and agree) finds
  the placed box's top (`perception.placed`, registered on the packing bin's rim) and
  compares its centre and yaw with the target and the yaw the robot commanded; a top is used
  only where it is the box as measured (its size within `SIZE_TOL_M`, its top at the
  expected height);
- the looks' own noise: the same settled box in two later looks (its seen centre and yaw
  differ by what the camera adds), taken out of the placed errors in quadrature;
- the station camera's calibration: the station's check on the empty cup
  (`perception.station_check`) at the start of each episode: its shift across the cup and
  its tilt (growth with distance), over the episodes.

Neither the noise profile's settings nor the simulator's true poses are read for the
estimate (the episode machinery records the truth for its judges, unused here).
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cell.config import CellConfig
from cell.episode import Episode
from cell.episode_config import EpisodeConfig
from cell.planning.calibration import CALIBRATION_SEED, CYCLES_PER_EPISODE, Calibration
from perception.camera import DepthFrame
from perception.measure import wrap_half_turn
from perception.placed import PlacedView, find_placed, registered_points

CALIBRATION_BUFFER_CM = 1.0  # per side while calibrating: neighbours 2 cm apart, so each top face is seen alone
CALIBRATION_POLICY = "bestfit"  # fills the floor first: top faces in the open
SIZE_TOL_M = 0.006  # a seen face is the placed box where its length and width are the measured ones within this
TOP_TOL_M = 0.008  # ... and its top within this of where the box's measured height puts it
NEAR_M = 0.03  # ... and its centre within this of the target
VIEWS_AGREE_M = 0.003  # the views of one box agree within this of their median, or the odd one is left out
SQUARE_M = 2 * SIZE_TOL_M  # sides differing by less: its long axis is not told apart, yaw modulo 90 deg


@dataclass
class Placed:
    """What the robot commanded for one box (bin frame), and what its looks saw of it since."""

    target: np.ndarray  # (2,) bottom-face centre aimed at
    top: float  # where its top should be: the target's height plus the measured height
    yaw: float  # commanded yaw of the measured long side (0 or pi/2)
    size: tuple[float, float]  # measured length, width
    seen: list[tuple[np.ndarray, float]] = field(default_factory=list)  # (centre (2,), yaw) per look that found it

    @property
    def square(self) -> bool:
        """Its long side is not told apart from its short one by a look: yaw modulo 90 deg."""
        return abs(self.size[0] - self.size[1]) < SQUARE_M

    def error(self, centre: np.ndarray, yaw: float) -> tuple[np.ndarray, float]:
        """(centre error (2,), yaw error rad) of a seen pose against the command."""
        return centre - self.target, _yaw_diff(yaw, self.yaw, self.square)


def _yaw_diff(a: float, b: float, square: bool) -> float:
    d = wrap_half_turn(a - b)
    if square:  # modulo a quarter turn
        d = (d + math.pi / 4) % (math.pi / 2) - math.pi / 4
    return d


def find(xyz: np.ndarray, placed: Placed) -> PlacedView | None:
    """`placed`'s top in the registered points `xyz`, where it is seen whole, or None."""
    v = find_placed(xyz, placed.target, placed.top, max(placed.size) / 2 + NEAR_M)
    if v is None or np.linalg.norm(v.center - placed.target) > NEAR_M or abs(v.top - placed.top) > TOP_TOL_M:
        return None
    if abs(v.length - placed.size[0]) > SIZE_TOL_M or abs(v.width - placed.size[1]) > SIZE_TOL_M:
        return None  # part of it hidden (a taller neighbour), or another box of its height against it
    return v


class _Watching(Episode):
    """An episode that keeps each look into the packing bin and what it commanded."""

    def __init__(self, cell_config: CellConfig, cfg: EpisodeConfig) -> None:
        super().__init__(cell_config, cfg)
        self.placements: list[Placed] = []
        self.wall = cell_config.bins.packing.wall_thickness

    def look_into_packing_bin(self) -> list[DepthFrame]:
        frames = super().look_into_packing_bin()
        self.see(frames)
        return frames

    def see(self, frames: list[DepthFrame]) -> None:
        """Find every box placed so far in the packing cameras' `frames`: the mean of the views
        that see it whole (each view's own error, from where it looks, is partly another's
        opposite: three views place a box better than the best one alone)."""
        if not self.placements:
            return
        clouds = [registered_points(f, self.grid, self.wall) for f in frames]
        for p in self.placements:
            views = [v for v in (find(xyz, p) for xyz in clouds) if v is not None]
            if views:  # a view that puts the box elsewhere than the others do misread its rim
                middle = np.median([v.center for v in views], axis=0)
                views = [v for v in views if np.linalg.norm(v.center - middle) < VIEWS_AGREE_M]
            if views:
                yaw = views[0].yaw + float(np.mean([_yaw_diff(v.yaw, views[0].yaw, p.square) for v in views]))
                p.seen.append((np.mean([v.center for v in views], axis=0), yaw))

    def commanded(self) -> None:
        """The placement the last step commanded (its target, yaw and measured size: the robot's own)."""
        it = self.items[-1]
        origin = self.frame.origin
        target = np.array(it["target_mm"]) / 1000.0 - origin
        length, width, height = (v / 1000.0 for v in it["measured_mm"])
        self.placements.append(Placed(target[:2], float(target[2] + height),
                                      math.pi / 2 if it["plan"]["rotated"] else 0.0, (length, width)))


@dataclass(frozen=True)
class Samples:
    """What the calibration's episodes saw."""

    centre_errors: np.ndarray  # (N, 2) m: first look after each placement, against the target
    yaw_errors: np.ndarray  # (N,) rad
    centre_repeats: np.ndarray  # (M, 2) m: the same settled box in two looks
    yaw_repeats: np.ndarray  # (M,) rad
    station_shift: np.ndarray  # (E, 2) m: the station's check, per episode
    station_tilt: np.ndarray  # (E, 2) m per m
    placements: int  # commanded
    episodes: int
    station_checked: bool


def _rms(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x**2))) if x.size else 0.0


def _robust(x: np.ndarray) -> float:
    """One sigma of zero-mean samples from their median absolute value (a box a later
    placement bumped does not count as the camera's noise)."""
    x = np.abs(np.asarray(x, dtype=float)).ravel()
    return float(np.median(x) / 0.6745) if x.size else 0.0


def estimate(s: Samples) -> dict[str, float]:
    """The sigmas the clearance needs (mm, deg), from the samples."""
    look_centre = _robust(s.centre_repeats) / math.sqrt(2)  # a difference of two looks: twice the variance
    look_yaw = _robust(s.yaw_repeats) / math.sqrt(2)
    centre = math.sqrt(max(_rms(s.centre_errors) ** 2 - look_centre**2, 0.0))
    yaw = math.sqrt(max(_rms(s.yaw_errors) ** 2 - look_yaw**2, 0.0))
    return {"placed_centre_mm": 1000 * centre, "placed_yaw_deg": math.degrees(yaw),
            "station_shift_mm": 1000 * _rms(s.station_shift), "station_tilt_mm_per_m": 1000 * _rms(s.station_tilt),
            "look_centre_mm": 1000 * look_centre, "look_yaw_deg": math.degrees(look_yaw)}


def run_calibration(cell_config: CellConfig, noise: str, cycles: int, seed: int = CALIBRATION_SEED,
                    progress: bool = False) -> Samples:
    """`cycles` pick -> station -> place cycles, `CYCLES_PER_EPISODE` an episode, and what the
    cell saw of them."""
    base = dataclasses.replace(cell_config.episode, policy=CALIBRATION_POLICY, checkpoint="", deliberate="",
                               buffer_cm=CALIBRATION_BUFFER_CM, buffer_mode="per_side", noise=noise)
    errors, yaws, repeats, yaw_repeats, shifts, tilts = [], [], [], [], [], []
    placements, episodes, checked = 0, 0, cell_config.perception.measure.check_station
    while placements < cycles:
        cfg = dataclasses.replace(base, seed=seed + episodes, max_items=min(CYCLES_PER_EPISODE, cycles - placements))
        ep = _Watching(cell_config, cfg)
        episodes += 1
        try:
            if checked:
                ep.check_station()
                if ep.station is not None:
                    shifts.append(ep.station.shift[:2])
                    tilts.append(ep.station.tilt[:2])
            for item in range(cfg.max_items):
                n = len(ep.items)
                reason = ep.step(item)
                if len(ep.items) > n:
                    ep.commanded()
                if reason is not None:
                    break
            if ep.placements:  # the last box: the arm out of the way, one more look
                ep.cell.park()
                ep.look_into_packing_bin()
        finally:
            ep.cameras.close()
        placements += max(len(ep.placements), 1)  # an episode that places nothing still counts a cycle
        for p in ep.placements:
            if p.seen:
                e, y = p.error(*p.seen[0])
                errors.append(e)
                yaws.append(y)
            for (c0, y0), (c1, y1) in zip(p.seen, p.seen[1:]):
                repeats.append(c1 - c0)
                yaw_repeats.append(_yaw_diff(y1, y0, p.square))
        if progress:
            print(f"calibrate: episode {episodes} (seed {cfg.seed}): {len(ep.placements)} placed, "
                  f"{sum(bool(p.seen) for p in ep.placements)} seen", file=sys.stderr)
    two = lambda rows: np.array(rows, dtype=float).reshape(-1, 2)  # noqa: E731
    return Samples(two(errors), np.array(yaws, dtype=float), two(repeats), np.array(yaw_repeats, dtype=float),
                   two(shifts), two(tilts), placements, episodes, checked)


def calibrate(cell_config: CellConfig, noise: str, cycles: int, seed: int = CALIBRATION_SEED,
              progress: bool = False) -> tuple[Calibration, Samples, dict[str, float]]:
    """The calibration of `cell_config` under the noise profile `noise` (its name only: what the
    operator told the cell), from `cycles` placements; (calibration, samples, every estimate)."""
    samples = run_calibration(cell_config, noise, cycles, seed, progress)
    est = estimate(samples)
    cal = Calibration(
        placed_centre_mm=round(est["placed_centre_mm"], 4), placed_yaw_deg=round(est["placed_yaw_deg"], 4),
        station_shift_mm=round(est["station_shift_mm"], 4),
        station_tilt_mm_per_m=round(est["station_tilt_mm_per_m"], 4),
        station_checked=samples.station_checked, placements_seen=int(len(samples.yaw_errors)),
        repeat_views=int(len(samples.yaw_repeats)), station_checks=int(len(samples.station_shift)),
    )
    return cal, samples, est


def header(argv: list[str], cell: str, noise: str, cycles: int, seed: int, episodes: int) -> str:
    """The file's comment: how it was made."""
    day = datetime.date.today().isoformat()
    return (f"# made by: gopt-cell calibrate {' '.join(argv)}\n"
            f"# cell {cell}, noise {noise}, {cycles} cycles in {episodes} episodes "
            f"(seeds {seed}-{seed + episodes - 1}), {day}\n"
            "# the cell's own estimate of its errors (cell/calibrate.py): what its cameras saw, "
            "never the noise settings\n")


def summary(cal: Calibration, est: dict[str, float], samples: Samples) -> dict[str, Any]:
    return {**dataclasses.asdict(cal), "look_centre_mm": round(est["look_centre_mm"], 4),
            "look_yaw_deg": round(est["look_yaw_deg"], 4), "placements": samples.placements,
            "episodes": samples.episodes}
