"""The physical episode as a Gymnasium env (`gopt_cell/PickAndPack-v0`, cell/episode/env.py):
Gymnasium's own checker, the registered id with `run`'s keyword arguments, the reward and the
item's record, and `run_episode` as the env driven by the episode's policy. Tiny piles."""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import cell
from cell.config import CellConfig, PileConfig
from cell.episode import PickAndPackEnv, run_episode
from policy.observation import decode_action

TINY = CellConfig(pile=PileConfig(min_boxes=2, fill_ratio=0.0))


def tiny(**kwargs) -> PickAndPackEnv:
    cfg = dataclasses.replace(TINY.episode, policy="bestfit", noise="none", max_items=2)
    return PickAndPackEnv(cell_config=TINY, episode_config=cfg, **kwargs)


def test_gymnasiums_checker_passes():
    env = tiny()
    check_env(env, skip_render_check=True)
    env.close()


def test_registered_on_import_with_runs_keywords():
    assert cell.ENV_ID in gymnasium.registry
    env = gymnasium.make(cell.ENV_ID, catalog="retail", noise="none", buffer=0.35, seed=5, policy="bestfit")
    base = env.unwrapped
    assert base.episode_config.buffer_cm == 0.35 and base.episode_config.seed == 5
    assert base.cell_config.pile.catalog == "retail" and base.episode_config.noise == "none"
    env.close()


def test_a_step_places_the_box_the_action_says_and_is_rewarded_with_the_true_volume_added():
    env = tiny(render_mode="rgb_array")
    obs, info = env.reset(seed=1)
    assert "end_reason" not in info and obs["action_mask"].any() and obs in env.observation_space
    assert np.array_equal(obs["heightmap"], env.observation.heightmap)  # the policy's observation, as a dict
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    masked = int(np.flatnonzero(~obs["action_mask"].reshape(-1))[0])
    same, reward, done, _, info = env.step(masked)  # a masked-out action changes nothing
    assert info["refused"] == "masked" and reward == 0.0 and not done
    assert np.array_equal(same["heightmap"], obs["heightmap"])
    seen = env.observation
    action = env.policy.select(seen)
    obs, reward, done, truncated, info = env.step(action)
    item, p = info["item"], decode_action(seen, action)
    assert item is not None and item["plan"] == {"x": p.x, "y": p.y, "z": p.z, "rotated": p.rotated}
    volume = np.prod(item["true_mm"]) / 1e9 / np.prod(env.episode.frame.inner_size)
    assert reward == pytest.approx(volume, rel=0.05) and not truncated  # the box stands in the bin, judged on the truth
    while not done:
        obs, reward, done, _, info = env.step(env.policy.select(env.observation))
    record = info["record"]
    assert info["end_reason"] == record.end_reason and record.items_packed == len(env.episode.items)
    env.close()


def test_run_episode_is_the_env_driven_by_the_episodes_policy():
    cfg = dataclasses.replace(TINY.episode, policy="bestfit", noise="none", max_items=2, seed=2)
    record = run_episode(TINY, cfg).to_dict()
    env = tiny()
    env.reset(seed=2)
    info = {}
    while env.end_reason is None:
        _, _, _, _, info = env.step(env.policy.select(env.observation))
    again = info["record"].to_dict()
    env.close()
    for clock in ("wall_s", "setup_s", "decision_ms"):
        record.pop(clock), again.pop(clock)
    for it in (*record["items"], *again["items"]):
        it.pop("decision_ms")
    assert record == again
