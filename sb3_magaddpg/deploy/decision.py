"""One CAV's part of the game prior (Algorithm 1) and the inspector (Algorithm 2), from what it received.

No second implementation: each step calls the function the in-process :class:`~sb3_magaddpg.safety.wrapper.
SafetyWrapper` calls, on the same inputs rebuilt from the messages:

- :func:`priority_order`: :func:`~sb3_magaddpg.safety.game_prior.cav_order` on the attention rows, observation
  row ids and distances every CAV published (stacked in the scene's CAV order), ties broken by the stand-in
  score of the scene; every CAV computes the same order;
- :func:`inspection_sequence`: that order with the committed CAVs first, as ``inspect`` orders it;
- :func:`own_decision`: :func:`~sb3_magaddpg.safety.inspector.inspect` with ``until`` = this CAV and
  ``received`` = the final plans of the CAVs before it, which they sent; :func:`plan_of` is the plan it sends.
"""

from __future__ import annotations

import inspect as signature_of
from typing import NamedTuple

import numpy as np

from sb3_magaddpg.safety.game_prior import cav_order, fcfs_score
from sb3_magaddpg.safety.inspector import InspectorConfig, committed_cavs, inspect, inspection_order
from sb3_magaddpg.safety.prediction import plan_travel
from sb3_magaddpg.safety.scene import Scene
from sb3_magaddpg.safety.wrapper import SafetyWrapper

PRIOR_KEYS = ("dis_0", "delta_0", "q_max")
PRIOR_DEFAULTS = {name: p.default for name, p in signature_of.signature(SafetyWrapper).parameters.items()
                  if name in PRIOR_KEYS}  # the wrapper's Algorithm 1 settings


class Decision(NamedTuple):
    """What a CAV decided: the executed action, its plan's travel (frames,) and the inspector's diagnostics."""

    action: float
    travel: np.ndarray
    rank: int
    committed: bool
    corrected: bool
    ci_before: int
    ci_after: int


DEPLOYED_INSPECTOR = {"go_plans": False}  # the InspectorConfig overrides a deployment runs (check_deployable)


def check_deployable(config: InspectorConfig) -> InspectorConfig:
    """``config`` if a deployed CAV can run it; a clear error for go plans, which it cannot (yet).

    A go plan is checked against every vehicle on the road and a going CAV is seen on it by the others at the
    next decision: a deployed CAV perceives only its own N_i (:mod:`~sb3_magaddpg.deploy.perception`) and its
    messages do not carry whether it is going.
    """
    if config.go_plans:
        raise ValueError("the deployment runs the inspector without go plans (InspectorConfig.go_plans=True is "
                         "not supported: a deployed CAV perceives only its own vehicles and does not send whether "
                         "it is going); set go_plans=False")
    return config


def priority_order(scene: Scene, attention: np.ndarray, row_ids: np.ndarray, distances: np.ndarray,
                   dis_0: float = PRIOR_DEFAULTS["dis_0"], delta_0: float = PRIOR_DEFAULTS["delta_0"],
                   q_max: int = PRIOR_DEFAULTS["q_max"]) -> np.ndarray:
    """Algorithm 1's order of the CAVs (indices into ``scene.cav_rows``) from their published rows.

    :param attention: (N_cav, M) each CAV's head-averaged attention, in the order of ``scene.cav_rows``
    :param row_ids: (N_cav, M) the identities of each CAV's observation rows
    :param distances: (N_cav, M) their distances to that CAV [m]
    """
    stand_in = fcfs_score(scene.cav_entries, scene.speed[scene.cav_rows])
    return cav_order(stand_in, attention, row_ids, distances, scene.ids[scene.cav_rows], dis_0, delta_0, q_max)


def inspection_sequence(order: np.ndarray, scene: Scene, config: InspectorConfig) -> np.ndarray:
    """The order in which ``inspect`` decides the CAVs: the committed ones first (``committed_first``)."""
    if not config.committed_first:
        return np.asarray(order, dtype=int)
    return inspection_order(order, committed_cavs(scene, config.braking))


def plan_of(scene: Scene, cav: int, action: float, config: InspectorConfig) -> np.ndarray:
    """(frames,) the travel of CAV ``cav``'s plan under ``action`` (the plan ``inspect`` holds it to)."""
    speed = scene.speed[scene.cav_rows[cav : cav + 1]]
    acceleration = config.to_acceleration(np.clip([[action]], -1.0, 1.0))
    return plan_travel(speed, acceleration, config.braking, config.speed_max, config.frame, config.frames,
                       config.frames_per_step, config.fallback)[0, 0]


def own_decision(cav: int, proposals: np.ndarray, order: np.ndarray, scene: Scene, config: InspectorConfig,
                 visible: np.ndarray, received: dict[int, np.ndarray]) -> Decision:
    """CAV ``cav``'s part of Algorithm 2: ``inspect`` up to it, the CAVs before it by their received plans.

    :param proposals: (N_cav,) every CAV's proposed action (their intents), scene order
    :param order: Algorithm 1's order (:func:`priority_order`)
    :param visible: (N_cav, N) the vehicles each CAV observes
    :param received: the travel of the final plan of every CAV inspected before ``cav``
    """
    result = inspect(proposals, order, scene, config, visible=visible, until=cav, received=received)
    action = float(result.actions[cav])
    return Decision(action, plan_of(scene, cav, action, config), int(result.rank[cav]), bool(result.committed[cav]),
                    bool(result.corrected[cav]), int(result.ci_before[cav]), int(result.ci_after[cav]))


def braking_decision(scene: Scene, cav: int, config: InspectorConfig) -> Decision:
    """Full braking, the plan every other CAV has checked its own against (the fallback on a missing message)."""
    committed = bool(committed_cavs(scene, config.braking)[cav]) if scene.n_cav else False
    return Decision(-1.0, plan_of(scene, cav, -1.0, config), -1, committed, True, -1, -1)


__all__ = ["DEPLOYED_INSPECTOR", "PRIOR_DEFAULTS", "Decision", "braking_decision", "check_deployable",
           "inspection_sequence", "own_decision", "plan_of", "priority_order"]
