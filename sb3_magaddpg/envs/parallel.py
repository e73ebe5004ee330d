"""PettingZoo parallel view of :class:`CAVIntersectionEnv`: agents ``cav_0`` .. ``cav_3``.

A CAV that crashes or arrives is terminated and leaves ``agents``; at the time limit the remaining
CAVs are truncated. Per-agent infos carry ``crashed``, ``arrived``, ``speed``,
``executed_action`` (the action the CAV really executed, after clipping) and, at the end of the
episode, ``success`` for every agent that finishes on that step. ``row_ids(agent)`` tells which
vehicle each observation row shows.

``step`` takes a dict ``{agent: action}``; anything else (a list, an array, ``None``), an action for an unknown
agent, a missing action for a live one or one that is not a single number raises a one-line ``ValueError``;
``step`` before the first ``reset`` or after the episode ended raises ``gymnasium.error.ResetNeeded``
(:meth:`IntersectionParallelEnv.joint_action` holds the checks).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sb3_magaddpg.envs.intersection import N_CAVS, CAVIntersectionEnv

AGENTS = [f"cav_{k}" for k in range(N_CAVS)]


class IntersectionParallelEnv(ParallelEnv):
    """The intersection as a PettingZoo ``ParallelEnv``.

    :param env: the joint highway-env env (available as ``.unwrapped``)
    """

    metadata = {"render_modes": ["rgb_array"], "name": "sb3_magaddpg_intersection_v1", "is_parallelizable": True}

    def __init__(self, env: CAVIntersectionEnv) -> None:
        self.env = env
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self._needs_reset = True
        self.render_mode = env.render_mode
        joint = env.observation_space
        self._observation_space = spaces.Box(-1.0, 1.0, shape=joint.shape[1:], dtype=np.float32)
        self._action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    @property
    def unwrapped(self) -> CAVIntersectionEnv:
        return self.env

    def observation_space(self, agent: str) -> gymnasium.Space:
        return self._observation_space

    def action_space(self, agent: str) -> gymnasium.Space:
        return self._action_space

    def row_ids(self, agent: str) -> np.ndarray:
        """Vehicle id shown in each row of ``agent``'s current observation (-1: empty row)."""
        return self.env.observe().row_ids[AGENTS.index(agent)]

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self._needs_reset = False
        return self._split(obs), {a: dict(info["agents"][k]) for k, a in enumerate(AGENTS)}

    def joint_action(self, actions: Any) -> np.ndarray:
        """The checked ``(4, 1)`` joint action of ``actions`` ``{agent: action}`` (zeros for finished CAVs).

        Wrappers that read the actions before :meth:`step` (the safety inspector) call it first, so that bad
        input gets the same errors through them.

        :raises gymnasium.error.ResetNeeded: no episode is running (before the first reset, after the end)
        :raises ValueError: not a dict, an unknown agent, a live agent without an action, an action that is not
            one number
        """
        if self._needs_reset:
            raise gymnasium.error.ResetNeeded("call reset() before step(): no episode is running")
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: action}} over the live agents {self.agents}, got "
                             f"{type(actions).__name__} {actions!r:.80}")
        unknown = set(actions) - set(self.possible_agents)
        if unknown:
            raise ValueError(f"actions for unknown agents {sorted(unknown)}; agents are {self.possible_agents}")
        joint = np.zeros((N_CAVS, 1), dtype=np.float32)
        for k, agent in enumerate(AGENTS):
            if agent in self.agents:
                if agent not in actions:
                    raise ValueError(f"no action for live agent {agent!r}")
                try:
                    value = np.asarray(actions[agent], dtype=np.float32)
                except (TypeError, ValueError) as error:
                    raise ValueError(f"action of {agent!r} must be a number, got {actions[agent]!r:.80}") from error
                if value.size != 1:
                    raise ValueError(f"action of {agent!r} must have shape (1,), got shape {value.shape}")
                joint[k, 0] = value.reshape(())
        return joint

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        joint = self.joint_action(actions)
        obs, _, terminated, truncated, info = self.env.step(joint)
        live = list(self.agents)
        observations, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for agent in live:
            k = AGENTS.index(agent)
            observations[agent] = obs[k]
            rewards[agent] = float(info["agents_rewards"][k])
            terms[agent] = bool(info["agents"][k]["terminated"])
            truncs[agent] = bool(truncated and not terms[agent])
            infos[agent] = dict(info["agents"][k])
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        self._needs_reset = not self.agents
        return observations, rewards, terms, truncs, infos

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {agent: obs[k] for k, agent in enumerate(AGENTS)}

    def render(self) -> np.ndarray | None:
        return self.env.render()

    def close(self) -> None:
        self.env.close()

    def state(self) -> np.ndarray:
        """The joint observation of all CAVs (the centralized critic's x)."""
        return self.env.observe().matrices
