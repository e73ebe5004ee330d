"""The ego-attention features extractor of the paper's attention-based policy network (section IV-B).

Input: one agent's observation matrix ``(n_vehicles, n_features)``, the ego's row first, column
``presence_index`` (0 in our envs) 1 for an observed vehicle and 0 for an empty row. Blocks:

- encoder: an MLP (64x64) applied to every row with the same weights (eq. ``X_i = MLP(F_i, O_i)``);
- attention: the ego's encoding emits one query per head, every row a key and a value
  (``Q = W^Q X``, ``K = W^K X``, ``V = W^V X``); ``softmax(Q K^T / sqrt(d_k)) V`` per head, absent rows
  masked out; the heads' outputs are concatenated and combined by a linear layer;
- decoder: an MLP (64x64) over the combined attention output and the ego's encoding.

The computation gives these numbers with less arithmetic: only the observed rows are encoded, and since the
projections have no bias, the ego's query is taken into the encoding's space (``(W^K)^T q``) and ``W^V``
applied after the weighted sum, instead of projecting every row to a key and a value (``forward``).

The attention weights of the last forward pass are kept on the module: ``attention`` (heads averaged, so
each row sums to 1 as the paper's ``At_i``; ``(batch, n_vehicles)``) and ``head_attention``
``(batch, n_heads, n_vehicles)``; after a pass without gradients (a decision), ``inputs`` holds its
observations, so the game prior can read the attention of the pass that chose the actions. The output does
not depend on the order of the non-ego rows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import gymnasium as gym
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn


def mlp(in_dim: int, arch: Sequence[int]) -> nn.Sequential:
    """Linear + ReLU layers of the given sizes."""
    layers: list[nn.Module] = []
    for size in arch:
        layers += [nn.Linear(in_dim, size), nn.ReLU()]
        in_dim = size
    return nn.Sequential(*layers)


class EgoAttentionExtractor(BaseFeaturesExtractor):
    """Ego-attention over the observed vehicles (encoder, one-query multi-head attention, decoder).

    :param observation_space: ``Box`` of shape ``(n_vehicles, n_features)``, ego row first
    :param encoder_arch: sizes of the per-vehicle encoder MLP
    :param feature_size: total size of the query/key/value projections (split among the heads)
    :param n_heads: number of attention heads
    :param decoder_arch: sizes of the decoder MLP; the last one is ``features_dim``
    :param presence_index: feature column marking observed vehicles (> 0.5); ``None`` attends to every row
    """

    def __init__(
        self,
        observation_space: gym.spaces.Box,
        encoder_arch: Sequence[int] = (64, 64),
        feature_size: int = 128,
        n_heads: int = 2,
        decoder_arch: Sequence[int] = (64, 64),
        presence_index: int | None = 0,
    ) -> None:
        if len(observation_space.shape) != 2:
            shape = observation_space.shape
            raise ValueError(f"expected (n_vehicles, n_features) observations, got shape {shape}")
        if feature_size % n_heads != 0:
            raise ValueError(f"feature_size={feature_size} is not a multiple of n_heads={n_heads}")
        super().__init__(observation_space, features_dim=decoder_arch[-1])
        n_features = observation_space.shape[1]
        embed = encoder_arch[-1]
        self.n_heads = n_heads
        self.head_dim = feature_size // n_heads
        self.presence_index = presence_index
        self.encoder_dim = embed
        self.encoder = mlp(n_features, encoder_arch)
        self.query = nn.Linear(embed, feature_size, bias=False)
        self.key = nn.Linear(embed, feature_size, bias=False)
        self.value = nn.Linear(embed, feature_size, bias=False)
        self.combine = nn.Linear(feature_size, feature_size)
        self.decoder = mlp(feature_size + embed, decoder_arch)
        self.attention: th.Tensor | None = None
        self.head_attention: th.Tensor | None = None
        self.inputs: th.Tensor | None = None

    def presence_mask(self, observations: th.Tensor) -> th.Tensor:
        """``(batch, n_vehicles)`` booleans: rows attended to (the ego's row always is)."""
        if self.presence_index is None:
            return th.ones(observations.shape[:2], dtype=th.bool, device=observations.device)
        mask = observations[..., self.presence_index] > 0.5
        mask[:, 0] = True
        return mask

    def forward(self, observations: th.Tensor) -> th.Tensor:
        batch, n_vehicles = observations.shape[:2]
        present = self.presence_mask(observations)
        # X_j = MLP(F_j, O_j), for the observed rows only: an absent row gets weight 0, so its encoding never
        # reaches the output; zeros stand for it
        rows = present.nonzero(as_tuple=True)
        encoded = observations.new_zeros(batch, n_vehicles, self.encoder_dim)
        encoded[rows] = self.encoder(observations[rows])
        ego = encoded[:, 0]
        # One query per head, q_h = W^Q_h X_ego. The keys and values are linear in X (no bias), so
        # q_h . (W^K_h X_j) = ((W^K_h)^T q_h) . X_j and sum_j w_hj W^V_h X_j = W^V_h (sum_j w_hj X_j): the
        # query is taken into the encoding's space and the value projection applied after the weighted
        # sum, so no row is projected (the same products, summed in another order).
        query = self.query(ego).view(batch, self.n_heads, self.head_dim)
        key_weight = self.key.weight.view(self.n_heads, self.head_dim, -1)
        value_weight = self.value.weight.view(self.n_heads, self.head_dim, -1)
        query_in_encoding = th.einsum("bhd,hde->bhe", query, key_weight)
        scores = query_in_encoding @ encoded.transpose(1, 2) / math.sqrt(self.head_dim)  # (batch, heads, vehicles)
        weights = th.softmax(scores.masked_fill(~present[:, None, :], float("-inf")), dim=-1)
        mixed = weights @ encoded  # sum_j w_hj X_j: (batch, heads, embed)
        attended = th.einsum("bhe,hde->bhd", mixed, value_weight).reshape(batch, self.n_heads * self.head_dim)

        self.head_attention = weights.detach()
        self.attention = self.head_attention.mean(dim=1)
        self.inputs = None if th.is_grad_enabled() else observations.clone()
        return self.decoder(th.cat([self.combine(attended), ego], dim=1))
