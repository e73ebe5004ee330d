"""Evaluation protocol: fixed unseen scenario seeds, success / collision / PET / speed metrics, output files."""

from sb3_magaddpg.evaluation.metrics import episode_pets, summarize, write_outputs
from sb3_magaddpg.evaluation.pet import post_encroachment_time
from sb3_magaddpg.evaluation.references import fcfs_policy, idm_policy
from sb3_magaddpg.evaluation.rollout import (
    EVALUATION_SEED,
    EpisodeRecord,
    full_throttle_policy,
    model_policy,
    random_policy,
    run_episode,
    run_evaluation,
)

__all__ = [
    "EVALUATION_SEED",
    "EpisodeRecord",
    "episode_pets",
    "fcfs_policy",
    "full_throttle_policy",
    "idm_policy",
    "model_policy",
    "post_encroachment_time",
    "random_policy",
    "run_episode",
    "run_evaluation",
    "summarize",
    "write_outputs",
]
