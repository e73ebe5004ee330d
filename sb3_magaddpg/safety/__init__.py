"""MA-GA-DDPG's level-k game prior (paper Algorithm 1) and safety inspector (Algorithm 2), pure numpy.

See ``docs/safety.md`` for the choices (conflict index, safety distance, candidate set, dt,
stand-in prior) and each module's docstring for the exact array contract.
"""

from sb3_magaddpg.safety.conflict import (
    best_candidate,
    circle_radius,
    conflict_index,
    pair_conflicts,
    safety_enhancement_degree,
    vehicle_circles,
)
from sb3_magaddpg.safety.game_prior import (
    GamePrior,
    InteractionObjects,
    PriorityScore,
    conflict_zone_distance,
    game_prior,
    global_attention,
    interaction_objects,
    level_rank,
    time_to_conflict_prior,
)
from sb3_magaddpg.safety.inspector import InspectionResult, InspectorConfig, Scene, inspect
from sb3_magaddpg.safety.prediction import (
    IDMParams,
    idm_acceleration,
    path_points,
    rollout_constant_accel,
    rollout_idm,
)

__all__ = [
    "GamePrior",
    "IDMParams",
    "InspectionResult",
    "InspectorConfig",
    "InteractionObjects",
    "PriorityScore",
    "Scene",
    "best_candidate",
    "circle_radius",
    "conflict_index",
    "conflict_zone_distance",
    "game_prior",
    "global_attention",
    "idm_acceleration",
    "inspect",
    "interaction_objects",
    "level_rank",
    "pair_conflicts",
    "path_points",
    "rollout_constant_accel",
    "rollout_idm",
    "safety_enhancement_degree",
    "time_to_conflict_prior",
    "vehicle_circles",
]
