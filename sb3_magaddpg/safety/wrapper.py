"""The game prior and safety inspector wired into the intersection env's ``step()`` (MA-GA-DDPG, Alg. 3).

:class:`SafetyWrapper` is a PettingZoo ``BaseParallelWrapper`` around
:class:`~sb3_magaddpg.envs.parallel.IntersectionParallelEnv` (``make_parallel_env(..., safety=True)`` and
``make_vec_env(..., safety=True)`` build it). It only wires; each ``step(actions)``:

1. reads the scene from the simulator (:func:`~sb3_magaddpg.safety.scene.gather_scene`) and each CAV's
   observation rows (its N_i, the HVs it perceives);
2. orders the live CAVs with the prior (:func:`~sb3_magaddpg.safety.game_prior.cav_order`: Algorithm 1 on the
   attached policy's attention, :meth:`SafetyWrapper.set_attention_source`; the stand-in first come, first
   served without one, or with ``prior="stand_in"``);
3. runs Algorithm 2 (:func:`~sb3_magaddpg.safety.inspector.inspect`) with the env's settings
   (:func:`inspector_config_from_env`);
4. steps the env with the executed actions and reports per CAV ``info["executed_action"]`` and
   ``info["safety"]`` (see :meth:`SafetyWrapper.step`).

With ``inspector=False`` the wrapper only monitors: the same diagnostics, the policy's actions executed. During
training, ``guard_probability`` (set by the model's inspector schedule, :mod:`sb3_magaddpg.safety.schedule`) is
the probability that an episode is guarded; an unguarded episode is monitored only. ``correction_penalty``
(beyond the paper) takes ``penalty * |a - a*|`` off the reward of a CAV whose action was corrected.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from sb3_magaddpg.safety.game_prior import cav_order, fcfs_score
from sb3_magaddpg.safety.inspector import InspectionResult, InspectorConfig, inspect
from sb3_magaddpg.safety.scene import Scene, gather_scene

AttentionFn = Callable[[np.ndarray], np.ndarray]
PRIORS = ("attention", "stand_in")


def inspector_config_from_env(config: dict[str, Any], preset: str = "default", **overrides: Any) -> InspectorConfig:
    """The inspector settings matching the env: action range, speed limit, decision step and frame.

    :param config: the env config (``env.unwrapped.config``)
    :param preset: ``"default"`` or ``"paper"`` (:meth:`InspectorConfig.preset`)
    :param overrides: any :class:`InspectorConfig` field (``horizon``, ``candidates``, ``margin``...)
    """
    a_max = float(config["cav_max_acceleration"])
    values = {"acc_range": (-a_max, a_max), "speed_max": float(config["cav_max_speed"]),
              "dt": 1.0 / config["policy_frequency"], "frame": 1.0 / config["simulation_frequency"], **overrides}
    if "candidates" in values:
        values["candidates"] = tuple(float(c) for c in values["candidates"])
    known = sorted(InspectorConfig.__dataclass_fields__)
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f"unknown inspector setting(s) {unknown}; known: {known}")
    return InspectorConfig.preset(preset, **values)


class SafetyWrapper(BaseParallelWrapper):
    """Game prior (Alg. 1) + safety inspector (Alg. 2) around the intersection's PettingZoo env.

    :param env: the parallel env (its ``unwrapped`` is the ``CAVIntersectionEnv``)
    :param inspector: correct the actions (``False``: monitor only, the policy's actions are executed)
    :param prior: ``"attention"`` (Algorithm 1 on the attached policy's attention; the stand-in while none is
        attached) or ``"stand_in"`` (always first come, first served)
    :param preset: the inspector's named setting, ``"default"`` or ``"paper"`` (T = 5 decision steps)
    :param inspector_config: overrides of :class:`InspectorConfig` fields (on top of the preset)
    :param dis_0: Algorithm 1's attention radius [m]
    :param delta_0: Algorithm 1's attention threshold
    :param q_max: Algorithm 1's Q
    :param correction_penalty: reward taken off a corrected CAV per unit of ``|a - a*|`` (normalised actions)
    """

    def __init__(self, env: ParallelEnv, inspector: bool = True, prior: str = "attention", preset: str = "default",
                 inspector_config: dict[str, Any] | None = None, dis_0: float = 40.0, delta_0: float = 0.05,
                 q_max: int = 5, correction_penalty: float = 0.0) -> None:
        super().__init__(env)
        if prior not in PRIORS:
            raise ValueError(f"SafetyWrapper: prior must be one of {PRIORS}, got {prior!r}")
        if not (math.isfinite(correction_penalty) and correction_penalty >= 0.0):
            raise ValueError(f"SafetyWrapper: correction_penalty must be a finite number >= 0, "
                             f"got {correction_penalty}")
        self.inspector = bool(inspector)
        self.correction_penalty = float(correction_penalty)
        self.guard_probability = 1.0  # the schedule's value (sb3_magaddpg.safety.schedule), drawn per episode
        self.guarded = True  # this episode's draw
        self._guard_rng = np.random.default_rng()
        self.prior = prior
        self.config = inspector_config_from_env(env.unwrapped.config, preset, **(inspector_config or {}))
        self.dis_0, self.delta_0, self.q_max = dis_0, delta_0, q_max
        self.metadata = getattr(env, "metadata", {})
        self.render_mode = getattr(env, "render_mode", None)
        self._agent_row = {agent: k for k, agent in enumerate(env.possible_agents)}
        self._attention_fn: AttentionFn | None = None
        self.last_result: InspectionResult | None = None
        self.last_scene: Scene | None = None  # the scene of last_result
        self._going: dict[int, bool] = {}  # by CAV id: its executed way out is a go plan (InspectionResult.going)
        self._reset_counters()

    @property
    def agents(self) -> list[str]:
        return self.env.agents

    @property
    def possible_agents(self) -> list[str]:
        return self.env.possible_agents

    def set_attention_source(self, attention_fn: AttentionFn | None) -> None:
        """Attach the live actor's attention: ``(4, rows, 8)`` observations -> ``(4, rows)`` head-averaged weights.

        Called on every step with the CAVs' current observations, so the prior follows the current weights.
        ``None`` detaches it (back to the stand-in). Not pickled: attach it after the env (or VecEnv) is built,
        e.g. with :func:`attach_attention_source`.
        """
        self._attention_fn = attention_fn

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_attention_fn"] = None  # never pickle (a stale copy of) the model into env clones
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self._reset_counters()
        self.last_result, self.last_scene = None, None
        self._going = {}
        if seed is not None:
            self._guard_rng = np.random.default_rng(seed)
        p = self.guard_probability
        self.guarded = True if p >= 1.0 else False if p <= 0.0 else bool(self._guard_rng.random() < p)
        return self.env.reset(seed=seed, options=options)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Inspect and correct the live CAVs' actions, then step the env with them.

        Per live agent, ``info["executed_action"]`` is the executed action and ``info["safety"]`` a dict:
        ``rank`` (the inspection order, 0 = first), ``committed`` (could no longer stop before a conflict area
        with another CAV), ``corrected`` (bool), ``released`` (the correction was the release rule's: it was
        waiting with its way free), ``ci_before`` / ``ci_after`` (CI_i under the policy's / the
        executed action), ``proposed`` (the policy's action), ``prior`` (``"attention"`` or ``"stand_in"``, the
        one used) and the episode's running totals over all CAVs: ``episode_decisions`` (CAV-steps inspected),
        ``episode_conflicts`` (of them with ``ci_before > 0``), ``episode_corrections`` (corrected), ``guarded``
        (the episode's actions are corrected: the inspector is on and the schedule's draw guarded it) and
        ``penalty`` (the correction penalty taken off the CAV's reward).
        """
        joint = self.env.joint_action(actions)  # the env's one-line errors for bad input, before any inspection
        live = list(self.env.agents)
        proposed = [float(joint[self._agent_row[agent], 0]) for agent in live]
        executed = dict(actions)
        decided = None
        if live and all(math.isfinite(x) for x in proposed):  # (a NaN goes to the env, which names it)
            result, used, agents = self._inspect(live, proposed)
            self.last_result = result
            corrected = result.corrected & self.correcting
            # the CAVs whose executed way out is a go plan (go_plans): inspected first at the next decision
            scene = self.last_scene
            self._going = {int(scene.ids[row]): bool(result.going[k]) for k, row in enumerate(scene.cav_rows)
                           if self.correcting and result.going.size}
            for k, agent in enumerate(agents):
                if corrected[k]:
                    executed[agent] = np.array([result.actions[k]], dtype=np.float32)
            self.episode_decisions += len(agents)
            self.episode_conflicts += int((result.ci_before > 0).sum())
            self.episode_corrections += int(corrected.sum())
            decided = (agents, result, corrected, used)
        # malformed actions go through unchanged: the env raises its documented ValueError
        obs, rewards, terms, truncs, infos = self.env.step(executed)
        if decided is not None:
            agents, result, corrected, used = decided
            totals = {"episode_decisions": self.episode_decisions, "episode_conflicts": self.episode_conflicts,
                      "episode_corrections": self.episode_corrections}
            for k, agent in enumerate(agents):
                info = infos.setdefault(agent, {})
                ci_after = result.ci_after[k] if corrected[k] else result.ci_before[k]
                penalty = 0.0
                if corrected[k] and self.correction_penalty > 0.0 and agent in rewards:
                    proposal = min(max(proposed[live.index(agent)], -1.0), 1.0)  # as the env executes it
                    penalty = self.correction_penalty * abs(float(result.actions[k]) - proposal)
                    rewards[agent] = rewards[agent] - penalty
                info["safety"] = {"rank": int(result.rank[k]), "committed": bool(result.committed[k]),
                                  "corrected": bool(corrected[k]),
                                  "released": bool(corrected[k] and result.released[k]),
                                  "ci_before": int(result.ci_before[k]),
                                  "ci_after": int(ci_after), "proposed": np.asarray(actions[agent], np.float32)
                                  .reshape(1), "prior": used, "guarded": self.correcting,
                                  "penalty": penalty, **totals}
                value = info["executed_action"] if "executed_action" in info else np.clip(executed[agent], -1, 1)
                info["executed_action"] = np.asarray(value, dtype=np.float32).reshape(1)
        return obs, rewards, terms, truncs, infos

    @property
    def correcting(self) -> bool:
        """This episode's actions are corrected: the inspector is on and the schedule's draw guarded it."""
        return self.inspector and self.guarded

    def _reset_counters(self) -> None:
        self.episode_decisions = 0
        self.episode_conflicts = 0
        self.episode_corrections = 0

    def _inspect(self, live: list[str], proposed: list[float]) -> tuple[InspectionResult, str, list[str]]:
        """Algorithm 2 on the current state: the result (in the scene's CAV order), the prior used, the agents."""
        env = self.unwrapped
        scene = self.last_scene = gather_scene(env, self.config.horizon, self.config.speed_max,
                                               hv_commitments=self.config.hv_commitment)
        row_of_id = {int(scene.ids[row]): int(row) for row in scene.cav_rows}
        cav_id_of = {agent: int(env.cav_ids[self._agent_row[agent]]) for agent in live}
        agent_of_row = {row_of_id[vid]: agent for agent, vid in cav_id_of.items() if vid in row_of_id}
        agents = [agent_of_row[int(row)] for row in scene.cav_rows if int(row) in agent_of_row]
        if len(agents) != scene.n_cav:
            raise RuntimeError(f"SafetyWrapper: the road's CAVs {scene.cav_rows.tolist()} and the live agents {live} "
                               "do not match")
        actions = np.array([proposed[live.index(agent)] for agent in agents])
        observations = env.observe()
        obs_rows = [self._agent_row[agent] for agent in agents]
        visible = (scene.ids[None, :, None] == observations.row_ids[obs_rows][:, None, :]).any(axis=2)
        stand_in = fcfs_score(scene.cav_entries, scene.speed[scene.cav_rows])
        if self.prior == "attention" and self._attention_fn is not None:
            attention = np.asarray(self._attention_fn(observations.matrices), dtype=float)[obs_rows]
            order = cav_order(stand_in, attention, observations.row_ids[obs_rows],
                              observations.row_distances[obs_rows], scene.ids[scene.cav_rows], self.dis_0,
                              self.delta_0, self.q_max)
            used = "attention"
        else:
            order, used = cav_order(stand_in), "stand_in"
        going = np.array([self._going.get(int(scene.ids[row]), False) for row in scene.cav_rows], dtype=bool)
        return inspect(actions, order, scene, self.config, visible=visible, going=going), used, agents


def safety_wrappers(env: Any) -> list[SafetyWrapper]:
    """Every :class:`SafetyWrapper` inside ``env``: a parallel env, or a VecEnv from ``make_vec_env``."""
    found: list[SafetyWrapper] = []
    seen: set[int] = set()

    def visit(obj: Any, depth: int = 0) -> None:
        if obj is None or id(obj) in seen or depth > 12:
            return
        seen.add(id(obj))
        if isinstance(obj, SafetyWrapper):
            found.append(obj)
            return
        if hasattr(obj, "parallel_envs"):
            for par in obj.parallel_envs():
                visit(par, depth + 1)
        for attr in ("venv", "env", "par_env"):
            visit(obj.__dict__.get(attr) if hasattr(obj, "__dict__") else getattr(obj, attr, None), depth + 1)

    visit(env)
    return found


def attach_attention_source(env: Any, attention_fn: AttentionFn | None) -> int:
    """Attach ``attention_fn`` to every :class:`SafetyWrapper` in ``env``; return how many were found."""
    wrappers = safety_wrappers(env)
    for wrapper in wrappers:
        wrapper.set_attention_source(attention_fn)
    return len(wrappers)


__all__ = ["PRIORS", "SafetyWrapper", "attach_attention_source", "inspector_config_from_env", "safety_wrappers"]
