"""The game prior and safety inspector injected into the intersection env's ``step()`` (MA-GA-DDPG, Alg. 3).

:class:`SafetyWrapper` is a PettingZoo ``ParallelEnv`` around
:class:`~sb3_magaddpg.envs.parallel.IntersectionParallelEnv` (``make_parallel_env(..., safety=True)``
builds it, ``make_vec_env(..., safety=True)`` too). Each ``step(actions)``:

1. gathers the scene of the current state from the simulator (``vehicle_paths``, vectorised by
   :func:`~sb3_magaddpg.safety.scene.gather_paths`: every vehicle's path
   ahead, speed, IDM parameters and leader; ``observe()``: each CAV's observation rows, their vehicle
   ids and distances). Live CAVs are inspected; arrived CAVs are gone from the road; crashed CAVs stay
   on the road as static obstacles (speed 0, no acceleration);
2. ranks the live CAVs: Algorithm 1 on the attention of the attached policy
   (:meth:`SafetyWrapper.set_attention_source`), ties broken by the stand-in score; with no policy
   attached, or ``prior="stand_in"``, the stand-in
   :func:`~sb3_magaddpg.safety.game_prior.time_to_conflict_prior` (first come, first served);
3. runs the inspector (Algorithm 2) with an :class:`InspectorConfig` taken from the env config
   (``acc_range = +-cav_max_acceleration``, ``speed_max = cav_max_speed``, ``dt = 1 / policy_frequency``,
   ``substeps = simulation_frequency // policy_frequency``), each CAV seeing the HVs of its observation;
4. steps the env with the corrected actions and reports per CAV ``info["executed_action"]``
   (float32 (1,), the action really executed: the corrected one, clipped by the env) and
   ``info["safety"]`` (see :meth:`SafetyWrapper.step`).

With ``inspector=False`` the wrapper only monitors: the same diagnostics, the policy's actions executed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from sb3_magaddpg.safety.game_prior import conflict_zone_distance, fcfs_floats, game_prior, order_floats
from sb3_magaddpg.safety.inspector import InspectionResult, InspectorConfig, Scene, inspect
from sb3_magaddpg.safety.prediction import IDMParams
from sb3_magaddpg.safety.route_inspector import RouteScene, inspect_routes
from sb3_magaddpg.safety.routes import RouteTables, route_tables
from sb3_magaddpg.safety.scene import gather_paths, hv_model_rows, hv_model_table, route_rows

AttentionFn = Callable[[np.ndarray], np.ndarray]
PRIORS = ("attention", "stand_in")
METHODS = ("tables", "paths")
# IDM row of a crashed CAV: (almost) no acceleration (a = 1e-6), so it stays where it is at speed 0
_STATIC_IDM = (1.0, 1e-6, 1.0, 1.0, 5.0, 4.0)


def inspector_config_from_env(config: dict[str, Any], **overrides: Any) -> InspectorConfig:
    """The inspector settings matching the env: action range, speed bound, policy step and frames.

    :param config: the env config (``env.unwrapped.config``)
    :param overrides: any other :class:`InspectorConfig` field (``horizon``, ``candidates``, ``margin``...)
    """
    a_max = float(config["cav_max_acceleration"])
    values = {
        "acc_range": (-a_max, a_max),
        "speed_max": float(config["cav_max_speed"]),
        "dt": 1.0 / config["policy_frequency"],
        "substeps": config["simulation_frequency"] // config["policy_frequency"],
        **overrides,
    }
    if "candidates" in values:
        values["candidates"] = tuple(float(c) for c in values["candidates"])
    return InspectorConfig(**values)


class SafetyWrapper(ParallelEnv):
    """Game prior (Alg. 1) + safety inspector (Alg. 2) around the intersection's PettingZoo env.

    :param env: the parallel env (its ``unwrapped`` is the ``CAVIntersectionEnv``)
    :param inspector: correct the actions (``False``: monitor only, the policy's actions are executed)
    :param prior: ``"attention"`` (Algorithm 1 on the attached policy's attention; the stand-in while
        none is attached) or ``"stand_in"`` (always the time-to-conflict prior)
    :param inspector_config: overrides of :class:`InspectorConfig` fields (on top of the env-derived ones)
    :param path_length: metres of path ahead gathered per vehicle (>= speed_max * horizon * dt + 2.5)
    :param path_points: samples along it
    :param dis_0: Algorithm 1's attention radius [m]
    :param delta_0: Algorithm 1's attention threshold
    :param q_max: Algorithm 1's Q
    :param method: ``"tables"`` (conflicts and the stand-in prior's conflict zones read from per-route-pair
        grids on 1-D route positions, :mod:`~sb3_magaddpg.safety.routes`) or ``"paths"`` (2-D circle
        tests on the gathered paths, the reference); equal up to the grids' 0.5 m resolution
    """

    def __init__(self, env: ParallelEnv, inspector: bool = True, prior: str = "attention",
                 inspector_config: dict[str, Any] | None = None, path_length: float = 40.0,
                 path_points: int = 21, dis_0: float = 40.0, delta_0: float = 0.05, q_max: int = 5,
                 method: str = "tables") -> None:
        if prior not in PRIORS:
            raise ValueError(f"SafetyWrapper: prior must be one of {PRIORS}, got {prior!r}")
        if method not in METHODS:
            raise ValueError(f"SafetyWrapper: method must be one of {METHODS}, got {method!r}")
        self.method = method
        self.env = env
        self.inspector = bool(inspector)
        self.prior = prior
        self.config = inspector_config_from_env(env.unwrapped.config, **(inspector_config or {}))
        needed = self.config.speed_max * self.config.horizon * self.config.dt + 2.5
        if path_length < needed:
            raise ValueError(f"SafetyWrapper: path_length {path_length} m < the {needed:.1f} m the horizon needs")
        self.path_length, self.path_points = float(path_length), int(path_points)
        self.dis_0, self.delta_0, self.q_max = dis_0, delta_0, q_max
        self.possible_agents = list(env.possible_agents)
        self._agent_row = {agent: k for k, agent in enumerate(self.possible_agents)}
        self._tables: tuple[tuple[float, float], RouteTables] | None = None  # route_tables(...) by its settings
        self.metadata = getattr(env, "metadata", {})
        self.render_mode = getattr(env, "render_mode", None)
        self._attention_fn: AttentionFn | None = None
        self.last_result: InspectionResult | None = None
        self._reset_counters()

    # -- the policy's attention --------------------------------------------------------------------
    def set_attention_source(self, attention_fn: AttentionFn | None) -> None:
        """Attach the live actor's attention: ``(4, rows, 8)`` observations -> ``(4, rows)`` head-averaged weights.

        Called on every step with the CAVs' current observations, so the prior follows the current
        weights. ``None`` detaches it (back to the stand-in). Not pickled: attach it after the env (or
        VecEnv) is built, e.g. with :func:`attach_attention_source`.
        """
        self._attention_fn = attention_fn

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_attention_fn"] = None  # never pickle (a stale copy of) the model into env clones
        state["_tables"] = None  # the process-wide grids: looked up again where the copy runs
        return state

    # -- PettingZoo API -----------------------------------------------------------------------------
    @property
    def agents(self) -> list[str]:
        return self.env.agents

    @agents.setter
    def agents(self, value: list[str]) -> None:
        # ParallelEnv's base sets ``agents`` on some code paths; the wrapped env owns the list
        pass

    @property
    def unwrapped(self) -> Any:
        return self.env.unwrapped

    def observation_space(self, agent: str) -> gymnasium.Space:
        return self.env.observation_space(agent)

    def action_space(self, agent: str) -> gymnasium.Space:
        return self.env.action_space(agent)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self._reset_counters()
        self.last_result = None
        return self.env.reset(seed=seed, options=options)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Inspect and correct the live CAVs' actions, then step the env with them.

        Per live agent, ``info["executed_action"]`` is the executed action and ``info["safety"]`` a dict:
        ``rank`` (0 = highest priority, inspected first), ``corrected`` (bool), ``ci_before`` / ``ci_after``
        (CI_i under the policy's / the executed action), ``proposed`` (the policy's action), ``prior``
        (``"attention"`` or ``"stand_in"``, the one used) and the episode's running totals over all
        CAVs: ``episode_decisions`` (CAV-steps inspected), ``episode_conflicts`` (of them with
        ``ci_before > 0``), ``episode_corrections`` (corrected). The values on an episode's last step
        are its totals; they are also attributes of the same names.
        """
        live = [agent for agent in self.env.agents if agent in actions]
        proposed = [value if type(value) is np.ndarray and value.dtype == np.float32 else  # (the policy's arrays)
                    np.asarray(value, dtype=np.float32) for value in [actions[agent] for agent in live]]
        executed = dict(actions)
        decided = None
        if live and all(value.size == 1 for value in proposed):
            values = [value.item() for value in proposed]  # float32 -> float, exact
            if all(math.isfinite(x) for x in values):
                result, prior_used = self._inspect(live, values)
                self.last_result = result
                corrected = [bool(c) and self.inspector for c in result.corrected.tolist()]
                ci_before = result.ci_before.tolist()
                ci_after = [a if c else b for a, b, c in zip(result.ci_after.tolist(), ci_before, corrected,
                                                               strict=True)]
                for k, agent in enumerate(live):
                    if corrected[k]:
                        executed[agent] = np.array([result.actions[k]], dtype=np.float32)
                self.episode_decisions += len(live)
                self.episode_conflicts += sum(x > 0 for x in ci_before)
                self.episode_corrections += sum(corrected)
                decided = (result.rank.tolist(), corrected, ci_before, ci_after, np.array(values, dtype=np.float32),
                           prior_used)
        # malformed actions go through unchanged: the env raises the documented ValueError
        obs, rewards, terms, truncs, infos = self.env.step(executed)
        if decided is not None:
            rank, corrected, ci_before, ci_after, policy, prior_used = decided
            totals = {"episode_decisions": self.episode_decisions, "episode_conflicts": self.episode_conflicts,
                      "episode_corrections": self.episode_corrections}
            for k, agent in enumerate(live):
                info = infos.setdefault(agent, {})
                info["safety"] = {"rank": int(rank[k]), "corrected": corrected[k], "ci_before": int(ci_before[k]),
                                  "ci_after": int(ci_after[k]), "proposed": policy[k : k + 1], "prior": prior_used,
                                  **totals}
                # the env's value: the executed (corrected) action after its clipping
                value = info["executed_action"] if "executed_action" in info else np.clip(executed[agent], -1, 1)
                if not (type(value) is np.ndarray and value.dtype == np.float32 and value.shape == (1,)):
                    value = np.asarray(value, dtype=np.float32).reshape(1)
                info["executed_action"] = value
        return obs, rewards, terms, truncs, infos

    def render(self) -> Any:
        return self.env.render()

    def close(self) -> None:
        self.env.close()

    def state(self) -> np.ndarray:
        return self.env.state()

    def row_ids(self, agent: str) -> np.ndarray:
        return self.env.row_ids(agent)

    # -- internals ---------------------------------------------------------------------------------
    def _reset_counters(self) -> None:
        self.episode_decisions = 0
        self.episode_conflicts = 0
        self.episode_corrections = 0

    def scene(self) -> tuple[Scene, dict[str, np.ndarray]]:
        """The inspector's :class:`Scene` of the current state, and the raw ``vehicle_paths`` arrays."""
        raw = gather_paths(self.unwrapped, self.path_length, self.path_points)  # = vehicle_paths, vectorised
        speed = raw["speed"].copy()
        idm = np.stack([raw[key] for key in ("v0", "a", "b", "time_headway", "d0", "delta")])
        crashed = np.array([v.crashed for v in self.unwrapped.road.vehicles], dtype=bool)
        static = crashed & raw["is_cav"]
        speed[static] = 0.0
        idm[:, static] = np.array(_STATIC_IDM)[:, None]
        scene = Scene(raw["path_xy"], raw["path_s"], speed, idm=IDMParams(*idm), leader_gap=raw["leader_gap"],
                      leader_speed=raw["leader_speed"], ids=raw["ids"])
        return scene, raw

    def route_scene(self) -> tuple[RouteScene, dict[str, np.ndarray]] | None:
        """The :class:`RouteScene` of the current state and its raw arrays (None if a route cannot be tabulated).

        The raw arrays are :func:`~sb3_magaddpg.safety.scene.gather_routes`' (``models=False``). The HVs'
        IDM parameters and leaders are looked up only for the HVs the inspector predicts.
        """
        gathered = self._route_scene()
        if gathered is None:
            return None
        scene, _ = gathered
        vehicles = self.unwrapped.road.vehicles
        raw = {"ids": scene.ids, "is_cav": np.array([v.is_cav for v in vehicles], dtype=bool),
               "crashed": np.array([v.crashed for v in vehicles], dtype=bool), "route": scene.route, "s": scene.s,
               "speed": np.array([max(v.speed, 0.0) for v in vehicles], dtype=float)}
        return scene, raw

    def route_tables(self) -> RouteTables:
        """The process-wide :func:`~sb3_magaddpg.safety.routes.route_tables` of the inspector's margin and window."""
        key = (self.config.margin, self.path_length)
        cached = self._tables
        if cached is None or cached[0] != key:
            cached = self._tables = (key, route_tables(margin=key[0], zone_window=key[1]))
        return cached[1]

    def _route_scene(self) -> tuple[RouteScene, list[int]] | None:
        """:meth:`route_scene`'s scene and the vehicle ids as a list (None if a route cannot be tabulated)."""
        env = self.unwrapped
        tables = self.route_tables()
        rows = route_rows(env.road.vehicles, tables)
        if rows is None:
            return None
        ids, route, s, speed, static = rows
        for k in static:  # crashed CAVs: static obstacles
            speed[k] = 0.0
        static_rows = set(static)

        def model(rows: np.ndarray) -> tuple[IDMParams, np.ndarray, np.ndarray]:
            rows = np.asarray(rows, dtype=int).tolist()
            table = hv_model_table(env, rows)  # v0, a, b, time_headway, d0, delta, leader_gap, leader_speed
            fixed = [k for k, row in enumerate(rows) if row in static_rows] if static_rows else ()
            if fixed:
                table[:6, fixed] = np.array(_STATIC_IDM)[:, None]
            return IDMParams(table[0], table[1], table[2], table[3], table[4], table[5]), table[6], table[7]

        def model_rows(rows: list[int]) -> list[tuple[float, ...]]:
            values = hv_model_rows(env, rows)  # (v0, a, b, time_headway, d0, delta, leader_gap, leader_speed)
            if static_rows:
                values = [(*_STATIC_IDM, *value[6:]) if row in static_rows else value
                          for row, value in zip(rows, values, strict=True)]
            return values

        # each vehicle's IDM a (the cull's bound on its predicted acceleration): as model_rows gives it
        accel = [_STATIC_IDM[1] if k in static_rows else getattr(v, "COMFORT_ACC_MAX", math.inf)
                 for k, v in enumerate(env.road.vehicles)]
        return RouteScene.from_lists(route, s, speed, tables, ids, model, model_rows, accel=accel), ids

    def _inspect(self, live: list[str], actions: np.ndarray | list[float]) -> tuple[InspectionResult, str]:
        env = self.unwrapped
        gathered = self._route_scene() if self.method == "tables" else None
        if gathered is None:
            scene, raw = self.scene()
            vehicle_ids = raw["ids"].tolist()
        else:
            scene, vehicle_ids = gathered
        # (a few CAVs and vehicles: the bookkeeping on Python ints)
        agent_row = self._agent_row
        agent_rows = [agent_row[a] for a in live]
        cav_ids = [int(env.cav_ids[row]) for row in agent_rows]
        row_of = {vid: k for k, vid in enumerate(vehicle_ids)}
        cav_rows = [row_of[vid] for vid in cav_ids]
        observations = env.observe()
        observed = observations.row_ids.tolist()
        # N_i: the vehicles CAV i observes, (N_cav, N) bool as nested lists (inspect_routes reads them as such)
        n = len(vehicle_ids)
        visible = []
        for row in agent_rows:
            line = [False] * n
            for vid in observed[row]:
                k = row_of.get(vid)
                if k is not None:
                    line[k] = True
            visible.append(line)
        stand_in = self._stand_in(scene, cav_rows)
        if self.prior == "attention" and self._attention_fn is not None:
            attention = np.asarray(self._attention_fn(observations.matrices), dtype=float)[agent_rows]
            order = game_prior(attention, observations.row_ids[agent_rows], observations.row_distances[agent_rows],
                               np.array(cav_ids), self.dis_0, self.delta_0, self.q_max,
                               tie_break=np.array(stand_in, dtype=float)).order
            used = "attention"
        else:  # = score_order(stand_in) = level_rank(cav_ids, time-to-conflict prior)
            order, used = order_floats(stand_in), "stand_in"
        if isinstance(scene, RouteScene):
            actions = actions if isinstance(actions, list) else np.asarray(actions, dtype=float).reshape(-1).tolist()
            return inspect_routes(actions, cav_rows, order, scene, self.config, visible=visible), used
        return inspect(np.asarray(actions, dtype=float), np.array(cav_rows, dtype=int), np.asarray(order, dtype=int),
                       scene, self.config, visible=np.array(visible, dtype=bool)), used

    @staticmethod
    def _stand_in(scene: Scene | RouteScene, cav_rows: list[int]) -> list[float]:
        """The time-to-conflict prior's score per CAV (on 2 m path samples, or on the route tables' cells).

        :func:`~sb3_magaddpg.safety.game_prior.fcfs_score` on Python floats (the same values); ``cav_rows``:
        the CAVs' scene rows.
        """
        if isinstance(scene, RouteScene):
            route, s, speed = scene.lists()
            zone = scene.tables.zone_distance_lists([route[k] for k in cav_rows], [s[k] for k in cav_rows])
            return fcfs_floats(zone, [speed[k] for k in cav_rows])
        zone = conflict_zone_distance(scene.path_xy[cav_rows], scene.path_s[cav_rows], ds=2.0)
        return fcfs_floats(np.asarray(zone, dtype=float).tolist(), scene.speed[cav_rows].tolist())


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
            visit(getattr(obj, attr, None), depth + 1)

    visit(env)
    return found


def attach_attention_source(env: Any, attention_fn: AttentionFn | None) -> int:
    """Attach ``attention_fn`` to every :class:`SafetyWrapper` in ``env``; return how many were found."""
    wrappers = safety_wrappers(env)
    for wrapper in wrappers:
        wrapper.set_attention_source(attention_fn)
    return len(wrappers)


__all__ = ["METHODS", "PRIORS", "SafetyWrapper", "attach_attention_source", "inspector_config_from_env",
           "safety_wrappers"]

