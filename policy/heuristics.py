"""Heuristic baselines: each is a scoring rule over the same feasible (2, N) actions.

Every heuristic ranks the feasible placements of an `Observation` lexicographically by
its keys (primary first) and takes the first; the action index breaks remaining ties,
so every choice is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numba import njit

from policy.ems import generate_ems
from policy.observation import N_EMS, Observation
from policy.packing import place


@dataclass(frozen=True)
class Candidates:
    """The feasible placements of one observation, one entry per action."""

    action: np.ndarray
    ems: np.ndarray  # EMS index k
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray  # true resting height
    l: np.ndarray  # footprint along x (oriented)
    w: np.ndarray  # footprint along y
    h: int


def candidates(obs: Observation) -> Candidates:
    o, k = np.nonzero(obs.action_mask)
    l0, w0, h = (int(v) for v in obs.item_dims)
    return Candidates(
        action=o * obs.action_mask.shape[1] + k,
        ems=k,
        x=obs.ems_raw[k, 0].astype(np.int64),
        y=obs.ems_raw[k, 1].astype(np.int64),
        z=obs.rest_z[o, k].astype(np.int64),
        l=np.where(o == 0, l0, w0),
        w=np.where(o == 0, w0, l0),
        h=h,
    )


def _footprint_sums(hm: np.ndarray, c: Candidates) -> np.ndarray:
    """Sum of the heightmap under each candidate footprint (2-D prefix sums)."""
    P = np.zeros((hm.shape[0] + 1, hm.shape[1] + 1), np.int64)
    P[1:, 1:] = hm.cumsum(0).cumsum(1)
    x2, y2 = c.x + c.l, c.y + c.w
    return P[x2, y2] - P[c.x, y2] - P[x2, c.y] + P[c.x, c.y]


def keys_onlinebph(obs: Observation, c: Candidates) -> list[np.ndarray]:
    """OnlineBPH (Ha et al. 2017): the first EMS in deepest-bottom-left order (x, z, y)
    that holds the item, with the orientation that fits it best (smallest margin between
    the item's and the EMS's faces)."""
    e = obs.ems_raw[c.ems].astype(np.int64)
    H = obs.bin_size[2]
    margin = np.minimum(np.minimum(e[:, 3] - c.x - c.l, e[:, 4] - c.y - c.w), H - c.z - c.h)
    return [e[:, 0], e[:, 2], e[:, 1], c.ems, margin]


def keys_firstfit(obs: Observation, c: Candidates) -> list[np.ndarray]:
    """First fit: the first feasible EMS of the list in its (z, y, x) order, unrotated first.

    The yardstick of the list's richness in SPEC §2."""
    return [c.ems]


def keys_bestfit(obs: Observation, c: Candidates) -> list[np.ndarray]:
    """Best Fit on extreme points: the lowest resting point, then front (y), then left (x)."""
    return [c.z, c.y, c.x]


def keys_dblf(obs: Observation, c: Candidates) -> list[np.ndarray]:
    """Deepest-bottom-left-fill: smallest x (deepest), then lowest z, then smallest y."""
    return [c.x, c.z, c.y]


def keys_hm(obs: Observation, c: Candidates) -> list[np.ndarray]:
    """Heightmap minimization (Wang & Hauser 2019): least increase of the heightmap's total
    volume (the item plus the gap it leaves under itself), ties by position (z, y, x)."""
    increase = c.l * c.w * (c.z + c.h) - _footprint_sums(obs.heightmap, c)
    return [increase, c.z, c.y, c.x]


def keys_lsah(obs: Observation, c: Candidates) -> list[np.ndarray]:
    """Least surface area: the smallest surface of the box bounding all packed items and
    this one, ties by position (z, y, x)."""
    hm = obs.heightmap
    used_x = np.nonzero(hm.any(1))[0]
    used_y = np.nonzero(hm.any(0))[0]
    X = np.maximum(used_x[-1] + 1 if used_x.size else 0, c.x + c.l)
    Y = np.maximum(used_y[-1] + 1 if used_y.size else 0, c.y + c.w)
    Z = np.maximum(int(hm.max()), c.z + c.h)
    return [X * Y + Y * Z + X * Z, c.z, c.y, c.x]


@njit(cache=True)
def accessible_space(hm, H, x, y, z, l, w, h, n_max):
    """For each candidate: total volume of the EMSs left after placing it (MACS's score)."""
    out = np.empty(len(x), np.int64)
    after = np.empty_like(hm)
    for t in range(len(x)):
        after[:] = hm
        place(after, x[t], y[t], l[t], w[t], z[t], h)
        ems, n = generate_ems(after, H, n_max)
        total = 0
        for r in range(n):
            total += (ems[r, 3] - ems[r, 0]) * (ems[r, 4] - ems[r, 1]) * (ems[r, 5] - ems[r, 2])
        out[t] = total
    return out


def keys_macs(obs: Observation, c: Candidates) -> list[np.ndarray]:
    """Maximize accessible convex space (Hu et al. 2020): keep the most EMS volume free for
    future items, ties by position (z, y, x)."""
    space = accessible_space(obs.heightmap, obs.bin_size[2], c.x, c.y, c.z, c.l, c.w, c.h, N_EMS)
    return [-space, c.z, c.y, c.x]


class HeuristicPolicy:
    """A `Policy` from a key function: the feasible action with the smallest keys."""

    def __init__(self, name: str, keys: Callable[[Observation, Candidates], list[np.ndarray]]) -> None:
        self.name = name
        self._keys = keys

    def select(self, obs: Observation) -> int:
        c = candidates(obs)
        if c.action.size == 0:
            raise ValueError("no feasible action: check obs.action_mask.any() first")
        keys = self._keys(obs, c) + [c.action]
        return int(c.action[np.lexsort(keys[::-1])[0]])


class RandomPolicy:
    """Uniform over the feasible actions; seeded, so a fresh policy repeats its choices."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self._rng = np.random.default_rng(seed)

    def select(self, obs: Observation) -> int:
        feasible = np.flatnonzero(obs.action_mask)
        if feasible.size == 0:
            raise ValueError("no feasible action: check obs.action_mask.any() first")
        return int(self._rng.choice(feasible))


HEURISTICS: dict[str, Callable[[Observation, Candidates], list[np.ndarray]]] = {
    "onlinebph": keys_onlinebph,
    "bestfit": keys_bestfit,
    "macs": keys_macs,
    "hm": keys_hm,
    "dblf": keys_dblf,
    "lsah": keys_lsah,
    "firstfit": keys_firstfit,
}
