"""Policies by name: `make_policy(name, checkpoint=None) -> Policy`.

A `Policy` maps one `Observation` to a feasible action (callers check
`obs.action_mask.any()` first) and is deterministic. Learned policies are imported
lazily, so evaluating a heuristic never loads torch.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Callable, Protocol

from policy.errors import InputError
from policy.files import sha256_file
from policy.heuristics import HEURISTICS, HeuristicPolicy, RandomPolicy
from policy.observation import Observation


class Policy(Protocol):
    name: str

    def select(self, obs: Observation) -> int: ...


Factory = Callable[[str | None], Policy]


def _no_checkpoint(name: str, build: Callable[[], Policy]) -> Factory:
    def factory(checkpoint: str | None) -> Policy:
        if checkpoint is not None:
            raise InputError(f"policy '{name}' takes no checkpoint")
        return build()

    return factory


def lazy(module: str, attribute: str) -> Factory:
    """A factory that imports `module.attribute(checkpoint)` only when the policy is made."""

    def factory(checkpoint: str | None) -> Policy:
        return getattr(importlib.import_module(module), attribute)(checkpoint)

    return factory


_FACTORIES: dict[str, Factory] = {
    name: _no_checkpoint(name, lambda name=name, keys=keys: HeuristicPolicy(name, keys))
    for name, keys in HEURISTICS.items()
}
_FACTORIES["random"] = _no_checkpoint("random", RandomPolicy)
# Learned policies register here, lazily.
_FACTORIES["gopt"] = lazy("policy.gopt_agent", "load_policy")

POLICY_NAMES: tuple[str, ...] = tuple(_FACTORIES)
# the weights a learned policy loads when it is given no checkpoint
DEFAULT_CHECKPOINTS: dict[str, Path] = {"gopt": Path(__file__).parent / "checkpoints" / "gopt_rs10.safetensors"}


def checkpoint_sha256(name: str, checkpoint: str | None = None) -> str:
    """sha256 of the weights file policy `name` loads ("" for a policy without weights, or a
    file that cannot be read: loading it then says why)."""
    path = Path(checkpoint) if checkpoint else DEFAULT_CHECKPOINTS.get(name)
    if path is None:
        return ""
    try:
        return sha256_file(path)
    except OSError:
        return ""


def make_policy(name: str, checkpoint: str | None = None) -> Policy:
    """The policy called `name`; InputError for an unknown name."""
    if name not in _FACTORIES:
        raise InputError(f"unknown policy '{name}'; choose from {', '.join(POLICY_NAMES)}")
    return _FACTORIES[name](checkpoint)
