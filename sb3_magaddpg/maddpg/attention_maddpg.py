"""Attention-MADDPG (section V-B baseline) and MA-GA-DDPG (Alg. 3): MADDPG with an ego-attention actor."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar, Protocol, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_magaddpg.common.attention import EgoAttentionExtractor
from sb3_magaddpg.maddpg.maddpg import MADDPG
from sb3_magaddpg.maddpg.policies import AttentionMADDPGPolicy
from sb3_magaddpg.safety.schedule import InspectorSchedule

SelfAttentionMADDPG = TypeVar("SelfAttentionMADDPG", bound="AttentionMADDPG")
# how MA-GA-DDPG trains with its inspector, chosen on pilots (docs/algorithms.md, "Pilots")
DEFAULT_INSPECTOR_SCHEDULE = "fade:0.2:0.6"
DEFAULT_CORRECTION_PENALTY = 0.5
AttentionFn = Callable[[np.ndarray], np.ndarray]


class AttentionMADDPG(MADDPG):
    """MADDPG whose shared actor is the ego-attention network.

    Same algorithm and defaults as :class:`MADDPG`; the default policy is
    :class:`~sb3_magaddpg.maddpg.policies.AttentionMADDPGPolicy` (encoder 64x64, 2 heads, feature size
    128, decoder 64x64) with ``critic_features="flatten"``: the centralized critic reads the flattened
    observations, as MADDPG's, so the three algorithms differ in the actor only (the paper gives the
    attention network for the actor; ``policy_kwargs=dict(critic_features="attention")`` gives the critic
    one too: three times the compute per gradient step, and it learned more slowly, docs/algorithms.md).
    Observations must be ``(n_vehicles, n_features)`` matrices, ego row first,
    presence in column 0. :meth:`attention_weights` gives the live actor's attention for observations.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": AttentionMADDPGPolicy,
        "AttentionPolicy": AttentionMADDPGPolicy,
    }

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        policy = args[0] if args else kwargs.get("policy")
        policy = self.policy_aliases.get(policy, policy) if isinstance(policy, str) else policy
        if isinstance(policy, type) and issubclass(policy, AttentionMADDPGPolicy):
            # new models record their critic explicitly; load() then restores what the saved model had
            kwargs["policy_kwargs"] = {"critic_features": "flatten", **(kwargs.get("policy_kwargs") or {})}
        super().__init__(*args, **kwargs)

    @property
    def attention_extractor(self) -> EgoAttentionExtractor:
        """The live actor's ego-attention features extractor."""
        extractor = self.actor.features_extractor
        if not isinstance(extractor, EgoAttentionExtractor):
            raise TypeError(f"the actor's features extractor is a {type(extractor).__name__}, not attention")
        return extractor

    def attention_weights(self, observations: np.ndarray) -> np.ndarray:
        """The actor's attention of each agent over its observed vehicles (heads averaged, rows sum to 1).

        The attention of the actor's last decision when ``observations`` are the ones it decided on (the
        prior reads the pass that chose the actions), else of a new pass.

        :param observations: ``(n_vehicles, n_features)`` or a batch ``(n, n_vehicles, n_features)``
        :return: ``(n_vehicles,)`` or ``(n, n_vehicles)``
        """
        single = np.ndim(observations) == 2
        batch = np.asarray(observations, dtype=np.float32)
        batch = th.as_tensor(batch[None] if single else batch, device=self.device)
        extractor = self.attention_extractor
        last = extractor.inputs  # the observations of the last decision: its pass already has the weights
        if last is None or last.shape != batch.shape or not th.equal(last, batch):
            with th.no_grad():
                extractor(batch)
        assert extractor.attention is not None
        weights = extractor.attention.cpu().numpy()
        return weights[0] if single else weights

    def learn(
        self: SelfAttentionMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "AttentionMADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAttentionMADDPG:
        return super().learn(
            total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar
        )


class AttentionConsumer(Protocol):
    """What :class:`MAGADDPG` attaches itself to: e.g. the safety inspector wrapper (game prior, Alg. 1-2)."""

    def set_attention_source(self, attention_fn: AttentionFn) -> None:
        """Receive the function giving the live actor's attention weights for observations."""


class MAGADDPG(AttentionMADDPG):
    """MA-GA-DDPG (Algorithm 3): Attention-MADDPG whose attention feeds the game prior and safety inspector.

    The inspector lives in the environment (:class:`~sb3_magaddpg.safety.wrapper.SafetyWrapper`, built by
    ``make_vec_env(..., safety=True)``): it corrects the actions and reports them in
    ``info["executed_action"]``, which the buffer stores (Alg. 3 line 11). It needs the live actor's
    attention weights ``At_i`` (Alg. 1): the model hands :meth:`attention_weights` to every safety wrapper
    of its env when it is built and at every :meth:`set_env` (``n_attached`` tells how many), so the prior
    always reads the current actor, never a copy. ``safety_wrapper`` attaches one more consumer by hand
    (anything with ``set_attention_source(fn)``, see :class:`AttentionConsumer`). With no safety wrapper,
    MAGADDPG trains exactly as :class:`AttentionMADDPG`.

    The inspector guards the training episodes by ``inspector_schedule``
    (:class:`~sb3_magaddpg.safety.schedule.InspectorSchedule`): ``"always"`` (Algorithm 3 read literally),
    ``"off"`` or ``"fade:<start>:<end>"`` (guarded until the fraction ``start`` of the ``learn`` call's budget,
    then fewer and fewer episodes, none from ``end``); its value is logged as ``safety/inspector_schedule``.
    A corrected CAV's training reward loses ``correction_penalty * |a - a*|``
    (:class:`~sb3_magaddpg.safety.wrapper.SafetyWrapper`'s ``correction_penalty``, set on the training env's
    wrappers; ``None`` leaves theirs). The defaults, fading the inspector out over 20-60 % of the budget with a
    penalty of 0.5, come from pilots of three seeds (docs/algorithms.md, "Pilots" and "The penalty's weight");
    Algorithm 3 as written is ``inspector_schedule="always", correction_penalty=0.0``.

    :param safety_wrapper: an extra attention consumer to attach, or ``None``
    :param inspector_schedule: when the training episodes are guarded
    :param correction_penalty: reward taken off a corrected CAV per unit of ``|a - a*|`` in training
    The other parameters are :class:`MADDPG`'s.
    """

    def __init__(self, *args: Any, safety_wrapper: AttentionConsumer | None = None,
                 inspector_schedule: str | InspectorSchedule = DEFAULT_INSPECTOR_SCHEDULE,
                 correction_penalty: float | None = DEFAULT_CORRECTION_PENALTY, **kwargs: Any) -> None:
        if correction_penalty is not None and not (math.isfinite(correction_penalty) and correction_penalty >= 0):
            raise ValueError(f"MAGADDPG: correction_penalty must be a finite number >= 0 or None, "
                             f"got {correction_penalty}")
        self.correction_penalty = correction_penalty
        self.safety_wrapper = safety_wrapper
        self.inspector_schedule = InspectorSchedule.parse(inspector_schedule)
        self.n_attached = 0
        self._guards: list[Any] = []
        super().__init__(*args, **kwargs)
        self.attach_safety_wrapper(safety_wrapper)

    def _setup_model(self) -> None:
        super()._setup_model()
        self._attach_to_env()

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        super().set_env(env, force_reset)
        self._attach_to_env()

    def _attach_to_env(self) -> None:
        from sb3_magaddpg.safety.wrapper import attach_attention_source, safety_wrappers

        if self.env is not None:
            self.n_attached = attach_attention_source(self.env, self.attention_weights)
            self._guards = safety_wrappers(self.env)
            if self.correction_penalty is not None:
                for wrapper in self._guards:
                    wrapper.correction_penalty = float(self.correction_penalty)

    def attach_safety_wrapper(self, safety_wrapper: AttentionConsumer | None) -> None:
        """Attach (or replace) the attention consumer; ``None`` detaches nothing and attaches nothing."""
        self.safety_wrapper = safety_wrapper
        if safety_wrapper is not None:
            safety_wrapper.set_attention_source(self.attention_weights)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "safety_wrapper", "_guards"]

    def _guard(self, progress: float) -> float:
        """Set the training env's guard probability to the schedule's value at ``progress``; return it."""
        value = self.inspector_schedule.value(progress)
        for wrapper in self._guards:
            wrapper.guard_probability = value
        return value

    def _on_step(self) -> None:
        super()._on_step()
        value = self._guard(1.0 - self._current_progress_remaining)
        if self._guards:
            self.logger.record("safety/inspector_schedule", value)

    def learn(
        self: SelfAttentionMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MAGADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAttentionMADDPG:
        self._guard(0.0)  # the first episode's reset comes before the first step
        return super().learn(
            total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar
        )
