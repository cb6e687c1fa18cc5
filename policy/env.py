"""Online 3D bin-packing environments: one Gymnasium bin, and a batched one for training.

`BatchedPackingEnv` steps every bin in a single numba call (placement, next item,
Placement Generator, mask, auto-reset), so PPO is limited by the network, not by the
environment. `PackingEnv` is the Gymnasium view of one bin, built on the same kernels.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numba import njit

from policy.dataset import check_items_fit, rs_item_types
from policy.ems import ems_and_mask
from policy.errors import InputError
from policy.items import ItemTypeSampler
from policy.observation import (
    N_EMS,
    Normalization,
    Observation,
    Placement,
    build_observation,
    decode_action,
    normalization_scales,
)
from policy.packing import place


def apply_action(heightmap: np.ndarray, obs: Observation, action: int) -> tuple[Placement, int]:
    """One bin's transition: decode `action` of `obs`, place the item on `heightmap` (in place).

    Returns the placement and the item's volume. ValueError if the mask rules the action out.
    """
    p = decode_action(obs, action)
    place(heightmap, p.x, p.y, p.l, p.w, p.z, p.h)
    return p, p.l * p.w * p.h


def default_item_types(bin_size) -> np.ndarray:
    """RS types {1..5}^3 scaled to the bin: x (min(L, W, H) // 10), at least 1."""
    return rs_item_types(max(1, min(int(v) for v in bin_size) // 10))


# ----------------------------------------------------------------------------- kernels


@njit(cache=True)
def _refresh(b, hms, H, items, ems, n_ems, masks, rest_z) -> bool:
    """Recompute env b's EMS list and mask for its current item; True if it can be placed."""
    e, n, m, z = ems_and_mask(hms[b], H, ems.shape[1], items[b, 0], items[b, 1], items[b, 2])
    ems[b] = e
    n_ems[b] = n
    masks[b] = m
    rest_z[b] = z
    return m.any()


@njit(cache=True)
def _reset_env(b, draw, hms, H, items, ems, n_ems, masks, rest_z, vol, count, seq_id, seq_pos, item_types,
               sequences, next_seq) -> None:
    """Empty bin b and give it the first item of a new episode."""
    hms[b] = 0
    vol[b] = 0
    count[b] = 0
    if sequences.shape[0] > 0:
        seq_id[b] = next_seq[0] % sequences.shape[0]
        next_seq[0] += 1
        seq_pos[b] = 0
        items[b] = sequences[seq_id[b], 0]
    else:
        items[b] = item_types[draw]
    _refresh(b, hms, H, items, ems, n_ems, masks, rest_z)


@njit(cache=True)
def _reset_all(draws, hms, H, items, ems, n_ems, masks, rest_z, vol, count, seq_id, seq_pos, item_types,
               sequences, next_seq) -> None:
    for b in range(hms.shape[0]):
        _reset_env(b, draws[b], hms, H, items, ems, n_ems, masks, rest_z, vol, count, seq_id, seq_pos,
                   item_types, sequences, next_seq)


@njit(cache=True)
def _step_all(actions, draws, hms, H, items, ems, n_ems, masks, rest_z, vol, count, seq_id, seq_pos,
              item_types, sequences, next_seq, reward, done, ep_util, ep_items) -> int:
    """Place every env's item, draw the next, auto-reset finished episodes.

    Returns -1, or the index of the first env whose action is infeasible (then nothing
    has changed).
    """
    B = hms.shape[0]
    N = ems.shape[1]
    bin_vol = hms.shape[1] * hms.shape[2] * H
    for b in range(B):
        a = actions[b]
        if a < 0 or a >= 2 * N or not masks[b, a // N, a % N]:
            return b
    for b in range(B):
        o, k = actions[b] // N, actions[b] % N
        l, w, h = items[b, 0], items[b, 1], items[b, 2]
        fl, fw = (l, w) if o == 0 else (w, l)
        place(hms[b], ems[b, k, 0], ems[b, k, 1], fl, fw, rest_z[b, o, k], h)
        vol[b] += l * w * h
        count[b] += 1
        reward[b] = l * w * h / bin_vol
        ended = False
        if sequences.shape[0] > 0:
            seq_pos[b] += 1
            p = seq_pos[b]
            if p >= sequences.shape[1] or sequences[seq_id[b], p, 0] <= 0:
                ended = True
            else:
                items[b] = sequences[seq_id[b], p]
        else:
            items[b] = item_types[draws[b, 0]]
        if not ended:
            ended = not _refresh(b, hms, H, items, ems, n_ems, masks, rest_z)
        done[b] = ended
        if ended:
            ep_util[b] = vol[b] / bin_vol
            ep_items[b] = count[b]
            _reset_env(b, draws[b, 1], hms, H, items, ems, n_ems, masks, rest_z, vol, count, seq_id, seq_pos,
                       item_types, sequences, next_seq)
        else:
            ep_util[b] = np.nan
            ep_items[b] = -1
    return -1


# ----------------------------------------------------------------------------- batched


class BatchedPackingEnv:
    """`num_envs` bins stepped together; numpy in, numpy out, auto-reset.

    reset() -> obs; step(actions (B,) int64 in [0, 2N)) -> (obs, reward, done, info).
    obs: "ems" (B, N, 6) float32 normalized, "ems_mask" (B, N) bool, "item" (B, 2, 3)
    float32 normalized, "action_mask" (B, 2, N) bool, "n_ems" (B,) int32 (rows are
    front-packed). reward = item volume / bin volume. done: the episode ended after
    this step (next item infeasible or sequence exhausted); the env was reset and obs
    is the new episode's first state. info: "episode_utilization" (B,) float32 (NaN where
    not done), "episode_items" (B,) int32 (-1 where not done). An infeasible action raises
    ValueError. With `sequences` (n, len, 3) each new episode takes the next sequence in
    order (env b starts with sequence b; a row of zeros ends a shorter sequence); otherwise
    items are drawn from `item_types`, uniformly or with `item_probs`
    (`policy.items.ItemTypeSampler`), with a numpy Generator seeded by `seed`. `get_state()` / `set_state()`
    snapshot and restore the whole state (checkpoints resume bit-exactly from it);
    `observation()` is the current obs again.
    """

    def __init__(
        self,
        num_envs: int,
        bin_size=(10, 10, 10),
        item_types: np.ndarray | None = None,
        sequences: np.ndarray | None = None,
        seed: int = 0,
        n_ems: int = N_EMS,
        normalization: Normalization = "per_axis",
        item_probs: np.ndarray | None = None,
    ) -> None:
        if num_envs <= 0:
            raise InputError(f"num_envs must be positive, got {num_envs}")
        self.num_envs = int(num_envs)
        self.bin_size = tuple(int(v) for v in bin_size)
        L, W, H = self.bin_size
        self.sampler = ItemTypeSampler(default_item_types(self.bin_size) if item_types is None else item_types,
                                       item_probs)
        self.item_types = np.ascontiguousarray(self.sampler.item_types)
        self.sequences = np.zeros((0, 1, 3), np.int32) if sequences is None else np.ascontiguousarray(sequences, np.int32)
        if self.sequences.ndim != 3 or self.sequences.shape[2] != 3:
            raise InputError(f"sequences must have shape (n, len, 3), got {self.sequences.shape}")
        check_items_fit(self.bin_size, self.item_types)
        if len(self.sequences) and (self.sequences[:, 0] <= 0).any():
            raise InputError("every sequence must start with an item (a row of positive dimensions)")
        check_items_fit(self.bin_size, self.sequences[self.sequences[..., 0] > 0])
        self.n_ems = int(n_ems)
        self._ems_scale, self._item_scale = normalization_scales(self.bin_size, normalization)
        self._rng = np.random.default_rng(seed)
        B, N = self.num_envs, self.n_ems
        self.heightmaps = np.zeros((B, L, W), np.int32)
        self.items = np.zeros((B, 3), np.int32)
        self.ems_raw = np.zeros((B, N, 6), np.int32)
        self.ems_count = np.zeros(B, np.int32)
        self._masks = np.zeros((B, 2, N), np.bool_)
        self.rest_z = np.zeros((B, 2, N), np.int32)
        self._vol = np.zeros(B, np.int64)
        self._count = np.zeros(B, np.int32)
        self._seq_id = np.zeros(B, np.int64)
        self._seq_pos = np.zeros(B, np.int64)
        self._next_seq = np.zeros(1, np.int64)

    def _draws(self, k: int) -> np.ndarray:
        return self.sampler.indices(self._rng, (self.num_envs, k))

    def _kernel_args(self):
        return (self.heightmaps, self.bin_size[2], self.items, self.ems_raw, self.ems_count, self._masks, self.rest_z,
                self._vol, self._count, self._seq_id, self._seq_pos, self.item_types, self.sequences, self._next_seq)

    # the arrays that decide the future (with the item RNG); their names are the tensor names in
    # training-state files (policy/checkpoint.py), so renaming one breaks resuming older runs
    STATE_ARRAYS = ("heightmaps", "items", "ems_raw", "ems_count", "_masks", "rest_z", "_vol", "_count",
                    "_seq_id", "_seq_pos", "_next_seq")

    def get_state(self) -> dict:
        """A copy of the state: {"arrays": {name: array}, "rng": the item RNG's bit-generator state}.

        `set_state` of an env built with the same arguments continues exactly from here.
        """
        return {"arrays": {k: getattr(self, k).copy() for k in self.STATE_ARRAYS},
                "rng": self._rng.bit_generator.state}

    def set_state(self, state: dict) -> None:
        """Continue from `get_state()`; ValueError if an array is missing or has another shape.
        Array names outside STATE_ARRAYS are ignored (older training states also stored
        config-derived arrays)."""
        arrays = state["arrays"]
        for k in self.STATE_ARRAYS:
            if k not in arrays:
                raise ValueError(f"environment state lacks {k!r}")
            if np.shape(arrays[k]) != getattr(self, k).shape:
                raise ValueError(f"environment state {k!r} has shape {np.shape(arrays[k])}, "
                                 f"this environment {getattr(self, k).shape}")
        for k in self.STATE_ARRAYS:
            np.copyto(getattr(self, k), arrays[k])
        self._rng.bit_generator.state = state["rng"]

    def observation(self) -> dict[str, np.ndarray]:
        """The current observation (what the last reset() or step() returned)."""
        n = self.ems_count
        rows = np.stack([self.items, self.items[:, [1, 0, 2]]], axis=1)
        return {
            "ems": np.multiply(self.ems_raw, self._ems_scale, dtype=np.float32),
            "ems_mask": np.arange(self.n_ems)[None, :] < n[:, None],
            "item": np.multiply(rows, self._item_scale, dtype=np.float32),
            "action_mask": self._masks.copy(),
            "n_ems": n.copy(),
        }

    def reset(self) -> dict[str, np.ndarray]:
        self._next_seq[0] = 0
        _reset_all(self._draws(1)[:, 0], *self._kernel_args())
        return self.observation()

    def step(self, actions: np.ndarray):
        actions = np.ascontiguousarray(actions, dtype=np.int64).reshape(self.num_envs)
        reward = np.zeros(self.num_envs, np.float32)
        done = np.zeros(self.num_envs, np.bool_)
        ep_util = np.zeros(self.num_envs, np.float32)
        ep_items = np.zeros(self.num_envs, np.int32)
        bad = _step_all(actions, self._draws(2), *self._kernel_args(), reward, done, ep_util, ep_items)
        if bad >= 0:
            raise ValueError(f"env {bad}: action {int(actions[bad])} is infeasible (masked out)")
        info = {"episode_utilization": ep_util, "episode_items": ep_items}
        return self.observation(), reward, done, info


# ----------------------------------------------------------------------------- gymnasium


class PackingEnv(gym.Env):
    """One bin as a Gymnasium env; `action_masks()` gives the flat (2N,) feasibility.

    The episode terminates when the next item has no feasible action or the sequence
    ends. Pass `sequence` (len, 3) for a fixed instance, else items are drawn from
    `item_types` with the reset seed.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        bin_size=(10, 10, 10),
        item_types: np.ndarray | None = None,
        sequence: np.ndarray | None = None,
        n_ems: int = N_EMS,
        max_items: int = 1000,
        normalization: Normalization = "per_axis",
    ) -> None:
        self.bin_size = tuple(int(v) for v in bin_size)
        L, W, H = self.bin_size
        self.item_types = np.asarray(default_item_types(self.bin_size) if item_types is None else item_types,
                                     np.int32).reshape(-1, 3)
        self.sequence = None if sequence is None else np.asarray(sequence, np.int32).reshape(-1, 3)
        check_items_fit(self.bin_size, self.item_types if self.sequence is None else self.sequence)
        self.n_ems = int(n_ems)
        self.max_items = int(max_items)
        self.normalization = normalization
        self.action_space = spaces.Discrete(2 * self.n_ems)
        self.observation_space = spaces.Dict(
            {
                "ems": spaces.Box(0.0, 1.0, (self.n_ems, 6), np.float32),
                "ems_mask": spaces.MultiBinary(self.n_ems),
                "item": spaces.Box(0.0, 1.0, (2, 3), np.float32),
                "action_mask": spaces.MultiBinary((2, self.n_ems)),
            }
        )
        self.heightmap = np.zeros((L, W), np.int32)
        self._obs = None
        self._t = 0
        self.packed_volume = 0

    def _item(self, t: int) -> np.ndarray | None:
        if self.sequence is not None:
            return self.sequence[t] if t < len(self.sequence) else None
        return self.item_types[self.np_random.integers(len(self.item_types))] if t < self.max_items else None

    def _observe(self, item) -> dict[str, np.ndarray]:
        self._obs = build_observation(self.heightmap, self.bin_size, item, self.normalization, self.n_ems)
        o = self._obs
        return {"ems": o.ems, "ems_mask": o.ems_mask, "item": o.item, "action_mask": o.action_mask}

    @property
    def observation(self):
        """The current `policy.observation.Observation` (for heuristics and GOPT)."""
        return self._obs

    def utilization(self) -> float:
        return self.packed_volume / float(np.prod(self.bin_size))

    def action_masks(self) -> np.ndarray:
        return self._obs.action_mask.reshape(-1).copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.heightmap[:] = 0
        self._t = 0
        self.packed_volume = 0
        return self._observe(self._item(0)), {}

    def step(self, action: int):
        p, volume = apply_action(self.heightmap, self._obs, action)
        self.packed_volume += volume
        reward = volume / float(np.prod(self.bin_size))
        self._t += 1
        item = self._item(self._t)
        exhausted = item is None
        obs = self._observe(self._obs.item_dims if exhausted else item)
        terminated = exhausted or not self._obs.action_mask.any()
        info = {"placement": p, "utilization": self.utilization(), "items": self._t}
        return obs, reward, terminated, False, info
