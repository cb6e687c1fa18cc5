"""What one pick-and-pack episode does and how its failures are judged.

Kept apart from the episode loop so `cell.config.CellConfig` can nest it (the loop
imports the config, not the other way round) and `--config FILE.toml` can set every
field in an `[episode]` table. Plain types only (0 and "" mean "none"), as the TOML
loader wants. The contact-force limit for `collision` is `motion.max_placement_force`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from policy.bounds import SEEDS, check_fields, within
from policy.errors import InputError

# Beyond a few cm a buffer costs a whole box width of space per item and stops being a
# safety margin.
MAX_BUFFER_CM = 5.0
# How the buffer B inflates each measured footprint (length and width) before it is rounded
# up to grid cells: `per_side` adds B on every side (neighbours stand 2B apart, the rule of
# every figure before buffer modes), `gap` adds B/2 on every side (neighbours stand B apart;
# the sum m + B is rounded up once, not each half). `adaptive` ignores B: each side that faces
# something gets the margin the cell's own error estimate asks for (cell.planning.clearance).
FIXED_BUFFER_MODES = ("per_side", "gap")
BUFFER_MODES = (*FIXED_BUFFER_MODES, "adaptive")
ADAPTIVE = "adaptive"
MAX_ITEMS_CAP = 100_000  # `max_items` at most (a pile holds at most cell.config.MAX_PILE_BOXES)
CELL_TOL = 1e-6  # metres -> cells rounds up; only float noise on an exact multiple is forgiven


def inflated(length_m: float, buffer_cm: float, mode: str) -> float:
    """A measured edge with the fixed buffer the mode adds to it, in metres."""
    return length_m + (2.0 if mode == "per_side" else 1.0) * buffer_cm / 100.0


def clearance_per_side(buffer_cm: float, mode: str) -> float:
    """The least clearance a fixed buffer leaves each side of a box in its planned cells, in
    metres (rounding up to cells only adds to it); 0 for the adaptive buffer (its margins
    depend on each side's neighbour)."""
    return 0.0 if mode == ADAPTIVE else (inflated(0.0, buffer_cm, mode) / 2.0)


def to_cells(length_m: float, cell: float) -> int:
    """A measured length in whole grid cells, rounded up (only float noise on an exact multiple is forgiven)."""
    return int(math.ceil(length_m / cell - CELL_TOL))


def buffer_label(buffer_cm: float, mode: str) -> str:
    """How a record's buffer reads in tables and on the command line: `0.7`, or `adaptive`."""
    return ADAPTIVE if mode == ADAPTIVE else f"{buffer_cm:g}"


def with_buffer(cfg: "EpisodeConfig", buffer: float | str, mode: str | None = None) -> "EpisodeConfig":
    """`cfg` with a buffer as the command line gives it: cm, or `adaptive`; `mode` a fixed
    mode for a number (default: the config's, per_side where the config's is adaptive)."""
    if buffer == ADAPTIVE:
        if mode is not None:
            raise InputError("the adaptive buffer has no --buffer-mode: give one or the other")
        return replace(cfg, buffer_cm=0.0, buffer_mode=ADAPTIVE)
    fixed = mode or (cfg.buffer_mode if cfg.buffer_mode != ADAPTIVE else "per_side")
    return replace(cfg, buffer_cm=float(buffer), buffer_mode=fixed)


def describe_buffer(buffer_cm: float, mode: str) -> str:
    """`0.7 cm per_side`, or `adaptive`: for logs and the video's overlay."""
    return ADAPTIVE if mode == ADAPTIVE else f"{buffer_cm:g} cm {mode}"


AUTO_CHECKPOINT = "auto"  # `--checkpoint auto`, the default
SHIPPED_CHECKPOINT = "shipped"  # `--checkpoint shipped`


@dataclass(frozen=True)
class EpisodeConfig:
    policy: str = "gopt"
    # AUTO_CHECKPOINT: the one in policy/checkpoints/ fine-tuned for the cell, catalog and buffer,
    # else the shipped one (cell.item_stream.resolve_checkpoint); SHIPPED_CHECKPOINT or "": the
    # shipped one; else a weights file
    checkpoint: str = AUTO_CHECKPOINT
    buffer_cm: float = 0.7  # the paper's real-cell buffer (0 and unused when adaptive)
    buffer_mode: str = "per_side"  # BUFFER_MODES
    noise: str = "nominal"  # sensing noise profile (perception.noise)
    max_items: int = within(0, f"[0, {MAX_ITEMS_CAP}]")  # 0: until the source bin is empty or nothing fits
    # "": the policy decides alone; "K,M,D": each decision deliberated with Monte-Carlo rollouts
    # (policy.deliberate) over futures drawn from the pile's catalog (cell.planning.futures)
    deliberate: str = ""
    seed: int = within(0, SEEDS)
    # Failure thresholds.
    tilt_limit_deg: float = within(10.0, "(0, 90]")  # a settled box tilted more than this has toppled
    displacement_limit_mm: float = within(10.0, "(0, 1000]")  # a placed neighbour moved more than this
    rim_margin_mm: float = within(5.0, "(0, 1000]")  # tolerated overhang past the walls or above the rim
    settle_s: float = within(1.5, "(0, 60]")  # longest extra wait for the bin to come to rest after a release
    # The cell's own check of the policy's choice (cell.planning.support): the footprint centre must
    # lie this far inside the support measured on the heightmap eroded by `support_erosion_cells`
    # (0 turns that margin off)
    support_margin_cells: float = within(0.5, "[0, 10]")
    support_erosion_cells: int = within(1, "[0, 10]")
    support_noisy_tolerance_cells: int = within(1, "[0, 10]")  # on a noisy heightmap, cells this close below carry too
    # a placement the arm could not finish with the box still in the cup (the set-down met
    # something above its plan twice: at 0 cm a neighbour placed 1-2 mm into the slot; or the
    # way down was out of reach) brings the box back up; the policy then places it elsewhere,
    # its choices at the corners tried masked, at most this many times
    place_replans: int = within(3, "[0, 10]")

    def __post_init__(self) -> None:
        """InputError for values no experiment means."""
        if not (math.isfinite(self.buffer_cm) and 0.0 <= self.buffer_cm <= MAX_BUFFER_CM):
            raise InputError(f"buffer must be between 0 and {MAX_BUFFER_CM:g} cm, got {self.buffer_cm:g}")
        if self.buffer_mode not in BUFFER_MODES:
            raise InputError(f"buffer mode must be one of {', '.join(BUFFER_MODES)}, got {self.buffer_mode!r}")
        if self.buffer_mode == ADAPTIVE and self.buffer_cm != 0:
            raise InputError(f"the adaptive buffer sizes itself: leave buffer_cm at 0, got {self.buffer_cm:g}")
        if self.deliberate:
            from policy.deliberate import parse_budget  # torch: only when asked for

            parse_budget(self.deliberate)
        check_fields(self, "episode")
