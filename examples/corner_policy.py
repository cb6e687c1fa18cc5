"""An example policy plug-in: the lowest feasible placement, then the one nearest the bin's
origin corner (front-left), written only against the `Observation` contract.

    gopt-cell eval --policy examples.corner_policy:CornerPolicy --instances 5
    gopt-cell run --policy examples.corner_policy:CornerPolicy --max-items 3 --out runs/corner

`--policy package.module:Name` imports `package.module` (from the current folder or any
installed package) and calls `Name()`, or `Name(checkpoint)` with `--checkpoint FILE`.
The object needs a `name` and `select(obs) -> int` returning a feasible action: an index
`a` in `[0, 2N)` with `obs.action_mask.flat[a]` true (orientation `a // N`, EMS `a % N`).
Callers ask only when some action is feasible.
"""

from __future__ import annotations

import numpy as np

from policy.observation import Observation


class CornerPolicy:
    """Lowest resting height first, then nearest the origin corner (x + y), then the lowest
    action index: deterministic, like every policy the cell runs."""

    name = "corner"

    def __init__(self, checkpoint: str | None = None) -> None:
        if checkpoint is not None:  # a plug-in with weights would load them here
            raise ValueError("CornerPolicy takes no checkpoint")

    def select(self, obs: Observation) -> int:
        o, k = np.nonzero(obs.action_mask)  # the feasible (orientation, EMS) pairs
        z = obs.rest_z[o, k]  # where the item would rest there
        corner = obs.ems_raw[k, 0].astype(np.int64) + obs.ems_raw[k, 1]  # x + y of the FLB corner
        action = o * obs.action_mask.shape[1] + k
        best = np.lexsort((action, corner, z))[0]  # last key is the primary one
        return int(action[best])
