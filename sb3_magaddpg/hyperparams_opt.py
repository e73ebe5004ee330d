"""Optuna search spaces for rl-zoo3's ``-optimize`` with MADDPG, Attention-MADDPG and MA-GA-DDPG.

``python train_cli.py --algo magaddpg --env sb3_magaddpg/Intersection-CAVOnly-v2 -optimize --n-trials 20 -n 50000``

The space is rl-zoo3's TD3 space (:func:`rl_zoo3.hyperparams_opt.sample_td3_params`: learning rate, batch size,
``train_freq`` with as many gradient steps, tau, exploration noise, network size) with two changes:

- the discount ``gamma = 1 - one_minus_gamma``, ``one_minus_gamma`` in [0.001, 0.1] (log): TD3's [0.0001, 0.03]
  leaves out the paper's 0.95 (Table II), the value whose saturation ``zoo_configs/stable.py`` answers with 0.99;
- the actor penalty ``actor_reg`` in [1e-5, 0.1] (log), MADDPG's pre-tanh penalty (``zoo_configs/stable.py``: 1e-3).

The attention algorithms keep the paper's ego-attention actor: the sampled network size is their critic's
(``net_arch={"pi": [], "qf": size}``). With ``noise_type`` ``None`` the trial runs without exploration noise
(the config's noise is dropped too). :func:`register_samplers` adds the samplers and their converters (which
turn a stored trial's parameters back into hyperparameters, for ``--trial-id``) to rl-zoo3's tables.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import optuna
from rl_zoo3 import hyperparams_opt
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

NOISE_TYPES = ("ornstein-uhlenbeck", "normal", None)


def convert_maddpg_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """Sampled parameters -> MADDPG hyperparameters (rl-zoo3's off-policy conversion).

    A stored trial's ``noise_type`` / ``noise_std`` stay rl-zoo3 keys (it builds the noise from them and they
    override the config's); no noise (``noise_type`` ``None``) is a normal noise of std 0.
    """
    params = dict(sampled_params)
    if "noise_type" in params and params["noise_type"] is None:
        params["noise_type"], params["noise_std"] = "normal", 0.0
    return hyperparams_opt.convert_offpolicy_params(params)


def convert_attention_maddpg_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """As :func:`convert_maddpg_params`; the network size is the critic's, the actor stays the attention one."""
    hyperparams = convert_maddpg_params(sampled_params)
    hyperparams["policy_kwargs"]["net_arch"] = {"pi": [], "qf": hyperparams["policy_kwargs"]["net_arch"]}
    return hyperparams


def _sample(trial: optuna.Trial, n_actions: int) -> dict[str, Any]:
    """TD3's space with the wider discount range and ``actor_reg`` (module docstring)."""
    one_minus_gamma = trial.suggest_float("one_minus_gamma", 0.001, 0.1, log=True)
    batch_size_pow = trial.suggest_int("batch_size_pow", 2, 11)
    params: dict[str, Any] = {
        "one_minus_gamma": one_minus_gamma,
        "batch_size_pow": batch_size_pow,
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 0.002, log=True),
        "train_freq": trial.suggest_int("train_freq", 1, 10),
        "tau": trial.suggest_float("tau", 0.001, 0.08, log=True),
        "actor_reg": trial.suggest_float("actor_reg", 1e-5, 0.1, log=True),
        "net_arch": trial.suggest_categorical("net_arch", ["small", "medium", "big"]),
    }
    noise_type = trial.suggest_categorical("noise_type", list(NOISE_TYPES))
    noise_std = trial.suggest_float("noise_std", 0, 0.5)
    params["action_noise"] = None
    if noise_type == "normal":
        params["action_noise"] = NormalActionNoise(np.zeros(n_actions), noise_std * np.ones(n_actions))
    elif noise_type == "ornstein-uhlenbeck":
        params["action_noise"] = OrnsteinUhlenbeckActionNoise(np.zeros(n_actions), noise_std * np.ones(n_actions))
    trial.set_user_attr("gamma", 1 - one_minus_gamma)
    trial.set_user_attr("batch_size", 2**batch_size_pow)
    return params


def sample_maddpg_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """MADDPG hyperparameters for one Optuna trial (rl-zoo3's sampler signature; ``n_envs`` is unused)."""
    return convert_maddpg_params(_sample(trial, n_actions))


def sample_attention_maddpg_params(trial: optuna.Trial, n_actions: int, n_envs: int,
                                   additional_args: dict) -> dict[str, Any]:
    """Attention-MADDPG / MA-GA-DDPG hyperparameters for one Optuna trial (rl-zoo3's sampler signature)."""
    return convert_attention_maddpg_params(_sample(trial, n_actions))


SAMPLERS = {"maddpg": sample_maddpg_params, "attention_maddpg": sample_attention_maddpg_params,
            "magaddpg": sample_attention_maddpg_params}
CONVERTERS = {"maddpg": convert_maddpg_params, "attention_maddpg": convert_attention_maddpg_params,
              "magaddpg": convert_attention_maddpg_params}


def register_samplers() -> None:
    """Add our samplers and converters to rl-zoo3's ``HYPERPARAMS_SAMPLER`` / ``HYPERPARAMS_CONVERTER``."""
    hyperparams_opt.HYPERPARAMS_SAMPLER.update(SAMPLERS)
    hyperparams_opt.HYPERPARAMS_CONVERTER.update(CONVERTERS)
