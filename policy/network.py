"""GOPT: EMS and item encoders, the Packing Transformer, actor score map and critic.

Inputs are the normalized observation arrays of `policy.observation` with a batch
dimension: `ems (B, N, 6)`, `ems_mask (B, N)` (valid rows, front-packed), `item (B, 2, 3)`
and `action_mask (B, 2, N)`. N may be any length (callers pad a batch only to its
longest EMS list); padded EMS rows take no part in attention, pooling or the softmax,
so what stands in them changes no output.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from policy.bounds import check_fields, within

Transformer = Literal["pt", "none", "mlp"]
TRANSFORMERS: tuple[str, ...] = ("pt", "none", "mlp")
Init = Literal["torch", "orthogonal"]


@dataclass(frozen=True)
class NetworkConfig:
    """Shape of the network. `transformer`: "pt" (the paper), "none" (GOPT w/o PT),
    "mlp" (GOPT-MLP: per-token MLP blocks in place of the attention layers)."""

    embed_dim: int = within(128, "[1, 1024]")
    n_blocks: int = within(3, "[0, 16]")
    n_heads: int = within(1, "[1, 64]")
    transformer: Transformer = "pt"
    # The score map divided by sqrt(embed_dim), as attention scores are (the shipped
    # checkpoint), or not (the reference implementation), which starts with ~11x sharper
    # logits.
    scaled_scores: bool = True
    # "torch": PyTorch's default initialization (the shipped checkpoint); "orthogonal":
    # the reference's orthogonal weights (LeakyReLU gain) and zero biases for the
    # encoders and the actor and critic heads.
    init: Init = "torch"
    # Hidden width of the transformer's (and GOPT-MLP's) MLPs in units of embed_dim: 1 is
    # the paper's {128, 128} (the shipped checkpoint), 2 the reference implementation's 256.
    ffn_expansion: int = within(1, "[1, 16]")

    def __post_init__(self):
        """InputError (a ValueError) for a shape no network can take (a config file's typo
        fails here, before anything is built or written)."""
        check_fields(self, "network")
        if self.embed_dim % self.n_heads:
            raise ValueError(f"embed_dim {self.embed_dim} is not a multiple of n_heads {self.n_heads}")

    def to_dict(self) -> dict:
        return asdict(self)


def mlp(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    """The paper's two-layer MLP with LeakyReLU."""
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.LeakyReLU(), nn.Linear(d_hidden, d_out))


class Attention(nn.Module):
    """Multi-head attention on `F.scaled_dot_product_attention` (queries attend keys).

    The projections follow autocast (bf16 on AMX CPUs is 2-5x faster), but the attention
    itself runs in fp32: on CPU (torch 2.13) its bf16 backward is 3-4x slower than the
    fp32 one, so with it in bf16 a training step of a 128 x 60-EMS batch took 309 ms
    against 159 ms this way (fp32 throughout: 372 ms).
    """

    def __init__(self, dim: int, n_heads: int):
        super().__init__()
        self.n_heads = n_heads
        self.q = nn.Linear(dim, dim, bias=False)
        self.kv = nn.Linear(dim, 2 * dim, bias=False)
        self.out = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, context: torch.Tensor, key_mask: torch.Tensor | None) -> torch.Tensor:
        b, n_q, d = x.shape
        h = self.n_heads
        q = self.q(x).view(b, n_q, h, d // h).transpose(1, 2)
        k, v = self.kv(context).view(b, -1, 2, h, d // h).permute(2, 0, 3, 1, 4).unbind(0)
        mask = None if key_mask is None else key_mask[:, None, None, :]
        with torch.autocast(x.device.type, enabled=False):
            y = F.scaled_dot_product_attention(q.float(), k.float(), v.float(), attn_mask=mask)
        return self.out(y.transpose(1, 2).reshape(b, n_q, d))


class AttentionLayer(nn.Module):
    """Attention then MLP, each followed by residual + LayerNorm (post-norm, as the paper)."""

    def __init__(self, dim: int, n_heads: int, hidden: int):
        super().__init__()
        self.attention = Attention(dim, n_heads)
        self.norm1 = nn.LayerNorm(dim)
        self.mlp = mlp(dim, hidden, dim)
        self.norm2 = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor, context: torch.Tensor, key_mask: torch.Tensor | None) -> torch.Tensor:
        x = self.norm1(x + self.attention(x, context, key_mask))
        return self.norm2(x + self.mlp(x))


class PackingBlock(nn.Module):
    """EMS and item self-attention, then bi-directional cross-attention (both directions
    read the self-attended features)."""

    def __init__(self, dim: int, n_heads: int, hidden: int):
        super().__init__()
        self.ems_self = AttentionLayer(dim, n_heads, hidden)
        self.item_self = AttentionLayer(dim, n_heads, hidden)
        self.ems_on_item = AttentionLayer(dim, n_heads, hidden)
        self.item_on_ems = AttentionLayer(dim, n_heads, hidden)

    def forward(self, ems: torch.Tensor, item: torch.Tensor, ems_keys: torch.Tensor):
        ems = self.ems_self(ems, ems, ems_keys)
        item = self.item_self(item, item, None)
        return self.ems_on_item(ems, item, None), self.item_on_ems(item, ems, ems_keys)


class MLPLayer(nn.Module):
    """GOPT-MLP ablation: the same residual + LayerNorm MLP, no interaction between tokens."""

    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.mlp = mlp(dim, hidden, dim)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x + self.mlp(x))


class MLPBlock(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.ems = nn.Sequential(MLPLayer(dim, hidden), MLPLayer(dim, hidden))
        self.item = nn.Sequential(MLPLayer(dim, hidden), MLPLayer(dim, hidden))

    def forward(self, ems: torch.Tensor, item: torch.Tensor, ems_keys: torch.Tensor):
        return self.ems(ems), self.item(item)


class GOPTNetwork(nn.Module):
    """Actor-critic: `forward(...) -> (logits (B, 2, N) with -inf at infeasible actions,
    value (B,))`."""

    def __init__(self, config: NetworkConfig = NetworkConfig()):
        super().__init__()
        self.config = config
        d = config.embed_dim
        hidden = config.ffn_expansion * d
        self.ems_encoder = mlp(6, d, d)
        self.item_encoder = mlp(3, d, d)
        if config.transformer == "pt":
            blocks = [PackingBlock(d, config.n_heads, hidden) for _ in range(config.n_blocks)]
        elif config.transformer == "mlp":
            blocks = [MLPBlock(d, hidden) for _ in range(config.n_blocks)]
        else:
            blocks = []
        self.blocks = nn.ModuleList(blocks)
        self.actor_ems = nn.Sequential(nn.Linear(d, d), nn.LeakyReLU())
        self.actor_item = nn.Sequential(nn.Linear(d, d), nn.LeakyReLU())
        self.critic_ems = nn.Sequential(nn.Linear(d, d), nn.LeakyReLU())
        self.critic_item = nn.Sequential(nn.Linear(d, d), nn.LeakyReLU())
        self.critic_head = nn.Sequential(mlp(2 * d, d, d), nn.LeakyReLU(), nn.Linear(d, 1))
        self.score_scale = d**-0.5 if config.scaled_scores else 1.0
        if config.init == "orthogonal":
            gain = nn.init.calculate_gain("leaky_relu")
            for part in (self.ems_encoder, self.item_encoder, self.actor_ems, self.actor_item, self.critic_ems,
                         self.critic_item, self.critic_head):
                for layer in part.modules():
                    if isinstance(layer, nn.Linear):
                        nn.init.orthogonal_(layer.weight, gain=gain)
                        nn.init.zeros_(layer.bias)

    def forward(
        self,
        ems: torch.Tensor,
        ems_mask: torch.Tensor,
        item: torch.Tensor,
        action_mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        # A state with no valid EMS has no action either; let it attend to slot 0 so that
        # attention stays finite (its logits are all -inf anyway).
        first = torch.zeros_like(ems_mask)
        first[:, 0] = True
        ems_keys = ems_mask | (first & ~ems_mask.any(dim=1, keepdim=True))
        e = self.ems_encoder(ems)
        i = self.item_encoder(item)
        for block in self.blocks:
            e, i = block(e, i, ems_keys)
        scores = self.actor_item(i) @ self.actor_ems(e).transpose(1, 2) * self.score_scale
        logits = scores.masked_fill(~action_mask, float("-inf"))
        weights = ems_mask.unsqueeze(-1).to(e.dtype)
        pooled_ems = (self.critic_ems(e) * weights).sum(1) / weights.sum(1).clamp(min=1.0)
        pooled_item = self.critic_item(i).mean(1)
        value = self.critic_head(torch.cat([pooled_item, pooled_ems], dim=-1)).squeeze(-1)
        return logits, value


def widen_into(net: GOPTNetwork, narrower: dict[str, torch.Tensor]) -> None:
    """Load the weights of a network with narrower transformer MLPs (a smaller
    `ffn_expansion`, otherwise the same shape) so that `net` computes the same function:
    the old hidden units keep their weights, the new ones keep `net`'s fresh input weights
    and get zero output weights. The outputs are unchanged, and the new units learn from
    the first update (their activations reach the output weights' gradient)."""
    with torch.no_grad():
        for name, target in net.state_dict().items():
            source = narrower[name]
            if source.shape == target.shape:
                target.copy_(source)
            elif name.endswith("mlp.0.weight") or name.endswith("mlp.0.bias"):  # rows: hidden units
                target[: source.shape[0]] = source
            elif name.endswith("mlp.2.weight"):  # columns: hidden units
                target[:, : source.shape[1]] = source
                target[:, source.shape[1]:] = 0.0
            else:
                raise ValueError(f"{name}: cannot widen {tuple(source.shape)} to {tuple(target.shape)}")


def masked_log_softmax(logits: torch.Tensor) -> torch.Tensor:
    """Log-probabilities over the flattened (2 * N) actions; masked actions give -inf."""
    return torch.log_softmax(logits.flatten(1), dim=-1)


def masked_entropy(log_probs: torch.Tensor) -> torch.Tensor:
    """Entropy over the valid actions only (masked actions, p = 0, contribute nothing)."""
    # Zero the -inf entries before the product: 0 * -inf would poison the gradient.
    finite_log_probs = log_probs.masked_fill(torch.isinf(log_probs), 0.0)
    return -(log_probs.exp() * finite_log_probs).sum(-1)


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())
