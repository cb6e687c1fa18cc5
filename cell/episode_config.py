"""What one pick-and-pack episode does and how its failures are judged.

Kept apart from the episode loop so `cell.config.CellConfig` can nest it (the loop
imports the config, not the other way round) and `--config FILE.toml` can set every
field in an `[episode]` table. Plain types only (0 and "" mean "none"), as the TOML
loader wants. The contact-force limit for `collision` is `motion.max_placement_force`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from policy.errors import InputError

# Beyond a few cm a buffer costs a whole box width of space per item and stops being a
# safety margin.
MAX_BUFFER_CM = 5.0
# How the buffer B inflates each measured footprint (length and width) before it is rounded
# up to grid cells: `per_side` adds B on every side (neighbours stand 2B apart, the rule of
# every figure before buffer modes), `gap` adds B/2 on every side (neighbours stand B apart;
# the sum m + B is rounded up once, not each half).
BUFFER_MODES = ("per_side", "gap")


def inflated(length_m: float, buffer_cm: float, mode: str) -> float:
    """A measured edge with the buffer the mode adds to it, in metres."""
    return length_m + (2.0 if mode == "per_side" else 1.0) * buffer_cm / 100.0


@dataclass(frozen=True)
class EpisodeConfig:
    policy: str = "gopt"
    checkpoint: str = ""  # "": the policy's shipped checkpoint
    buffer_cm: float = 0.7  # the paper's real-cell buffer
    buffer_mode: str = "per_side"  # BUFFER_MODES
    noise: str = "nominal"  # sensing noise profile (perception.noise)
    max_items: int = 0  # 0: until the source bin is empty or nothing fits
    seed: int = 0
    # Failure thresholds.
    tilt_limit_deg: float = 10.0  # a settled box tilted more than this has toppled
    displacement_limit_mm: float = 10.0  # a placed neighbour moved more than this
    rim_margin_mm: float = 5.0  # tolerated overhang past the walls or above the rim
    settle_s: float = 1.5  # longest extra wait for the bin to come to rest after a release
    # The cell's own check of the policy's choice (cell.support): the footprint centre must
    # lie this far inside the support measured on the heightmap eroded by `support_erosion_cells`
    support_margin_cells: float = 0.5
    support_erosion_cells: int = 1
    support_noisy_tolerance_cells: int = 1  # on a noisy heightmap, cells this close below carry too

    def __post_init__(self) -> None:
        """InputError for values no experiment means."""
        if not (math.isfinite(self.buffer_cm) and 0.0 <= self.buffer_cm <= MAX_BUFFER_CM):
            raise InputError(f"buffer must be between 0 and {MAX_BUFFER_CM:g} cm, got {self.buffer_cm:g}")
        if self.buffer_mode not in BUFFER_MODES:
            raise InputError(f"buffer mode must be one of {', '.join(BUFFER_MODES)}, got {self.buffer_mode!r}")
        if self.max_items < 0:
            raise InputError(f"max items must be positive (0: no cap), got {self.max_items}")
        for f in fields(self):
            if f.name.endswith(("_deg", "_mm", "_s")):
                value = getattr(self, f.name)
                if not (math.isfinite(value) and value > 0):
                    raise InputError(f"episode.{f.name} must be a positive number, got {value}")
            elif f.name.endswith("_cells"):  # the support check's margins: 0 turns one off
                value = getattr(self, f.name)
                if not (math.isfinite(value) and value >= 0):
                    raise InputError(f"episode.{f.name} must be 0 or more, got {value}")
