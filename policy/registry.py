"""Policies by name: `make_policy(name, checkpoint=None) -> Policy`.

A `Policy` maps one `Observation` to a feasible action (callers check
`obs.action_mask.any()` first) and is deterministic. Learned policies are imported
lazily, so evaluating a heuristic never loads torch.

A name with a colon, `package.module:Name`, is a plug-in: the module is imported (from
`sys.path`, the current folder included) and `Name()`, or `Name(checkpoint)` when a
checkpoint is given, must return an object with `name` and `select(obs) -> int`. Every
problem loading it is an InputError naming the spec, and the plug-in runs inside
`PluginPolicy`, which turns an action that is not an int or that the mask rules out (or
an exception from `select`) into an InputError too.
"""

from __future__ import annotations

import importlib
import math
import operator
import os
import sys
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


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def check_action(obs: Observation, action, who: str) -> int:
    """`action` as an int if it is a feasible action of `obs`; InputError (naming `who`) if it
    is not an integer, lies outside [0, 2N) or the mask rules it out."""
    if isinstance(action, bool):
        raise InputError(f"policy {who} returned {action!r}, not an int action")
    try:
        a = operator.index(action)
    except TypeError:
        raise InputError(f"policy {who} returned {type(action).__name__} {str(action)[:40]!r}, not an int action") from None
    n = obs.action_mask.shape[1]
    if not 0 <= a < 2 * n:
        raise InputError(f"policy {who} returned action {a}, outside [0, {2 * n})")
    if not obs.action_mask.flat[a]:
        raise InputError(f"policy {who} returned action {a} (orientation {a // n}, EMS {a % n}), which the mask rules out")
    return a


class PluginPolicy:
    """A user's policy checked at every decision: what it returns must be a feasible action."""

    def __init__(self, spec: str, inner, checkpoint: str | None = None) -> None:
        self.spec, self.inner = spec, inner
        name = getattr(inner, "name", None)
        self.name = name if isinstance(name, str) and name else spec
        # what the episode record states: the weights file's hash, as for the shipped policies
        own = getattr(inner, "checkpoint_sha256", None)
        self.checkpoint_sha256 = own if isinstance(own, str) and own else checkpoint_sha256(spec, checkpoint)

    def select(self, obs: Observation) -> int:
        try:
            action = self.inner.select(obs)
        except InputError as exc:
            raise InputError(f"policy {self.spec}: {exc}") from None
        except Exception as exc:  # noqa: BLE001 - the user's code: one line, not a traceback
            raise InputError(f"policy {self.spec}: select raised {_first_line(exc)}") from None
        return check_action(obs, action, self.spec)

    def scores(self) -> bool:
        """Whether the plug-in scores states too (`score(obs) -> float`): a staging cell then
        chooses its next box by that score (cell/staging.py)."""
        return callable(getattr(self.inner, "score", None))

    def score(self, obs: Observation) -> float:
        try:
            value = self.inner.score(obs)
        except Exception as exc:  # noqa: BLE001 - the user's code: one line, not a traceback
            raise InputError(f"policy {self.spec}: score raised {_first_line(exc)}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"policy {self.spec}: score returned {value!r}, not a finite number")
        return float(value)


def _import_plugin_module(spec: str, module: str):
    # a plug-in next to the user (`gopt-cell` run from its folder) imports like `python -m`
    # would import it; spawned sweep workers inherit this sys.path
    if os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.append(os.getcwd())
    try:
        return importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001 - any failure to import is a bad spec or a broken module
        raise InputError(f"policy plug-in '{spec}': cannot import module '{module}': {_first_line(exc)}") from None


def load_plugin(spec: str, checkpoint: str | None = None) -> PluginPolicy:
    """The plug-in `package.module:Name` made (with `checkpoint` if given) and checked."""
    module, _, attribute = spec.partition(":")
    if not module or not attribute or ":" in attribute:
        raise InputError(f"policy plug-in '{spec}' must look like package.module:Name")
    mod = _import_plugin_module(spec, module)
    target = mod
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise InputError(f"policy plug-in '{spec}': module '{module}' has no attribute '{attribute}'")
        target = getattr(target, part)
    if not callable(target):
        raise InputError(f"policy plug-in '{spec}': '{attribute}' is not a class or factory")
    try:
        inner = target() if checkpoint is None else target(checkpoint)
    except InputError as exc:
        raise InputError(f"policy plug-in '{spec}': {exc}") from None
    except Exception as exc:  # noqa: BLE001 - the user's constructor failed: say why, in one line
        how = f"{attribute}()" if checkpoint is None else f"{attribute}({checkpoint!r})"
        raise InputError(f"policy plug-in '{spec}': {how} raised {_first_line(exc)}") from None
    if not callable(getattr(inner, "select", None)):
        raise InputError(f"policy plug-in '{spec}': {attribute} made a {type(inner).__name__} without a select(obs) method")
    return PluginPolicy(spec, inner, checkpoint)


def make_policy(name: str, checkpoint: str | None = None) -> Policy:
    """The policy called `name`, or the plug-in `package.module:Name`; InputError for an
    unknown name or a plug-in that does not load."""
    if ":" in name:
        return load_plugin(name, checkpoint)
    if name not in _FACTORIES:
        raise InputError(f"unknown policy '{name}'; choose from {', '.join(POLICY_NAMES)} or a plug-in package.module:Name")
    return _FACTORIES[name](checkpoint)


def make_deliberate(name: str, checkpoint: str | None = None, budget=None, item_types=None,
                    seed: int = 0, probabilities=None) -> Policy:
    """Policy `name` deliberating with Monte-Carlo rollouts (`policy.deliberate`, imported
    lazily): budget "K,M,D[,P]" (None: `policy.deliberate.DEFAULT_BUDGET`), futures drawn from
    `item_types` with `probabilities` (None: uniformly; no types: RS scaled to the bin).
    InputError for a bad budget (checked before
    anything loads) or a policy without a critic. `make_policy` itself is unchanged."""
    deliberate = importlib.import_module("policy.deliberate")
    budget = deliberate.parse_budget(deliberate.DEFAULT_BUDGET if budget is None else budget)
    return deliberate.deliberate(make_policy(name, checkpoint), budget, item_types, seed, probabilities)
