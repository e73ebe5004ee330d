"""The ego-attention features extractor and the attention algorithms' actor."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_magaddpg.common.attention import EgoAttentionExtractor
from sb3_magaddpg.envs.config import OBSERVATION_FEATURES
from sb3_magaddpg.envs.vec_env import parallel_env_to_vec_env
from sb3_magaddpg.maddpg import MAGADDPG, AttentionMADDPG
from sb3_magaddpg.make_env import make_parallel_env
from tests.toy_envs import VehicleMatrixEnv

N_VEHICLES, N_FEATURES = 15, len(OBSERVATION_FEATURES)
SPACE = spaces.Box(-1.0, 1.0, shape=(N_VEHICLES, N_FEATURES), dtype=np.float32)


def observations(batch: int = 8, present: int = 9, seed: int = 0) -> np.ndarray:
    """Random observation matrices: ``present`` vehicles (ego first), the other rows empty (zeros)."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, size=(batch, N_VEHICLES, N_FEATURES)).astype(np.float32)
    obs[:, :, 0] = 0.0
    obs[:, :present, 0] = 1.0
    obs[:, present:, 1:] = 0.0
    return obs


@pytest.fixture(scope="module")
def extractor() -> EgoAttentionExtractor:
    th.manual_seed(0)
    return EgoAttentionExtractor(SPACE)


def test_architecture_follows_the_paper(extractor: EgoAttentionExtractor) -> None:
    linear_sizes = [m.out_features for m in extractor.encoder if isinstance(m, th.nn.Linear)]
    assert linear_sizes == [64, 64]
    assert [m.out_features for m in extractor.decoder if isinstance(m, th.nn.Linear)] == [64, 64]
    assert extractor.n_heads == 2 and extractor.n_heads * extractor.head_dim == 128
    assert extractor.features_dim == 64


def test_encoder_reads_the_feature_count_from_the_observation_space() -> None:
    env_space = make_parallel_env(traffic="cav_only", seed=0).observation_space("cav_0")
    assert env_space.shape == (N_VEHICLES, len(OBSERVATION_FEATURES))
    for space in (env_space, spaces.Box(-1.0, 1.0, shape=(N_VEHICLES, 5), dtype=np.float32)):
        extractor = EgoAttentionExtractor(space)
        assert extractor.encoder[0].in_features == space.shape[1]
        assert extractor(th.zeros(2, *space.shape)).shape == (2, 64)


def test_attention_weights_per_agent_after_forward(extractor: EgoAttentionExtractor) -> None:
    obs = observations(batch=5, present=6)
    features = extractor(th.as_tensor(obs))
    assert features.shape == (5, 64)
    weights = extractor.attention.numpy()
    assert weights.shape == (5, N_VEHICLES)
    assert extractor.head_attention.shape == (5, 2, N_VEHICLES)
    assert np.allclose(weights.sum(axis=1), 1.0, atol=1e-5)  # heads averaged: At_i sums to 1
    assert np.all(weights[:, 6:] == 0.0)  # absent vehicles get no attention


def test_absent_rows_do_not_matter(extractor: EgoAttentionExtractor) -> None:
    obs = observations(present=5)
    noisy = obs.copy()
    noisy[:, 5:, 1:] = np.random.default_rng(1).uniform(-1, 1, size=noisy[:, 5:, 1:].shape)
    with th.no_grad():
        assert th.allclose(extractor(th.as_tensor(obs)), extractor(th.as_tensor(noisy)), atol=1e-6)


def test_empty_observation_attends_to_the_ego_row(extractor: EgoAttentionExtractor) -> None:
    with th.no_grad():
        out = extractor(th.zeros(2, N_VEHICLES, N_FEATURES))  # an inactive agent's padding observation
    assert th.isfinite(out).all()
    assert np.allclose(extractor.attention.numpy()[:, 0], 1.0)


@pytest.mark.parametrize("algo", [AttentionMADDPG, MAGADDPG])
def test_action_is_invariant_to_the_order_of_non_ego_rows(algo: type[AttentionMADDPG]) -> None:
    venv = parallel_env_to_vec_env(lambda: VehicleMatrixEnv(n_agents=2, n_vehicles=N_VEHICLES), seed=0)
    model = algo("MlpPolicy", venv, seed=0)
    obs = observations(batch=16, present=11)
    perm = np.concatenate([[0], 1 + np.random.default_rng(2).permutation(N_VEHICLES - 1)])
    actions, _ = model.predict(obs, deterministic=True)
    permuted, _ = model.predict(obs[:, perm], deterministic=True)
    assert np.allclose(actions, permuted, atol=1e-5)
    assert np.abs(actions - model.predict(observations(16, 11, seed=5), deterministic=True)[0]).max() > 1e-4
    weights = model.attention_weights(obs)
    assert weights.shape == (16, N_VEHICLES)
    assert np.allclose(model.attention_weights(obs[:, perm]), weights[:, perm], atol=1e-5)
    assert model.attention_weights(obs[0]).shape == (N_VEHICLES,)


def test_the_prior_reads_the_attention_of_the_decision_pass() -> None:
    venv = parallel_env_to_vec_env(lambda: VehicleMatrixEnv(n_agents=2, n_vehicles=N_VEHICLES), seed=0)
    model = MAGADDPG("MlpPolicy", venv, seed=0)
    obs, other = observations(batch=4, present=9), observations(batch=4, present=9, seed=7)
    passes = []
    extractor = model.attention_extractor
    forward = extractor.forward
    extractor.forward = lambda x: passes.append(x.shape) or forward(x)
    model.predict(obs, deterministic=True)
    decided = model.attention_weights(obs)  # the decision's pass: no second one
    assert len(passes) == 1
    fresh = model.attention_weights(other)  # other observations: a pass of their own
    assert len(passes) == 2 and not np.allclose(fresh, decided)
    extractor.forward = forward
    extractor.inputs = None  # forget the decision: a fresh pass gives the same weights
    np.testing.assert_array_equal(model.attention_weights(obs), decided)


def reference_forward(extractor: EgoAttentionExtractor, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """The paper's ego-attention written out: every row encoded and projected to a key and a value.

    :return: the features and the per-head attention weights ``(batch, heads, n_vehicles)``
    """
    batch, heads, head_dim = obs.shape[0], extractor.n_heads, extractor.head_dim
    encoded = extractor.encoder(obs)

    def split(x: th.Tensor) -> th.Tensor:  # (batch, rows, feature_size) -> (batch, heads, rows, head_dim)
        return x.view(batch, -1, heads, head_dim).transpose(1, 2)

    query = split(extractor.query(encoded[:, :1]))
    keys, values = split(extractor.key(encoded)), split(extractor.value(encoded))
    scores = query @ keys.transpose(-2, -1) / head_dim**0.5
    absent = ~extractor.presence_mask(obs)[:, None, None, :]
    weights = th.softmax(scores.masked_fill(absent, float("-inf")), dim=-1)
    attended = (weights @ values).reshape(batch, heads * head_dim)
    return extractor.decoder(th.cat([extractor.combine(attended), encoded[:, 0]], dim=1)), weights[:, :, 0]


def mixed_presence(batch: int = 64, seed: int = 3) -> th.Tensor:
    """Observations with 1 to 15 vehicles, absent rows anywhere after the ego's (as the CAV rows 1-3 can be)."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, size=(batch, N_VEHICLES, N_FEATURES)).astype(np.float32)
    present = rng.uniform(size=(batch, N_VEHICLES)) < rng.uniform(0.0, 1.0, size=(batch, 1))
    present[:, 0] = True
    present[0] = False  # an inactive agent's all-zero observation
    obs[:, :, 0] = present
    obs[~present] = 0.0
    return th.as_tensor(obs)


@pytest.mark.parametrize("presence_index", [0, None])
def test_forward_and_gradients_equal_the_written_out_attention(presence_index: int | None) -> None:
    th.manual_seed(1)
    extractor = EgoAttentionExtractor(SPACE, presence_index=presence_index)
    obs = mixed_presence()
    features = extractor(obs)
    head_attention = extractor.head_attention
    grads = th.autograd.grad(features.square().sum(), list(extractor.parameters()))
    expected, expected_heads = reference_forward(extractor, obs)
    expected_grads = th.autograd.grad(expected.square().sum(), list(extractor.parameters()))
    assert th.allclose(features, expected, atol=1e-5)
    assert th.allclose(head_attention, expected_heads, atol=1e-5)
    assert th.allclose(extractor.attention, expected_heads.mean(dim=1), atol=1e-5)
    for (name, _), grad, expected_grad in zip(extractor.named_parameters(), grads, expected_grads, strict=True):
        assert th.allclose(grad, expected_grad, atol=1e-5), name


def test_masking_is_unchanged(extractor: EgoAttentionExtractor) -> None:
    obs = mixed_presence()
    with th.no_grad():
        extractor(obs)
    present = extractor.presence_mask(obs)
    assert th.all(extractor.head_attention[~present[:, None, :].expand_as(extractor.head_attention)] == 0.0)
    assert th.all(extractor.head_attention[:, :, 0][~present[:, 1:].any(dim=1)] == 1.0)  # the ego alone
    assert th.allclose(extractor.head_attention.sum(dim=-1), th.ones(1), atol=1e-6)
    assert th.equal(extractor.inputs, obs)


def test_the_saved_model_acts_as_with_the_written_out_attention() -> None:
    path = Path(__file__).resolve().parents[1] / "models" / "magaddpg_heterogeneous_seed0_100k.zip"
    model = MAGADDPG.load(path, device="cpu")
    obs = mixed_presence(batch=256)
    with th.no_grad():
        expected = model.actor.mu(reference_forward(model.attention_extractor, obs)[0])
        assert th.allclose(model.actor(obs), expected, atol=1e-5)
