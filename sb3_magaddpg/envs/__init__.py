"""The intersection simulator: highway-env env, PettingZoo parallel env, SB3 VecEnv factory."""

from __future__ import annotations

from typing import Any

import gymnasium
from stable_baselines3.common.vec_env import VecEnv

from sb3_magaddpg.envs.config import DRIVER_STYLES, TRAFFIC_MODES, default_config, make_config
from sb3_magaddpg.envs.intersection import CAVIntersectionEnv
from sb3_magaddpg.envs.parallel import AGENTS, IntersectionParallelEnv
from sb3_magaddpg.envs.vec_env import parallel_env_to_vec_env

# gymnasium id -> the config overrides it stands for
SCENARIOS: dict[str, dict[str, Any]] = {
    "sb3_magaddpg/Intersection-CAVOnly-v1": {"traffic": "cav_only", "lanes": 1},
    "sb3_magaddpg/Intersection-Homogeneous-v1": {"traffic": "homogeneous", "lanes": 1},
    "sb3_magaddpg/Intersection-Heterogeneous-v1": {"traffic": "heterogeneous", "lanes": 1},
    "sb3_magaddpg/Intersection-TwoLane-v1": {"traffic": "heterogeneous", "lanes": 2},
    "sb3_magaddpg/Intersection-ThreeLane-v1": {"traffic": "heterogeneous", "lanes": 3},
}


def register_envs() -> None:
    """Register the gymnasium ids of :data:`SCENARIOS` (the joint env: (4, rows, 8) obs, (4, 1) actions)."""
    for env_id, overrides in SCENARIOS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="sb3_magaddpg.envs.intersection:CAVIntersectionEnv",
                               kwargs={"config": dict(overrides)}, disable_env_checker=True)


def scenario_config(env_id: str) -> dict[str, Any]:
    """The config overrides of a registered scenario id; ``ValueError`` names the unknown id."""
    if env_id not in SCENARIOS:
        raise ValueError(f"unknown scenario {env_id!r}; known: {', '.join(SCENARIOS)}")
    return dict(SCENARIOS[env_id])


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
        from sb3_magaddpg.safety.wrapper import SafetyWrapper

        parallel = SafetyWrapper(parallel, **safety_kwargs)  # type: ignore[assignment]
    if seed is not None:
        parallel.reset(seed=seed)
    return parallel


def make_vec_env(env_id: str = "sb3_magaddpg/Intersection-Heterogeneous-v1", n_envs: int = 1,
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


__all__ = [
    "AGENTS",
    "DRIVER_STYLES",
    "SCENARIOS",
    "TRAFFIC_MODES",
    "CAVIntersectionEnv",
    "IntersectionParallelEnv",
    "default_config",
    "make_config",
    "make_parallel_env",
    "make_vec_env",
    "parallel_env_to_vec_env",
    "register_envs",
    "scenario_config",
]
