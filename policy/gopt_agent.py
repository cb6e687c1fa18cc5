"""The trained GOPT network as a `Policy`: one state in, the argmax feasible action out.

Inputs are re-normalized from the observation's raw EMS boxes and item size with the
normalization the checkpoint was trained with, so any bin works. The batch holds
one state padded only to its own EMS count, and the forward pass runs on one thread:
for a batch of one, a second thread only adds synchronization (measured on the shared
2-core machine: 2.1 ms CPU on one thread, 19 ms median wall with two under load).

A batch of one is bound by dispatch, not arithmetic: about 250 small operators, each
paying Python's module call and the eager dispatcher. So the policy runs a TorchScript
trace of the network, frozen with its weights: the same ATen kernels on the same
inputs, so the same bits (a test holds every output to the eager network's), in about
half the time (`gopt-cell eval --instances 100` on the AMD EPYC, both cores busy with
training: 9.9-11.2 -> 5.1-5.3 ms per Bin-10 decision).
"""

from __future__ import annotations

import functools
import warnings
from pathlib import Path

import numpy as np
import torch

from policy.checkpoint import load_policy_checkpoint
from policy.errors import InputError
from policy.files import sha256_file
from policy.network import GOPTNetwork
from policy.observation import NORMALIZATIONS, Observation, item_rows, normalization_scales, reindex_action
from policy.registry import DEFAULT_CHECKPOINTS

DEFAULT_CHECKPOINT = DEFAULT_CHECKPOINTS["gopt"]


class GOPTPolicy:
    name = "gopt"

    def __init__(self, net: GOPTNetwork, normalization: str = "per_axis", checkpoint_sha256: str = ""):
        if normalization not in NORMALIZATIONS:
            raise InputError(f"checkpoint normalization {normalization!r} is not one of {NORMALIZATIONS}")
        self.net = net.eval()
        self.normalization = normalization
        self.checkpoint_sha256 = checkpoint_sha256  # of the weights file it was loaded from
        self.inference = frozen_trace(self.net)

    def evaluate(self, obs: Observation) -> tuple[torch.Tensor, float]:
        """(2, n) masked logits over the observation's n valid EMSs, and the critic's value."""
        n = max(int(obs.n_ems), 1)
        ems_scale, item_scale = normalization_scales(obs.bin_size, self.normalization)
        ems = torch.from_numpy(np.multiply(obs.ems_raw[:n], ems_scale, dtype=np.float32))[None]
        item = torch.from_numpy(np.multiply(item_rows(obs.item_dims), item_scale, dtype=np.float32))[None]
        ems_mask = torch.from_numpy(np.ascontiguousarray(obs.ems_mask[:n]))[None]
        action_mask = torch.from_numpy(np.ascontiguousarray(obs.action_mask[:, :n]))[None]
        logits, value = self.infer(ems, ems_mask, item, action_mask)
        return logits[0], float(value.reshape(-1)[0])

    def logits(self, obs: Observation) -> torch.Tensor:
        """(2, n) masked logits over the observation's n valid EMSs."""
        return self.evaluate(obs)[0]

    def score(self, obs: Observation) -> float:
        """How good this bin is with this item to place, by the critic (the return it expects
        from here): what a staging cell compares its candidate boxes by (cell/staging.py)."""
        return self.evaluate(obs)[1]

    def infer(self, *batch: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits, value) of a batch on one thread, as the robot loop decides (torch's pool
        of every core ran a batch-of-one forward 100x slower here)."""
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with torch.inference_mode():
                return self.inference(*batch)
        finally:
            torch.set_num_threads(threads)

    def select(self, obs: Observation) -> int:
        logits = self.logits(obs)
        local = int(logits.flatten().argmax())
        return reindex_action(local, logits.shape[1], obs.action_mask.shape[1])


def frozen_trace(net: GOPTNetwork) -> torch.jit.ScriptModule:
    """`net` traced on an example state and frozen: a module with the same outputs for
    any EMS count (nothing in the forward pass branches on shapes or values)."""
    n = 4  # fixed values: tracing must not draw from torch's global generator
    example = (torch.full((1, n, 6), 0.5), torch.ones(1, n, dtype=torch.bool), torch.full((1, 2, 3), 0.5),
               torch.ones(1, 2, n, dtype=torch.bool))
    # TorchScript is deprecated in favour of torch.compile, which here took 120 s to
    # compile, ran slower (6.0 ms) and changed the logits' bits; torch is pinned (2.13).
    # No check_trace: its second trace and comparison took 2.5 of 4 s, and
    # tests/test_network.py holds the trace to the eager network instead.
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return torch.jit.freeze(torch.jit.trace(net.eval(), example, check_trace=False))


def load_policy(checkpoint: str | Path | None = None) -> GOPTPolicy:
    """The policy in `checkpoint` (default: the shipped Bin-10 checkpoint).

    Loaded once per process for each version of the files: the cell builds a policy per
    episode, and loading and tracing take 1-2 s, against about 0.1 s of decisions in an
    episode. The policy keeps no state between decisions, so episodes can share it."""
    path = Path(DEFAULT_CHECKPOINT if checkpoint is None else checkpoint)
    return _load_version(path, path.resolve(), _file_version(path), _file_version(path.with_suffix(".json")))


def _file_version(path: Path) -> tuple[int, int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None  # the loader says what is missing
    return st.st_ino, st.st_mtime_ns, st.st_size  # a rewrite (atomic: a new inode) is a new version


@functools.lru_cache(maxsize=4)
def _load_version(path: Path, *version) -> GOPTPolicy:
    net, meta = load_policy_checkpoint(path)
    return GOPTPolicy(net, (meta.get("env") or {}).get("normalization", "per_axis"), sha256_file(path))
