"""The centralized-critic replay buffer: one sample = one time step of one env copy, every agent's row.

SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer` stores ``(time, slot)`` arrays but draws the
slot of every sample independently, so the joint observation ``x = (o_1, ..., o_N)`` and the joint action
``(a_1, ..., a_N)`` of one step are lost. This buffer keeps the same storage and samples an *ego*
``(time, slot)``; it returns the rows of every agent of the ego's env copy at that time, arranged ego first
(paper section III-C: the transition tuples ``(x, a, r, x')`` of the centralized critic ``Q_i``).

Agent order: ego ``k`` first, then the others in cyclic order ``k+1, ..., N-1, 0, ..., k-1``. With one
agent per approach (S, W, N, E) this keeps "the agent after me" in the same input position for every
ego, so one shared critic serves as every agent's ``Q_i``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize


class MultiAgentReplayBufferSamples(NamedTuple):
    """A minibatch of joint transitions, agents on axis 1, ego first.

    ``observations`` / ``next_observations``: ``(batch, n_agents, *obs_shape)``; ``actions``:
    ``(batch, n_agents, action_dim)`` (executed actions, scaled to [-1, 1], zero for inactive agents);
    ``dones`` / ``rewards``: ``(batch, 1)``, the ego's (``dones`` is 0 on time-outs, which bootstrap);
    ``next_alive``: ``(batch, n_agents)``, 1 where the agent still acts at the next step (its target
    action ``a'_j`` enters ``Q(x', a')``), 0 where it had already finished or just terminated;
    ``corrected``: ``(batch, 1)``, 1 where the safety inspector replaced the ego's proposed action (its
    ``info["safety"]["corrected"]``), so ``actions[:, 0]`` is the inspector's a*.
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    next_alive: th.Tensor
    corrected: th.Tensor


def ego_first_order(n_agents: int) -> np.ndarray:
    """Row ``k`` lists the agents of a copy as seen from ego ``k``: ``[k, k+1, ..., k-1]`` (mod N).

    :param n_agents: agents per env copy
    :return: integer array ``(n_agents, n_agents)``
    """
    return (np.arange(n_agents)[:, None] + np.arange(n_agents)[None, :]) % n_agents


class MultiAgentReplayBuffer(ReplayBuffer):
    """Replay buffer for a centralized critic: each env copy of the VecEnv is ``n_agents`` contiguous slots.

    Storage is SB3's ``(buffer_size // n_envs, n_envs, ...)``. ``buffer_size`` counts agent transitions, as in
    SB3. Slots whose info has ``active=False`` (padding after that agent finished) are stored as absent:
    never drawn as ego, zero action and zero next observation when they appear as another agent.

    :param buffer_size: maximum number of agent transitions
    :param observation_space: one agent's observation space
    :param action_space: one agent's action space
    :param device: torch device of the samples
    :param n_envs: VecEnv slots (``n_copies * n_agents``)
    :param optimize_memory_usage: not supported (must be False)
    :param handle_timeout_termination: time-outs (``TimeLimit.truncated``) bootstrap
    :param n_agents: agents per env copy
    """

    active: np.ndarray
    corrected: np.ndarray

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        n_agents: int = 1,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("MultiAgentReplayBuffer does not support optimize_memory_usage=True")
        if n_agents < 1 or n_envs % n_agents != 0:
            raise ValueError(f"n_envs={n_envs} is not a multiple of n_agents={n_agents}")
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=False,
            handle_timeout_termination=handle_timeout_termination,
        )
        self.n_agents = n_agents
        self.n_copies = n_envs // n_agents
        self.active = np.zeros((self.buffer_size, self.n_envs), dtype=bool)
        self.corrected = np.zeros((self.buffer_size, self.n_envs), dtype=bool)

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if "corrected" not in state:  # a buffer saved before the inspector's corrections were kept
            self.corrected = np.zeros_like(self.active)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one VecEnv step (every slot); inactive slots are kept as absent agents."""
        active = np.array([bool(info.get("active", True)) for info in infos])
        action = np.array(action).reshape((self.n_envs, self.action_dim))
        next_obs = np.array(next_obs)
        action[~active] = 0.0
        next_obs[~active] = 0.0
        self.active[self.pos] = active
        self.corrected[self.pos] = [bool((info.get("safety") or {}).get("corrected", False)) for info in infos]
        super().add(obs, next_obs, action, reward, np.where(active, done, False), infos)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> MultiAgentReplayBufferSamples:
        """Draw ``batch_size`` ego transitions uniformly among the stored active ones.

        :param batch_size: number of ego transitions
        :param env: VecNormalize to normalize observations and rewards with, if any
        :return: the joint transitions, ego first
        """
        upper_bound = self.buffer_size if self.full else self.pos
        candidates = np.flatnonzero(self.active[:upper_bound])
        if len(candidates) == 0:
            raise RuntimeError("the replay buffer holds no active transition to sample")
        flat = candidates[np.random.randint(0, len(candidates), size=batch_size)]
        return self._get_joint_samples(flat // self.n_envs, flat % self.n_envs, env)

    def _get_samples(
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> MultiAgentReplayBufferSamples:
        # SB3's entry point gives time indices only: draw each sample's ego among that step's active slots.
        egos = np.array([np.random.choice(np.flatnonzero(self.active[t])) for t in batch_inds])
        return self._get_joint_samples(batch_inds, egos, env)

    def _get_joint_samples(
        self, time_inds: np.ndarray, ego_slots: np.ndarray, env: VecNormalize | None
    ) -> MultiAgentReplayBufferSamples:
        copies, egos = np.divmod(ego_slots, self.n_agents)
        # slots[b, j]: VecEnv slot of the j-th agent (ego first) of sample b
        slots = copies[:, None] * self.n_agents + ego_first_order(self.n_agents)[egos]
        times = time_inds[:, None]
        terminated = self.dones[times, slots] * (1.0 - self.timeouts[times, slots])
        next_alive = self.active[times, slots] * (1.0 - terminated)
        data = (
            self._normalize_obs(self.observations[times, slots], env),
            self.actions[times, slots],
            self._normalize_obs(self.next_observations[times, slots], env),
            terminated[:, :1],
            self._normalize_reward(self.rewards[time_inds, ego_slots].reshape(-1, 1), env),
            next_alive.astype(np.float32),
            self.corrected[time_inds, ego_slots].reshape(-1, 1).astype(np.float32),
        )
        return MultiAgentReplayBufferSamples(*tuple(map(self.to_torch, data)))
