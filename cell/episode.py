"""One pick-and-pack episode in the twin, judged against the simulator's truth.

Per item: overhead depth of the source bin -> pick detection -> pick -> measure the
box at the up-looking station camera -> overhead depth of the packing bin -> measured
heightmap -> measured footprint inflated by the buffer (fixed, or per side from the
cell's own error estimate: `cell.planning.clearance`), rounded up to grid cells -> plan
(Placement Generator + policy, on the MEASURED heightmap only) -> place (target from the plan, in-hand offset and yaw from the measurement) -> release
-> settle -> detect failures -> record. The episode ends when the source bin shows
nothing to pick, when the measured box fits nowhere, at `max_items`, or at the first
failure (a real cell stops for an operator too).

Everything the planner and the motion commands use comes from perception; ground
truth (`cell.ground_truth`, `Cell.true_box`) is read only to judge and to record.
"""

from __future__ import annotations

import contextlib
import functools
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
from tqdm import tqdm

from cell.cameras import CameraRenderer
from cell.config import CellConfig
from cell.episode_config import ADAPTIVE, EpisodeConfig, describe_buffer, inflated, to_cells
from cell.failures import OUTCOME_KINDS, axis_yaw_error, judge_neighbours, judge_placed
from cell.ground_truth import SLIVER_M, fits_on_truth, true_heightmap, true_utilization
from cell.records import EpisodeRecord, Failure, Stat, provenance
from cell.robot.payload import measured_payload
from cell.robot.placing import Grasp
from cell.scene.truth import instability
from cell.scene.bins import source_grid
from cell.sim import Cell
from cell.staging import AGAIN, Shelf
from cell.planning.clearance import Fit, PlacedBox, SideSigmas, Sides, fit_in_footprint, inflation, side_sigmas
from cell.planning.calibration import Calibration, calibration_path, load_calibration
from cell.planning.futures import future_item_cells
from cell.planning.support import stands, support_map
from cell.video import EpisodeRecorder, VideoOutput, VideoSettings
from perception.camera import DepthFrame, Pose
from perception.carry import came_along
from perception.bin_map import RememberedBox, build_map
from perception.heightmap import BinGrid, HeightmapResult, build_heightmap, close_gaps
from perception.measure import BoxMeasurement, measure_box
from perception.noise import SensorNoise, noise_profile
from perception.picking import PickTarget, Tier, TopFace, choose_pick, pile_top
from perception.tool_path import SeenSurface, tube_meets
from perception.station_check import StationCorrection, lip_centre
from perception.temporal import expose
from policy.observation import Observation, Placement, build_observation, decode_action
from policy.registry import make_deliberate, make_policy

# attempts for one item (a face tried, an approach refused, a box put back unmeasured) before the
# pile counts as unpickable: a tote of 30-40 boxes shows more faces (8 ended seed 4 of the
# 2026-12-23 run after eight stuck lifts on eight boxes in a row)
PICK_ATTEMPTS = 16
# pick failures that leave the whole face for later: stuck in the pile, out of the arm's
# reach, a descent that met something above the face (another point on it meets it too), or
# a lift that something came along with
LEAVE_FACE = ("stuck", "ik", "blocked", "carried")
RETRY_DISTANCE_M = 0.03  # a retry picks at least this far from a point that did not seal
# the ways an episode ends as planned; stopping because perception cannot go on
# (unpickable, unmeasurable, no_heightmap) needs an operator, so it is no success either
# (no_stable_fit: placements fit the measured box, but the cell's support check vetoed each one)
NORMAL_ENDS = ("source_empty", "no_fit", "no_stable_fit", "max_items")
MAX_DETAIL = 300  # characters of perception's explanation kept in a record
NOISE_STREAM = 0x5E45  # the sensor noise draws from its own stream of the episode seed


def check_episode_inputs(cfg: EpisodeConfig) -> None:
    """InputError now, before any output is written, for a policy, checkpoint or noise
    profile the episode could not use."""
    noise_profile(cfg.noise)
    if cfg.deliberate:  # the rollouts need a learned policy with a critic
        make_deliberate(cfg.policy, cfg.checkpoint or None, cfg.deliberate, item_types=[(1, 1, 1)])
    else:
        make_policy(cfg.policy, cfg.checkpoint or None)


def video_file(out_dir: str | Path, seed: int) -> Path:
    return Path(out_dir) / f"episode_seed{seed}.mp4"


def _mm(x: float) -> float:
    return round(1000.0 * float(x), 3)


def heightmap_errors(error: np.ndarray, below_deep: np.ndarray) -> dict[str, float]:
    """A measured map against the truth (`error`: measured - true, m per cell), in mm: the
    absolute error's mean and max, and over- and under-reads apart (cells read too high lose
    space; cells read too low put boxes into what is there: `below_deep`, measured - the truth
    of boxes reaching more than `ground_truth.SLIVER_M` into a cell)."""
    over, under = np.maximum(error, 0.0), np.maximum(-below_deep, 0.0)
    return {"mean": _mm(np.abs(error).mean()), "max": _mm(np.abs(error).max()), "over_mean": _mm(over.mean()),
            "over_p95": _mm(np.percentile(over, 95)), "over_max": _mm(over.max()), "under_max": _mm(under.max())}


@dataclass(frozen=True)
class Plan:
    placement: Placement
    fit: Fit  # where the box sits in the planned footprint, and its clearance per side
    target: np.ndarray  # bottom-face centre, world
    yaw: float  # of the measured long axis, world
    decision_ms: float


@dataclass(frozen=True)
class Choice:
    """The policy's plan for one measured box on the map (`Episode.choose`)."""

    obs: Observation
    plan: Plan | None  # None: it fits nowhere
    size: tuple[float, float]  # the planned (buffered) length and width, m
    vetoed: int  # the policy's choices the cell's checks vetoed first


@dataclass(frozen=True)
class BinView:
    """The packing bin as one look saw it, and what the judge reads beside it."""

    packing: list[DepthFrame]
    hm: HeightmapResult
    planned_on: np.ndarray  # the map the policy plans on (gaps closed)
    truth: np.ndarray  # the true heightmap (judging only)
    deep: np.ndarray  # the same of the boxes reaching more than `SLIVER_M` into a cell: under-reads are judged on it
    memory_record: dict[str, Any] | None


@dataclass(frozen=True)
class Picked:
    """Where the box in hand was picked: to put it back there, and to leave its face out after."""

    point: np.ndarray  # world, the cup's point on the face
    tool_yaw: float
    face: tuple[np.ndarray, float]  # (face point, radius) covering the face in plan view


class Episode:
    """The state of one running episode: the cell, its sensors, the policy and the log."""

    def __init__(self, cell_config: CellConfig, cfg: EpisodeConfig) -> None:
        self.cfg, self.cell_config = cfg, cell_config
        self.perception = cell_config.perception
        self.policy = make_policy(cfg.policy, cfg.checkpoint or None)  # deliberating: below, with the bin's cells
        if "torch" in sys.modules:  # a learned policy: decide on one core, as the robot loop does
            # (torch's default pool of every core ran a batch-of-one forward 100x slower here)
            sys.modules["torch"].set_num_threads(1)
        self.noise = SensorNoise(noise_profile(cfg.noise), np.random.default_rng((cfg.seed, NOISE_STREAM)))
        # the adaptive clearance's error estimate: the cell's own calibration (`gopt-cell calibrate`),
        # the file given or the shipped one of this cell preset and noise profile's name
        self.calibration: Calibration | None = None if cfg.buffer_mode != ADAPTIVE else load_calibration(
            calibration_path(cell_config.clearance.calibration, cell_config.preset, cfg.noise))
        self.station_tcp = np.zeros(3)  # where the TCP held the last box measured
        self.station: StationCorrection | None = None  # what the station's check on the cup saw
        self.station_check: dict[str, Any] = {}  # ... as the record states it
        self.cell = Cell(cell_config, seed=cfg.seed)
        self.cameras = CameraRenderer(self.cell.model)
        self.frame = self.cell.packing_bin_frame()
        self.grid = BinGrid(Pose(np.eye(3), self.frame.origin), tuple(self.frame.inner_size), self.frame.cell)
        src, bins = cell_config.bins.source, cell_config.bins
        self.source_grid = source_grid(cell_config)
        # the rim band perception registers each frame on is that bin's own wall
        self.pick_config = replace(self.perception.picking, rim_wall_m=src.wall_thickness,
                                   cup_radius_m=cell_config.suction.cup_diameter / 2)
        # the boxes the pile is drawn from, which a face seen may be (`[perception.picking] prefer = "pack"`)
        self.pick_catalog = self.cell.catalog.size_distribution() if self.pick_config.prefer == "pack" else None
        self.heightmap_config = replace(self.perception.heightmap, rim_wall_m=bins.packing.wall_thickness,
                                        memory_reach_m=self.cell.catalog.max_edge)
        self.bin_size = self.frame.grid
        if cfg.deliberate:  # futures drawn from the pile's catalog, in this bin's cells
            from policy.deliberate import deliberate  # torch and numba: only a learned policy needs them

            types, probabilities = future_item_cells(self.cell.catalog.size_distribution(), self.frame.cell,
                                                     self.bin_size, cfg.buffer_cm, cfg.buffer_mode)
            self.policy = deliberate(self.policy, cfg.deliberate, types, cfg.seed, probabilities)
        # the first decision compiles/loads the Placement Generator's kernels: not a decision time
        warm = build_observation(np.zeros(self.bin_size[:2], np.int32), self.bin_size, (1, 1, 1))
        self.policy.select(warm)
        self.placed: list[int] = []
        self.believed: list[PlacedBox] = []  # where the robot put each box, as it believes (adaptive clearance)
        # ... as the packing-bin map remembers it (`[perception.heightmap] memory`), checked by every look
        self.memory: list[RememberedBox] = []
        self.items: list[dict[str, Any]] = []
        self.failures: list[Failure] = []
        self.recorder: EpisodeRecorder | None = None
        self.pick_load: dict[str, float] = {}  # peak cup load lifting the item in hand out of the pile
        self.pick_tier = ""  # the tier of the face the item in hand was picked by (perception.picking.Tier)
        self.lost: set[int] = set()  # boxes found in neither bin (judged after every item)
        # faces left for later (Episode.pick), kept across items: (point, radius, TUBE_BLOCKED or LATER)
        self.later: list[tuple[np.ndarray, float, Tier]] = []
        self.attempts: list[dict[str, str]] = []  # the item's failed pick attempts before the box in hand
        self.plans_rejected = 0  # the policy's choices the cell's support check vetoed, all items
        # execution metrics (RoboBPP's Execution level): placements that moved an earlier box,
        # carrying moves (placements, put-backs) and those of them that met something hard
        self.collapsed = self.moves = self.dangerous_ops = 0
        self.false_no_fit: bool | None = None  # set where the episode ends no_fit (judged on the truth)
        self.item_started = (0.0, 0.0)  # sim time and TCP path when the item in hand was started
        self.shelf = Shelf(self) if cell_config.staging.slots else None  # the staging shelf, if the cell has one
        self.picked: Picked | None = None  # where the box in hand came from in the source bin

    # ------------------------------------------------------------------ sensing
    def look(self, camera: str, self_filter: bool = False) -> DepthFrame:
        """A depth frame from `camera`: exposures of the still scene averaged until the depth
        noise falls to the cameras' target (each exposure with fresh sensor noise). With
        `self_filter`, the pixels where the robot sees itself are missing."""
        cams = self.cell_config.cameras
        c = getattr(cams, camera)
        scene = self.cameras.render(self.cell.data, camera, c.width, c.height)
        frame = expose(lambda: self.noise.frame(scene), cams.exposure_target_noise_m, cams.max_exposures)
        if not self_filter:
            return frame
        own = self.cameras.silhouette(self.cell.data, camera, c.width, c.height, self.cell.robot_geoms,
                                      self.perception.carry.self_padding_px)
        return replace(frame, depth=np.where(own, 0.0, frame.depth).astype(frame.depth.dtype))

    def look_after_lift(self, before: DepthFrame, face: TopFace, moved: np.ndarray) -> str:
        """The look down after a lift: what rose with the box in the cup since `before`, the
        look its `face` was picked on ("" for nothing); the cup has moved it `moved` (world)
        sideways since its first look."""
        cup_z = float(self.cell.tcp_pose()[0][2] - self.source_grid.pose.t[2])  # from the joints
        return came_along(before, self.look("source", self_filter=True), self.source_grid, face, cup_z,
                          self.cell.catalog.max_edge, self.perception.carry,
                          moved=self.source_grid.pose.R.T @ moved).reason

    def tube_clear(self, frame: DepthFrame, cup: np.ndarray) -> Callable[[np.ndarray], bool] | None:
        """Whether the tool's tube, its cup at `cup` (world) along an axis (world, from the cup
        up), stays out of the pile `frame` saw; None with the check off."""
        cfg = self.perception.tool_path
        if not cfg.check:
            return None
        surface, tube = SeenSurface(frame, self.source_grid, cfg.cell_m), self.cell.tube()
        return lambda axis: tube_meets(surface, cup, axis, tube, cfg) < cfg.min_points

    def look_again_at(self, cup: np.ndarray, higher_at: np.ndarray | None) -> np.ndarray | None:
        """Where (world xy) to hold a box picked at `cup` for a second look, with something
        higher against its face at `higher_at`: `again_offset_m` from the source camera's
        nadir, on the side away from it; None for no second look."""
        carry = self.perception.carry
        if higher_at is None or not carry.look_again:
            return None
        side = np.asarray(higher_at[:2]) - np.asarray(cup[:2])
        nadir = np.asarray(self.cell_config.cameras.source.pos[:2], dtype=float)
        return nadir - carry.again_offset_m * side / max(float(np.linalg.norm(side)), 1e-9)

    def look_into_packing_bin(self) -> list[DepthFrame]:
        """A frame from each packing-bin camera (`cameras.packing_views`), fused by the heightmap."""
        return [self.look(name) for name in self.cell_config.cameras.packing_views]

    def remembered(self, failed: list[tuple[np.ndarray, float]]) -> Callable[[np.ndarray], Tier | None]:
        """Where the cell has left faces, as `choose_pick` orders them: the latest tier of the
        faces left for later (`self.later`) and those failed in this item (`failed`: (point,
        radius)) that cover a world point; None for none."""
        disks = self.later + [(p, r, Tier.FAILED) for p, r in failed]
        return lambda point: max((t for p, r, t in disks if np.linalg.norm(point[:2] - p[:2]) <= r), default=None)

    def pick_and_measure(self) -> tuple[int | None, BoxMeasurement | None, str]:
        """Pick a box and measure it at the station: (held box, its measurement, "") or
        (None, None, why the episode ends). The pick side's one retry policy: each attempt
        looks at the pile and tries the first of perception's candidate faces (`choose_pick`,
        in `Tier` order), a face that fails moves down that order (`pick`), and the item has
        `PICK_ATTEMPTS` attempts. A box hanging too askew on the cup to be measured, or
        standing taller than the packing bin is deep, is put back where it was and another
        face tried, as a re-grasp."""
        failed: list[tuple[np.ndarray, float]] = []  # (point, radius) where a pick failed in this item
        self.attempts, went_over, why, box = [], False, "", None
        for _ in range(PICK_ATTEMPTS):
            frame = self.look("source")
            top = pile_top(frame, self.source_grid, self.cell_config.bins.source.wall_thickness + self.cell.catalog.max_edge / 2)
            if top is not None:  # transfers, and the lift out that `can_reach` checks, keep above the pile as measured now
                self.cell.set_pile_top(top)
            result = choose_pick(frame, self.source_grid, self.pick_config, lambda p: self.cell.can_reach(p, 0.0),
                                 remembered=self.remembered(failed), catalog=self.pick_catalog)
            if not result.ok:
                return None, None, "source_empty" if not result.faces else f"unpickable: {result.reason}"
            target = result.target
            if target.tier == Tier.FAILED:
                # every face seen failed in this item: the put-backs have moved the pile since,
                # so each is tried once more (seed 4 at 0.7 cm ended here after 11 items)
                if went_over:
                    return None, None, f"unpickable: every face seen failed in this item, twice; the last: {why}"
                failed.clear()
                went_over = True
            box, picked, kind, why = self.pick(frame, target, failed)
            if box is not None:
                m, kind, why = self.measure_held()
                if not kind:
                    self.picked = picked
                    return box, m, ""
            if kind != "failure":
                self.attempts.append({"kind": kind, "tier": str(target.tier), "detail": why[:MAX_DETAIL]})
            if kind == "failure" or (box is not None and not self.put_back(picked, failed)):
                return None, None, "failure"
        return None, None, why if box is not None else f"unpickable: {why}"

    def pick(self, frame: DepthFrame, target: PickTarget,
             failed: list[tuple[np.ndarray, float]]) -> tuple[int | None, Picked | None, str, str]:
        """Pick `target`, chosen on `frame`: (held box, where, "", "") or (None, None, the
        attempt's kind, why); kind "failure" for a drop, which ends the episode.

        A face that fails moves down the candidates' order: one the tool reaches only through
        the pile seen to `TUBE_BLOCKED`; one stuck in the pile, out of the arm's or the wrist's
        reach, blocked or carried to `FAILED`, and to `LATER` for the next items (`self.later`,
        until a pick there succeeds: the pile changes around it); one that did not seal is
        tried elsewhere on it first. A face of `TUBE_BLOCKED` or after (nothing earlier is
        left) is approached without the tube's check."""
        err = self.noise.pick()
        point = target.position + [err.dx, err.dy, 0.0]
        whole_face = RETRY_DISTANCE_M + max(target.face.length, target.face.width) / 2
        yaw = target.yaw + err.dyaw
        checked = target.tier < Tier.TUBE_BLOCKED
        axis = self.cell.approach(point, yaw, -target.approach, clear=self.tube_clear(frame, point) if checked else None)
        if axis is None and checked and self.cell.approach(point, yaw, -target.approach) is not None:
            self.later.append((target.position, whole_face, Tier.TUBE_BLOCKED))
            return None, None, "approach", (f"the tool would meet the pile seen approaching the face at "
                                            f"{np.round(point, 3).tolist()}; left for later")
        if axis is None:  # a tilted face whose normal the wrist cannot follow
            failed.append((target.position, whole_face))
            self.later.append((target.position, whole_face, Tier.LATER))
            return None, None, "approach", (f"the arm cannot approach the face at {np.round(point, 3).tolist()} "
                                            "close enough to its normal")
        outcome = self.cell.pick(-1, point, yaw, normal=axis,
                                 look=functools.partial(self.look_after_lift, frame, target.face),
                                 look_again_at=self.look_again_at(point, target.higher_at))
        if outcome.ok:
            self.pick_load = {"pull_n": round(outcome.max_pull, 3), "moment_nm": round(outcome.max_moment, 3)}
            self.pick_tier = str(target.tier)
            self.later = [(p, r, t) for p, r, t in self.later if np.linalg.norm(target.position[:2] - p[:2]) > r]
            return outcome.box, Picked(point, yaw, (target.position, whole_face)), "", ""
        if outcome.failure == "drop":
            self.failures.append(Failure(len(self.items), "dropped", f"pick: {outcome.detail}"))
            return None, None, "failure", ""
        # out of reach (the box, if sealed, put back) is a face to leave out, like a stuck box
        failed.append((target.position, whole_face if outcome.failure in LEAVE_FACE else RETRY_DISTANCE_M))
        if outcome.failure in LEAVE_FACE:
            self.later.append((target.position, whole_face, Tier.LATER))
        self.cell.park()
        return None, None, outcome.failure, outcome.detail

    def measure_held(self) -> tuple[BoxMeasurement, str, str]:
        """Measure the box in the cup at the station: (measurement, "", "") where it can be
        packed, else (measurement, the attempt's kind, why); kind "failure" where the cup let
        go on the way, a failure as any drop."""
        m = self.measure()
        if self.cell.held is None:
            self.failures.append(Failure(len(self.items), "dropped", f"carried to the station: {self.cell.last_drop}"))
            return m, "failure", ""
        if m.ok:
            self.tell_measured(m)
        if not m.ok:
            return m, "unmeasurable", f"unmeasurable: {m.reason}"
        if to_cells(m.height, self.frame.cell) > self.bin_size[2]:  # a long box on its end
            return m, "too_tall", (f"too_tall: the box stands {1000 * m.height:.0f} mm tall, the packing bin is "
                                   f"{1000 * self.frame.inner_size[2]:.0f} mm deep")
        return m, "", ""

    def put_back(self, picked: Picked, failed: list[tuple[np.ndarray, float]]) -> bool:
        """Put the held box back where it was picked, its face left out for this item; False
        (a failure recorded) where that failed."""
        failure = self.cell.put_back(picked.point, picked.tool_yaw)
        self.carried(self.cell.put_back_force)
        if failure:
            kind, detail = failure
            self.failures.append(Failure(len(self.items), OUTCOME_KINDS[kind], f"put back: {detail}"))
            return False
        self.cell.park()
        failed.append(picked.face)
        return True

    def check_station(self) -> None:
        """The empty cup shown to the station camera as far from it as a box face is measured
        (the usual height) and as near (lowered by the largest box edge): where it sees the lip's
        centre is its calibration's error at those distances (`perception.station_check`). Where
        it sees too little of the lip, offsets stay as measured and the record says why."""
        cam_z, looks = self.cell_config.cameras.station.pos[2], []
        for lower in (self.cell.catalog.max_edge, 0.0):
            self.cell.present_at_station(lower)
            pos, rot = self.cell.tcp_pose()
            centre = lip_centre(self.look("station"), Pose(rot, pos), self.cell_config.suction.cup_diameter / 2)
            if centre is None:
                self.station_check = {"failed": f"the station camera saw too little of the cup's lip "
                                                f"{1000 * (pos[2] - cam_z):.0f} mm away"}
                return
            looks.append((pos[2] - cam_z, centre))
        self.station = StationCorrection.from_looks(*looks)
        self.station_check = {"shift_mm": [_mm(v) for v in self.station.shift],
                              "tilt_mm_per_m": [_mm(v) for v in self.station.tilt]}

    def tell_measured(self, m: BoxMeasurement) -> None:
        """The controller told the measured box's payload (cell.robot.payload)."""
        self.cell.tell_payload(measured_payload(self.cell.catalog, self.cell_config.pile.density,
                                                (m.length, m.width, m.height), m.offset))

    def grasp(self, m: BoxMeasurement) -> Grasp:
        """The box in the cup as the station measured it; measure_box's yaw is in the cup's xy
        plane, whose y axis is the world's yaw - 90 deg."""
        return Grasp(offset=np.array([m.offset[0], m.offset[1], m.height]), yaw=-m.yaw, footprint=(m.length, m.width))

    def measure(self) -> BoxMeasurement:
        self.cell.present_at_station()
        pos, rot = self.cell.tcp_pose()  # the robot knows its TCP from its joint encoders
        self.station_tcp = pos
        m = measure_box(self.look("station"), Pose(rot, pos), self.perception.measure)
        if not (m.ok and self.station):
            return m
        error = self.station.at(self.face_distance(m))
        return replace(m, offset=m.offset - error[:2], height=m.height - error[2])

    def face_distance(self, m: BoxMeasurement) -> float:
        """From the station camera to the bottom face of the box it measured (m)."""
        return self.station_tcp[2] - m.height - self.cell_config.cameras.station.pos[2]

    # ------------------------------------------------------------------ planning
    def sigmas(self, m: BoxMeasurement, noisy_heightmap: bool) -> SideSigmas | None:
        """The adaptive clearance's error estimate for the box in hand (None: a fixed buffer)."""
        if self.cfg.buffer_mode != ADAPTIVE:
            return None
        assert self.calibration is not None
        # what the cell measured of itself (cell.planning.calibration), never the noise generator's settings
        return side_sigmas(m, self.calibration, self.face_distance(m), noisy_heightmap, self.cell_config.clearance,
                           station_checked=self.station is not None)

    def planned_sizes(self, m: BoxMeasurement, sigmas: SideSigmas | None) -> list[tuple[float, float]]:
        """The measured (length, width) with what the buffer adds, in metres, before rounding
        up: one size for a fixed buffer; for the adaptive one the measured size first (where
        rounding up to cells leaves the room its facing sides need) and then the size grown by
        one side's clearance per axis, where that is more cells."""
        if sigmas is None:
            b, mode = self.cfg.buffer_cm, self.cfg.buffer_mode
            return [(inflated(m.length, b, mode), inflated(m.width, b, mode))]
        grow = inflation(sigmas, self.cell_config.clearance)
        sizes = [(m.length, m.width), (m.length + grow[0], m.width + grow[1])]
        return sizes if self.item_cells(sizes[1], m) != self.item_cells(sizes[0], m) else sizes[1:]

    def item_cells(self, size: tuple[float, float], m: BoxMeasurement) -> tuple[int, int, int]:
        cell = self.frame.cell
        return to_cells(size[0], cell), to_cells(size[1], cell), to_cells(m.height, cell)

    def fit(self, heightmap: np.ndarray, p: Placement, box_xy: tuple[float, float],
            sigmas: SideSigmas | None) -> Fit | None:
        """The box in the planned footprint: centred for a fixed buffer; for the adaptive one
        with each facing side's clearance, None where the footprint lacks room for them."""
        c = self.frame.cell
        if sigmas is not None:
            return fit_in_footprint(heightmap, p, box_xy, sigmas, self.cell_config.clearance, c, self.believed)
        sx, sy = (p.l * c - box_xy[0]) / 2, (p.w * c - box_xy[1]) / 2
        return Fit((p.l / 2, p.w / 2), Sides(sx, sx, sy, sy), Sides(0.0, 0.0, 0.0, 0.0))

    def plan(self, heightmap: np.ndarray, cells: tuple[int, int, int], box_m: tuple[float, float],
             tolerance_cells: int = 0, sigmas: SideSigmas | None = None,
             seen: np.ndarray | None = None, taken: frozenset[tuple[int, int, bool]] = frozenset()
             ) -> tuple[Observation, Plan | None, int]:
        """The policy's choice on the measured heightmap, and how many of its choices were
        vetoed first: a choice whose footprint lacks the adaptive clearance of the sides that
        face something, or that the measured support under the box itself (`box_m`, its
        measured length and width) would not carry (`cell.planning.support`, cells within
        `tolerance_cells` below carrying), is masked out and the policy asked again. No plan
        with vetoes is `no_stable_fit`, no plan without `no_fit`. The clearance looks at what
        the cameras `seen` (default `heightmap`), before the planner's gap closing. A choice at a
        corner and orientation in `taken` (where a set-down found the slot occupied) is masked
        out without counting as a veto."""
        t = time.perf_counter()
        obs = build_observation(heightmap, self.bin_size, cells)
        support = support_map(heightmap, self.cfg.support_erosion_cells)
        c = self.frame.cell
        vetoed = 0
        while obs.action_mask.any():
            action = self.policy.select(obs)
            p = decode_action(obs, action)
            box_xy = box_m[::-1] if p.rotated else box_m
            fit = None if (p.x, p.y, p.rotated) in taken else self.fit(heightmap if seen is None else seen, p, box_xy, sigmas)
            if fit is not None and stands(support, p, self.cfg.support_margin_cells, tolerance_cells,
                                          (box_xy[0] / c, box_xy[1] / c),
                                          (p.x + fit.centre[0], p.y + fit.centre[1])):
                decision_ms = 1000.0 * (time.perf_counter() - t)
                target = self.frame.origin + np.array([(p.x + fit.centre[0]) * c, (p.y + fit.centre[1]) * c, p.z * c])
                return obs, Plan(p, fit, target, np.pi / 2 if p.rotated else 0.0, decision_ms), vetoed
            mask = obs.action_mask.copy()
            mask.flat[action] = False
            obs, vetoed = replace(obs, action_mask=mask), vetoed + ((p.x, p.y, p.rotated) not in taken)
        return obs, None, vetoed

    def choose(self, planned_on: np.ndarray, hm: HeightmapResult, m: BoxMeasurement, sigmas: SideSigmas | None,
               depth: np.ndarray, taken: frozenset[tuple[int, int, bool]] = frozenset()
               ) -> tuple[Observation, Plan | None, tuple[float, float], int]:
        """The plan for the measured box `m` on the map: each planned size in turn (the adaptive
        clearance's, widest first) until one has a plan; with the size and the vetoes it took.
        The video shows it over the packing camera's `depth`."""
        vetoed = 0
        for size in self.planned_sizes(m, sigmas):
            obs, plan, rejected = self.plan(planned_on, self.item_cells(size, m), (m.length, m.width),
                                            self.cfg.support_noisy_tolerance_cells if hm.noisy else 0, sigmas,
                                            hm.heightmap, taken)
            vetoed += rejected
            if plan is not None:
                break
        self.plans_rejected += vetoed
        if self.recorder is not None:
            chosen = None if plan is None else (plan.placement.x, plan.placement.y, plan.placement.l, plan.placement.w)
            self.recorder.set_plan(depth, planned_on, self.bin_size[2], obs.ems_raw[: obs.n_ems], chosen)
        return obs, plan, size, vetoed

    def in_footprint(self, target: np.ndarray, p: Placement, heightmap: np.ndarray, box_xy: tuple[float, float]) -> np.ndarray:
        """`target` (world, the box's bottom centre) moved back, where the map shows something
        standing higher than the box's bottom right beyond a side of its planned footprint
        `p`, until the box is inside the footprint on that side: the wall clearance takes only
        the footprint's slack there (boxes 2 mm under whole cells held 4 mm off a wall reached
        into their neighbours' cells, and at buffer 0 came down on their top edges)."""
        c, out = self.frame.cell, np.array(target, dtype=float)
        lo = self.frame.origin[:2] + c * np.array([p.x, p.y])
        hi = lo + c * np.array([p.l, p.w])
        L, W = heightmap.shape
        beyond = {(0, -1): heightmap[p.x - 1, p.y:p.y + p.w] if p.x > 0 else None,
                  (0, 1): heightmap[p.x + p.l, p.y:p.y + p.w] if p.x + p.l < L else None,
                  (1, -1): heightmap[p.x:p.x + p.l, p.y - 1] if p.y > 0 else None,
                  (1, 1): heightmap[p.x:p.x + p.l, p.y + p.w] if p.y + p.w < W else None}
        for (axis, side), strip in beyond.items():
            if strip is None or strip.max() <= p.z:
                continue
            half = box_xy[axis] / 2
            out[axis] = max(out[axis], lo[axis] + half) if side < 0 else min(out[axis], hi[axis] - half)
        return out

    def surfaces_beside(self, heightmap: np.ndarray, p: Placement) -> list[float]:
        """World z of each surface in `heightmap` within `motion.slow_margin` of the footprint
        `p` and higher than its plan: heights where the set-down may meet something."""
        c = self.frame.cell
        grow = math.ceil(self.cell_config.motion.slow_margin / c - 1e-9)
        window = heightmap[max(p.x - grow, 0):p.x + p.l + grow, max(p.y - grow, 0):p.y + p.w + grow]
        return [float(self.frame.origin[2] + c * h) for h in np.unique(window) if h > p.z]

    # ------------------------------------------------------------------ judging
    def carried(self, max_force: float, failed: bool = False) -> None:
        """Count a carrying move (a placement, a put-back) for the execution metrics: one whose
        box met anything harder than `judge.dangerous_force_n` and did not fail is dangerous."""
        self.moves += 1
        self.dangerous_ops += not failed and max_force > self.cell_config.judge.dangerous_force_n

    def show_status(self, item: int) -> None:
        """The video's text overlay: item count, true utilization so far, failures."""
        if self.recorder is None:
            return
        uti = true_utilization(self.cell.true_boxes(), self.frame)
        kinds = ", ".join(f.kind for f in self.failures) or "none"
        self.recorder.composer.lines = (
            f"seed {self.cfg.seed}  item {item + 1}  buffer {describe_buffer(self.cfg.buffer_cm, self.cfg.buffer_mode)}"
            f"  noise {self.cfg.noise}",
            f"packed {len(self.placed)}  utilization {100 * uti:.1f}%", f"failures: {kinds}")

    def judge_lost(self, item: int) -> bool:
        """A box that left the source bin other than in the cup (lifted along with the picked
        box and shaken off, or pushed over the rim) and lies in neither bin is a dropped box."""
        lost = {b.index for b in self.cell.true_boxes() if b.location == "elsewhere"} - self.lost
        self.lost |= lost
        if lost and not any(f.item == item and f.kind == "dropped" for f in self.failures):  # not the cup's own drop
            self.failures += [Failure(item, "dropped", f"box {i} left the source bin without the cup and fell outside the bins")
                              for i in sorted(lost)]
        return bool(lost)

    # ------------------------------------------------------------------ one item
    def look_at_bin(self) -> BinView | str:
        """The packing cameras' look fused into the map (with the placement memory where on), or
        why the episode ends (`no_heightmap`)."""
        packing = self.look_into_packing_bin()
        memory_record = None
        if self.heightmap_config.memory:  # the frames fused with the robot's placement memory (perception.bin_map)
            mapped = build_map(packing, self.grid, self.memory, self.heightmap_config)
            hm, self.memory, memory_record = mapped.heightmap, mapped.memory, mapped.record()
        else:
            hm = build_heightmap(packing, self.grid, self.heightmap_config)
        if not hm.ok:
            return f"no_heightmap: {hm.reason}"
        truth = true_heightmap(self.cell.true_boxes(), self.frame)
        deep = true_heightmap(self.cell.true_boxes(), self.frame, SLIVER_M)
        if memory_record is not None:  # judging: how far the map reads below the truth (beyond its rounding)
            memory_record["under_max_mm"] = _mm(max(0.0, -float((hm.heightmap * self.frame.cell - deep).min())
                                                    - hm.round_margin_m))
        planned_on = close_gaps(hm.heightmap, self.heightmap_config.close_gaps_cells, self.bin_size[2])
        return BinView(packing, hm, planned_on, truth, deep, memory_record)

    def choose_for(self, m: BoxMeasurement, view: BinView) -> Choice:
        """`choose` for the measured box `m` on the map of `view`."""
        return Choice(*self.choose(view.planned_on, view.hm, m, self.sigmas(m, view.hm.noisy), view.packing[0].depth))

    def box_to_pack(self, item: int) -> tuple[int, BoxMeasurement, Choice, BinView, int | None] | str:
        """The next box in the hand with its plan: from the source, or with a staging shelf the
        best of the box in hand and the staged ones (`cell.staging.Shelf.decide`); or why the
        episode ends."""
        while True:
            box, m, why = self.pick_and_measure()
            if box is None and not (why == "source_empty" and self.shelf is not None and self.shelf.staged()):
                return why
            if box is None:  # the last placement left the arm over the packing bin, in its cameras' view
                self.cell.park()
            view = self.look_at_bin()
            if isinstance(view, str):
                return view
            hand = None if m is None else self.choose_for(m, view)
            decided = None if self.shelf is None else self.shelf.decide(item, box, m, hand, view)
            if decided == AGAIN:
                continue
            if isinstance(decided, str):
                return decided
            if decided is not None:
                return (*decided[:3], view, decided[3])
            assert box is not None and m is not None and hand is not None
            if hand.plan is None:
                if not hand.vetoed:  # judged on the truth: would the same item have fitted the true surface?
                    sizes = self.planned_sizes(m, self.sigmas(m, view.hm.noisy))
                    self.false_no_fit = fits_on_truth(view.truth, self.frame, self.item_cells(sizes[0], m))
                return "no_stable_fit" if hand.vetoed else "no_fit"
            return box, m, hand, view, None

    def step(self, item: int) -> str | None:
        """Handle one item; the reason the episode ends, or None to go on."""
        self.item_started = (float(self.cell.data.time), self.cell.tcp_path_m)
        chosen = self.box_to_pack(item)
        if isinstance(chosen, str):
            return chosen
        box, m, choice, view, from_slot = chosen
        truth_in_hand, told, true_payload = self.cell.true_box(box), self.cell.payload, self.cell.true_payload()
        hm, planned_on, packing, memory_record = view.hm, view.planned_on, view.packing, view.memory_record
        hm_err = hm.heightmap * self.frame.cell - view.truth  # signed: over-reads cost space, under-reads boxes
        below_deep = hm.heightmap * self.frame.cell - view.deep
        sigmas = self.sigmas(m, hm.noisy)
        obs, plan, size, vetoed = choice.obs, choice.plan, choice.size, choice.vetoed
        assert plan is not None
        before = {j: self.cell.true_box(j).pos.copy() for j in self.placed}
        grasp = self.grasp(m)
        taken: list[dict[str, Any]] = []  # slots found occupied or out of reach, the box brought back up
        while True:
            p, c = plan.placement, self.frame.cell
            bx, by = (m.width, m.length) if p.rotated else (m.length, m.width)
            target = self.in_footprint(self.cell.off_the_walls(plan.target, plan.yaw, grasp), p, planned_on, (bx, by))
            outcome = self.cell.place(target, plan.yaw, grasp, seen=self.surfaces_beside(planned_on, p))
            if not outcome.retreated:
                break
            taken.append({"plan": {k: getattr(p, k) for k in ("x", "y", "z", "rotated")}, "kind": outcome.failure,
                          **outcome.set_down, "detail": outcome.detail})
            if len(taken) > self.cfg.place_replans:
                break
            corners = frozenset((t["plan"]["x"], t["plan"]["y"], t["plan"]["rotated"]) for t in taken)
            obs, replanned, size, rejected = self.choose(planned_on, hm, m, sigmas, packing[0].depth, corners)
            vetoed += rejected
            if replanned is None:
                break
            self.carried(outcome.max_contact_force)  # the way back up with the box: a carrying move that went on
            plan = replanned
        cells = self.item_cells(size, m)
        if outcome.failure in ("ik", "set_down"):  # the box is still in the hand: not placed, nothing to judge
            tried = f"; {len(taken)} slots tried" if len(taken) > 1 else ""
            self.failures.append(Failure(item, OUTCOME_KINDS[outcome.failure], f"place: {outcome.detail}{tried}"))
            return "failure"
        self.carried(outcome.max_contact_force, failed=outcome.failure is not None)
        self.cell.settle(self.cfg.settle_s)
        self.placed.append(box)
        x, y = target[:2] - self.frame.origin[:2]
        self.believed.append(PlacedBox(x - bx / 2, x + bx / 2, y - by / 2, y + by / 2, plan.placement.z * c + m.height,
                                       0.0 if sigmas is None else max(sigmas.across_length, sigmas.across_width)))
        if self.heightmap_config.memory:  # the measured box where it was released, its top checked by the next look
            self.memory.append(RememberedBox(box, (m.length, m.width, m.height), (float(x), float(y)), plan.yaw,
                                             plan.placement.z * c))
        final = self.cell.true_box(box)
        failures = [Failure(item, OUTCOME_KINDS[outcome.failure], outcome.detail)] if outcome.failure else []
        neighbours = {j: self.cell.true_box(j) for j in before}
        hurt = judge_neighbours(item, before, neighbours, self.cfg)
        failures += judge_placed(item, final, self.frame, self.cfg, (target, plan.yaw), self.cell_config.judge) + hurt
        self.collapsed += bool(hurt)  # an earlier box moved or tilted past the limits by this placement (RoboBPP)
        self.failures += failures
        true_dims = (max(truth_in_hand.footprint), min(truth_in_hand.footprint), truth_in_hand.height)
        self.items.append({
            "item": item, "box": box,
            "measured_mm": [_mm(m.length), _mm(m.width), _mm(m.height)],
            "true_mm": [_mm(v) for v in true_dims],
            "dim_error_mm": _mm(max(abs(a - b) for a, b in zip((m.length, m.width, m.height), true_dims))),
            "cells": list(cells),
            "planned_mm": [_mm(v) for v in size],
            "clearance_mm": [_mm(v) for v in plan.fit.clearance.as_list()],  # -x, +x, -y, +y in the bin
            **({} if sigmas is None else {
                "needed_mm": [_mm(v) for v in plan.fit.needed.as_list()],
                "sigma_mm": dict(zip("xy", (_mm(v) for v in sigmas.along_axes(plan.placement.rotated))),
                                 centre=_mm(sigmas.centre), yaw_deg=round(math.degrees(sigmas.yaw), 4))}),
            "plan": {k: getattr(plan.placement, k) for k in ("x", "y", "z", "rotated")},
            "target_mm": [_mm(v) for v in target], "final_mm": [_mm(v) for v in final.bottom_center],
            "placement_error_mm": _mm(np.linalg.norm(final.bottom_center[:2] - target[:2])),
            "yaw_error_deg": axis_yaw_error(plan.yaw, final, self.cell_config.judge.misplaced_mm),
            "set_down": outcome.set_down,  # where the wrist felt the support against the plan; a retry's shift
            "replanned": taken,  # plans whose slot the set-down found occupied or the arm could not reach, before this one
            "heightmap_error_mm": heightmap_errors(hm_err, below_deep),
            "max_contact_n": round(outcome.max_contact_force, 3),
            # what the controller was told hangs on the cup against the truth (cell.robot.payload)
            "payload": {"told_kg": round(told.mass, 4), "true_kg": round(true_payload.mass, 4),
                        "com_error_mm": _mm(np.linalg.norm(told.com - true_payload.com))},
            "pick_load": self.pick_load,
            "pick_tier": self.pick_tier,
            "pick_attempts_failed": self.attempts,  # stuck, blocked, no seal, ... before this box was picked
            "decision_ms": round(plan.decision_ms, 3),
            "cycle_s": round(float(self.cell.data.time) - self.item_started[0], 4),  # simulated, pick to settled
            "trajectory_m": round(self.cell.tcp_path_m - self.item_started[1], 4),  # the TCP's path
            "plans_rejected": vetoed,
            **({} if self.shelf is None else {"from_slot": from_slot}),  # the shelf's slot it was picked back from
            "failures": [f.kind for f in failures],
            **({} if memory_record is None else {"memory": memory_record}),
        })
        return "failure" if failures else None

    def record(self, end_reason: str, wall_s: float, setup_s: float) -> EpisodeRecord:
        cfg, packed = self.cfg, self.items
        reason, _, detail = end_reason.partition(": ")
        warnings = self.cell.physics_warnings()
        detail = "; ".join(filter(None, [detail, instability(warnings)]))
        planned_cells = sum(int(np.prod(it["cells"])) for it in packed)
        inflated_m3 = sum(it["planned_mm"][0] * it["planned_mm"][1] * it["measured_mm"][2] for it in packed) / 1e9
        loss = (planned_cells * self.frame.cell**3 - inflated_m3) / float(np.prod(self.frame.inner_size))
        return EpisodeRecord(
            episode=0, seed=cfg.seed, policy=cfg.policy, buffer_cm=cfg.buffer_cm, noise=cfg.noise,
            items_packed=len(packed),
            utilization=round(true_utilization(self.cell.true_boxes(), self.frame), 6),
            success=not self.failures and reason in NORMAL_ENDS, failures=list(self.failures),
            placement_error_mm=Stat.of(it["placement_error_mm"] for it in packed),
            dim_error_mm=Stat.of(it["dim_error_mm"] for it in packed),
            heightmap_error_mm=Stat(
                Stat.of(it["heightmap_error_mm"]["mean"] for it in packed).mean,
                Stat.of(it["heightmap_error_mm"]["max"] for it in packed).max),
            wall_s=round(wall_s, 3), setup_s=round(setup_s, 3), sim_s=round(float(self.cell.data.time), 4),
            planned_utilization=round(planned_cells / float(np.prod(self.bin_size)), 6),
            discretization_loss=round(float(loss), 6),
            boxes_lost=sum(b.location == "elsewhere" for b in self.cell.true_boxes()),
            end_reason=reason, end_detail=detail[:MAX_DETAIL],
            decision_ms=round(float(np.mean([it["decision_ms"] for it in packed])), 3) if packed else None,
            false_no_fit=self.false_no_fit if reason == "no_fit" else None,
            collapsed=self.collapsed, dangerous_ops=self.dangerous_ops, carrying_moves=self.moves,
            trajectory_m=round(self.cell.tcp_path_m, 3),
            cycle_s=round(float(self.cell.data.time) / len(packed), 4) if packed else None,
            plans_rejected=self.plans_rejected,
            station_check=self.station_check,
            staging=None if self.shelf is None else self.shelf.record(),
            physics_warnings=warnings,
            items=packed,
            **provenance(self.cell_config, cfg, getattr(self.policy, "checkpoint_sha256", "")),
        )


def run_episode(cell_config: CellConfig, cfg: EpisodeConfig, video: VideoOutput | None = None,
                progress: bool = False) -> EpisodeRecord:
    """One full episode; the record's `episode` index and `key` are set by the caller."""
    t0 = time.perf_counter()
    ep = Episode(cell_config, cfg)
    setup_s = time.perf_counter() - t0
    limit = cfg.max_items or len(ep.cell.boxes_spec)  # no pile outlasts its own boxes
    end = "max_items" if cfg.max_items else "source_empty"
    filming = EpisodeRecorder(ep.cell, video) if video else contextlib.nullcontext()
    try:
        with filming as ep.recorder, tqdm(total=limit, unit="item", desc=f"seed {cfg.seed}", disable=not progress,
                                          leave=False) as bar:
            if ep.perception.measure.check_station:
                ep.check_station()
            for item in range(limit):
                ep.show_status(item)
                reason = ep.step(item)
                if ep.judge_lost(item) and reason is None:
                    reason = "failure"
                if reason is not None:
                    end = reason
                    break
                bar.update()
            if ep.recorder is not None:  # one still second of the final state
                ep.show_status(len(ep.items))
                for _ in range(int(ep.recorder.settings.fps)):
                    ep.recorder.capture()
    finally:
        ep.cameras.close()
    return ep.record(end, time.perf_counter() - t0, setup_s)


@dataclass(frozen=True)
class EpisodeWithVideo:
    """`run_episode` filming each episode to `out_dir/episode_seed<seed>.mp4` (picklable)."""

    out_dir: Path
    settings: VideoSettings

    def __call__(self, cell_config: CellConfig, cfg: EpisodeConfig) -> EpisodeRecord:
        return run_episode(cell_config, cfg, VideoOutput(video_file(self.out_dir, cfg.seed), self.settings),
                           progress=True)
