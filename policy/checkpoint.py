"""GOPT checkpoints in formats that load without executing code.

- Policy checkpoint: `NAME.safetensors` (network weights) + `NAME.json` beside it
  (network and environment config, env steps, evaluation). What `--policy gopt` loads.
- Training state: one `state.safetensors` holding weights, Adam moments, the torch RNG,
  the environment's arrays (`BatchedPackingEnv.get_state`; the current observation is
  recomputed from them on resume), with everything else (config,
  counters, numpy RNG states, optimizer hyperparameters) as JSON in the safetensors
  metadata; one file, so one atomic rename makes it consistent.

Every problem reading a checkpoint (missing, truncated, not safetensors, wrong
shapes, wrong format) is a `policy.errors.InputError`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from policy.errors import InputError
from policy.files import atomic_write, atomic_write_text
from policy.network import GOPTNetwork, NetworkConfig

POLICY_FORMAT = "gopt-cell/gopt-policy/1"
STATE_FORMAT = "gopt-cell/train-state/1"
CPU_GENERATOR_BYTES = 5056  # a CPU torch.Generator's state (Mersenne Twister); CUDA's is 16 bytes


# ----------------------------------------------------------------------------- reading


def _read_tensors(path: Path) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise InputError(f"checkpoint not found: {path}")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise InputError(f"cannot read checkpoint {path}: {str(exc).splitlines()[0]}") from None


def _read_metadata(path: Path) -> dict[str, str]:
    try:
        with safe_open(str(path), framework="pt") as f:
            return f.metadata() or {}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise InputError(f"cannot read checkpoint {path}: {str(exc).splitlines()[0]}") from None


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise InputError(f"checkpoint config not found: {path}")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read checkpoint config {path}: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(f"checkpoint config {path} is not a JSON object")
    return data


def build_network(network: Any, source: Path) -> GOPTNetwork:
    """A network from a config dict; InputError if the dict is not a valid config."""
    try:
        return GOPTNetwork(NetworkConfig(**network))
    except (TypeError, ValueError) as exc:
        raise InputError(f"checkpoint {source}: invalid network config: {exc}") from None


def load_weights(net: GOPTNetwork, tensors: dict[str, torch.Tensor], source: Path) -> None:
    """Copy `tensors` into `net`; InputError unless names and shapes match exactly and every
    weight is finite."""
    expected = net.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise InputError(
            f"checkpoint {source} does not match the network: "
            f"{len(missing)} missing, {len(unexpected)} unexpected tensors"
            f" (e.g. {(missing or unexpected)[0]})"
        )
    for name, t in tensors.items():
        if t.shape != expected[name].shape:
            raise InputError(
                f"checkpoint {source}: {name} has shape {tuple(t.shape)}, network expects {tuple(expected[name].shape)}"
            )
        if t.is_floating_point() and not torch.isfinite(t).all():  # a diverged run's weights: NaN actions
            raise InputError(f"checkpoint {source}: {name} holds NaN or infinite weights")
    net.load_state_dict(tensors)


# ----------------------------------------------------------------------------- policy checkpoint


def save_policy(path: Path, net: GOPTNetwork, info: dict) -> None:
    """Write `path` (.safetensors) and its .json: `info` plus the network config."""
    path = Path(path)
    meta = {"format": POLICY_FORMAT, "network": net.config.to_dict(), **info}
    tensors = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    atomic_write(path, lambda tmp: save_file(tensors, tmp, metadata={"format": POLICY_FORMAT}))
    atomic_write_text(path.with_suffix(".json"), json.dumps(meta, indent=2, sort_keys=True) + "\n")


def policy_record(path: str | Path) -> dict:
    """The JSON record beside a policy checkpoint (network config, environment, what trained it),
    read without the weights."""
    path = Path(path)
    if path.suffix != ".safetensors":
        raise InputError(f"checkpoint must be a .safetensors file, got {path}")
    if not path.is_file():
        raise InputError(f"checkpoint not found: {path}")
    meta = _read_json(path.with_suffix(".json"))
    if meta.get("format") != POLICY_FORMAT:
        raise InputError(f"checkpoint config {path.with_suffix('.json')} has format {meta.get('format')!r}, expected {POLICY_FORMAT!r}")
    return meta


def load_policy_checkpoint(path: str | Path) -> tuple[GOPTNetwork, dict]:
    """The network (eval mode) and the JSON record of a policy checkpoint."""
    path = Path(path)
    meta = policy_record(path)
    tensors = _read_tensors(path)
    net = build_network(meta.get("network"), path)
    load_weights(net, tensors, path)
    return net.eval(), meta


# ----------------------------------------------------------------------------- training state


def save_train_state(path: Path, trainer, extra: dict, arrays: dict[str, np.ndarray] | None = None) -> None:
    """Everything `PPOTrainer` needs to continue bit-exactly, in one safetensors file; `extra`
    (JSON) and `arrays` (tensors named `run.NAME`) are the caller's."""
    tensors: dict[str, torch.Tensor] = {f"net.{k}": v.detach().cpu().contiguous() for k, v in trainer.net.state_dict().items()}
    tensors.update({f"run.{k}": torch.from_numpy(np.ascontiguousarray(v)) for k, v in (arrays or {}).items()})
    opt = trainer.optimizer.state_dict()
    for idx, st in opt["state"].items():
        for key, value in st.items():
            tensors[f"optim.{idx}.{key}"] = torch.as_tensor(value).detach().cpu().contiguous()
    tensors["rng.torch"] = trainer.torch_rng.get_state().cpu()
    env_state = trainer.env.get_state()
    for k, v in env_state["arrays"].items():
        tensors[f"env.{k}"] = torch.from_numpy(np.ascontiguousarray(v))
    state = {
        "format": STATE_FORMAT,
        "config": trainer.config.to_dict(),
        "global_step": trainer.global_step,
        "updates": trainer.updates,
        "device": trainer.device.type,  # whose generator "rng.torch" is
        "param_groups": opt["param_groups"],
        "np_rng": trainer.np_rng.bit_generator.state,
        "env_rng": env_state["rng"],
        **extra,
    }
    atomic_write(Path(path), lambda tmp: save_file(tensors, tmp, metadata={"state": json.dumps(state)}))


def read_train_state(path: str | Path) -> tuple[dict, dict[str, torch.Tensor]]:
    """(JSON state, tensors) of a training-state file; InputError if it is not one."""
    path = Path(path)
    tensors = _read_tensors(path)
    raw = _read_metadata(path).get("state")
    try:
        state = json.loads(raw) if raw is not None else None
    except json.JSONDecodeError:
        state = None
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise InputError(f"{path} is not a gopt-cell training state ({STATE_FORMAT})")
    return state, tensors


def restore_train_state(trainer, state: dict, tensors: dict[str, torch.Tensor], source: Path) -> str | None:
    """Load a state written by `save_train_state` into a trainer built with the same config.

    A state saved on another device type (a CPU run moved to a GPU, or back) carries over
    everything but the action sampler's generator, whose state is device-specific: that
    one is reseeded from the seed and step count, and the returned note says so."""
    load_weights(trainer.net, {k[4:]: v for k, v in tensors.items() if k.startswith("net.")}, source)
    opt_state: dict[int, dict[str, torch.Tensor]] = {}
    for name, value in tensors.items():
        if name.startswith("optim."):
            _, idx, key = name.split(".", 2)
            opt_state.setdefault(int(idx), {})[key] = value.clone()  # Adam updates its state in place
    try:
        trainer.optimizer.load_state_dict({"state": opt_state, "param_groups": state["param_groups"]})
        saved_on = state.get("device") or ("cpu" if tensors["rng.torch"].numel() == CPU_GENERATOR_BYTES else "cuda")
        moved = saved_on != trainer.device.type
        if moved:
            trainer.torch_rng.manual_seed(trainer.config.seed + 1 + int(state["global_step"]))
        else:
            trainer.torch_rng.set_state(tensors["rng.torch"])
        arrays = {k[4:]: v.numpy() for k, v in tensors.items() if k.startswith("env.")}
        trainer.env.set_state({"arrays": arrays, "rng": state["env_rng"]})
        trainer.obs = trainer.env.observation()
        trainer.np_rng.bit_generator.state = state["np_rng"]
        trainer.global_step = int(state["global_step"])
        trainer.updates = int(state["updates"])
    except (KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise InputError(f"training state {source} does not match this run: {exc}") from None
    return (f"{source} was saved on {saved_on} and resumes on {trainer.device.type}: weights, Adam, "
            "environments and schedule carry over, the action sampler is reseeded (seed + step), "
            "so the run goes on deterministically but not bit for bit as it would have") if moved else None

