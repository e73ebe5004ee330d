"""Learning test: on cooperative communication the centralized critic learns, independent learners do not.

In :class:`toy_envs.SpeakerListenerEnv` the speaker pays a small message cost now and is rewarded only
through the listener's next action. Independent learners (SB3 DDPG over the same slots, one shared actor,
a critic of the agent's own observation and action) only see the cost and fall silent (return about
-1/3, the listener guessing 0). MADDPG's critic reads the message in the listener's next observation and
learns to communicate. Measured over 5 seeds: MADDPG -0.13 .. -0.05, DDPG -0.43 .. -0.33.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DDPG
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise

from sb3_magaddpg.envs.vec_env import parallel_env_to_vec_env
from sb3_magaddpg.maddpg import MADDPG
from tests.toy_envs import SpeakerListenerEnv

SETTINGS = dict(
    learning_rate=1e-3,
    buffer_size=20_000,
    learning_starts=200,
    batch_size=64,
    gamma=0.95,
    tau=0.02,
    train_freq=1,
    gradient_steps=1,
    policy_kwargs=dict(net_arch=[64, 64]),
)


def team_return(model: BaseAlgorithm, episodes: int = 200, seed: int = 12345) -> float:
    """Mean team return of the deterministic shared policy on fresh episodes."""
    env = SpeakerListenerEnv()
    env.reset(seed=seed)
    returns = []
    for _ in range(episodes):
        obs, _ = env.reset()
        total = 0.0
        while env.agents:
            actions = {agent: model.predict(obs[agent], deterministic=True)[0] for agent in env.agents}
            obs, rewards, *_ = env.step(actions)
            total += rewards["speaker"]
        returns.append(total)
    return float(np.mean(returns))


def train(algo: type[BaseAlgorithm], seed: int, steps: int = 8000) -> BaseAlgorithm:
    th.set_num_threads(1)
    venv = parallel_env_to_vec_env(SpeakerListenerEnv, n_envs=4, seed=seed)
    noise = NormalActionNoise(np.zeros(1), 0.3 * np.ones(1))
    model = algo("MlpPolicy", venv, action_noise=noise, seed=seed, **SETTINGS)
    return model.learn(steps)


@pytest.mark.parametrize("seed", [0])
def test_centralized_critic_learns_to_communicate_where_independent_learners_fail(seed: int) -> None:
    silent = -1.0 / 3.0  # listener always guessing 0
    maddpg = team_return(train(MADDPG, seed))
    independent = team_return(train(DDPG, seed))
    assert maddpg > -0.2, f"MADDPG did not learn to communicate: {maddpg:.3f}"
    assert independent < silent + 0.08, f"independent learners unexpectedly communicate: {independent:.3f}"
    assert maddpg - independent > 0.15
