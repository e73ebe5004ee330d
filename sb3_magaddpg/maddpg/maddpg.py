"""MADDPG (paper section III-C) as an SB3 DDPG: one shared actor, one centralized critic, ego first.

Every VecEnv slot is one agent; the agents of an env copy are contiguous slots (``n_agents`` of them).
Transitions go to :class:`~sb3_magaddpg.maddpg.buffers.MultiAgentReplayBuffer`, which returns, for each
sampled ego, the joint observation and the joint (executed) action of its env copy at that step.
"""

from __future__ import annotations

import io
import pathlib
from collections.abc import Iterable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.ddpg import DDPG
from torch.nn import functional

from sb3_magaddpg.maddpg.archive import atomic_file, check_archive
from sb3_magaddpg.maddpg.buffers import MultiAgentReplayBuffer
from sb3_magaddpg.maddpg.policies import MADDPGPolicy

SelfMADDPG = TypeVar("SelfMADDPG", bound="MADDPG")


def soft_update(params: Iterable[th.Tensor], targets: Iterable[th.Tensor], tau: float) -> None:
    """``theta' <- tau * theta + (1 - tau) * theta'``: SB3's ``polyak_update`` on all the tensors in one call per op.

    :param params: the trained parameters ``theta``
    :param targets: the target parameters ``theta'`` (updated in place, same order)
    :param tau: the soft update coefficient
    """
    params, targets = list(params), list(targets)
    if len(params) != len(targets):
        raise ValueError(f"{len(params)} parameters for {len(targets)} target parameters")
    with th.no_grad():
        th._foreach_mul_(targets, 1.0 - tau)
        th._foreach_add_(targets, params, alpha=tau)


def find_n_agents(env: VecEnv | None) -> int | None:
    """``n_agents`` of the first layer of a VecEnv stack that defines it (e.g. ``MultiAgentVecEnv``)."""
    layer: Any = env
    while layer is not None:
        if "n_agents" in vars(layer):
            return int(layer.n_agents)
        layer = getattr(layer, "venv", None)
    return None


class MADDPG(DDPG):
    """Multi-Agent DDPG with parameter sharing: ``pi(o_i)`` for every agent, ``Q(x, a_1..a_N)`` for every ego.

    Paper: Lowe et al. 2017, and section III-C / Algorithm 3 of the MA-GA-DDPG paper. Per gradient step
    (Algorithm 3, lines 13-17), on a minibatch of ego transitions:

    - target ``y = r_i + gamma * (1 - d_i) * Q'(x', a'_1..a'_N)`` with ``a'_j = pi'(o'_j)`` for every agent
      still acting at the next step (time-outs are not terminal: ``d_i`` is a crash or an arrival);
    - critic: minimise ``(y - Q(x, a_1..a_N))^2``, ``a`` the executed actions from the buffer;
    - actor: ascend ``Q(x, pi(o_i), a_{-i})`` (the other agents' actions from the buffer);
    - targets: ``theta' <- tau * theta + (1 - tau) * theta'``.

    Defaults follow the paper's Table II: ``buffer_size=10000``, ``learning_rate=0.01``,
    ``batch_size=128``, ``gamma=0.95``, ``tau=0.01``. "Steps per update 100" is read as in the MADDPG
    reference code (one update every 100 environment steps, one gradient step per agent):
    ``train_freq=100`` counts VecEnv steps, i.e. 100 steps of every env copy, and ``gradient_steps=None``
    means one gradient step per VecEnv slot (``n_copies * n_agents``) after each of them. ``buffer_size``
    counts agent transitions as in SB3 (Algorithm 3's per-agent buffers of 10000 are
    ``buffer_size = 10000 * n_agents``).

    :meth:`save` and :meth:`save_replay_buffer` write atomically (a temporary file, then a rename: an interrupt
    never leaves a truncated file); :meth:`load` refuses, with a one-line ``ValueError``, a file that is not a
    model of this algorithm (:func:`~sb3_magaddpg.maddpg.archive.check_archive`).

    The buffer stores the action actually executed: ``info["executed_action"]`` when the env reports one
    (a safety wrapper may have replaced the policy's action), else the policy's action. Slots whose info
    says ``active=False`` (the agent already finished its episode) are not stored.

    :param n_agents: agents per env copy; ``None`` reads it from the env (``n_agents`` attribute of the
        VecEnv stack, as set by :func:`sb3_magaddpg.envs.vec_env.parallel_env_to_vec_env`)
    :param gradient_steps: gradient steps after each rollout; ``None`` is one per VecEnv slot, ``-1`` as many
        as agent transitions collected
    :param actor_reg: weight of the actor's pre-activation penalty ``mean(u^2)``, ``a = tanh(u)`` (the MADDPG
        reference code adds it with weight 1e-3); it keeps ``u`` where tanh still has a gradient, so the actor
        cannot lock at full throttle or at a standstill. 0 turns it off (the paper does not mention it).
    :param correction_cloning: weight of a behaviour-cloning term pulling the actor towards the safety
        inspector's action a* on the transitions it corrected, ``mean(c * (pi(o) - a*)^2)`` with ``c`` 1 on
        the corrected ones (beyond the paper: the proposal learns from the corrections); 0 turns it off
    The other parameters are :class:`~stable_baselines3.DDPG`'s.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MADDPGPolicy}
    policy: MADDPGPolicy
    replay_buffer: MultiAgentReplayBuffer

    def __init__(
        self,
        policy: str | type[MADDPGPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 0.01,
        buffer_size: int = 10_000,
        learning_starts: int = 1000,
        batch_size: int = 128,
        tau: float = 0.01,
        gamma: float = 0.95,
        train_freq: int | tuple[int, str] = 100,
        gradient_steps: int | None = None,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        n_agents: int | None = None,
        actor_reg: float = 0.0,
        correction_cloning: float = 0.0,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            policy=policy,
            env=env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=1 if gradient_steps is None else gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class or MultiAgentReplayBuffer,
            replay_buffer_kwargs=replay_buffer_kwargs,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        if not np.isfinite(actor_reg) or actor_reg < 0:
            raise ValueError(f"actor_reg must be a finite number >= 0, got {actor_reg}")
        self.actor_reg = float(actor_reg)
        if not np.isfinite(correction_cloning) or correction_cloning < 0:
            raise ValueError(f"correction_cloning must be a finite number >= 0, got {correction_cloning}")
        self.correction_cloning = float(correction_cloning)
        self.n_agents = n_agents if n_agents is not None else find_n_agents(self.env)
        if self.env is not None:
            if self.n_agents is None:
                raise ValueError("the env does not say how many agents a copy has: pass n_agents")
            if self.n_envs % self.n_agents != 0:
                raise ValueError(f"{self.n_envs} env slots is not a multiple of n_agents={self.n_agents}")
            if gradient_steps is None:
                self.gradient_steps = self.n_envs
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if self.n_agents is None:
            raise ValueError("n_agents is unknown: pass it, or an env made by sb3_magaddpg.make_vec_env")
        # copies: SB3 keeps the caller's dicts, which must not change under them
        self.policy_kwargs = {**self.policy_kwargs, "n_agents": self.n_agents}
        if issubclass(self.replay_buffer_class, MultiAgentReplayBuffer):  # type: ignore[arg-type]
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "n_agents": self.n_agents}
        super()._setup_model()

    def save(self, path: str | pathlib.Path | io.BufferedIOBase, exclude: Any = None, include: Any = None) -> None:
        """SB3's ``save``; to a file path it writes atomically (``.zip`` added when the name has no suffix)."""
        if isinstance(path, io.BufferedIOBase):
            super().save(path, exclude, include)
            return
        with atomic_file(path, "zip") as file:
            super().save(file, exclude, include)  # type: ignore[arg-type]

    def save_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """SB3's ``save_replay_buffer``; to a file path it writes atomically (``.pkl`` added when no suffix)."""
        if isinstance(path, io.BufferedIOBase):
            super().save_replay_buffer(path)
            return
        with atomic_file(path, "pkl") as file:
            super().save_replay_buffer(file)  # type: ignore[arg-type]

    @classmethod
    def load(cls: type[SelfMADDPG], path: str | pathlib.Path | io.BufferedIOBase,  # type: ignore[override]
             env: GymEnv | None = None, device: th.device | str = "auto", custom_objects: dict[str, Any] | None = None,
             print_system_info: bool = False, force_reset: bool = True, **kwargs: Any) -> SelfMADDPG:
        """SB3's ``load``, after checking that the file at ``path`` is a model this class can load.

        :raises ValueError: the file is missing, not an SB3 archive, or a model of another algorithm
        """
        if not isinstance(path, io.BufferedIOBase):
            check_archive(path, cls.__name__)
        return super().load(path, env=env, device=device, custom_objects=custom_objects,
                            print_system_info=print_system_info, force_reset=force_reset, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        # an instance-level ``learn`` (sb3_magaddpg.zoo's resume wraps it) is code, not state
        return [*super()._excluded_save_params(), "learn"]

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store the executed actions (``info["executed_action"]``, scaled) instead of the policy's."""
        executed = np.array(buffer_action, copy=True)
        for i, info in enumerate(infos):
            if info.get("executed_action") is not None:
                action = np.asarray(info["executed_action"], dtype=np.float32)
                action = action.reshape(self.action_space.shape)
                executed[i] = self.policy.scale_action(action)
        super()._store_transition(replay_buffer, executed, new_obs, reward, dones, infos)

    def _per_agent(self, obs: th.Tensor) -> th.Tensor:
        """Target actor's action of every agent: ``(batch, N, *obs_shape)`` -> ``(batch, N, action_dim)``."""
        batch, n_agents = obs.shape[:2]
        return self.actor_target(obs.reshape(batch * n_agents, *obs.shape[2:])).reshape(batch, n_agents, -1)

    def pre_activation(self, obs: th.Tensor) -> th.Tensor:
        """The actor's output before its final tanh: ``actor(obs) == tanh(pre_activation(obs))``."""
        if not isinstance(self.actor.mu[-1], th.nn.Tanh):
            raise TypeError(f"the actor's last layer is {type(self.actor.mu[-1]).__name__}, expected Tanh")
        output = self.actor.extract_features(obs, self.actor.features_extractor)
        for layer in list(self.actor.mu)[:-1]:
            output = layer(output)
        return output

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])

        actor_losses, critic_losses, saturation, cloning_losses = [], [], [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)

            with th.no_grad():
                # y = r_i + gamma * Q'(x', a'_1..a'_N), a'_j = pi'(o'_j) for the agents still acting
                next_actions = self._per_agent(data.next_observations) * data.next_alive.unsqueeze(-1)
                next_q = th.cat(self.critic_target(data.next_observations, next_actions), dim=1)
                next_q, _ = th.min(next_q, dim=1, keepdim=True)
                target_q = data.rewards + (1 - data.dones) * self.gamma * next_q

            # critic: L = (y - Q(x, a_1..a_N))^2 on the executed joint action
            current_q = self.critic(data.observations, data.actions)
            critic_loss = sum(functional.mse_loss(q, target_q) for q in current_q)
            assert isinstance(critic_loss, th.Tensor)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            # actor: grad of Q(x, a_1..pi(o_i)..a_N) w.r.t. the ego's action (ego is agent 0)
            pre_activation = self.pre_activation(data.observations[:, 0])
            ego_action = th.tanh(pre_activation).unsqueeze(1)
            joint_actions = th.cat([ego_action, data.actions[:, 1:]], dim=1)
            actor_loss = -self.critic.q1_forward(data.observations, joint_actions).mean()
            if self.actor_reg > 0:
                actor_loss = actor_loss + self.actor_reg * pre_activation.pow(2).mean()
            if self.correction_cloning > 0:  # towards a* where the inspector corrected the ego
                cloning = (data.corrected * (ego_action[:, 0] - data.actions[:, 0]).pow(2)).mean()
                actor_loss = actor_loss + self.correction_cloning * cloning
                cloning_losses.append(cloning.item())
            actor_losses.append(actor_loss.item())
            saturation.append(pre_activation.detach().abs().mean().item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            # theta' <- tau * theta + (1 - tau) * theta'
            soft_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            soft_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
            polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
            polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        # mean |u| of a = tanh(u): above ~3 the actor sits at a bound and its gradient vanishes
        self.logger.record("train/actor_pre_activation", np.mean(saturation))
        if cloning_losses:
            self.logger.record("train/correction_cloning_loss", np.mean(cloning_losses))

    def learn(
        self: SelfMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMADDPG:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
