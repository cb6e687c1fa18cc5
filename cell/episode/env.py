"""The physical episode as a Gymnasium env (`gopt_cell/PickAndPack-v0`), and `run_episode`, the one loop that drives it.

    env = gymnasium.make("gopt_cell/PickAndPack-v0", cell="paper", noise="nominal", buffer=0.7, seed=0)
    obs, info = env.reset()                  # builds the cell, picks and measures the first box
    policy = env.unwrapped.policy            # the config's (or bring one: it sees `env.unwrapped.observation`)
    while True:
        obs, reward, terminated, truncated, info = env.step(policy.select(env.unwrapped.observation))
        if terminated:
            break                            # info["end_reason"], info["record"]: the episode's record

The observation is the policy's (`policy.observation.Observation` as a dict: the measured
heightmap the policy plans on, the item, the EMS and the action mask); an action is one of
`2 * N_EMS` (`decode_action`). `step` places the box in hand where the action says, lets it
settle, judges it, then picks and measures the next box: the reward is the true volume fraction
of the packing bin the step added (`true_utilization`, judging only), `info["item"]` the placed
item's record. An action the cell's checks veto (the support under the box, the adaptive
clearance) or a slot the set-down finds taken leaves the box in the hand: the step returns the
same box's observation with that action masked out and `info["items"]` empty, as the loop has
always asked the policy again; a masked-out action changes nothing (`info["refused"]`). With a staging shelf
(`[staging] slots`) the shelf's choice among the box in hand and the staged ones stays inside
the env, planned with the episode's own policy, before the next observation is formed; a step
may then pack more than one box (`info["items"]`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from tqdm import tqdm

from cell.config import CellConfig
from cell.episode.core import Episode, video_file
from cell.episode.placing import Decisions
from cell.episode_config import EpisodeConfig, with_buffer
from cell.ground_truth import true_utilization
from cell.item_stream import resolve_checkpoint
from cell.records import EpisodeRecord
from cell.video import CellFrames, EpisodeRecorder, VideoOutput, VideoSettings
from policy.observation import N_EMS, Observation

from cell import ENV_ID  # registered on `import cell`


class PickAndPackEnv(gym.Env):
    """One physical pick-and-pack episode per reset; its keyword arguments are `gopt-cell run`'s.

    `cell` (a preset name), `config` (a TOML file over it), `catalog`, `noise`, `buffer` (cm, or
    "adaptive"), `seed` (of the first reset; each reset without one takes the next, as `run
    --episodes` does), `policy` / `checkpoint` (the episode's own policy: the staging shelf's
    judge, and `policy` below), `max_items`, `staging` (slots). `cell_config` and
    `episode_config` give both configs whole instead (`run_episode`). `render_mode="rgb_array"`:
    `render()` is the video's frame; `video` films each episode to a file as `run --video` does.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": VideoSettings().fps}

    def __init__(self, cell: str | None = None, catalog: str | None = None, noise: str | None = None,
                 buffer: float | str | None = None, seed: int | None = None, *, config: str | None = None,
                 policy: str | None = None, checkpoint: str | None = None, max_items: int | None = None,
                 staging: int | None = None, cell_config: CellConfig | None = None,
                 episode_config: EpisodeConfig | None = None, render_mode: str | None = None,
                 video: VideoOutput | None = None) -> None:
        if cell_config is None:
            from cell.commands.episode_args import compose_cell_config

            cell_config = compose_cell_config(cell, config, catalog)
        if staging is not None:
            from cell.config import with_staging

            cell_config = with_staging(cell_config, staging)
        cfg = episode_config or cell_config.episode
        given = {"noise": noise, "seed": seed, "policy": policy, "checkpoint": checkpoint, "max_items": max_items}
        cfg = replace(cfg, **{k: v for k, v in given.items() if v is not None})
        cfg = cfg if buffer is None else with_buffer(cfg, buffer)
        self.cell_config, self.episode_config = cell_config, resolve_checkpoint(cell_config, cfg)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r}: this env renders rgb_array frames only")
        self.render_mode, self.video = render_mode, video
        L, W, H = cell_config.bins.grid_size()
        self.action_space = spaces.Discrete(2 * N_EMS)
        self.observation_space = spaces.Dict({
            "heightmap": spaces.Box(0, H, (L, W), np.int32),
            "ems": spaces.Box(0.0, 1.0, (N_EMS, 6), np.float32),
            "ems_mask": spaces.MultiBinary(N_EMS),
            "item": spaces.Box(0.0, float(max(L, W, H)), (2, 3), np.float32),  # a side over the bin's: above 1
            "action_mask": spaces.MultiBinary((2, N_EMS)),
        })
        self.episode: Episode | None = None
        self.observation: Observation | None = None  # the box in hand's, as the policy takes it
        self.end_reason: str | None = None
        self.record: EpisodeRecord | None = None
        self._next_seed = self.episode_config.seed
        self._steps: Decisions[str] | None = None
        self._frames: CellFrames | None = None
        self._utilization = 0.0
        self._t0 = self._setup_s = 0.0

    @property
    def policy(self) -> Any:
        """The episode's own policy (`policy.registry.make_policy` of the config's), after `reset`."""
        assert self.episode is not None, "reset first"
        return self.episode.policy

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        self.close()
        seed = self._next_seed if seed is None else int(seed)
        self._next_seed = seed + 1
        self._t0 = time.perf_counter()
        ep = self.episode = Episode(self.cell_config, replace(self.episode_config, seed=seed))
        self._setup_s = time.perf_counter() - self._t0
        if self.video is not None:
            self._frames = EpisodeRecorder(ep.cell, self.video).__enter__()
        elif self.render_mode == "rgb_array":
            self._frames = CellFrames(ep.cell, VideoSettings())
        ep.recorder = self._frames
        self.observation, self.end_reason, self.record, self._utilization = None, None, None, 0.0
        self._steps = ep.steps()
        self._advance(None)
        return self._obs(), self._info(0)

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._steps is None or self.episode is None:
            raise RuntimeError("step() before reset() or after the episode ended: reset first")
        obs, action = self.observation, int(action)
        if obs is None or not (0 <= action < 2 * N_EMS) or not obs.action_mask.flat[action]:
            return self._obs(), 0.0, False, False, {"items": [], "item": None, "refused": "masked"}
        n = len(self.episode.items)
        self._advance(action)
        now = true_utilization(self.episode.cell.true_boxes(), self.episode.frame)  # the reward: judging only
        reward, self._utilization = now - self._utilization, now
        return self._obs(), float(reward), self.end_reason is not None, False, self._info(n)

    def render(self) -> np.ndarray | None:
        """The video's frame of the cell now (both views, the overlay and the plan's insets)."""
        return None if self._frames is None else self._frames.frame()

    def close(self) -> None:
        """The running episode's cameras and video closed (an unfinished video kept as failed)."""
        self._finish(ok=False)
        if self._frames is not None and not isinstance(self._frames, EpisodeRecorder):
            self._frames.close()
        self._frames = None

    def _advance(self, action: int | None) -> None:
        """Run the episode until it asks the policy again (`observation`) or ends (`end_reason`)."""
        assert self._steps is not None
        try:
            self.observation = next(self._steps) if action is None else self._steps.send(action)
        except StopIteration as done:
            self.end_reason = done.value
            self._finish(ok=True)
        except BaseException:
            self._finish(ok=False)
            raise

    def _finish(self, ok: bool) -> None:
        """The episode's end: one still second of the final state filmed, cameras and video
        closed, the record made (`ok`); else only closed."""
        ep, steps = self.episode, self._steps
        if ep is None or steps is None:
            return
        self._steps = None
        filming = self._frames if isinstance(self._frames, EpisodeRecorder) else None
        try:
            if ok and filming is not None:
                ep.show_status(len(ep.items))
                for _ in range(int(filming.settings.fps)):
                    filming.capture()
        finally:
            try:
                ep.cameras.close()
            finally:
                if filming is not None:
                    filming.__exit__(None if ok else RuntimeError, None, None)
                    self._frames = None
        if ok:
            assert self.end_reason is not None
            self.record = ep.record(self.end_reason, time.perf_counter() - self._t0, self._setup_s)

    def _obs(self) -> dict[str, np.ndarray]:
        o = self.observation
        if o is None:  # no box to decide on (the episode ended before): an empty map, nothing feasible
            L, W, _ = self.cell_config.bins.grid_size()
            return {"heightmap": np.zeros((L, W), np.int32), "ems": np.zeros((N_EMS, 6), np.float32),
                    "ems_mask": np.zeros(N_EMS, bool), "item": np.zeros((2, 3), np.float32),
                    "action_mask": np.zeros((2, N_EMS), bool)}
        return {"heightmap": o.heightmap.copy(), "ems": o.ems.copy(), "ems_mask": o.ems_mask.copy(),
                "item": o.item.copy(), "action_mask": o.action_mask.copy()}

    def _info(self, before: int) -> dict[str, Any]:
        """The items packed since `before` (their records), the last as `item`; at the end, why and the record."""
        assert self.episode is not None
        items = self.episode.items[before:]
        info: dict[str, Any] = {"items": items, "item": items[-1] if items else None}
        if self.end_reason is not None:
            info.update(end_reason=self.end_reason, record=self.record)
        return info


def run_episode(cell_config: CellConfig, cfg: EpisodeConfig, video: VideoOutput | None = None,
                progress: bool = False) -> EpisodeRecord:
    """One full episode, `PickAndPackEnv` driven by the episode's own policy; the record's
    `episode` index and `key` are set by the caller."""
    env = PickAndPackEnv(cell_config=cell_config, episode_config=cfg, video=video)
    try:
        _, info = env.reset(seed=cfg.seed)
        assert env.episode is not None
        limit = cfg.max_items or len(env.episode.cell.boxes_spec)
        with tqdm(total=limit, unit="item", desc=f"seed {cfg.seed}", disable=not progress, leave=False) as bar:
            while env.end_reason is None:
                _, _, _, _, info = env.step(env.policy.select(env.observation))
                bar.update(len(info["items"]))
    finally:
        env.close()
    assert env.record is not None
    return env.record


@dataclass(frozen=True)
class EpisodeWithVideo:
    """`run_episode` filming each episode to `out_dir/episode_seed<seed>.mp4` (picklable)."""

    out_dir: Path
    settings: VideoSettings

    def __call__(self, cell_config: CellConfig, cfg: EpisodeConfig) -> EpisodeRecord:
        return run_episode(cell_config, cfg, VideoOutput(video_file(self.out_dir, cfg.seed), self.settings),
                           progress=True)

