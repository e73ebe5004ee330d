"""MA-GA-DDPG's level-k game prior (paper Algorithm 1) and safety inspector (Algorithm 2).

Both are functions of arrays, testable without a simulator: the prior of attention matrices
(:mod:`~sb3_magaddpg.safety.game_prior`), the inspector of a :class:`Scene`
(:mod:`~sb3_magaddpg.safety.inspector`, with :mod:`~sb3_magaddpg.safety.prediction` and
:mod:`~sb3_magaddpg.safety.conflict`). :mod:`~sb3_magaddpg.safety.scene` reads a scene from the simulator and
:mod:`~sb3_magaddpg.safety.wrapper` wires them into the env. See ``docs/safety.md``.
"""

from sb3_magaddpg.safety.conflict import best_candidate, circle_radius, conflict_points, safety_enhancement_degree
from sb3_magaddpg.safety.game_prior import (
    GamePrior,
    InteractionObjects,
    PriorityScore,
    cav_order,
    fcfs_score,
    first_come_first_served,
    game_prior,
    global_attention,
    interaction_objects,
    level_rank,
)
from sb3_magaddpg.safety.inspector import InspectionResult, InspectorConfig, default_horizon, inspect
from sb3_magaddpg.safety.prediction import plan_travel, predict_traffic
from sb3_magaddpg.safety.scene import Scene, gather_scene

__all__ = [
    "GamePrior",
    "InspectionResult",
    "InspectorConfig",
    "InteractionObjects",
    "PriorityScore",
    "Scene",
    "best_candidate",
    "cav_order",
    "circle_radius",
    "conflict_points",
    "default_horizon",
    "fcfs_score",
    "first_come_first_served",
    "game_prior",
    "gather_scene",
    "global_attention",
    "inspect",
    "interaction_objects",
    "level_rank",
    "plan_travel",
    "predict_traffic",
    "safety_enhancement_degree",
]
