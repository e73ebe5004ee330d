"""Policies of the MADDPG family: SB3's TD3 actor (shared by every agent) and a centralized critic.

The actor is SB3's :class:`~stable_baselines3.td3.policies.Actor`: it maps one agent's observation to its
action, and every VecEnv slot uses it (parameter sharing). The critic is :class:`CentralizedCritic`,
``Q(x, a_1, ..., a_N)`` over the joint observation and joint action of one env copy, ego first.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.td3.policies import TD3Policy

from sb3_magaddpg.common.attention import EgoAttentionExtractor


def joint_action_space(action_space: spaces.Box, n_agents: int) -> spaces.Box:
    """The flat action space of ``n_agents`` agents sharing ``action_space`` (agent-major order)."""
    low = np.tile(action_space.low.reshape(-1), n_agents)
    high = np.tile(action_space.high.reshape(-1), n_agents)
    return spaces.Box(low=low, high=high, dtype=action_space.dtype)  # type: ignore[arg-type]


class CentralizedCritic(ContinuousCritic):
    """``Q(x, a_1, ..., a_N)``: SB3's continuous critic over the joint observation and action, ego first.

    The features extractor is applied to each agent's observation (shared weights) and the N feature
    vectors are concatenated with the N actions. Inputs: ``obs`` ``(batch, n_agents, *obs_shape)``,
    ``actions`` ``(batch, n_agents, action_dim)``.

    :param observation_space: one agent's observation space
    :param action_space: one agent's action space
    :param n_agents: number of agents in the joint input
    :param kwargs: the rest of :class:`~stable_baselines3.common.policies.ContinuousCritic`'s arguments
        (``features_dim`` is one agent's)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        n_agents: int = 1,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            observation_space,
            joint_action_space(action_space, n_agents),
            net_arch=net_arch,
            features_extractor=features_extractor,
            features_dim=n_agents * features_dim,
            **kwargs,
        )
        self.n_agents = n_agents

    def extract_features(self, obs: PyTorchObs, features_extractor: BaseFeaturesExtractor) -> th.Tensor:
        """Per-agent features, concatenated: ``(batch, N, *obs_shape)`` -> ``(batch, N * features_dim)``."""
        assert isinstance(obs, th.Tensor)
        batch = obs.shape[0]
        per_agent = obs.reshape(batch * self.n_agents, *obs.shape[2:])
        return super().extract_features(per_agent, features_extractor).reshape(batch, -1)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        return super().forward(obs, actions.flatten(1))

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return super().q1_forward(obs, actions.flatten(1))


CRITIC_FEATURES = ("attention", "flatten")


class MADDPGPolicy(TD3Policy):
    """TD3/DDPG policy with a shared actor and a :class:`CentralizedCritic` over ``n_agents`` agents.

    Takes TD3Policy's arguments plus ``n_agents``; ``net_arch`` defaults to ``[64, 64]`` (MADDPG's
    reference networks). The default optimizer, Adam, is torch's fused implementation (``fused=True``, the
    same update in one kernel per step; ``optimizer_kwargs=dict(fused=False)`` gives the per-tensor one).

    :param n_agents: agents per env copy (set by the algorithm from the env)
    """

    def __init__(self, *args: Any, n_agents: int = 1, **kwargs: Any) -> None:
        self.n_agents = n_agents
        if kwargs.get("net_arch") is None and len(args) < 4:
            kwargs["net_arch"] = [64, 64]
        if kwargs.get("optimizer_class", th.optim.Adam) is th.optim.Adam and len(args) < 9:
            kwargs["optimizer_kwargs"] = {"fused": True, **(kwargs.get("optimizer_kwargs") or {})}
        super().__init__(*args, **kwargs)

    def set_training_mode(self, mode: bool) -> None:
        """TD3Policy's, skipped when the actor and the critic are in that mode already (``predict`` calls it at
        every step, and it visits every module)."""
        if self.actor.training != mode or self.critic.training != mode:
            super().set_training_mode(mode)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> CentralizedCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return CentralizedCritic(n_agents=self.n_agents, **critic_kwargs).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "n_agents": self.n_agents}


class AttentionMADDPGPolicy(MADDPGPolicy):
    """:class:`MADDPGPolicy` whose actor and critic read each agent's observation through
    :class:`~sb3_magaddpg.common.attention.EgoAttentionExtractor` (paper section IV-B).

    Defaults: the extractor's MLP decoder is the actor's hidden network (``pi=[]``: a linear + tanh
    output layer follows it), the critic has a ``[64, 64]`` MLP over the N agents' features and actions.

    :param critic_features: ``"attention"`` (default): the critic reads each agent's observation through its
        own ego-attention extractor; ``"flatten"``: through a flattening (as MADDPG's MLP critic). The paper
        specifies the attention network for the actor only.
    """

    def __init__(self, *args: Any, critic_features: str = "attention", **kwargs: Any) -> None:
        if critic_features not in CRITIC_FEATURES:
            raise ValueError(f"critic_features={critic_features!r}; expected one of {', '.join(CRITIC_FEATURES)}")
        self.critic_features = critic_features
        kwargs.setdefault("features_extractor_class", EgoAttentionExtractor)
        if kwargs.get("net_arch") is None and len(args) < 4:
            kwargs["net_arch"] = {"pi": [], "qf": [64, 64]}
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> CentralizedCritic:
        if self.critic_features == "flatten" and features_extractor is None:
            features_extractor = FlattenExtractor(self.observation_space)
        return super().make_critic(features_extractor)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "critic_features": self.critic_features}
