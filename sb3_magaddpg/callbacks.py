"""Training callbacks: per-episode driving statistics to TensorBoard; the live attention for evaluation envs.

An episode here is one episode of one env copy (all its CAVs), on the VecEnv of
:func:`sb3_magaddpg.envs.vec_env.parallel_env_to_vec_env`: slots ``c * N .. c * N + N - 1`` are copy ``c``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback


class EpisodeStatsCallback(BaseCallback):
    """Log the paper's episode statistics, averaged over the last ``window`` episodes.

    - ``rollout/success_rate``: episodes with ``info["success"]`` (every CAV arrived, no collision);
    - ``rollout/collision_rate``: episodes in which at least one CAV had ``info["crashed"]``;
    - ``rollout/mean_speed``: mean of ``info["speed"]`` over the CAVs' live steps [m/s];
    - ``rollout/mean_reward``: mean reward per CAV and step (the paper's "mean reward");
    - ``rollout/episode_reward``: episode return summed over the copy's CAVs (the paper's "cumulative
      reward" of an episode), and ``rollout/total_episodes``;
    - with the safety inspector (``info["safety"]``): ``safety/correction_rate`` (corrected CAV decisions /
      CAV decisions) and ``safety/conflicts_per_episode`` (CAV decisions with a predicted conflict, CI > 0).

    Keys absent from the infos are skipped (e.g. toy envs without ``speed``). Losses are logged by the
    algorithm (``train/actor_loss``, ``train/critic_loss``).

    :param n_agents: agents per env copy
    :param window: number of recent episodes averaged
    """

    def __init__(self, n_agents: int, window: int = 100, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.n_agents = n_agents
        self.window = window
        self.stats: dict[str, deque[float]] = {}
        self.n_episodes = 0

    def _on_training_start(self) -> None:
        n_copies = self.training_env.num_envs // self.n_agents
        self._reward = np.zeros(n_copies)
        self._steps = np.zeros(n_copies)
        self._speed_sum = np.zeros(n_copies)
        self._speed_n = np.zeros(n_copies)
        self._crashed = np.zeros(n_copies, dtype=bool)
        self._success = np.zeros(n_copies, dtype=bool)
        self._corrections = np.zeros(n_copies)
        self._conflicts = np.zeros(n_copies)
        self._inspected = np.zeros(n_copies, dtype=bool)

    def _record(self, key: str, value: float, group: str = "rollout") -> None:
        values = self.stats.setdefault(f"{group}/{key}", deque(maxlen=self.window))
        values.append(value)
        self.logger.record(f"{group}/{key}", float(np.mean(values)))

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], np.asarray(self.locals["dones"], dtype=bool)
        rewards = np.asarray(self.locals["rewards"], dtype=float)
        for copy in range(len(self._reward)):
            slots = range(copy * self.n_agents, (copy + 1) * self.n_agents)
            active = np.array([infos[i].get("active", True) for i in slots])
            for i, live in zip(slots, active, strict=True):
                if not live:
                    continue
                info = infos[i]
                self._reward[copy] += rewards[i]
                self._steps[copy] += 1
                if info.get("speed") is not None:
                    self._speed_sum[copy] += float(info["speed"])
                    self._speed_n[copy] += 1
                self._crashed[copy] |= bool(info.get("crashed", False))
                self._success[copy] |= bool(info.get("success", False))
                safety = info.get("safety")
                if safety is not None:
                    self._inspected[copy] = True
                    self._corrections[copy] += bool(safety.get("corrected", False))
                    self._conflicts[copy] += float(safety.get("ci_before", 0)) > 0
            copy_dones = dones[copy * self.n_agents : (copy + 1) * self.n_agents]
            if copy_dones.any() and np.all(copy_dones | ~active):
                self._end_episode(copy)
        return True

    def _end_episode(self, copy: int) -> None:
        self.n_episodes += 1
        self._record("success_rate", float(self._success[copy]))
        self._record("collision_rate", float(self._crashed[copy]))
        if self._speed_n[copy] > 0:
            self._record("mean_speed", self._speed_sum[copy] / self._speed_n[copy])
        self._record("mean_reward", self._reward[copy] / max(self._steps[copy], 1))
        self._record("episode_reward", self._reward[copy])
        if self._inspected[copy]:
            self._record("correction_rate", self._corrections[copy] / max(self._steps[copy], 1), group="safety")
            self._record("conflicts_per_episode", self._conflicts[copy], group="safety")
        self.logger.record("rollout/total_episodes", self.n_episodes)
        for array in (self._reward, self._steps, self._speed_sum, self._speed_n, self._crashed, self._success,
                      self._corrections, self._conflicts, self._inspected):
            array[copy] = 0


class AttentionSourceCallback(BaseCallback):
    """Hand the model's live attention to the safety wrappers of other envs, e.g. the training-time evaluation's.

    :class:`~sb3_magaddpg.maddpg.MAGADDPG` attaches its attention to the safety wrappers of its own (training)
    env only; the env of an ``EvalCallback`` (``--eval-freq``, which picks ``best_model.zip``) is built before
    the model, so this callback attaches it at the start of training: the evaluation then runs the method with
    its game prior on the current actor, as ``train_cli.py evaluate`` does.

    :param envs: the envs (VecEnvs) whose safety wrappers get the attention; ``EvalCallback`` instances stand
        for their ``eval_env``
    """

    def __init__(self, envs: Sequence[Any], verbose: int = 0) -> None:
        super().__init__(verbose)
        self.envs = [env.eval_env if isinstance(env, EvalCallback) else env for env in envs]
        self.n_attached = 0

    def _on_training_start(self) -> None:
        from sb3_magaddpg.safety.wrapper import attach_attention_source

        self.n_attached = sum(attach_attention_source(env, self.model.attention_weights) for env in self.envs)

    def _on_step(self) -> bool:
        return True
