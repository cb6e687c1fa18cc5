"""Where the next item comes from: item types and their probabilities.

`ItemTypeSampler(types, probabilities)` is the one item source of training
(`policy.env.BatchedPackingEnv`) and of deliberation's futures (`policy.deliberate`): the RS
types uniformly (the shipped checkpoint's training distribution), a dataset's types, or a
distribution built elsewhere (the cell's catalog in its own grid cells, `cell.item_stream`).
Uniform draws are `rng.integers` over the types, weighted ones `rng.choice` with the
probabilities; the same generator state gives the same items.
"""

from __future__ import annotations

import numpy as np

from policy.errors import InputError


class ItemTypeSampler:
    """Items drawn from a list of types (T, 3): uniformly, or with `probabilities` (T,)."""

    def __init__(self, item_types, probabilities=None):
        types = np.asarray(item_types, np.int32).reshape(-1, 3)
        if len(types) == 0 or types.min() <= 0:
            raise InputError("an item sampler needs at least one item type of positive sizes")
        self.item_types = types
        self.probabilities = None
        if probabilities is not None:
            p = np.asarray(probabilities, np.float64).reshape(-1)
            if p.shape != (len(types),) or not np.all(np.isfinite(p)) or p.min() < 0 or p.sum() <= 0:
                raise InputError(f"item probabilities must be {len(types)} non-negative numbers, not all 0")
            self.probabilities = p / p.sum()

    def indices(self, rng: np.random.Generator, shape) -> np.ndarray:
        """Indices into `item_types` of `shape` draws."""
        if self.probabilities is None:
            return rng.integers(0, len(self.item_types), size=shape)
        return rng.choice(len(self.item_types), size=shape, p=self.probabilities)

    def __call__(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return self.item_types[self.indices(rng, shape)]
