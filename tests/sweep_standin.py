"""A cheap, deterministic stand-in for `run_episode` to test the sweep machinery.

Its numbers are simple functions of the seed and buffer (so tests can check every
record exactly); seed 13 raises, to prove a crash is recorded and does not stop a sweep.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from cell.config import PileConfig
from cell.episode_config import EpisodeConfig
from cell.records import EpisodeRecord, Failure, Stat

CRASH_SEED = 13


@dataclass(frozen=True)
class StandInCell:
    name: str = "stand-in"
    sleep_s: float = 0.0
    preset: str = ""
    pile: PileConfig = field(default_factory=PileConfig)  # the catalog its records name


def standin_episode(cell: StandInCell, cfg: EpisodeConfig) -> EpisodeRecord:
    time.sleep(cell.sleep_s)
    if cfg.seed == CRASH_SEED:
        raise RuntimeError("physics went unstable")
    failed = cfg.buffer_cm == 0 and cfg.seed % 2 == 1  # odd seeds fail without a buffer
    return EpisodeRecord(
        episode=-1, seed=cfg.seed, policy=cfg.policy, buffer_cm=cfg.buffer_cm, noise=cfg.noise,
        items_packed=10 + cfg.seed % 3, utilization=0.7 - 0.05 * cfg.buffer_cm + 0.001 * cfg.seed,
        success=not failed,
        failures=[Failure(item=3, kind="collision", detail="82 N")] if failed else [],
        placement_error_mm=Stat.of([1.0, 2.0 + cfg.seed]), wall_s=time.perf_counter() % 1, sim_s=12.5,
    )
