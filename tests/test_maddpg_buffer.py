"""The centralized-critic replay buffer, through the real PettingZoo -> VecEnv stack (toy env)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_magaddpg.envs.vec_env import parallel_env_to_vec_env
from sb3_magaddpg.maddpg import MADDPG, MultiAgentReplayBuffer
from sb3_magaddpg.maddpg.buffers import ego_first_order
from tests.toy_envs import StampEnv

N_AGENTS = 3


def collect(steps: int = 60, n_envs: int = 2, **env_kwargs) -> MADDPG:
    """A model that only collected ``steps`` vector steps (no gradient step)."""
    env_kwargs = {"n_agents": N_AGENTS, "finish_steps": [2, 4, 9], "max_steps": 5, **env_kwargs}
    venv = parallel_env_to_vec_env(lambda: StampEnv(**env_kwargs), n_envs=n_envs, seed=0)
    model = MADDPG("MlpPolicy", venv, learning_starts=10**9, buffer_size=10_000, seed=0)
    model.learn(steps * venv.num_envs)
    return model


@pytest.fixture(scope="module")
def model() -> MADDPG:
    return collect()


def test_algorithm_reads_agents_per_copy_from_the_env(model: MADDPG) -> None:
    assert model.n_agents == N_AGENTS
    assert isinstance(model.replay_buffer, MultiAgentReplayBuffer)
    assert model.gradient_steps == model.n_envs  # "one update per agent": one gradient step per slot


def test_ego_first_order_is_cyclic() -> None:
    assert ego_first_order(3).tolist() == [[0, 1, 2], [1, 2, 0], [2, 0, 1]]


def test_sample_returns_one_copy_one_step_ego_first(model: MADDPG) -> None:
    data = model.replay_buffer.sample(512)
    obs, next_obs = data.observations.numpy(), data.next_observations.numpy()
    assert obs.shape == (512, N_AGENTS, 4)
    ego = obs[:, 0, 0].astype(int)
    present = obs[..., 3] > 0  # absent (already finished) agents have zero rows
    assert present[:, 0].all(), "an inactive slot was drawn as ego"
    for b in range(len(obs)):
        rows = obs[b][present[b]]
        assert np.all(rows[:, 1] == rows[0, 1]), "rows of different time steps"
        assert np.all(rows[:, 2] == rows[0, 2]), "rows of different env copies or episodes"
        expected_agents = ego_first_order(N_AGENTS)[ego[b]]
        assert np.array_equal(obs[b, present[b], 0], expected_agents[present[b]])
        alive = data.next_alive[b].numpy() > 0
        assert np.all(next_obs[b, alive, 1] == rows[0, 1] + 1)
    # rewards identify the ego's own transition: k + t' / 10
    assert np.allclose(data.rewards.numpy()[:, 0], ego + (obs[:, 0, 1] + 1) / 10, atol=1e-5)
    # both copies and every ego are drawn
    assert len(np.unique(obs[:, 0, 2])) > 2 and set(ego) == set(range(N_AGENTS))


def test_finished_agents_are_not_stored_and_terminations_do_not_bootstrap(model: MADDPG) -> None:
    data = model.replay_buffer.sample(1024)
    obs = data.observations.numpy()
    ego, t = obs[:, 0, 0].astype(int), obs[:, 0, 1].astype(int)
    # agent 0 terminates on its 2nd step (t=1), agent 1 on its 4th (t=3): no later transition exists
    assert not np.any((ego == 0) & (t > 1)) and not np.any((ego == 1) & (t > 3))
    dones = data.dones.numpy()[:, 0]
    assert np.all(dones[(ego == 0) & (t == 1)] == 1) and np.all(dones[(ego == 1) & (t == 3)] == 1)
    # agent 2 hits the time limit at t=4: a truncation, bootstrapped (done 0, target action still used)
    truncated = (ego == 2) & (t == 4)
    assert truncated.any() and np.all(dones[truncated] == 0)
    assert np.all(data.next_alive.numpy()[truncated, 0] == 1)
    # a terminated agent takes no target action at the next step
    assert np.all(data.next_alive.numpy()[(ego == 0) & (t == 1), 0] == 0)


def test_executed_action_is_stored_not_the_policy_action() -> None:
    """Regression: SB3 stores the pre-step action; a correcting wrapper's action must be stored."""
    model = collect(steps=20, n_envs=1, correct_actions=True)
    venv_env = model.env.venv.venv.venv.vec_envs[0].par_env.env  # the StampEnv copy
    data = model.replay_buffer.sample(256)
    actions, obs = data.actions.numpy(), data.observations.numpy()
    present = obs[..., 3] > 0
    # the warm-up policy acts uniformly in [-1, 1]; the env executes -0.5 * action: |a| <= 0.5 stored
    assert np.all(np.abs(actions[present]) <= 0.5 + 1e-6)
    assert np.abs(actions[present]).max() > 0.2
    assert np.all(actions[~present] == 0)
    # the very last step: stored actions equal what the env executed
    last = (model.replay_buffer.pos - 1) % model.replay_buffer.buffer_size
    stored = model.replay_buffer.actions[last]
    live = model.replay_buffer.active[last]
    executed = np.array([venv_env.executed[a] for a in venv_env.possible_agents]).reshape(stored.shape)
    assert np.allclose(stored[live], executed[live])


def test_the_inspectors_corrections_are_kept_per_ego() -> None:
    model = collect(steps=20, n_envs=1, correct_actions=True)  # agent 1's actions are reported corrected
    data = model.replay_buffer.sample(256)
    ego = data.observations.numpy()[:, 0, 0].astype(int)
    assert data.corrected.shape == (256, 1)
    assert np.array_equal(data.corrected.numpy()[:, 0], (ego == 1).astype(np.float32))
    assert not collect(steps=5, n_envs=1).replay_buffer.sample(32).corrected.any()  # no safety info: none


def test_a_buffer_saved_before_corrections_were_kept_loads(tmp_path) -> None:
    model = collect(steps=5, n_envs=1)
    del model.replay_buffer.__dict__["corrected"]  # as pickled by the earlier code
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    assert not model.replay_buffer.sample(16).corrected.any()


def test_buffer_rejects_inconsistent_agent_count() -> None:
    venv = parallel_env_to_vec_env(lambda: StampEnv(n_agents=N_AGENTS), n_envs=1, seed=0)
    with pytest.raises(ValueError, match="multiple"):
        MultiAgentReplayBuffer(100, venv.observation_space, venv.action_space, n_envs=3, n_agents=2)
