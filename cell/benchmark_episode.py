"""`gopt-cell bench episode`: wall time per packed item and real-time factor of full
episodes, without video, pinned to one core."""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Any

from cell.commands.episode_args import episode_config, load_cell_config, positive_episodes
from cell.item_stream import resolve_checkpoint

TARGET_WALL_S_PER_ITEM = 2.0


def bench_episode(args: Any) -> dict[str, Any]:
    """Runs `episodes` seeded episodes (default 1) of the cell `run` would build from the
    same flags and sums their time and items. Reads the optional episode flags of `run`
    (`cell`, `config`, `catalog`, `policy`, `noise`, `buffer_cm`, `buffer_mode`, `seed`,
    `max_items`) and `episodes` from `args`.

    `wall_s_per_item` includes building each cell (scene, pile drop, IK seeds), as a
    user waits for it; `loop_s_per_item` leaves that out. `sim_s / wall_s` is the
    real-time factor of the whole loop (physics, rendering, perception, planning). CPU
    seconds are reported too: on a shared machine they are what the work itself cost.
    """
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ.setdefault("LP_NUM_THREADS", "1")  # llvmpipe, read when the GL context is made
    affinity = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(affinity)})
    try:
        import torch

        torch.set_num_threads(1)
        from cell.episode import check_episode_inputs, run_episode

        cell_config = load_cell_config(args)
        cfg = resolve_checkpoint(cell_config, episode_config(args, cell_config))
        check_episode_inputs(cfg)
        episodes = getattr(args, "episodes", None)
        episodes = positive_episodes(1 if episodes is None else episodes)  # 0 is an error, not one episode
        cpu = time.process_time()
        records = [run_episode(cell_config, dataclasses.replace(cfg, seed=cfg.seed + i)) for i in range(episodes)]
        cpu = time.process_time() - cpu
    finally:
        os.sched_setaffinity(0, affinity)
    items = sum(r.items_packed for r in records)
    wall = sum(r.wall_s for r in records)
    setup = sum(r.setup_s for r in records)
    sim = sum(r.sim_s for r in records)

    def per_item(x: float) -> float | None:
        return round(x / items, 3) if items else None

    return {
        "policy": cfg.policy, "noise": cfg.noise, "buffer_cm": cfg.buffer_cm, "buffer_mode": cfg.buffer_mode,
        "cell_preset": cell_config.preset or "default", "catalog": records[0].catalog, "episodes": episodes, "items_packed": items,
        "end_reasons": [r.end_reason for r in records],
        "wall_s": round(wall, 3), "setup_s": round(setup, 3), "sim_s": round(sim, 3), "cpu_s": round(cpu, 3),
        "wall_s_per_item": per_item(wall), "loop_s_per_item": per_item(wall - setup), "cpu_s_per_item": per_item(cpu),
        "real_time_factor": round(sim / wall, 2) if wall else None,
        "real_time_factor_cpu": round(sim / cpu, 2) if cpu else None,
        "target_wall_s_per_item": TARGET_WALL_S_PER_ITEM,
    }
