"""The ego-attention features extractor and the attention algorithms' actor."""

from __future__ import annotations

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
