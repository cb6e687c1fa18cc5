"""Heuristic baselines: feasible choices, hand-worked preferences, evaluation, determinism."""

import numpy as np
import pytest

from policy.dataset import load_dataset
from policy.env import BatchedPackingEnv
from policy.evaluate import evaluate
from policy.observation import N_EMS, build_observation, decode_action
from policy.registry import POLICY_NAMES, make_policy
from policy.errors import InputError

HEURISTIC_NAMES = ("onlinebph", "bestfit", "macs", "hm", "dblf", "lsah", "firstfit", "random")


def random_states(count=60):
    env = BatchedPackingEnv(6, seed=5)
    rng = np.random.default_rng(5)
    obs = env.reset()
    states = []
    while len(states) < count:
        for b in range(6):
            states.append((env.heightmaps[b].copy(), env.items[b].copy()))
        m = obs["action_mask"].reshape(6, -1)
        obs, *_ = env.step((rng.random(m.shape) * m).argmax(1))
    return states


def test_all_heuristics_are_registered():
    assert set(HEURISTIC_NAMES) <= set(POLICY_NAMES)
    with pytest.raises(InputError, match="unknown policy"):
        make_policy("nope")
    with pytest.raises(InputError, match="no checkpoint"):
        make_policy("bestfit", checkpoint="x.pt")


@pytest.mark.parametrize("name", HEURISTIC_NAMES)
def test_choices_are_feasible(name):
    policy = make_policy(name)
    for hm, item in random_states():
        obs = build_observation(hm, (10, 10, 10), item)
        a = policy.select(obs)
        assert obs.action_mask.reshape(-1)[a]


def slab_state():
    """4x4x4 bin with a 2x4 slab, 2 high, at x = 0-1; item 2x4x2.

    Feasible: beside the slab on the floor (x=2, z=0) or on top of it (x=0, z=2); rotated,
    the item (4 along x) would overhang the slab's edge and is unstable.
    """
    hm = np.zeros((4, 4), np.int32)
    hm[0:2, :] = 2
    return build_observation(hm, (4, 4, 4), (2, 4, 2))


def test_slab_state_has_two_placements():
    obs = slab_state()
    spots = {(p.x, p.z) for p in (decode_action(obs, a) for a in np.flatnonzero(obs.action_mask))}
    assert spots == {(2, 0), (0, 2)}


@pytest.mark.parametrize("name, spot", [("bestfit", (2, 0)), ("dblf", (0, 2)), ("onlinebph", (0, 2))])
def test_hand_worked_preferences(name, spot):
    obs = slab_state()
    p = decode_action(obs, make_policy(name).select(obs))
    assert (p.x, p.z) == spot


def test_hm_avoids_leaving_a_gap_under_the_item():
    # 8x4 bin, a 3-wide step 1 high at x = 0-2; item 4x4x1. On the step (x=0, z=1) it is
    # stable (12 of 16 cells) but leaves a 1-high gap under x = 3; on the floor at x = 3
    # the heightmap grows by the item only.
    hm = np.zeros((8, 4), np.int32)
    hm[0:3, :] = 1
    obs = build_observation(hm, (8, 4, 4), (4, 4, 1))
    spots = {(p.x, p.z) for p in (decode_action(obs, a) for a in np.flatnonzero(obs.action_mask))}
    assert spots == {(0, 1), (3, 0)}
    p = decode_action(obs, make_policy("hm").select(obs))
    assert (p.x, p.z) == (3, 0)
    p = decode_action(obs, make_policy("dblf").select(obs))
    assert (p.x, p.z) == (0, 1)


def test_lsah_stacks_to_keep_the_bounding_box_small():
    # a 2x2x2 box at the corner, item 2x2x1: beside it the bounding box grows to 4x2x2
    # (surface 20), on top to 2x2x3 (surface 16); Best Fit takes the floor instead
    hm = np.zeros((6, 6), np.int32)
    hm[0:2, 0:2] = 2
    obs = build_observation(hm, (6, 6, 6), (2, 2, 1))
    p = decode_action(obs, make_policy("lsah").select(obs))
    assert (p.x, p.y, p.z) == (0, 0, 2)
    assert decode_action(obs, make_policy("bestfit").select(obs)).z == 0


@pytest.fixture(scope="module")
def dataset():
    return load_dataset().head(40)


def test_bestfit_beats_random_and_is_deterministic(dataset):
    best = evaluate(make_policy("bestfit"), dataset, progress=False)
    again = evaluate(make_policy("bestfit"), dataset, progress=False)
    rand = evaluate(make_policy("random"), dataset, progress=False)
    rand2 = evaluate(make_policy("random"), dataset, progress=False)
    np.testing.assert_array_equal(best.utilizations, again.utilizations)
    np.testing.assert_array_equal(rand.utilizations, rand2.utilizations)
    assert best.uti > rand.uti + 0.05
    assert best.uti == pytest.approx(best.utilizations.mean())
    assert best.sta == pytest.approx(best.utilizations.std())
    assert 0 < best.decision_ms < 5


def test_scaled_dataset(dataset):
    big = dataset.scaled(3)
    assert big.bin_size == (30, 30, 30)
    np.testing.assert_array_equal(big.items, dataset.items * 3)
    # the cell-level corner rules are not scale-invariant (a 3-cell block has distinct
    # first and last cells), so only the packing quality is comparable, not each choice
    result = evaluate(make_policy("bestfit"), big.head(10), progress=False)
    assert result.bin == (30, 30, 30) and 0.4 < result.uti < 0.9
