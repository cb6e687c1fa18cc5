"""One packing state as the policy sees it: EMS list, item, pairwise mask, and action decoding.

Action `a` in [0, 2N): orientation `a // N` (0: l along x, 1: rotated 90 degrees, footprint
(w, l)), EMS index `a % N`. The item's FLB corner goes to the EMS's FLB corner and rests
at the true resting height of its footprint there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from policy.ems import ems_and_mask

N_EMS = 80
Normalization = Literal["per_axis", "max_dim"]
NORMALIZATIONS: tuple[str, ...] = ("per_axis", "max_dim")


def normalization_scales(bin_size, normalization: Normalization = "per_axis") -> tuple[np.ndarray, np.ndarray]:
    """Multipliers for EMS rows (6,) and item rows (3,) that map cells to [0, 1].

    per_axis: x / L, y / W, z / H. max_dim: every coordinate / max(L, W, H), which keeps
    a non-cubic bin's aspect ratio visible to the network.
    """
    L, W, H = (float(v) for v in bin_size)
    if normalization == "per_axis":
        axis = np.array([1.0 / L, 1.0 / W, 1.0 / H], np.float32)
    elif normalization == "max_dim":
        axis = np.full(3, 1.0 / max(L, W, H), np.float32)
    else:
        raise ValueError(f"unknown normalization {normalization!r}; choose from {NORMALIZATIONS}")
    return np.concatenate([axis, axis]), axis


def item_rows(item_dims) -> np.ndarray:
    """The 2x3 item representation [[l, w, h], [w, l, h]]."""
    l, w, h = (int(v) for v in item_dims)
    return np.array([[l, w, h], [w, l, h]], np.int32)


@dataclass(frozen=True)
class Placement:
    """Where an action puts the item: FLB corner (x, y, z) and oriented size (l along x, w along y)."""

    x: int
    y: int
    z: int
    l: int
    w: int
    h: int
    rotated: bool


@dataclass(frozen=True)
class Observation:
    """One state with one item. `rest_z[o, k]`: resting height of orientation o at EMS k."""

    heightmap: np.ndarray
    bin_size: tuple[int, int, int]
    item_dims: np.ndarray
    ems_raw: np.ndarray
    ems: np.ndarray
    ems_mask: np.ndarray
    item: np.ndarray
    action_mask: np.ndarray
    rest_z: np.ndarray
    n_ems: int


def build_observation(
    heightmap: np.ndarray,
    bin_size,
    item_dims,
    normalization: Normalization = "per_axis",
    n_ems: int = N_EMS,
) -> Observation:
    """Run the Placement Generator and the mask for one heightmap and item."""
    L, W, H = (int(v) for v in bin_size)
    hm = np.ascontiguousarray(heightmap, dtype=np.int32)
    if hm.shape != (L, W):
        raise ValueError(f"heightmap shape {hm.shape} does not match bin {L}x{W}")
    l, w, h = (int(v) for v in item_dims)
    ems_raw, n, mask, rest_z = ems_and_mask(hm, H, n_ems, l, w, h)
    ems_scale, item_scale = normalization_scales((L, W, H), normalization)
    ems_mask = np.zeros(n_ems, bool)
    ems_mask[:n] = True
    return Observation(
        heightmap=hm,
        bin_size=(L, W, H),
        item_dims=np.array([l, w, h], np.int32),
        ems_raw=ems_raw,
        ems=np.multiply(ems_raw, ems_scale, dtype=np.float32),
        ems_mask=ems_mask,
        item=np.multiply(item_rows((l, w, h)), item_scale, dtype=np.float32),
        action_mask=mask,
        rest_z=rest_z,
        n_ems=n,
    )


def reindex_action(action, n_from: int, n_to: int):
    """The same (orientation, EMS) action over (2, n_to) instead of (2, n_from): between the
    env's N slots and a batch padded to its own longest EMS list (ints, arrays or tensors)."""
    return (action // n_from) * n_to + action % n_from


def decode_action(obs: Observation, action: int) -> Placement:
    """The placement of `action`; ValueError if the mask rules it out (a caller bug)."""
    n_total = obs.action_mask.shape[1]
    a = int(action)
    if not 0 <= a < 2 * n_total:
        raise ValueError(f"action {a} outside [0, {2 * n_total})")
    o, k = divmod(a, n_total)
    if not obs.action_mask[o, k]:
        raise ValueError(f"action {a} (orientation {o}, EMS {k}) is infeasible")
    l, w, h = (int(v) for v in obs.item_dims)
    if o == 1:
        l, w = w, l
    return Placement(
        x=int(obs.ems_raw[k, 0]), y=int(obs.ems_raw[k, 1]), z=int(obs.rest_z[o, k]), l=l, w=w, h=h, rotated=o == 1
    )
