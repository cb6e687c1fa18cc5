"""Deliberate decisions: Monte-Carlo rollouts on top of a learned policy (one step of
policy improvement).

For one state (heightmap + current item) the policy's top-K feasible actions by its masked
logits are the candidates. Each candidate's item is placed, and from there the greedy
policy packs M sampled futures of D items each; a rollout scores the volume it packs
(in bin fractions, the training reward) plus the critic's value of the state it reaches
with a (D+1)-th sampled item (the shipped checkpoint was trained with gamma = 1, so
nothing is discounted). A rollout whose next item fits nowhere has ended: it scores what
it packed, value 0. The candidate with the best mean score over the M futures wins; ties
go to the higher logit, so K = 1 is the greedy policy itself.

Future items come from a sampler (`ItemSampler`: `sampler(rng, shape) -> (*shape, 3)` int
sizes), by default uniform over the RS types {1..5}^3 scaled to the bin (what the
checkpoint was trained on); `policy.items.ItemTypeSampler(types, probabilities)` takes any list of
types, e.g. a dataset's `item_types` or the cell's catalog (`cell.planning.futures`).
Nothing reads the instance's true future items: the policy sees one `Observation`. Its
futures are drawn by its own numpy Generator seeded with (seed, a hash of the bin, the
heightmap and the item), so the choice is a function of
the state alone: the same state gives the same choice, in any order, in any instance.
All K candidates share the same M futures (common random numbers: their difference is
what decides).

All K x M rollouts advance together: one numba pass computes every live rollout's EMS
list and mask, and one network forward (in chunks of `CHUNK` states, each padded to its
longest EMS list) scores them, so a decision costs D + 1 batched forwards (about 0.5 ms of
one core per rollout state for Bin-10, against 1.7 ms for a lone state).
"""

from __future__ import annotations

import functools
import hashlib
import math
from typing import NamedTuple, Protocol

import numpy as np
import torch
from numba import njit

from policy.ems import ems_and_mask
from policy.env import default_item_types
from policy.errors import InputError
from policy.items import ItemTypeSampler
from policy.observation import N_EMS, Observation, decode_action, normalization_scales, reindex_action
from policy.packing import place


class Budget(NamedTuple):
    """K candidates, M futures of depth D; the policy's own choice stands, undeliberated,
    where its probability is at least `confident` (1: every decision is deliberated)."""

    k: int
    m: int
    d: int
    confident: float = 1.0

    def __str__(self) -> str:
        return f"{self.k},{self.m},{self.d}" + (f",{self.confident:g}" if self.confident < 1 else "")


# `--deliberate` alone: on all 1000 rs10_test sequences +1.48 +- 0.30 points of Uti over
# greedy (76.56%), 119 ms mean a Bin-10 decision on one core (docs/deliberation.md). The gate
# (0.9: the confident half of the decisions left to the policy) halves the time of 4,16,5 at
# no measurable cost. Few futures lose (first 50: 2,8,3,0.9 -0.1, 3,3,3 -1.2, 4,6,5 -2.1), and
# so do full-depth rollouts (3,4,40 -4.8).
DEFAULT_BUDGET = Budget(4, 16, 5, 0.9)
MAX_CANDIDATES = 2 * N_EMS  # every action of a state
MAX_ROLLOUTS = 1024  # K x M: heightmaps and EMS arrays held at once (Bin-100: 41 MB of heightmaps)
MAX_STATES = 20_000  # K x M x (D + 1) network states per decision: about 10 s on one core
CHUNK = 256  # states per network forward: bounds the activations' memory
PAD_MULTIPLE = 8  # a batch is padded to a multiple of this many EMSs (few matrix shapes, as in PPO)


class ItemSampler(Protocol):
    def __call__(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray: ...


@functools.lru_cache(maxsize=8)
def rs_sampler(bin_size: tuple[int, int, int]) -> ItemTypeSampler:
    """Uniform over the RS types {1..5}^3 scaled to the bin (`policy.env.default_item_types`):
    the training distribution of the shipped checkpoint, for any bin."""
    return ItemTypeSampler(default_item_types(bin_size))


def parse_budget(budget) -> Budget:
    """`"K,M,D"` or `"K,M,D,P"` (or such a sequence) -> Budget; InputError unless K, M, D are
    positive integers within the bounds (K <= MAX_CANDIDATES, K x M <= MAX_ROLLOUTS,
    K x M x (D + 1) <= MAX_STATES) and P, where given, is a probability in (0, 1]."""
    text = budget if isinstance(budget, str) else ",".join(str(v) for v in budget)
    parts = [p.strip() for p in text.split(",")]
    usage = (f"a deliberation budget is K,M,D (candidates, futures, depth) or K,M,D,P (P: the policy's "
             f"probability above which its choice stands), e.g. {DEFAULT_BUDGET}")
    if len(parts) not in (3, 4):
        raise InputError(f"{usage}; got {text!r}")
    try:
        k, m, d = (int(p) for p in parts[:3])
    except ValueError:
        raise InputError(f"{usage}, K, M, D three positive integers; got {text!r}") from None
    if min(k, m, d) <= 0:
        raise InputError(f"{usage}, K, M, D three positive integers; got {text!r}")
    try:
        confident = float(parts[3]) if len(parts) == 4 else 1.0
    except ValueError:
        confident = math.nan
    if not 0.0 < confident <= 1.0:
        raise InputError(f"{usage}, P a probability in (0, 1]; got {text!r}")
    if k > MAX_CANDIDATES:
        raise InputError(f"deliberation budget {text}: K = {k} candidates, at most {MAX_CANDIDATES} "
                         f"(2 x {N_EMS} actions)")
    if k * m > MAX_ROLLOUTS:
        raise InputError(f"deliberation budget {text}: K x M = {k * m} rollouts, at most {MAX_ROLLOUTS}")
    if k * m * (d + 1) > MAX_STATES:
        raise InputError(f"deliberation budget {text}: K x M x (D + 1) = {k * m * (d + 1)} network states per "
                         f"decision, at most {MAX_STATES}")
    return Budget(k, m, d, confident)


# ----------------------------------------------------------------------------- kernels


@njit(cache=True)
def _observe(hms, H, items, alive, ems, n_ems, masks, rest_z) -> None:
    """EMS list, mask and resting heights of every live rollout for its current item; a
    rollout whose item fits nowhere has ended (alive False)."""
    N = ems.shape[1]
    for r in range(hms.shape[0]):
        if alive[r]:
            e, n, m, z = ems_and_mask(hms[r], H, N, items[r, 0], items[r, 1], items[r, 2])
            ems[r] = e
            n_ems[r] = n
            masks[r] = m
            rest_z[r] = z
            alive[r] = m.any()


@njit(cache=True)
def _act(hms, rows, actions, n_pad, items, ems, masks, rest_z, vol) -> None:
    """Place rollout rows[i]'s item by local action actions[i] over n_pad EMS slots."""
    for i in range(rows.shape[0]):
        r = rows[i]
        o, k = actions[i] // n_pad, actions[i] % n_pad
        assert masks[r, o, k]
        l, w, h = items[r, 0], items[r, 1], items[r, 2]
        fl, fw = (l, w) if o == 0 else (w, l)
        place(hms[r], ems[r, k, 0], ems[r, k, 1], fl, fw, rest_z[r, o, k], h)
        vol[r] += l * w * h


# ----------------------------------------------------------------------------- the policy


class DeliberatePolicy:
    """`base` (a `GOPTPolicy`: `infer`, `normalization`, `logits`) deliberating with K
    candidates, M futures and depth D. A `Policy`: `select(obs) -> int`, deterministic."""

    def __init__(self, base, k: int, m: int, d: int, sampler: ItemSampler | None = None, seed: int = 0,
                 confident: float = 1.0, switch_z: float = 0.0):
        if not (hasattr(base, "infer") and hasattr(base, "normalization") and hasattr(base, "logits")):
            raise InputError(f"deliberation needs a learned policy with a critic (gopt); "
                             f"'{getattr(base, 'name', base)}' has none")
        self.budget = parse_budget((k, m, d, confident))
        self.k, self.m, self.d, self.confident = self.budget
        if int(seed) != seed or seed < 0:
            raise InputError(f"a seed must be a non-negative integer, got {seed}")
        self.base = base
        self.sampler = sampler
        self.seed = int(seed)
        if not (math.isfinite(switch_z) and switch_z >= 0):
            raise InputError(f"switch_z must be a finite number >= 0, got {switch_z}")
        # 0: the best mean wins (ties: higher logit). z > 0: a candidate other than the greedy one
        # (index 0) only where its paired mean advantage over it exceeds z standard errors.
        self.switch_z = float(switch_z)
        self.name = f"{base.name}+mc{self.budget}" + (f",z{self.switch_z:g}" if self.switch_z else "")
        self.checkpoint_sha256 = getattr(base, "checkpoint_sha256", "")  # the weights it deliberates with

    # -- pieces the tests hold to a one-by-one loop

    def rng(self, obs: Observation) -> np.random.Generator:
        """The generator of this state's futures: seeded with (seed, hash of the state)."""
        h = hashlib.blake2b(digest_size=16)
        h.update(np.asarray(obs.bin_size, "<i8").tobytes())
        h.update(np.asarray(obs.item_dims, "<i8").tobytes())
        h.update(np.ascontiguousarray(obs.heightmap, "<i4").tobytes())
        return np.random.default_rng([self.seed, *np.frombuffer(h.digest(), "<u4").tolist()])

    def futures(self, obs: Observation) -> np.ndarray:
        """(M, D + 1, 3) item sizes: M futures of D items to pack and one to value the horizon."""
        shape = (self.m, self.d + 1)
        sampler = rs_sampler(tuple(obs.bin_size)) if self.sampler is None else self.sampler
        items = sampler(self.rng(obs), shape)
        items = np.ascontiguousarray(items, np.int32)
        if items.shape != (*shape, 3):
            raise ValueError(f"item sampler returned shape {items.shape}, expected {(*shape, 3)}")
        return items

    def candidates(self, obs: Observation) -> np.ndarray:
        """Up to K feasible actions (over the observation's N slots), highest logit first
        (ties: lower index first, so the first is the greedy action); the greedy action alone
        where the policy gives it at least `confident` of its probability."""
        logits = self.base.logits(obs)
        flat = logits.flatten().numpy()
        order = np.argsort(-flat, kind="stable")
        order = order[np.isfinite(flat[order])][: self.k]
        if self.confident < 1.0 and len(order) > 1:
            top = 1.0 / np.exp(flat[np.isfinite(flat)] - flat[order[0]]).sum()  # its softmax probability
            if top >= self.confident:
                order = order[:1]
        return reindex_action(order, logits.shape[1], obs.action_mask.shape[1]).astype(np.int64)

    def evaluate(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(candidate actions (C,), mean rollout score of each (C,)), C <= K."""
        cands, scores = self.evaluate_futures(obs)
        return cands, scores.mean(1)

    def evaluate_futures(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(candidate actions (C,), rollout score of each candidate in each future (C, M));
        with one candidate (C = 1) the scores are (1, 0): nothing was rolled out."""
        cands = self.candidates(obs)
        if len(cands) <= 1:
            return cands, np.zeros((len(cands), 0))
        futures = self.futures(obs)
        C, M, D = len(cands), self.m, self.d
        L, W, H = obs.bin_size
        R = C * M  # rollout r: candidate r // M, future r % M
        hms = np.empty((R, L, W), np.int32)
        for c, a in enumerate(cands):
            p = decode_action(obs, int(a))
            hm = obs.heightmap.copy()
            place(hm, p.x, p.y, p.l, p.w, p.z, p.h)
            hms[c * M:(c + 1) * M] = hm
        N = obs.action_mask.shape[1]
        ems = np.zeros((R, N, 6), np.int32)
        n_ems = np.zeros(R, np.int32)
        masks = np.zeros((R, 2, N), np.bool_)
        rest_z = np.zeros((R, 2, N), np.int32)
        alive = np.ones(R, np.bool_)
        vol = np.zeros(R, np.int64)
        value = np.zeros(R, np.float64)
        ems_scale, item_scale = normalization_scales(obs.bin_size, self.base.normalization)
        future_of = np.arange(R) % M
        for t in range(D + 1):
            items = np.ascontiguousarray(futures[future_of, t])
            _observe(hms, H, items, alive, ems, n_ems, masks, rest_z)
            rows = np.flatnonzero(alive)
            if len(rows) == 0:
                break
            for chunk in np.array_split(rows, -(-len(rows) // CHUNK)):
                logits, v = self._forward(chunk, items, ems, n_ems, masks, ems_scale, item_scale)
                if t == D:
                    value[chunk] = v.numpy()
                else:
                    local = logits.flatten(1).argmax(1).numpy()
                    _act(hms, chunk, local, logits.shape[2], items, ems, masks, rest_z, vol)
        score = vol / float(L * W * H) + value
        return cands, score.reshape(C, M)

    def _forward(self, rows, items, ems, n_ems, masks, ems_scale, item_scale):
        n = min(-(-max(int(n_ems[rows].max()), 1) // PAD_MULTIPLE) * PAD_MULTIPLE, ems.shape[1])
        e = torch.from_numpy(np.multiply(ems[rows, :n], ems_scale, dtype=np.float32))
        ems_mask = torch.from_numpy(np.arange(n)[None, :] < n_ems[rows, None])
        rows_lwh = items[rows]
        item = np.stack([rows_lwh, rows_lwh[:, [1, 0, 2]]], axis=1)  # observation.item_rows, batched
        it = torch.from_numpy(np.multiply(item, item_scale, dtype=np.float32))
        am = torch.from_numpy(np.ascontiguousarray(masks[rows, :, :n]))
        return self.base.infer(e, ems_mask, it, am)

    def select(self, obs: Observation) -> int:
        cands, per_future = self.evaluate_futures(obs)
        if len(cands) <= 1:
            return int(cands[0])
        if self.switch_z == 0.0:
            return int(cands[int(np.argmax(per_future.mean(1)))])  # the best mean; ties to the higher logit
        return int(cands[switch_choice(per_future, self.switch_z)])


def switch_choice(per_future: np.ndarray, z: float) -> int:
    """Index into the candidates (C, M scores, row 0 the greedy action): the best mean among
    those whose paired mean advantage over row 0 exceeds z standard errors (std of the
    per-future differences, ddof 1, / sqrt(M)); 0 where none does."""
    C, M = per_future.shape
    if C <= 1 or M < 2:
        return 0
    diff = per_future[1:] - per_future[0]
    adv = diff.mean(1)
    se = diff.std(1, ddof=1) / math.sqrt(M)
    passing = np.flatnonzero(adv > z * se) + 1
    if len(passing) == 0:
        return 0
    means = per_future.mean(1)
    return int(passing[int(np.argmax(means[passing]))])


def deliberate(base, budget=DEFAULT_BUDGET, item_types=None, seed: int = 0, probabilities=None,
               switch_z: float = 0.0) -> DeliberatePolicy:
    """`base` wrapped with a budget ("K,M,D" or (K, M, D)); futures drawn from `item_types`
    with `probabilities` (None: uniformly; no types: the RS types scaled to the bin)."""
    k, m, d, confident = parse_budget(budget)
    sampler = None if item_types is None else ItemTypeSampler(item_types, probabilities)
    return DeliberatePolicy(base, k, m, d, sampler, seed, confident, switch_z)
