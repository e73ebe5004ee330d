"""MADDPG family: centralized critic shapes, training steps, save/load with the buffer, resume, hook."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.utils import polyak_update

from sb3_magaddpg import MADDPG, MAGADDPG, AttentionMADDPG
from sb3_magaddpg.envs.vec_env import parallel_env_to_vec_env
from sb3_magaddpg.maddpg import CentralizedCritic
from sb3_magaddpg.maddpg.maddpg import soft_update
from tests.toy_envs import N_FEATURES, StampEnv, VehicleMatrixEnv

ALGOS = [MADDPG, AttentionMADDPG, MAGADDPG]


def vehicle_env(n_envs: int = 2):
    return parallel_env_to_vec_env(lambda: VehicleMatrixEnv(n_agents=2, n_vehicles=6), n_envs=n_envs, seed=0)


def small(algo: type[MADDPG], **kwargs) -> MADDPG:
    settings = dict(learning_starts=16, train_freq=8, batch_size=16, buffer_size=400, seed=0)
    return algo("MlpPolicy", vehicle_env(), **{**settings, **kwargs})


def test_table_ii_defaults() -> None:
    model = MADDPG("MlpPolicy", vehicle_env())
    assert (model.buffer_size, model.learning_rate, model.batch_size) == (10_000, 0.01, 128)
    assert (model.gamma, model.tau, model.train_freq.frequency) == (0.95, 0.01, 100)
    assert model.gradient_steps == 4  # one gradient step per slot (2 copies x 2 agents) per update


def test_centralized_critic_input_shapes() -> None:
    model = small(MADDPG)
    critic = model.critic
    assert isinstance(critic, CentralizedCritic) and critic.n_agents == 2
    first = critic.qf0[0]
    assert first.in_features == 2 * (6 * N_FEATURES) + 2 * 1  # joint observation (flattened) + joint action
    obs, actions = th.zeros(5, 2, 6, N_FEATURES), th.zeros(5, 2, 1)
    assert critic(obs, actions)[0].shape == (5, 1)
    assert critic.q1_forward(obs, actions).shape == (5, 1)
    assert model.actor(obs[:, 0]).shape == (5, 1)  # the shared actor reads one agent's observation
    assert small(AttentionMADDPG).critic.qf0[0].in_features == 2 * (6 * N_FEATURES) + 2  # default: MADDPG's critic
    attention = small(AttentionMADDPG, policy_kwargs={"critic_features": "attention"}).critic
    assert attention.qf0[0].in_features == 2 * 64 + 2  # per-agent attention features + actions


def test_critic_depends_on_the_other_agents_action() -> None:
    critic = small(MADDPG).critic
    obs = th.randn(4, 2, 6, N_FEATURES)
    a = th.zeros(4, 2, 1)
    b = a.clone()
    b[:, 1] = 1.0
    with th.no_grad():
        assert not th.allclose(critic(obs, a)[0], critic(obs, b)[0])


@pytest.mark.parametrize("algo", ALGOS)
def test_training_updates_every_network(algo: type[MADDPG]) -> None:
    model = small(algo)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(160)
    assert model._n_updates > 0
    changed = [not th.equal(b, p) for b, p in zip(before, model.policy.parameters(), strict=True)]
    assert all(changed)


@pytest.mark.parametrize("algo", ALGOS)
def test_save_load_round_trip_with_buffer_and_resume(algo: type[MADDPG], tmp_path: Path) -> None:
    model = small(algo)
    model.learn(160)
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    obs = vehicle_env(1).reset()

    loaded = algo.load(tmp_path / "model.zip", env=vehicle_env())
    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    assert loaded.n_agents == 2 and loaded.gradient_steps == model.gradient_steps
    assert np.allclose(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    for name in ("observations", "actions", "active", "dones"):
        assert np.array_equal(getattr(model.replay_buffer, name), getattr(loaded.replay_buffer, name))
    assert loaded.replay_buffer.n_agents == 2

    steps, updates = loaded.num_timesteps, loaded._n_updates
    loaded.learn(80, reset_num_timesteps=False)
    assert loaded.num_timesteps >= steps + 80 and loaded._n_updates > updates


def test_n_agents_must_be_known() -> None:
    from stable_baselines3.common.env_util import make_vec_env

    with pytest.raises(ValueError, match="n_agents"):
        MADDPG("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2))
    model = MADDPG("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2), n_agents=2, learning_starts=0)
    assert model.critic.n_agents == 2


class RecordingInspector:
    """Stands in for the safety wrapper: keeps the attention function it is given."""

    def __init__(self) -> None:
        self.attention_fn = None

    def set_attention_source(self, attention_fn) -> None:
        self.attention_fn = attention_fn


def test_magaddpg_hands_the_live_attention_to_the_safety_wrapper(tmp_path: Path) -> None:
    inspector = RecordingInspector()
    model = small(MAGADDPG, safety_wrapper=inspector)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(2, 6, N_FEATURES)).astype(np.float32)
    obs[..., 0] = 1.0  # every row present: an ego alone gets all the attention whatever the actor
    assert inspector.attention_fn is not None
    assert np.allclose(inspector.attention_fn(obs), model.attention_weights(obs))
    before = inspector.attention_fn(obs)
    model.learn(160)
    assert not np.allclose(inspector.attention_fn(obs), before)  # follows the live actor
    model.save(tmp_path / "m.zip")  # the wrapper is not pickled with the model
    assert MAGADDPG.load(tmp_path / "m.zip").safety_wrapper is None


def test_magaddpg_attaches_to_the_safety_wrappers_of_its_env() -> None:
    from sb3_magaddpg.make_env import make_vec_env
    from sb3_magaddpg.safety.wrapper import safety_wrappers

    venv = make_vec_env("sb3_magaddpg/Intersection-CAVOnly-v2", n_envs=2, seed=0, safety=True)
    model = MAGADDPG("MlpPolicy", venv, learning_starts=50, seed=0)
    assert model.n_attached == 2
    assert len(safety_wrappers(venv)) == 2
    venv.reset()
    _, _, _, infos = venv.step(np.zeros((8, 1), dtype=np.float32))
    assert {info["safety"]["prior"] for info in infos if info["active"]} == {"attention"}
    model.learn(200)
    executed = model.replay_buffer.actions[: model.replay_buffer.pos].reshape(-1)
    assert np.all(np.abs(executed) <= 1.0)


def test_time_outs_bootstrap_and_terminations_do_not() -> None:
    venv = parallel_env_to_vec_env(lambda: StampEnv(n_agents=2, finish_steps=[2, 99], max_steps=3), seed=0)
    model = MADDPG("MlpPolicy", venv, learning_starts=10**9, seed=0)
    model.learn(40)
    buffer = model.replay_buffer
    stored = slice(0, buffer.pos)
    assert buffer.timeouts[stored][:, 1].any() and not buffer.timeouts[stored][:, 0].any()
    data = buffer.sample(256)
    t, ego = data.observations[:, 0, 1], data.observations[:, 0, 0]
    assert th.all(data.dones[(ego == 1) & (t == 2)] == 0)  # agent 1 truncated at its 3rd step
    assert th.all(data.dones[(ego == 0) & (t == 1)] == 1)  # agent 0 terminated at its 2nd step


@pytest.mark.parametrize("algo", [MADDPG, AttentionMADDPG])
def test_pre_activation_is_the_actor_before_its_tanh(algo: type[MADDPG]) -> None:
    model = small(algo)
    obs = th.randn(5, 6, N_FEATURES)
    obs[..., 0] = 1.0
    with th.no_grad():
        assert th.allclose(th.tanh(model.pre_activation(obs)), model.actor(obs), atol=1e-6)


def test_actor_reg_pulls_the_actor_away_from_its_bounds() -> None:
    """A huge penalty dominates the critic's gradient: the actor's pre-activations shrink towards 0."""
    obs = th.randn(64, 6, N_FEATURES)
    obs[..., 0] = 1.0
    sizes, start = {}, {}
    for reg in (0.0, 100.0):
        model = small(MADDPG, actor_reg=reg, learning_rate=1e-2)
        with th.no_grad():  # start the actor at its bound, as a saturated one
            model.actor.mu[-2].bias.fill_(5.0)
            model.actor_target.mu[-2].bias.fill_(5.0)
            start[reg] = model.pre_activation(obs).abs().mean().item()
        model.learn(400)
        with th.no_grad():
            sizes[reg] = model.pre_activation(obs).abs().mean().item()
    assert start[0.0] == start[100.0] > 4.0  # the same saturated start
    assert sizes[100.0] < 0.4 * start[100.0] and sizes[0.0] > 4 * start[0.0]


def test_actor_reg_is_checked_and_saved(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="actor_reg"):
        small(MADDPG, actor_reg=-1.0)
    with pytest.raises(ValueError, match="actor_reg"):
        small(MADDPG, actor_reg=float("nan"))
    model = small(MADDPG, actor_reg=1e-3)
    model.save(tmp_path / "m.zip")
    assert MADDPG.load(tmp_path / "m.zip").actor_reg == 1e-3


@pytest.mark.parametrize("algo", [MADDPG, AttentionMADDPG])
def test_correction_cloning_pulls_the_actor_towards_the_inspectors_action(algo: type[MADDPG], tmp_path: Path) -> None:
    """Every action is corrected to 0.7: with the cloning term the actor proposes 0.7 itself, without it not."""
    distance = {}
    for weight in (0.0, 50.0):
        venv = parallel_env_to_vec_env(lambda: VehicleMatrixEnv(n_agents=2, n_vehicles=6, correct_to=0.7), n_envs=1,
                                       seed=0)
        model = algo("MlpPolicy", venv, learning_starts=32, train_freq=4, batch_size=32, buffer_size=2_000,
                     learning_rate=1e-3, actor_reg=1e-3, seed=0, correction_cloning=weight)
        model.learn(800)
        data = model.replay_buffer.sample(256)
        assert data.corrected.all()
        with th.no_grad():
            distance[weight] = (model.actor(data.observations[:, 0]) - 0.7).abs().mean().item()
    assert distance[50.0] < 0.05 and distance[0.0] > 0.5
    with pytest.raises(ValueError, match="correction_cloning"):
        small(algo, correction_cloning=-1.0)
    model.save(tmp_path / "m.zip")
    assert algo.load(tmp_path / "m.zip").correction_cloning == 50.0


def test_attention_policy_with_a_flattening_critic(tmp_path: Path) -> None:
    model = small(AttentionMADDPG)
    assert model.critic.qf0[0].in_features == 2 * (6 * N_FEATURES) + 2  # joint observation flattened + actions
    assert model.actor.features_extractor.__class__.__name__ == "EgoAttentionExtractor"
    model.learn(64)
    model.save(tmp_path / "m.zip")
    assert AttentionMADDPG.load(tmp_path / "m.zip").policy.critic_features == "flatten"
    with pytest.raises(ValueError, match="critic_features"):
        small(AttentionMADDPG, policy_kwargs={"critic_features": "mlp"})


def test_soft_update_is_sb3s_polyak_update() -> None:
    th.manual_seed(0)
    params = [th.randn(7, 3), th.randn(5)]
    targets = [th.randn(7, 3), th.randn(5)]
    expected = [t.clone() for t in targets]
    polyak_update(params, expected, 0.01)
    soft_update(params, targets, 0.01)
    assert all(th.equal(t, e) for t, e in zip(targets, expected, strict=True))
    with pytest.raises(ValueError, match="1 parameters for 2"):
        soft_update(params[:1], targets, 0.01)


@pytest.mark.parametrize("algo", ALGOS)
def test_fused_adam_learns_as_the_per_tensor_adam(algo: type[MADDPG]) -> None:
    models = [small(algo, learning_starts=64), small(algo, learning_starts=64, policy_kwargs={"optimizer_kwargs": {
        "fused": False}})]
    assert [m.actor.optimizer.defaults["fused"] for m in models] == [True, False]
    for model in models:
        model.learn(64)  # the same transitions: same seed, no update yet
    for model in models:
        np.random.seed(1)  # the same minibatches
        model.train(gradient_steps=30, batch_size=16)
    for fused, plain in zip(models[0].policy.parameters(), models[1].policy.parameters(), strict=True):
        assert th.allclose(fused, plain, atol=1e-5)


@pytest.mark.parametrize("algo", ALGOS)
def test_training_mode_switches_every_module(algo: type[MADDPG]) -> None:
    policy = small(algo).policy
    for mode in (True, True, False, False, True):
        policy.set_training_mode(mode)
        assert all(m.training == mode for m in [*policy.actor.modules(), *policy.critic.modules()])
        assert policy.training == mode
