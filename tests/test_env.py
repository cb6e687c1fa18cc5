"""BatchedPackingEnv and PackingEnv against an independent voxel model of the bin.

The reference here is written in plain numpy, independently of the numba kernels: a
3-D occupancy grid per bin, and a stability test by angular gaps (the centre lies in
the convex hull of S iff no open half-plane through it holds all of S).
"""

import math

import numpy as np
import pytest

from policy.benchmark import random_feasible_actions
from policy.env import BatchedPackingEnv, PackingEnv, apply_action
from policy.observation import N_EMS, build_observation


def stable_reference(top: np.ndarray, x, y, l, w, z) -> bool:
    """SPEC §2 stability from the column tops, by angular gaps around the footprint centre."""
    if z == 0:
        return True
    cells = [(i, j) for i in range(x, x + l) for j in range(y, y + w) if top[i, j] == z]
    if 2 * len(cells) > l * w:
        return True
    if len(cells) <= 1:
        return False
    cx, cy = x + (l - 1) / 2, y + (w - 1) / 2
    if (cx, cy) in cells:
        return True
    angles = sorted(math.atan2(j - cy, i - cx) for i, j in cells)
    gaps = [b - a for a, b in zip(angles, angles[1:])] + [angles[0] + 2 * math.pi - angles[-1]]
    return max(gaps) <= math.pi + 1e-9


class VoxelBin:
    """The bin as voxels: what is really occupied, nothing derived from the heightmap."""

    def __init__(self, L, W, H):
        self.occ = np.zeros((L, W, H), bool)
        self.volume = 0
        self.items = 0

    def tops(self) -> np.ndarray:
        """Height of the highest occupied voxel + 1 per column (0 if empty)."""
        H = self.occ.shape[2]
        return np.where(self.occ.any(2), H - np.argmax(self.occ[:, :, ::-1], axis=2), 0)

    def feasible(self, x, y, l, w, h) -> int:
        L, W, H = self.occ.shape
        if x + l > L or y + w > W:
            return -1
        top = self.tops()
        z = int(top[x : x + l, y : y + w].max())
        if z + h > H or not stable_reference(top, x, y, l, w, z):
            return -1
        return z

    def add(self, x, y, z, l, w, h):
        box = self.occ[x : x + l, y : y + w, z : z + h]
        assert not box.any(), "overlap"
        assert z == 0 or self.occ[x : x + l, y : y + w, z - 1].any(), "floating"
        box[:] = True
        self.volume += l * w * h
        self.items += 1


def placement(env, b, action):
    o, k = divmod(int(action), env.n_ems)
    l, w, h = (int(v) for v in env.items[b])
    if o:
        l, w = w, l
    return int(env.ems_raw[b, k, 0]), int(env.ems_raw[b, k, 1]), l, w, h


def check_ems_rows(env, b, voxels):
    """Every EMS is an empty box on its floor: all cells <= z, one cell at z, sorted, unique."""
    top = voxels.tops()
    n = int(env.ems_count[b])
    rows = env.ems_raw[b, :n]
    for x1, y1, z, x2, y2, H in rows:
        region = top[x1:x2, y1:y2]
        assert region.size and region.max() == z < H == env.bin_size[2]
    keys = [tuple(r[[2, 1, 0, 3, 4]]) for r in rows]
    assert keys == sorted(keys) and len(set(keys)) == n
    assert not env.ems_raw[b, n:].any()


@pytest.mark.parametrize("bin_size, num_envs, steps, full_check", [
    ((10, 10, 10), 32, 700, False),  # ~1,000 episodes: overlap, floating, heights
    ((10, 10, 10), 8, 250, True),  # every action of every state vs the voxel model
    ((8, 13, 9), 8, 250, True),  # a non-cubic bin
    ((30, 30, 30), 4, 120, True),  # Bin-30 with items x3
])
def test_random_rollouts_match_the_voxel_model(bin_size, num_envs, steps, full_check):
    env = BatchedPackingEnv(num_envs, bin_size=bin_size, seed=3)
    rng = np.random.default_rng(4)
    obs = env.reset()
    voxels = [VoxelBin(*bin_size) for _ in range(num_envs)]
    episodes = 0
    for _ in range(steps):
        mask = obs["action_mask"]
        actions = np.zeros(num_envs, np.int64)
        for b in range(num_envs):
            feasible = np.flatnonzero(mask[b])
            assert feasible.size, "a live episode always has a feasible action"
            if full_check:
                check_ems_rows(env, b, voxels[b])
                for a in range(2 * N_EMS):
                    o, k = divmod(a, N_EMS)
                    expect = -1
                    if k < env.ems_count[b]:
                        x, y, l, w, h = placement(env, b, a)
                        inside = x + l <= env.ems_raw[b, k, 3] and y + w <= env.ems_raw[b, k, 4]
                        expect = voxels[b].feasible(x, y, l, w, h) if inside else -1
                        if expect != env.ems_raw[b, k, 2]:  # it must rest on the EMS's floor
                            expect = -1
                    assert mask[b, o, k] == (expect >= 0), (b, a)
                    if expect >= 0:
                        assert env.rest_z[b, o, k] == expect
            actions[b] = rng.choice(feasible)
        placed = [placement(env, b, actions[b]) + (int(env.rest_z[b].reshape(-1)[actions[b]]),)
                  for b in range(num_envs)]
        obs, reward, done, info = env.step(actions)
        for b, (x, y, l, w, h, z) in enumerate(placed):
            assert z == voxels[b].tops()[x : x + l, y : y + w].max()
            assert z + h <= bin_size[2]
            voxels[b].add(x, y, z, l, w, h)
            assert reward[b] == pytest.approx(l * w * h / np.prod(bin_size))
            if done[b]:
                episodes += 1
                assert info["episode_utilization"][b] == pytest.approx(voxels[b].volume / np.prod(bin_size))
                assert info["episode_items"][b] == voxels[b].items
                voxels[b] = VoxelBin(*bin_size)
            else:
                assert np.isnan(info["episode_utilization"][b]) and info["episode_items"][b] == -1
            top = voxels[b].tops()
            np.testing.assert_array_equal(env.heightmaps[b], top)
    assert episodes >= steps * num_envs // 40


def test_observation_contract():
    env = BatchedPackingEnv(5, bin_size=(10, 12, 8), seed=1)
    obs = env.reset()
    assert obs["ems"].shape == (5, N_EMS, 6) and obs["ems"].dtype == np.float32
    assert obs["ems_mask"].shape == (5, N_EMS) and obs["ems_mask"].dtype == bool
    assert obs["item"].shape == (5, 2, 3) and obs["item"].dtype == np.float32
    assert obs["action_mask"].shape == (5, 2, N_EMS) and obs["action_mask"].dtype == bool
    assert obs["n_ems"].dtype == np.int32
    np.testing.assert_array_equal(obs["ems_mask"].sum(1), obs["n_ems"])
    assert not obs["action_mask"][~np.stack([obs["ems_mask"]] * 2, 1)].any()
    l, w, h = env.items.T
    np.testing.assert_allclose(obs["item"][:, 0], np.stack([l / 10, w / 12, h / 8], 1))
    np.testing.assert_allclose(obs["item"][:, 1], np.stack([w / 10, l / 12, h / 8], 1))


def test_infeasible_action_raises_and_changes_nothing():
    env = BatchedPackingEnv(3, seed=0)
    obs = env.reset()
    before = env.heightmaps.copy()
    actions = np.array([np.flatnonzero(m)[0] for m in obs["action_mask"].reshape(3, -1)])
    bad = actions.copy()
    bad[1] = np.flatnonzero(~obs["action_mask"][1].reshape(-1))[0]
    with pytest.raises(ValueError, match="env 1"):
        env.step(bad)
    np.testing.assert_array_equal(env.heightmaps, before)
    with pytest.raises(ValueError):
        env.step(np.array([actions[0], actions[1], 2 * N_EMS]))
    env.step(actions)


def test_sequences_run_in_order_and_end_when_exhausted():
    seqs = np.array([[[5, 5, 5], [5, 5, 5]], [[2, 2, 2], [0, 0, 0]]], np.int32)  # the 2nd is one item long
    env = BatchedPackingEnv(2, sequences=seqs)
    obs = env.reset()
    np.testing.assert_array_equal(env.items, [[5, 5, 5], [2, 2, 2]])
    obs, reward, done, info = env.step(np.array([np.flatnonzero(m)[0] for m in obs["action_mask"].reshape(2, -1)]))
    assert done.tolist() == [False, True]
    assert info["episode_items"][1] == 1 and info["episode_utilization"][1] == pytest.approx(8 / 1000)
    np.testing.assert_array_equal(env.items[1], [5, 5, 5])  # the next episode took sequence 0 again


def run(seed):
    env = BatchedPackingEnv(6, seed=seed)
    rng = np.random.default_rng(seed)
    obs = env.reset()
    trace = []
    for _ in range(60):
        obs, reward, done, info = env.step(random_feasible_actions(obs["action_mask"], rng))
        trace.append((obs["ems"].copy(), reward, done, info["episode_utilization"]))
    return trace


def test_deterministic_for_a_seed():
    a, b, c = run(7), run(7), run(8)
    for (ea, ra, da, ua), (eb, rb, db, ub) in zip(a, b):
        np.testing.assert_array_equal(ea, eb)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        np.testing.assert_array_equal(ua, ub)
    assert any(not np.array_equal(x[0], y[0]) for x, y in zip(a, c))


def test_gymnasium_env():
    env = PackingEnv(bin_size=(10, 10, 10), sequence=[[5, 5, 5]] * 9)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(
        {k: (v.astype(np.int8) if v.dtype == bool else v) for k, v in obs.items()}
    )
    total, steps, terminated = 0.0, 0, False
    while not terminated:
        mask = env.action_masks()
        assert mask.shape == (2 * N_EMS,)
        obs, reward, terminated, truncated, info = env.step(int(np.flatnonzero(mask)[0]))
        total += reward
        steps += 1
    assert steps == 8 and total == pytest.approx(1.0) and env.utilization() == pytest.approx(1.0)


def test_set_state_continues_exactly_from_get_state():
    """Run A 30 steps, snapshot, 40 more; a fresh env B (other seed) from the snapshot, fed the
    same actions, reproduces A's observations, rewards and episode ends (RNG included)."""
    a = BatchedPackingEnv(4, seed=2)
    rng = np.random.default_rng(0)
    obs = a.reset()
    for _ in range(30):
        obs, *_ = a.step(random_feasible_actions(obs["action_mask"], rng))
    snapshot = a.get_state()
    a.heightmaps[:] = 0  # the snapshot is a copy, not a view
    a.set_state(snapshot)
    b = BatchedPackingEnv(4, seed=99)
    b.reset()
    b.set_state(snapshot)
    obs_b = b.observation()
    for k in obs:
        np.testing.assert_array_equal(obs[k], obs_b[k])
    ends = 0
    for _ in range(40):
        actions = random_feasible_actions(obs["action_mask"], rng)
        obs, ra, da, ia = a.step(actions)
        obs_b, rb, db, ib = b.step(actions)
        for k in obs:
            np.testing.assert_array_equal(obs[k], obs_b[k])
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        np.testing.assert_array_equal(ia["episode_utilization"], ib["episode_utilization"])
        ends += int(da.sum())
    assert ends > 0  # new episodes drew their items from the restored RNG


def test_set_state_rejects_a_state_of_another_env():
    small = BatchedPackingEnv(2, seed=0)
    small.reset()
    big = BatchedPackingEnv(3, seed=0)
    with pytest.raises(ValueError, match="shape"):
        big.set_state(small.get_state())
    state = small.get_state()
    del state["arrays"]["heightmaps"]
    with pytest.raises(ValueError, match="lacks"):
        small.set_state(state)


def test_apply_action_places_and_returns_the_volume():
    """Hand-worked: a 3x2x2 item rotated onto a 4-high ledge of an otherwise empty 6x6x10 bin."""
    hm = np.zeros((6, 6), np.int32)
    hm[:, :3] = 4
    obs = build_observation(hm, (6, 6, 10), (3, 2, 2))
    k = next(k for k in range(obs.n_ems) if tuple(obs.ems_raw[k, :3]) == (0, 0, 4))
    assert obs.action_mask[1, k]
    placement, volume = apply_action(hm, obs, N_EMS + k)
    assert volume == 12 and (placement.x, placement.y, placement.z, placement.l, placement.w) == (0, 0, 4, 2, 3)
    expect = np.zeros((6, 6), np.int32)
    expect[:, :3] = 4
    expect[:2, :3] = 6
    np.testing.assert_array_equal(hm, expect)
    with pytest.raises(ValueError):
        apply_action(hm, obs, 2 * N_EMS)
