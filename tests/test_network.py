"""GOPT network: masking, padding invariance, permutation equivariance, size, ablations."""

import pytest
import torch

from policy.gopt_agent import frozen_trace
from policy.network import (
    TRANSFORMERS,
    GOPTNetwork,
    NetworkConfig,
    count_parameters,
    masked_entropy,
    masked_log_softmax,
    widen_into,
)


def synthetic_batch(b: int = 6, n: int = 12, seed: int = 0):
    """Front-packed EMS lists of different lengths with random feasible subsets."""
    g = torch.Generator().manual_seed(seed)
    counts = torch.randint(1, n + 1, (b,), generator=g)
    counts[0] = n  # one full row, so the batch really is padded to n
    ems_mask = torch.arange(n)[None, :] < counts[:, None]
    ems = torch.rand(b, n, 6, generator=g) * ems_mask[..., None]
    item = torch.rand(b, 2, 3, generator=g)
    action_mask = ems_mask[:, None, :] & (torch.rand(b, 2, n, generator=g) < 0.6)
    action_mask[:, 0, 0] = True
    return ems, ems_mask, item, action_mask


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return GOPTNetwork().eval()


def test_parameter_count_matches_paper_scale(net):
    assert 1_300_000 <= count_parameters(net) <= 1_700_000


def test_masked_actions_get_exactly_zero_probability(net):
    ems, ems_mask, item, action_mask = synthetic_batch()
    logits, value = net(ems, ems_mask, item, action_mask)
    probs = masked_log_softmax(logits).exp().view_as(action_mask)
    assert torch.all(probs[~action_mask] == 0.0)
    assert torch.all(probs[action_mask] > 0.0)
    torch.testing.assert_close(probs.flatten(1).sum(1), torch.ones(len(probs)))
    assert torch.isfinite(value).all()


def test_bf16_autocast_keeps_the_mask_and_stays_close_to_fp32(net):
    """Training may run the network under bf16 autocast: masked actions must still get
    exactly zero probability, and log-probabilities stay within bf16 rounding of fp32."""
    ems, ems_mask, item, action_mask = synthetic_batch(seed=3)
    with torch.no_grad():
        logits, value = net(ems, ems_mask, item, action_mask)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            logits16, value16 = net(ems, ems_mask, item, action_mask)
    assert logits16.dtype == torch.bfloat16
    logp, logp16 = masked_log_softmax(logits), masked_log_softmax(logits16.float())
    valid = action_mask.flatten(1)
    assert torch.all(logp16.exp()[~valid] == 0.0)
    assert (logp16 - logp)[valid].abs().max() < 0.05
    assert (value16.float() - value).abs().max() < 0.05 * max(1.0, float(value.abs().max()))


def test_padded_slots_change_no_output(net):
    ems, ems_mask, item, action_mask = synthetic_batch(seed=1)
    logits, value = net(ems, ems_mask, item, action_mask)
    garbage = ems.clone()
    garbage[~ems_mask] = torch.randn(int((~ems_mask).sum()), 6) * 100.0
    logits2, value2 = net(garbage, ems_mask, item, action_mask)
    assert torch.equal(logits, logits2)
    assert torch.equal(value, value2)


def test_extra_padding_changes_no_output(net):
    """Batches are padded only to their longest EMS list; more padding must not matter."""
    ems, ems_mask, item, action_mask = synthetic_batch(seed=2)
    logits, value = net(ems, ems_mask, item, action_mask)
    pad = 7
    logits2, value2 = net(
        torch.cat([ems, torch.rand(len(ems), pad, 6)], 1),
        torch.cat([ems_mask, torch.zeros(len(ems), pad, dtype=torch.bool)], 1),
        item,
        torch.cat([action_mask, torch.zeros(len(ems), 2, pad, dtype=torch.bool)], 2),
    )
    torch.testing.assert_close(logits2[:, :, : ems.shape[1]], logits, rtol=1e-5, atol=1e-5)
    assert torch.all(logits2[:, :, ems.shape[1] :] == float("-inf"))
    torch.testing.assert_close(value2, value, rtol=1e-5, atol=1e-5)


def test_permuting_valid_ems_permutes_their_logits(net):
    ems, ems_mask, item, action_mask = synthetic_batch(b=1, n=10, seed=3)
    logits, value = net(ems, ems_mask, item, action_mask)
    perm = torch.tensor([3, 7, 0, 9, 1, 5, 2, 8, 6, 4])
    logits_p, value_p = net(ems[:, perm], ems_mask[:, perm], item, action_mask[:, :, perm])
    torch.testing.assert_close(logits_p, logits[:, :, perm], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(value_p, value, rtol=1e-5, atol=1e-5)


def test_logits_depend_on_the_item(net):
    """The actor must read the item: a different item re-ranks the same EMSs."""
    ems, ems_mask, item, _ = synthetic_batch(b=1, n=10, seed=4)
    full = ems_mask[:, None, :].expand(1, 2, 10)
    a, _ = net(ems, ems_mask, item, full)
    b, _ = net(ems, ems_mask, torch.rand(1, 2, 3), full)
    assert not torch.allclose(a, b)


def test_entropy_gradient_is_finite_with_masked_actions(net):
    ems, ems_mask, item, action_mask = synthetic_batch(seed=5)
    logits, value = GOPTNetwork()(ems, ems_mask, item, action_mask)
    log_probs = masked_log_softmax(logits)
    entropy = masked_entropy(log_probs)
    assert torch.all(entropy >= 0)
    (entropy.mean() + value.mean()).backward()
    # the hand-worked case: uniform over k valid actions has entropy log k
    uniform = torch.full((1, 2, 3), 0.0).masked_fill(torch.tensor([[[True, False, False], [True, True, False]]]), 1.0)
    lp = masked_log_softmax(torch.zeros(1, 2, 3).masked_fill(uniform == 0, float("-inf")))
    torch.testing.assert_close(masked_entropy(lp), torch.tensor([torch.log(torch.tensor(3.0))]))


@pytest.mark.parametrize("transformer", ["none", "mlp"])
def test_ablations_build_and_mask(transformer):
    torch.manual_seed(0)
    ablation = GOPTNetwork(NetworkConfig(transformer=transformer))
    ems, ems_mask, item, action_mask = synthetic_batch(seed=6)
    logits, value = ablation(ems, ems_mask, item, action_mask)
    probs = masked_log_softmax(logits).exp().view_as(action_mask)
    assert torch.all(probs[~action_mask] == 0.0)
    assert count_parameters(ablation) < count_parameters(GOPTNetwork())


def test_unknown_transformer_is_rejected():
    with pytest.raises(ValueError):
        GOPTNetwork(NetworkConfig(transformer="gru"))


def test_unscaled_scores_are_the_scaled_ones_times_sqrt_d():
    """`scaled_scores=False` (the reference implementation's score map) changes only the
    logits' scale: same weights, logits sqrt(embed_dim) times larger, same mask."""
    torch.manual_seed(0)
    scaled = GOPTNetwork(NetworkConfig(embed_dim=32, n_blocks=1)).eval()
    unscaled = GOPTNetwork(NetworkConfig(embed_dim=32, n_blocks=1, scaled_scores=False)).eval()
    unscaled.load_state_dict(scaled.state_dict())
    batch = synthetic_batch(seed=4)
    with torch.no_grad():
        (a, va), (b, vb) = scaled(*batch), unscaled(*batch)
    valid = batch[3]
    torch.testing.assert_close(b[valid], a[valid] * 32**0.5)
    assert torch.all(torch.isinf(b[~valid]))
    torch.testing.assert_close(va, vb)


def test_orthogonal_init_of_encoders_and_heads():
    torch.manual_seed(0)
    net = GOPTNetwork(NetworkConfig(init="orthogonal"))
    gain = torch.nn.init.calculate_gain("leaky_relu")
    for layer in (net.ems_encoder[2], net.actor_item[0], net.critic_ems[0]):
        w = layer.weight.detach()
        torch.testing.assert_close(w @ w.T, gain**2 * torch.eye(w.shape[0]), atol=1e-4, rtol=0)
        assert torch.all(layer.bias == 0)
    with pytest.raises(ValueError):
        GOPTNetwork(NetworkConfig(init="xavier"))


@pytest.mark.parametrize("transformer", TRANSFORMERS)
def test_frozen_trace_gives_the_eager_networks_bits(transformer):
    """The policy's traced network: every output bit-identical to the eager one, for EMS
    counts below and far above the trace's example, padded batches and empty states."""
    torch.manual_seed(1)
    eager = GOPTNetwork(NetworkConfig(transformer=transformer)).eval()
    traced = frozen_trace(eager)
    cases = [synthetic_batch(b=1, n=n, seed=n) for n in (1, 3, 4, 17, 150)] + [synthetic_batch(b=5, n=40)]
    no_ems = synthetic_batch(b=2, n=6, seed=9)
    no_ems[1][1] = False
    no_ems[3][1] = False
    cases.append(no_ems)
    with torch.inference_mode():
        for x in cases:
            for got, want in zip(traced(*x), eager(*x)):
                assert torch.equal(got, want)


@pytest.mark.parametrize("transformer", ["pt", "mlp"])
def test_widening_the_mlps_keeps_the_function_and_the_new_units_learn(transformer):
    torch.manual_seed(2)
    narrow = GOPTNetwork(NetworkConfig(transformer=transformer)).eval()
    wide = GOPTNetwork(NetworkConfig(transformer=transformer, ffn_expansion=2)).eval()
    assert count_parameters(wide) > count_parameters(narrow)
    widen_into(wide, narrow.state_dict())
    ems, ems_mask, item, action_mask = x = synthetic_batch(seed=3)
    logits, value = wide(*x)
    want_logits, want_value = narrow(*x)
    torch.testing.assert_close(logits, want_logits, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(value, want_value, rtol=1e-5, atol=1e-6)
    name = next(k for k in wide.state_dict() if k.endswith("mlp.2.weight"))
    output_weights = dict(wide.named_parameters())[name]
    assert output_weights.shape[1] == 256 and torch.all(output_weights[:, 128:] == 0.0)
    (logits[action_mask].sum() + value.sum()).backward()
    assert output_weights.grad[:, 128:].abs().sum() > 0  # the new units get a gradient


def test_widening_refuses_other_shapes():
    with pytest.raises(ValueError, match="cannot widen"):
        widen_into(GOPTNetwork(NetworkConfig(embed_dim=64)), GOPTNetwork().state_dict())
    with pytest.raises(ValueError, match="ffn_expansion"):
        GOPTNetwork(NetworkConfig(ffn_expansion=0))
