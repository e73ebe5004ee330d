"""The intersection simulator: highway-env env, PettingZoo parallel env, the scenario ids.

The factories that put the simulator, the safety layer and SB3 together live one level up, in
:mod:`sb3_magaddpg.make_env`; ``envs/`` does not import ``safety/``.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from sb3_magaddpg.envs.config import DRIVER_STYLES, TRAFFIC_MODES, default_config, make_config
from sb3_magaddpg.envs.intersection import CAVIntersectionEnv
from sb3_magaddpg.envs.parallel import AGENTS, IntersectionParallelEnv
from sb3_magaddpg.envs.vec_env import parallel_env_to_vec_env

# gymnasium id -> the config overrides it stands for
SCENARIOS: dict[str, dict[str, Any]] = {
    "sb3_magaddpg/Intersection-CAVOnly-v2": {"traffic": "cav_only", "lanes": 1},
    "sb3_magaddpg/Intersection-Homogeneous-v2": {"traffic": "homogeneous", "lanes": 1},
    "sb3_magaddpg/Intersection-Heterogeneous-v2": {"traffic": "heterogeneous", "lanes": 1},
    "sb3_magaddpg/Intersection-TwoLane-v2": {"traffic": "heterogeneous", "lanes": 2},
    "sb3_magaddpg/Intersection-ThreeLane-v2": {"traffic": "heterogeneous", "lanes": 3},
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


__all__ = [
    "AGENTS",
    "DRIVER_STYLES",
    "SCENARIOS",
    "TRAFFIC_MODES",
    "CAVIntersectionEnv",
    "IntersectionParallelEnv",
    "default_config",
    "make_config",
    "parallel_env_to_vec_env",
    "register_envs",
    "scenario_config",
]
