"""Many seeded episodes across buffers and noise profiles, on a process pool or on Ray.

Each finished episode is appended to `episodes.jsonl` at once (see `cell.records`), so
a stopped sweep loses at most the episodes still running, and a rerun with the same
output skips every episode whose record is already there (matched by the hash of its
full cell and episode configuration). An episode that raises is recorded with its
error and the sweep goes on. Ray is optional: with an address the same code runs on
a cluster whose nodes have `gopt-cell` installed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import os
import socket
import threading
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from tqdm import tqdm

from cell.code_identity import adopt, code_identity
from cell.episode_config import EpisodeConfig, with_buffer
from cell.records import JsonlAppender, crash_record, make_out_dir, provenance, read_jsonl
from policy.errors import InputError
from policy.registry import checkpoint_sha256

# `run_episode(cell_config, episode_config) -> EpisodeRecord`, or a stand-in in tests.
EpisodeFn = Callable[[Any, EpisodeConfig], Any]
BACKENDS = ("local", "ray")
EPISODES_FILE = "episodes.jsonl"


@dataclass(frozen=True)
class Job:
    episode: int  # index within its (buffer, noise) group; seed = base seed + episode
    config: EpisodeConfig
    key: str
    cell: Any = None  # the job's own cell config where an axis of the sweep changes it (staging); None: the sweep's


def _plain(obj: Any) -> Any:
    return dataclasses.asdict(obj) if dataclasses.is_dataclass(obj) else obj


def episode_key(cell_config: Any, episode_config: EpisodeConfig) -> str:
    """Identity of an episode: equal keys mean the same episode, so resume can skip it.

    The cell config's own `episode` section (the base the flags overrode) is left out:
    the episode config given here is what runs. The contents of the files it names count
    too (the policy's weights, the box catalog), so a rewritten checkpoint or catalog at
    the same path is a new episode, and so does the code (`provenance`'s `commit`: version,
    git commit, dirty flag), so a sweep resumed after a code change re-runs what other code made.
    """
    cell = _plain(cell_config)
    if isinstance(cell, dict):
        cell.pop("episode", None)
    made_by = made_by_files(cell_config, episode_config)
    blob = json.dumps([cell, _plain(episode_config), made_by], sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def made_by_files(cell_config: Any, cfg: EpisodeConfig) -> dict[str, Any]:
    """The record's provenance fields for an episode before it runs (the weights' hash of
    the file the policy will load)."""
    return provenance(cell_config, cfg, checkpoint_sha256(cfg.policy, cfg.checkpoint or None))


def grid_jobs(
    cell_config: Any, base: EpisodeConfig, buffers: Sequence[float | str], noises: Sequence[str],
    episodes: int, policies: Sequence[str] = (), stagings: Sequence[int] = (),
) -> list[Job]:
    """Policies x staging shelves (slots) x buffers (cm, or `adaptive`) x noises x `episodes` seeds;
    every cell of the grid gets the same seeds (`policies` empty: the base config's policy alone;
    `stagings` empty: the cell config's own shelf); checkpoint `auto` is chosen for each policy
    and buffer (`cell.item_stream.resolve_checkpoint`)."""
    from cell.config import with_staging  # the cell's config module: not for a stand-in cell
    from cell.item_stream import resolve_checkpoint

    jobs = []
    for policy in policies or (base.policy,):
        for slots in stagings or (None,):
            cell = None if slots is None else with_staging(cell_config, slots)
            for noise in noises:
                for buffer in buffers:
                    chosen = resolve_checkpoint(cell_config, dataclasses.replace(with_buffer(base, buffer), policy=policy))
                    for i in range(episodes):
                        cfg = dataclasses.replace(chosen, noise=noise, seed=base.seed + i)
                        jobs.append(Job(i, cfg, episode_key(cell_config if cell is None else cell, cfg), cell))
    return jobs


def attempt(episode_fn: EpisodeFn, cell_config: Any, job: Job) -> dict[str, Any]:
    """Run one job; a crash becomes a failed record carrying the error, never a lost episode."""
    cell_config = cell_config if job.cell is None else job.cell
    try:
        record = episode_fn(cell_config, job.config)
        record.episode, record.key = job.episode, job.key
        json.dumps(record.to_dict(), allow_nan=False)  # a NaN or odd type would stop the writer later
    except Exception as exc:  # noqa: BLE001 - any crash is recorded, the sweep goes on
        where = traceback.extract_tb(exc.__traceback__)[-1]
        error = f"{type(exc).__name__}: {exc} ({Path(where.filename).name}:{where.lineno})"
        record = crash_record(job.episode, job.config, job.key, error, made_by_files(cell_config, job.config))
    return record.to_dict()


PARENT_CHECK_S = 1.0  # how often a pool worker looks whether its sweep is still alive


def _worker_init(parent: int, identity: dict[str, Any] | None = None) -> None:
    """Each worker owns one core (torch's and OpenMP's default thread pools would
    oversubscribe), and ends when the sweep `parent` that started it is killed (even
    before this ran): a pool's workers otherwise live on, running episodes nobody will
    record, on the cores of the rerun. Its records state the code identity the parent
    made the keys with (`identity`)."""
    os.environ["OMP_NUM_THREADS"] = "1"  # read when torch is first imported, in the episode
    if identity is not None:
        adopt(identity)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_CHECK_S)
        os._exit(1)

    threading.Thread(target=watch, name="sweep-parent-watch", daemon=True).start()


def _local(episode_fn: EpisodeFn, cell_config: Any, jobs: list[Job], workers: int) -> Iterator[dict]:
    if workers == 1:
        for job in jobs:
            yield attempt(episode_fn, cell_config, job)
        return
    # spawn, not fork: a forked MuJoCo/EGL or torch state is not safe to reuse.
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                             initargs=(os.getpid(), code_identity())) as pool:
        futures = [pool.submit(attempt, episode_fn, cell_config, job) for job in jobs]
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()


def connect_ray(address: str | None, workers: int) -> Any:
    """Start a local Ray instance (address None) or join a cluster; InputError if unreachable."""
    try:
        import ray
    except ImportError:
        raise InputError("backend 'ray' needs the optional extra: pip install 'gopt-cell[ray]'") from None
    if address not in (None, "auto"):
        host, _, port = address.removeprefix("ray://").rpartition(":")
        try:
            socket.create_connection((host or "127.0.0.1", int(port)), timeout=5).close()
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot reach Ray cluster at {address}: {exc}") from None
    # workers render depth headless: they need the same GL back-end as this process
    runtime_env = {"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "OMP_NUM_THREADS": "1"}}
    try:
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     object_store_memory=200 * 2**20, runtime_env=runtime_env)
        else:
            ray.init(address=address, log_to_driver=False, runtime_env=runtime_env)
    except Exception as exc:  # noqa: BLE001 - ray raises several types for "no cluster"
        raise InputError(f"cannot start or join Ray ({address or 'local'}): {exc}") from None
    return ray


def _ray(ray: Any, episode_fn: EpisodeFn, cell_config: Any, jobs: list[Job]) -> Iterator[dict]:
    remote = ray.remote(num_cpus=1)(attempt)
    fn_ref, cfg_ref = ray.put(episode_fn), ray.put(cell_config)
    pending = [remote.remote(fn_ref, cfg_ref, job) for job in jobs]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        ray.shutdown()


def run_jobs(
    jobs: list[Job], cell_config: Any, out_dir: str | Path, episode_fn: EpisodeFn,
    workers: int = 1, backend: str = "local", address: str | None = None, progress: bool = True,
) -> list[dict[str, Any]]:
    """Run the jobs not yet in `out_dir/episodes.jsonl`; return the records of all `jobs`."""
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    if workers < 1:
        raise InputError(f"workers must be at least 1, got {workers}")
    path = Path(out_dir) / EPISODES_FILE
    done = {r.get("key") for r in read_jsonl(path)}
    todo = [job for job in jobs if job.key not in done]
    ray = connect_ray(address, workers) if backend == "ray" and todo else None
    make_out_dir(out_dir)
    if todo:
        results = _ray(ray, episode_fn, cell_config, todo) if ray else _local(episode_fn, cell_config, todo, workers)
        with JsonlAppender(path) as out, tqdm(
            total=len(jobs), initial=len(jobs) - len(todo), unit="episode", disable=not progress
        ) as bar:
            for record in results:
                out.append(record)
                bar.update()
    by_key = {r["key"]: r for r in read_jsonl(path)}
    return [by_key[job.key] for job in jobs]
