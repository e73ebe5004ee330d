"""From a PettingZoo parallel env to an SB3 VecEnv with one slot per agent (through SuperSuit).

The stack, bottom to top::

    ParallelEnv (agents finish one by one)
    -> FinishedAgentPadding      every possible agent always present; a finished agent gets a zero
                                 observation, reward 0 and ``info["active"] = False``
    -> supersuit.pettingzoo_env_to_vec_env_v1 + concat_vec_envs_v1   (one slot per agent, copies
                                 contiguous: copy 0 is slots 0..N-1, copy 1 is N..2N-1, ...)
    -> MultiAgentVecEnv          seeding that works, one ``done`` per agent and episode, time-outs
                                 marked ``TimeLimit.truncated``
    -> ActiveVecMonitor          episode returns and lengths per agent (padding steps not counted)

Per-slot infos the learners rely on:

- ``active``: False on padding steps (the slot's agent already finished this episode). Such a
  transition is not a real one and must not be stored.
- ``TimeLimit.truncated``: True when the agent's episode ended on the time limit (bootstrap).
- ``terminal_observation``: the agent's last real observation, on the step where it is done.
- whatever the env puts in the agent's info (``crashed``, ``arrived``, ``executed_action``...).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np
import supersuit as ss
from pettingzoo.utils.env import ParallelEnv
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn


class FinishedAgentPadding(ParallelEnv):
    """Keep every possible agent in the step dicts until the whole episode is over.

    A finished agent (terminated or truncated) gets a zero observation, reward 0, no termination and
    ``info["active"] = False`` until the last agent finishes; then every agent is reported done, and
    :class:`MultiAgentVecEnv` turns the repeated ``done`` of an already finished agent back off.
    The agent's real last observation is put in its info as ``terminal_observation``.
    """

    EPISODE_KEYS = ("success",)

    def __init__(self, env: ParallelEnv) -> None:
        self.env = env
        self.possible_agents = list(env.possible_agents)
        self.agents: list[str] = []
        self.metadata = getattr(env, "metadata", {})
        self.render_mode = getattr(env, "render_mode", None)
        self._finished: set[str] = set()

    @property
    def unwrapped(self) -> Any:
        return self.env.unwrapped

    def observation_space(self, agent: str) -> gymnasium.Space:
        return self.env.observation_space(agent)

    def action_space(self, agent: str) -> gymnasium.Space:
        return self.env.action_space(agent)

    def _zero_obs(self, agent: str) -> np.ndarray:
        return np.zeros(self.observation_space(agent).shape, dtype=self.observation_space(agent).dtype)

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        self._finished = set()
        for agent in self.possible_agents:
            infos.setdefault(agent, {})["active"] = True
        return obs, infos

    def step(self, actions: dict[str, Any]):
        live = {agent: actions[agent] for agent in self.env.agents if agent in actions}
        obs, rewards, terms, truncs, infos = self.env.step(live)
        out_obs, out_rew, out_term, out_trunc, out_info = {}, {}, {}, {}, {}
        for agent in self.possible_agents:
            if agent in self._finished:
                out_obs[agent] = self._zero_obs(agent)
                out_rew[agent] = 0.0
                out_term[agent] = False
                out_trunc[agent] = False
                out_info[agent] = {**infos.get(agent, {}), "active": False}
                continue
            out_obs[agent] = obs[agent]
            out_rew[agent] = rewards[agent]
            out_term[agent] = bool(terms[agent])
            out_trunc[agent] = bool(truncs[agent])
            out_info[agent] = {**infos.get(agent, {}), "active": True}
            if out_term[agent] or out_trunc[agent]:
                self._finished.add(agent)
                out_info[agent]["terminal_observation"] = obs[agent]
                out_info[agent]["TimeLimit.truncated"] = out_trunc[agent] and not out_term[agent]
                out_obs[agent] = self._zero_obs(agent)
        if len(self._finished) == len(self.possible_agents):
            # Every agent is done: report all of them done so that SuperSuit resets the copy, and give
            # every agent the episode-level keys (e.g. ``success``) of the agents that finished last.
            episode_keys = {key: value for agent in live for key, value in infos.get(agent, {}).items()
                            if key in self.EPISODE_KEYS}
            for agent in live:
                # SuperSuit overwrites info["terminal_observation"] with the returned obs when the copy is done
                out_obs[agent] = obs[agent]
            for agent in self.possible_agents:
                out_info[agent].update(episode_keys)
                if not out_term[agent] and not out_trunc[agent]:
                    out_term[agent] = True
                    out_info[agent]["already_finished"] = True
            self.agents = []
        return out_obs, out_rew, out_term, out_trunc, out_info

    def render(self) -> Any:
        return self.env.render()

    def close(self) -> None:
        self.env.close()


class MultiAgentVecEnv(VecEnvWrapper):
    """SB3 VecEnv over SuperSuit's concatenated copies, with seeding and per-agent episode ends.

    :param venv: SuperSuit's SB3 vec env (``concat_vec_envs_v1(..., base_class="stable_baselines3")``)
    :param n_agents: agents per env copy (contiguous slots)
    """

    def __init__(self, venv: VecEnv, n_agents: int) -> None:
        self.n_agents = n_agents
        self.n_copies = venv.num_envs // n_agents
        super().__init__(venv)
        self._seeds: list[int | None] = [None] * self.n_copies

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the next reset: copy ``k`` is seeded with ``seed + k``."""
        self._seeds = [None if seed is None else seed + k for k in range(self.n_copies)]
        return self._seeds

    def reset(self):
        concat = self.venv.venv  # supersuit ConcatVecEnv
        observations, infos = [], []
        for k, markov_env in enumerate(concat.vec_envs):
            options = self._options[k * self.n_agents] or None
            obs, info = markov_env.reset(seed=self._seeds[k], options=options)
            observations.append(obs)
            infos.extend(info)
        self._seeds = [None] * self.n_copies
        self._reset_options()
        self.reset_infos = infos
        return np.concatenate(observations, axis=0)

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options for the next reset (one dict for all copies, or one per slot)."""
        VecEnv.set_options(self, options)

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        dones = np.array(dones, dtype=bool)
        for i, info in enumerate(infos):
            if info.pop("already_finished", False):
                dones[i] = False  # this agent's done was reported when it finished
                info["active"] = False
        return obs, rewards, dones, infos

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        copies = [markov_env.par_env.unwrapped for markov_env in self.venv.venv.vec_envs]
        values = [getattr(copy_, attr_name) for copy_ in copies for _ in range(self.n_agents)]
        return [values[i] for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        copies = [markov_env.par_env.unwrapped for markov_env in self.venv.venv.vec_envs]
        for i in self._get_indices(indices):
            setattr(copies[i // self.n_agents], attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: VecEnvIndices = None, **kwargs: Any) -> list:
        copies = [markov_env.par_env.unwrapped for markov_env in self.venv.venv.vec_envs]
        return [getattr(copies[i // self.n_agents], method_name)(*args, **kwargs) for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> list[np.ndarray]:
        return [markov_env.par_env.render() for markov_env in self.venv.venv.vec_envs]

    def _get_indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def parallel_envs(self) -> list[Any]:
        """The wrapped PettingZoo parallel env of every copy (below the padding wrapper)."""
        return [markov_env.par_env.env for markov_env in self.venv.venv.vec_envs]


class ActiveVecMonitor(VecMonitor):
    """``VecMonitor`` that does not count an agent's padding steps (``info["active"] = False``) in episode lengths."""

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = super().step_wait()
        for i, info in enumerate(infos):
            if not info.get("active", True):
                self.episode_lengths[i] -= 1  # padding rewards are 0, so returns need no change
        return obs, rewards, dones, infos


def parallel_env_to_vec_env(
    make_env: Callable[[], ParallelEnv], n_envs: int = 1, seed: int | None = None, monitor: bool = True
) -> VecEnv:
    """Build an SB3 VecEnv with ``n_envs`` copies of a parallel env, one slot per agent.

    :param make_env: builds one copy of the PettingZoo parallel env
    :param n_envs: number of env copies
    :param seed: copy ``k`` is seeded with ``seed + k`` at the first reset; later episodes follow from it
    :param monitor: wrap in :class:`ActiveVecMonitor` (episode statistics per agent)
    :return: the VecEnv; ``venv.n_agents`` gives the agents per copy
    """
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    base = FinishedAgentPadding(make_env())
    n_agents = len(base.possible_agents)
    markov = ss.pettingzoo_env_to_vec_env_v1(base)
    markov.black_death = True  # agents are padded by FinishedAgentPadding; lifts SuperSuit's assertion
    concat = ss.concat_vec_envs_v1(markov, n_envs, num_cpus=0, base_class="stable_baselines3")
    venv: VecEnv = MultiAgentVecEnv(concat, n_agents)
    # SuperSuit's copies are clones of one env: without distinct seeds they would replay the same episodes.
    venv.seed(int(np.random.SeedSequence().generate_state(1)[0] % 2**31) if seed is None else seed)
    if monitor:
        venv = ActiveVecMonitor(venv, info_keywords=())
    return venv
