"""`Episode`: one pick-and-pack episode's state and its per-item step, judged against the simulator's truth.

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

import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from cell.cameras import CameraRenderer
from cell.config import CellConfig
from cell.episode.judge import EpisodeJudging
from cell.episode.picking import EpisodePicking, Picked
from cell.episode.placing import Choice, Decisions, EpisodePlacing, answered
from cell.episode.recording import EpisodeRecording
from cell.episode.sensing import BinView, EpisodeSensing
from cell.episode_config import ADAPTIVE, EpisodeConfig, clearance_per_side
from cell.ground_truth import fits_on_truth
from cell.item_stream import resolve_checkpoint
from cell.planning.calibration import Calibration, calibration_path, load_calibration
from cell.planning.clearance import PlacedBox
from cell.planning.futures import future_item_cells
from cell.robot.lift import FaceCandidates
from cell.records import Failure
from cell.failures import OUTCOME_KINDS
from cell.scene.bins import bin_grid
from cell.sim import Cell
from cell.staging import AGAIN, Shelf
from cell.video import CellFrames
from perception.bin_map import RememberedBox
from perception.camera import DepthFrame
from perception.measure import BoxMeasurement
from perception.noise import SensorNoise, noise_profile
from perception.picking import PickTarget, Tier
from perception.station_check import StationCorrection
from policy.observation import build_observation
from policy.registry import make_deliberate, make_policy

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


class Episode(EpisodeSensing, EpisodePicking, EpisodePlacing, EpisodeJudging, EpisodeRecording):
    """The state of one running episode: the cell, its sensors, the policy and the log."""

    def __init__(self, cell_config: CellConfig, cfg: EpisodeConfig) -> None:
        cfg = resolve_checkpoint(cell_config, cfg)  # "auto" (the default): the cell's fine-tuned weights, if any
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
        self.grid, self.source_grid = bin_grid(cell_config, "packing"), bin_grid(cell_config, "source")
        src, bins = cell_config.bins.source, cell_config.bins
        # the rim band perception registers each frame on is that bin's own wall
        self.pick_config = replace(self.perception.picking, rim_wall_m=src.wall_thickness,
                                   cup_radius_m=cell_config.suction.cup_diameter / 2)
        # the boxes the pile is drawn from, which a face seen may be (`[perception.picking] prefer = "pack"`)
        self.pick_catalog = self.cell.catalog.size_distribution() if self.pick_config.prefer == "pack" else None
        # a sliver at a cell's side is left free only where the buffer keeps a box planned there twice as far
        sliver = min(self.perception.heightmap.edge_sliver_m, clearance_per_side(cfg.buffer_cm, cfg.buffer_mode) / 2)
        self.heightmap_config = replace(self.perception.heightmap, rim_wall_m=bins.packing.wall_thickness,
                                        memory_reach_m=self.cell.catalog.max_edge, edge_sliver_m=sliver)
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
        self.recorder: CellFrames | None = None  # the video's frames (an EpisodeRecorder where filmed)
        self.pick_load: dict[str, float] = {}  # peak cup load lifting the item in hand out of the pile
        self.pick_tier = ""  # the tier of the face the item in hand was picked by (perception.picking.Tier)
        self.lost: set[int] = set()  # boxes found in neither bin (judged after every item)
        # ... of them those the pile's drop left outside the source bin (judging: the robot did not lose them)
        self.outside_at_start: frozenset[int] = frozenset()
        self.judge_lost(None)
        # faces left for later (Episode.pick), kept across items: (point, radius, TUBE_BLOCKED or LATER)
        self.later: list[tuple[np.ndarray, float, Tier]] = []
        self.attempts: list[dict[str, str]] = []  # the item's failed pick attempts before the box in hand
        self.end_attempts: list[dict[str, str]] = []  # ... of the item the episode ended on before placing it
        self.plans_rejected = 0  # the policy's choices the cell's support check vetoed, all items
        # execution metrics (RoboBPP's Execution level): placements that moved an earlier box,
        # carrying moves (placements, put-backs) and those of them that met something hard
        self.collapsed = self.moves = self.dangerous_ops = 0
        self.false_no_fit: bool | None = None  # set where the episode ends no_fit (judged on the truth)
        self.item_started = (0.0, 0.0)  # sim time and TCP path when the item in hand was started
        self.shelf = Shelf(self) if cell_config.staging.slots else None  # the staging shelf, if the cell has one
        self.picked: Picked | None = None  # where the box in hand came from in the source bin
        self.candidates: FaceCandidates | None = None  # what the face being picked can be (cell.robot.lift)
        self.retry: tuple[DepthFrame, PickTarget] | None = None  # a heavy box's next attempt (Episode.heavy_retry)
        self.retrying = False  # the attempt under way is that retry

    def box_to_pack(self, item: int) -> Decisions[tuple[int, BoxMeasurement, Choice, BinView, int | None] | str]:
        """The next box in the hand with its plan: from the source, or with a staging shelf the
        best of the box in hand and the staged ones (`cell.staging.Shelf.decide`, which plans the
        staged ones with the episode's own policy); or why the episode ends. The policy answers the
        hand's observations (a generator, `Decisions`)."""
        while True:
            box, m, why = self.pick_and_measure()
            if box is None and not (why == "source_empty" and self.shelf is not None and self.shelf.staged()):
                return why
            if box is None:  # the last placement left the arm over the packing bin, in its cameras' view
                self.cell.park()
            view = self.look_at_bin()
            if isinstance(view, str):
                return view
            hand = None if m is None else (yield from self.choices_for(m, view))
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

    def item_steps(self, item: int) -> Decisions[str | None]:
        """Handle one item; the reason the episode ends, or None to go on. A generator: the
        policy answers each observation it yields (`step` answers them with the episode's own)."""
        self.item_started = (float(self.cell.data.time), self.cell.tcp_path_m)
        chosen = yield from self.box_to_pack(item)
        if isinstance(chosen, str):
            self.end_attempts = list(self.attempts)  # no item record holds them
            return chosen
        box, m, choice, view, from_slot = chosen
        in_hand = self.cell.true_box(box), self.cell.payload, self.cell.true_payload()  # for the record
        before = {j: self.cell.true_box(j).pos.copy() for j in self.placed}  # the judge's: what this placement moved
        done = yield from self.place_chosen(m, choice, view)
        outcome = done.outcome
        if outcome.failure in ("ik", "set_down"):  # the box is still in the hand: not placed, nothing to judge
            tried = f"; {len(done.taken)} slots tried" if len(done.taken) > 1 else ""
            self.failures.append(Failure(item, OUTCOME_KINDS[outcome.failure], f"place: {outcome.detail}{tried}"))
            return "failure"
        self.carried(outcome.max_contact_force, failed=outcome.failure is not None)
        self.cell.settle(self.cfg.settle_s)
        self.remember(box, m, done)
        failures, final = self.judge_item(item, box, done, before)
        self.items.append(self.item_record(item, box, m, view, done, in_hand, failures, final, from_slot))
        return "failure" if failures else None

    def step(self, item: int) -> str | None:
        """`item_steps` answered by the episode's own policy."""
        return answered(self.item_steps(item), self.policy.select)

    def steps(self) -> Decisions[str]:
        """The whole episode, item by item after the station's check, until it ends: the reason
        (a generator, as `item_steps`; `cell.episode.env.PickAndPackEnv` drives it)."""
        if self.perception.measure.check_station:
            self.check_station()
        limit = self.cfg.max_items or len(self.cell.boxes_spec)  # no pile outlasts its own boxes
        for item in range(limit):
            self.show_status(item)
            reason = yield from self.item_steps(item)
            if self.judge_lost(item) and reason is None:
                reason = "failure"
            if reason is not None:
                return reason
        return "max_items" if self.cfg.max_items else "source_empty"
