"""Deliberate decisions (`policy/deliberate.py`): blind to the instance's future, the batched
rollouts equal a one-by-one loop, bad budgets are one-line rejections, deterministic."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from cli_helpers import cli_rejection

from policy.dataset import sample_rs_dataset
from policy.deliberate import DEFAULT_BUDGET, DeliberatePolicy, parse_budget, switch_choice
from policy.items import ItemTypeSampler
from policy.env import apply_action
from policy.errors import InputError
from policy.evaluate import pack_instance
from policy.gopt_agent import load_policy
from policy.observation import build_observation, item_rows, normalization_scales, reindex_action


@pytest.fixture(scope="module")
def base():
    torch.set_num_threads(1)
    return load_policy()


class Recorder:
    """A policy that remembers every action it returned."""

    def __init__(self, inner):
        self.inner, self.name, self.actions = inner, inner.name, []

    def select(self, obs):
        a = self.inner.select(obs)
        self.actions.append(a)
        return a


def pack(policy, sequence, bin_size=(10, 10, 10)) -> list[int]:
    rec = Recorder(policy)
    pack_instance(rec, bin_size, sequence, [])
    return rec.actions


def greedy_states(base, sequence, bin_size=(10, 10, 10)):
    """Every observation the greedy policy meets packing `sequence`."""
    hm = np.zeros(bin_size[:2], np.int32)
    states = []
    for item in sequence:
        obs = build_observation(hm, bin_size, item)
        if not obs.action_mask.any():
            break
        states.append(obs)
        apply_action(hm, obs, base.select(obs))
    return states


def test_the_choice_never_reads_future_items(base):
    """Two sequences with the same first P items and different items after: the deliberate
    choices along the shared prefix are the same (the policy sees only the current item)."""
    P = 10
    data = sample_rs_dataset(instances=2, length=40, seed=3)
    items = data.items.copy()
    items[1, :P] = items[0, :P]  # the shared prefix; the futures stay each sequence's own draws
    assert (items[0, :P] == items[1, :P]).all() and (items[0, P:] != items[1, P:]).any(axis=1).sum() > 20
    data = replace(data, items=items)
    policy = DeliberatePolicy(base, 3, 4, 3, seed=0)
    first, second = pack(policy, data.items[0]), pack(policy, data.items[1])
    assert len(first) > P and len(second) > P
    assert first[:P] == second[:P]


def value_of(base, obs) -> float:
    """The critic's value of one state, batch of one, eager network."""
    n = max(int(obs.n_ems), 1)
    ems_scale, item_scale = normalization_scales(obs.bin_size, base.normalization)
    with torch.inference_mode():
        _, v = base.net(
            torch.from_numpy(np.multiply(obs.ems_raw[:n], ems_scale, dtype=np.float32))[None],
            torch.from_numpy(obs.ems_mask[:n].copy())[None],
            torch.from_numpy(np.multiply(item_rows(obs.item_dims), item_scale, dtype=np.float32))[None],
            torch.from_numpy(obs.action_mask[:, :n].copy())[None],
        )
    return float(v[0])


def reference(policy, obs):
    """The slow loop: each candidate, each future, one state at a time."""
    base, d = policy.base, policy.d
    logits = base.logits(obs).flatten().numpy()
    feasible = sorted((i for i in range(len(logits)) if np.isfinite(logits[i])), key=lambda i: (-logits[i], i))
    n = len(logits) // 2
    cands = [int(reindex_action(i, n, obs.action_mask.shape[1])) for i in feasible[: policy.k]]
    futures = policy.futures(obs)
    bin_volume = float(np.prod(obs.bin_size))
    means = []
    for a in cands:
        scores = []
        for future in futures:
            hm = obs.heightmap.copy()
            apply_action(hm, obs, a)
            packed, value = 0, 0.0
            for t in range(d + 1):
                o = build_observation(hm, obs.bin_size, future[t], base.normalization)
                if not o.action_mask.any():
                    break  # the episode ends: no value
                if t == d:
                    value = value_of(base, o)
                    break
                packed += apply_action(hm, o, base.select(o))[1]
            scores.append(packed / bin_volume + value)
        means.append(np.mean(scores))
    return cands, np.array(means)


@pytest.mark.parametrize("budget", [(3, 3, 2), (4, 2, 4)])
def test_batched_rollouts_equal_a_one_by_one_loop(base, budget):
    sequence = sample_rs_dataset(instances=1, length=60, seed=11).items[0]
    every = greedy_states(base, sequence)
    states = [every[2], every[len(every) // 2], every[-2]]  # early, middle, near the end (rollouts end early)
    policy = DeliberatePolicy(base, *budget, seed=1)
    for obs in states:
        cands, scores = policy.evaluate(obs)
        ref_cands, ref_scores = reference(policy, obs)
        assert list(cands) == ref_cands
        np.testing.assert_allclose(scores, ref_scores, rtol=0, atol=1e-5)
        assert policy.select(obs) == ref_cands[int(np.argmax(ref_scores))]
    assert any(policy.select(obs) != base.select(obs) for obs in states)  # the rollouts did decide


def test_one_candidate_is_the_greedy_policy(base):
    sequence = sample_rs_dataset(instances=1, length=40, seed=5).items[0]
    assert pack(DeliberatePolicy(base, 1, 4, 2), sequence) == pack(base, sequence)


def test_deterministic_for_a_seed(base):
    sequence = sample_rs_dataset(instances=1, length=40, seed=6).items[0]
    one, two = DeliberatePolicy(base, 3, 3, 2, seed=5), DeliberatePolicy(base, 3, 3, 2, seed=5)
    assert pack(one, sequence) == pack(two, sequence)
    obs = greedy_states(base, sequence)[4]
    assert (one.futures(obs) == two.futures(obs)).all()
    assert (one.futures(obs) != DeliberatePolicy(base, 3, 3, 2, seed=6).futures(obs)).any()
    # the default sampler is the RS types of the bin; a sampler over a list of types is the same draw
    rs = DeliberatePolicy(base, 3, 3, 2, sampler=ItemTypeSampler(sample_rs_dataset(1, 1).item_types), seed=5)
    assert (rs.futures(obs) == one.futures(obs)).all()


def test_budget_parsing():
    assert parse_budget("4,8,5") == (4, 8, 5, 1.0) == parse_budget((4, 8, 5))
    assert parse_budget(" 2, 3 ,1") == (2, 3, 1, 1.0)
    assert parse_budget("4,8,5,0.9") == (4, 8, 5, 0.9) and str(parse_budget("4,8,5,0.90")) == "4,8,5,0.9"
    assert str(parse_budget("4,8,5,1")) == "4,8,5"
    assert parse_budget(DEFAULT_BUDGET) == DEFAULT_BUDGET == parse_budget(str(DEFAULT_BUDGET))
    for bad in ("4,8", "4,8,5,0", "4,8,5,1.5", "4,8,5,x", "4,8,5,nan", "4,8,5,0.9,1", "a,b,c", "4,8,2.5", "0,8,5", "4,-1,5", "4,8,0", "161,1,1", "64,64,1", "100,10,50"):
        with pytest.raises(InputError):
            parse_budget(bad)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--deliberate", "4,x,5"], "three positive integers"),
        (["--deliberate", "4,8,2.5"], "three positive integers"),
        (["--deliberate", "4,8"], "K,M,D"),
        (["--deliberate", "0,8,5"], "three positive integers"),
        (["--deliberate", "4,0,5"], "three positive integers"),
        (["--deliberate", "200,1,1"], "at most 160"),
        (["--deliberate", "100,100,1"], "rollouts, at most"),
        (["--deliberate", "10,100,100"], "network states per decision"),
        (["--deliberate", "4,8,5", "--policy", "bestfit"], "critic"),
    ],
)
def test_bad_budgets_exit_2(capsys, args, message):
    if "--policy" not in args:
        args = [*args, "--policy", "gopt"]
    assert message in cli_rejection(["eval", "--instances", "1", *args], capsys, args)


def test_eval_deliberates(capsys):
    import json

    from cell.cli import build_parser, main
    from policy.registry import make_deliberate

    assert build_parser().parse_args(["eval", "--policy", "gopt", "--deliberate"]).deliberate == "default"
    assert make_deliberate("gopt").name == f"gopt+mc{DEFAULT_BUDGET}"
    assert main(["eval", "--policy", "gopt", "--deliberate", "2,2,1", "--instances", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["policy"] == "gopt+mc2,2,1" and result["instances"] == 1 and result["uti"] > 0.5


def test_weighted_futures_follow_their_probabilities():
    sampler = ItemTypeSampler([(1, 1, 1), (2, 2, 2)], probabilities=[0.9, 0.1])
    draws = sampler(np.random.default_rng(0), (4000,))
    assert abs((draws[:, 0] == 1).mean() - 0.9) < 0.02
    with pytest.raises(InputError):
        ItemTypeSampler([(1, 1, 1)], probabilities=[-1.0])


def test_a_confident_policys_choice_stands_undeliberated(base):
    # the gate: only the decisions where the greedy action has under P of the policy's
    # probability get rollouts; the others are the greedy action itself
    states = greedy_states(base, sample_rs_dataset(1, 40, seed=3).items[0])
    gated = DeliberatePolicy(base, 4, 3, 2, seed=1, confident=0.6)
    always = DeliberatePolicy(base, 4, 3, 2, seed=1)
    seen = set()
    for obs in states:
        top = float(torch.softmax(base.logits(obs).flatten(), 0).max())
        cands = gated.candidates(obs)
        confident = top >= 0.6
        seen.add(confident)
        if confident:
            assert len(cands) == 1 and gated.select(obs) == base.select(obs)
        else:
            assert (cands == always.candidates(obs)).all() and gated.select(obs) == always.select(obs)
    assert seen == {True, False}, "the sequence should meet both kinds of state"


def test_the_switch_rule_leaves_greedy_only_for_a_clear_advantage():
    # rows: candidates (row 0 greedy), columns: the same 4 futures
    scores = np.array([[1.0, 2.0, 3.0, 4.0],
                       [1.1, 2.1, 3.1, 4.1],    # +0.1 in every future: no spread, clearly better
                       [3.0, 0.0, 5.0, 2.5]])   # +0.125 on average, but spread over -2..+2
    assert switch_choice(scores, 0.0) == 2  # z = 0: the best mean
    assert switch_choice(scores, 1.0) == 1  # z = 1: only row 1 passes
    assert switch_choice(scores[[0, 2]], 1.0) == 0  # nothing passes: greedy
    assert switch_choice(scores[:1], 1.0) == 0


def test_a_bad_switch_rule_is_an_input_error(base):
    with pytest.raises(InputError, match="switch_z"):
        DeliberatePolicy(base, 4, 16, 5, switch_z=-1.0)
