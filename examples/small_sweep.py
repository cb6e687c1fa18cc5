"""A small sweep from Python: two buffers x two seeds, recorded into a folder.

    MUJOCO_GL=egl .venv/bin/python examples/small_sweep.py --out runs/small_sweep
        [--buffers 0.35 0.7] [--episodes 2] [--policy gopt] [--noise nominal] [--max-items 3]
        [--workers 1] [--config F.toml]

The Python API behind `gopt-cell sweep` (docs/architecture.md, "Python API"):
`grid_jobs` lays out the grid (every buffer gets the same seeds), `run_jobs` runs the jobs
not yet in OUT/episodes.jsonl (a rerun with the same folder skips the finished ones) and
returns every job's record as a dict; `sweep_rows` groups them as `sweep.csv` does.
"""

import argparse
import dataclasses

from cell.config import CellConfig
from cell.episode import run_episode
from cell.sweep import grid_jobs, run_jobs
from cell.sweep_report import sweep_rows
from policy.errors import InputError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="output folder (episodes.jsonl); a rerun resumes it")
    parser.add_argument("--buffers", type=float, nargs="+", default=[0.35, 0.7], help="buffers, cm (default 0.35 0.7)")
    parser.add_argument("--episodes", type=int, default=2, help="seeds per buffer, 0 .. N-1 (default 2)")
    parser.add_argument("--policy", default="gopt", help="gopt, a heuristic (bestfit, ...) or package.module:Name")
    parser.add_argument("--noise", default="nominal", help="sensing noise profile: none, nominal or high")
    parser.add_argument("--max-items", type=int, default=3, help="stop each episode after K items (default 3)")
    parser.add_argument("--workers", type=int, default=1, help="episodes in parallel (default 1)")
    parser.add_argument("--config", metavar="FILE.toml", help="cell configuration over the default cell")
    args = parser.parse_args()

    try:
        cell_config = CellConfig.from_toml(args.config) if args.config else CellConfig()
        # the config's [episode] table with the policy and cap on top; grid_jobs sets buffer, noise, seed
        base = dataclasses.replace(cell_config.episode, policy=args.policy, max_items=args.max_items)
        jobs = grid_jobs(cell_config, base, buffers=args.buffers, noises=[args.noise], episodes=args.episodes)
        records = run_jobs(jobs, cell_config, args.out, run_episode, workers=args.workers)
    except InputError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")

    for r in records:
        print(f"buffer {r['buffer_cm']:4.2f} cm seed {r['seed']}: {r['items_packed']} items, "
              f"utilization {100 * r['utilization']:.1f}%, {'success' if r['success'] else r['end_reason']}"
              f"{' ERROR ' + r['error'] if r['error'] else ''}")
    for row in sweep_rows(records):
        print(f"{row['policy']} noise {row['noise']} buffer {row['buffer_cm']:.2f} cm: {row['episodes']} episodes, "
              f"success {100 * row['success_rate']:.0f}%, mean utilization {100 * row['utilization_mean']:.1f}%")
    print(f"records: {args.out}/episodes.jsonl")


if __name__ == "__main__":  # the guard a process pool (--workers > 1) needs
    main()
