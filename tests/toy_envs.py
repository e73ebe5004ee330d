"""Tiny PettingZoo parallel envs for the MADDPG tests (fast, no simulator).

- :class:`StampEnv`: observations stamp (agent index, step, episode id) so a test can tell which agent,
  step and env copy a stored row comes from; agents finish at different steps; an optional action
  correction reports ``info["executed_action"]`` like the safety inspector will.
- :class:`SpeakerListenerEnv`: a two-step cooperative communication task (Lowe et al. 2017) where the
  speaker's reward depends only on the listener's later action: an independent critic cannot credit the
  speaker's message, the centralized critic can.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sb3_magaddpg.envs.config import OBSERVATION_FEATURES

N_FEATURES = len(OBSERVATION_FEATURES)  # the intersection's observation columns


class StampEnv(ParallelEnv):
    """``n_agents`` agents; agent ``k``'s observation is ``[k, t, episode_id, 1]``.

    Agent ``k`` terminates after ``finish_steps[k]`` steps (a crash or an arrival), or is truncated at
    ``max_steps``. Reward ``k + t / 10`` identifies the transition. With ``correct_actions`` the env
    executes ``-0.5 * action`` and reports it in ``info["executed_action"]``, with ``info["safety"]
    ["corrected"]`` true for agent 1 only (as a safety inspector would report a correction); with
    ``correct_to`` it executes that action instead, every agent's reported as corrected.

    :param n_agents: number of agents
    :param finish_steps: step at which each agent terminates (``None``: none terminates)
    :param max_steps: time limit (truncation)
    :param correct_actions: replace each action by ``-0.5 * action`` and report it
    :param correct_to: replace each action by this one and report it as a correction
    """

    metadata = {"name": "stamp_v0"}
    render_mode = None

    def __init__(
        self,
        n_agents: int = 3,
        finish_steps: list[int] | None = None,
        max_steps: int = 6,
        correct_actions: bool = False,
        correct_to: float | None = None,
    ) -> None:
        self.possible_agents = [f"agent_{k}" for k in range(n_agents)]
        self.agents: list[str] = []
        self.finish_steps = finish_steps
        self.max_steps = max_steps
        self.correct_actions = correct_actions
        self.correct_to = correct_to
        self.executed: dict[str, np.ndarray] = {}
        self._rng = np.random.default_rng()
        self._t = 0
        self._episode_id = 0.0

    def observation_space(self, agent: str) -> gymnasium.Space:
        return spaces.Box(-1e6, 1e6, shape=(4,), dtype=np.float32)

    def action_space(self, agent: str) -> gymnasium.Space:
        return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def _obs(self, agent: str) -> np.ndarray:
        return np.array([self.possible_agents.index(agent), self._t, self._episode_id, 1.0], dtype=np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self._t = 0
        self._episode_id = float(self._rng.integers(1, 10**6))
        return {a: self._obs(a) for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        self._t += 1
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for agent in self.agents:
            k = self.possible_agents.index(agent)
            action = np.asarray(actions[agent], dtype=np.float32).reshape(1)
            executed = -0.5 * action if self.correct_actions else action
            if self.correct_to is not None:
                executed = np.full(1, self.correct_to, dtype=np.float32)
            self.executed[agent] = executed
            obs[agent] = self._obs(agent)
            rewards[agent] = k + self._t / 10
            terms[agent] = self.finish_steps is not None and self._t >= self.finish_steps[k]
            truncs[agent] = self._t >= self.max_steps and not terms[agent]
            infos[agent] = {}
            if self.correct_actions or self.correct_to is not None:
                corrected = k == 1 if self.correct_to is None else True
                infos[agent] = {"executed_action": executed, "safety": {"corrected": corrected}}
        self.agents = [a for a in self.agents if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def render(self) -> None:
        return None

    def close(self) -> None:
        return None


class SpeakerListenerEnv(ParallelEnv):
    """Two-step cooperative communication: the speaker sees a target, the listener must output it.

    Step 1: the speaker observes the target ``g`` in [-1, 1] and its action is the message ``m``; the
    listener sees nothing yet (its action is ignored). Step 2: the listener observes ``m`` and its action
    ``a`` is scored; both agents receive the team reward ``-(a - g)^2`` and the episode terminates.
    Observation ``[is_speaker, is_listener, step, target (speaker only), message (listener, step 2)]``.

    The speaker's reward depends on its message only through the listener's next action, and the
    speaker's own next observation does not show the message: an independent learner's critic
    ``Q(o_speaker, m)`` cannot tell good messages from bad ones. The centralized critic's target
    ``Q(x', a')`` reads the message in the listener's next observation.
    """

    metadata = {"name": "speaker_listener_v0"}
    render_mode = None

    def __init__(self, message_cost: float = 0.1) -> None:
        self.message_cost = message_cost
        self.possible_agents = ["speaker", "listener"]
        self.agents: list[str] = []
        self._rng = np.random.default_rng()
        self._t = 0
        self._target = 0.0
        self._message = 0.0

    def observation_space(self, agent: str) -> gymnasium.Space:
        return spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)

    def action_space(self, agent: str) -> gymnasium.Space:
        return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        step = float(self._t)
        return {
            "speaker": np.array([1.0, 0.0, step, self._target, 0.0], dtype=np.float32),
            "listener": np.array([0.0, 1.0, step, 0.0, self._message if self._t == 1 else 0.0], dtype=np.float32),
        }

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self._t = 0
        self._target = float(self._rng.uniform(-1.0, 1.0))
        self._message = 0.0
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if self._t == 0:
            self._message = float(np.clip(np.asarray(actions["speaker"]).reshape(()), -1.0, 1.0))
            reward = -self.message_cost * self._message**2
        else:
            guess = float(np.clip(np.asarray(actions["listener"]).reshape(()), -1.0, 1.0))
            reward = -((guess - self._target) ** 2)
        self._t += 1
        done = self._t >= 2
        obs = self._obs()
        rewards = {a: reward for a in self.agents}
        terms = {a: done for a in self.agents}
        truncs = {a: False for a in self.agents}
        infos: dict[str, dict] = {a: {} for a in self.agents}
        if done:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def render(self) -> None:
        return None

    def close(self) -> None:
        return None


class VehicleMatrixEnv(ParallelEnv):
    """Agents observe random ``(n_vehicles, N_FEATURES)`` matrices shaped like the intersection's (presence first).

    Ego row first, a random number of present vehicles, empty rows zero. Reward ``-action^2``; the episode
    is truncated after ``max_steps``. For attention-policy plumbing tests (save/load, hooks), not learning.
    With ``correct_to`` every action is replaced by that one, reported in ``info["executed_action"]`` and as a
    correction (``info["safety"]["corrected"]``), as a safety inspector would.

    :param n_agents: number of agents
    :param n_vehicles: observation rows
    :param max_steps: time limit
    :param correct_to: the action executed instead of every agent's
    """

    metadata = {"name": "vehicle_matrix_v0"}
    render_mode = None

    def __init__(self, n_agents: int = 2, n_vehicles: int = 6, max_steps: int = 4,
                 correct_to: float | None = None) -> None:
        self.possible_agents = [f"cav_{k}" for k in range(n_agents)]
        self.correct_to = correct_to
        self.agents: list[str] = []
        self.n_vehicles = n_vehicles
        self.max_steps = max_steps
        self._rng = np.random.default_rng()
        self._t = 0

    def observation_space(self, agent: str) -> gymnasium.Space:
        return spaces.Box(-1.0, 1.0, shape=(self.n_vehicles, N_FEATURES), dtype=np.float32)

    def action_space(self, agent: str) -> gymnasium.Space:
        return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def _matrix(self) -> np.ndarray:
        obs = self._rng.uniform(-1, 1, size=(self.n_vehicles, N_FEATURES)).astype(np.float32)
        present = int(self._rng.integers(1, self.n_vehicles + 1))
        obs[:, 0] = np.arange(self.n_vehicles) < present
        obs[present:] = 0.0
        return obs

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self._t = 0
        return {a: self._matrix() for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        self._t += 1
        over = self._t >= self.max_steps
        agents = list(self.agents)
        if self.correct_to is not None:
            actions = {a: np.full(1, self.correct_to, dtype=np.float32) for a in agents}
        rewards = {a: -float(np.square(actions[a]).sum()) for a in agents}
        infos: dict[str, dict] = {a: {} for a in agents}
        if self.correct_to is not None:
            infos = {a: {"executed_action": actions[a], "safety": {"corrected": True}} for a in agents}
        if over:
            self.agents = []
        return ({a: self._matrix() for a in agents}, rewards, dict.fromkeys(agents, False),
                dict.fromkeys(agents, over), infos)

    def render(self) -> None:
        return None

    def close(self) -> None:
        return None
