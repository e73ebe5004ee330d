"""The environment factories: the simulator, optionally behind the safety layer, as a PettingZoo
parallel env or an SB3 VecEnv.

This module sits above :mod:`sb3_magaddpg.envs` (the simulator) and :mod:`sb3_magaddpg.safety`
(the game prior and the inspector), so that neither of them imports the other's wiring.
"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.vec_env import VecEnv

from sb3_magaddpg.envs import scenario_config
from sb3_magaddpg.envs.intersection import CAVIntersectionEnv
from sb3_magaddpg.envs.parallel import IntersectionParallelEnv
from sb3_magaddpg.envs.vec_env import parallel_env_to_vec_env
from sb3_magaddpg.safety.wrapper import SafetyWrapper


def make_parallel_env(traffic: str = "heterogeneous", lanes: int = 1, seed: int | None = None, safety: bool = False,
                      render_mode: str | None = None, **config: Any) -> IntersectionParallelEnv:
    """The intersection as a PettingZoo parallel env with agents ``cav_0`` .. ``cav_3``.

    :param traffic: ``cav_only``, ``homogeneous`` or ``heterogeneous``
    :param lanes: lanes per direction, 1, 2 or 3
    :param seed: seed of the first reset (later resets continue the same random stream)
    :param safety: wrap with the game prior and safety inspector (:class:`sb3_magaddpg.safety.SafetyWrapper`)
    :param render_mode: ``None`` or ``"rgb_array"``
    :param config: any other key of :func:`default_config`; keys ``safety_<name>`` are the wrapper's
        argument ``<name>`` (``safety_inspector=False``, ``safety_prior="stand_in"``,
        ``safety_inspector_config={...}``), used only with ``safety=True``
    """
    safety_kwargs = {key[len("safety_"):]: config.pop(key) for key in list(config) if key.startswith("safety_")}
    env = CAVIntersectionEnv(config={**config, "traffic": traffic, "lanes": lanes}, render_mode=render_mode)
    parallel: IntersectionParallelEnv = IntersectionParallelEnv(env)
    if safety:
        parallel = SafetyWrapper(parallel, **safety_kwargs)  # type: ignore[assignment]
    if seed is not None:
        parallel.reset(seed=seed)
    return parallel


def make_vec_env(env_id: str = "sb3_magaddpg/Intersection-Heterogeneous-v2", n_envs: int = 1,
                 seed: int | None = None, monitor: bool = True, **config: Any) -> VecEnv:
    """The documented SB3 VecEnv factory: ``n_envs`` copies of a scenario, one slot per CAV (SuperSuit).

    Slots ``4k .. 4k+3`` are the CAVs of copy ``k``; copy ``k`` is seeded with ``seed + k``.
    See :mod:`sb3_magaddpg.envs.vec_env` for the per-slot infos (``active``, ``executed_action``...).

    :param env_id: one of :data:`SCENARIOS`
    :param n_envs: env copies
    :param seed: base seed (a random one when ``None``)
    :param monitor: wrap in ``VecMonitor``
    :param config: config overrides on top of the scenario's
    """
    overrides = {**scenario_config(env_id), **config}
    return parallel_env_to_vec_env(lambda: make_parallel_env(**overrides), n_envs=n_envs, seed=seed, monitor=monitor)


__all__ = ["make_parallel_env", "make_vec_env"]
