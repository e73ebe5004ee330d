"""The wrapper's optimised table inspector against a straightforward reference, on recorded random-policy steps.

The reference gathers the scene one vehicle at a time with highway-env's own calls (``lane.local_coordinates``,
``road.neighbour_vehicles``, ``lane_distance_to``), ranks the CAVs with ``level_rank`` on the stand-in prior
and runs Algorithm 2 as written: per CAV in rank order, every candidate against every HV it sees and every
other CAV's assumed plan, one ``in_conflict`` call per pair, no cull, no lazy candidates, no shared lookups.
The optimised path (``SafetyWrapper._inspect``: vectorised gathering, culled pairs, one lookup pass over a
trajectory bank, the policy action first) must give the same actions, ranks, CI values and plans.
"""

from __future__ import annotations

import numpy as np
import pytest

import sb3_magaddpg.safety.routes as routes_module
from sb3_magaddpg.make_env import make_parallel_env
from sb3_magaddpg.safety.conflict import _per_step, best_candidate
from sb3_magaddpg.safety.game_prior import PriorityScore, first_come_first_served, level_rank, score_order
from sb3_magaddpg.safety.inspector import InspectorConfig
from sb3_magaddpg.safety.prediction import IDMParams, rollout_constant_accel, rollout_idm
from sb3_magaddpg.safety.routes import RouteTables
from sb3_magaddpg.safety.scene import vehicle_route
from sb3_magaddpg.safety.wrapper import _STATIC_IDM, SafetyWrapper


def reference_scene(wrapper: SafetyWrapper, tables: RouteTables) -> dict[str, np.ndarray]:
    """Route ids, arc lengths, speeds and HV models of every vehicle, one highway-env call at a time."""
    rows = []
    for vehicle in wrapper.unwrapped.road.vehicles:
        rid, offset = vehicle_route(vehicle, tables)
        static = vehicle.is_cav and vehicle.crashed
        idm, gap, lead = (0.0,) * 6, np.inf, 0.0
        if static:
            idm = _STATIC_IDM
        elif not vehicle.is_cav:
            idm = (vehicle.target_speed, vehicle.COMFORT_ACC_MAX, -vehicle.COMFORT_ACC_MIN, vehicle.TIME_WANTED,
                   vehicle.DISTANCE_WANTED, vehicle.DELTA)
            front, _ = wrapper.unwrapped.road.neighbour_vehicles(vehicle)
            if front is not None:
                gap, lead = vehicle.lane_distance_to(front), front.speed
        rows.append((vehicle.vehicle_id, rid, offset + vehicle.lane.local_coordinates(vehicle.position)[0],
                     0.0 if static else max(vehicle.speed, 0.0), *idm, gap, lead))
    columns = np.array(rows, dtype=float).T
    return {"ids": columns[0].astype(int), "route": columns[1].astype(int), "s": columns[2], "speed": columns[3],
            "idm": IDMParams(*columns[4:10]), "gap": columns[10], "lead": columns[11]}


def reference_inspect(actions: np.ndarray, cav_index: np.ndarray, order: np.ndarray, scene: dict[str, np.ndarray],
                      tables: RouteTables, config: InspectorConfig, visible: np.ndarray) -> dict[str, np.ndarray]:
    """Algorithm 2 pair by pair (the table method's conflict test, nothing else shared with the inspector)."""
    n_cav, n = len(actions), len(scene["ids"])
    candidates = np.concatenate([np.clip(actions, -1.0, 1.0)[:, None],
                                 np.broadcast_to(config.candidates, (n_cav, len(config.candidates)))], axis=1)
    s_cav = scene["s"][cav_index][:, None, None] + rollout_constant_accel(
        scene["speed"][cav_index][:, None], config.to_acceleration(candidates), config.dt, config.horizon,
        config.substeps, config.speed_max)
    hvs = [h for h in range(n) if h not in set(cav_index.tolist())]
    s_hv = scene["s"][hvs][:, None] + rollout_idm(
        scene["speed"][hvs], scene["idm"].take(hvs), scene["gap"][hvs], scene["lead"][hvs], config.dt,
        config.horizon, config.substeps, config.speed_max, config.idm_accel_bound)
    route = scene["route"]

    def points(i: int, row: int, s_other: np.ndarray) -> np.ndarray:
        slot = tables.conflict_slots(route[cav_index[i]], route[row])
        flags = tables.in_conflict(slot, route[cav_index[i]], s_cav[i], route[row], s_other[None])
        return _per_step(flags, config.substeps).sum(axis=-1)

    chosen = np.zeros(n_cav, dtype=int)
    ci_before, ci_after = np.zeros(n_cav, dtype=int), np.zeros(n_cav, dtype=int)
    for r, i in enumerate(order.tolist()):
        ci = np.zeros(candidates.shape[1], dtype=int)
        for k, h in enumerate(hvs):
            if visible[i, h]:
                ci += points(i, h, s_hv[k])
        plans = [(j, chosen[j]) for j in order[:r].tolist()]
        if config.lower_ranked == "yield":
            plans += [(j, int(np.argmin(candidates[j]))) for j in order[r + 1 :].tolist()]
        elif config.lower_ranked == "proposed":
            plans += [(j, 0) for j in order[r + 1 :].tolist()]
        for j, c in plans:
            ci += points(i, cav_index[j], s_cav[j, c])
        ci_before[i] = ci[0]
        if ci[0] > 0:
            chosen[i] = best_candidate(candidates[i], ci[0] - ci, candidates[i, 0])
        ci_after[i] = ci[chosen[i]]
    s_plan = s_cav[np.arange(n_cav), chosen][:, config.substeps - 1 :: config.substeps]
    return {"actions": np.where(chosen != 0, candidates[np.arange(n_cav), chosen], actions),
            "corrected": chosen != 0, "ci_before": ci_before, "ci_after": ci_after,
            "plans": tables.positions(route[cav_index], s_plan)}


@pytest.mark.parametrize(("lanes", "lower_ranked", "seed"), [(1, "yield", 11), (2, "yield", 12), (1, "proposed", 13)])
def test_optimised_table_inspector_equals_the_reference_on_random_policy_steps(lanes, lower_ranked, seed):
    env = make_parallel_env(traffic="heterogeneous", lanes=lanes, safety=True, safety_inspector=False,
                            safety_inspector_config={"lower_ranked": lower_ranked})
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    steps = corrected = conflicts = 0
    while steps < 150:
        if not env.agents:
            env.reset()
        live = list(env.agents)
        actions = rng.uniform(-1.0, 1.0, len(live))
        got, used = env._inspect(live, actions)  # the optimised path
        # the reference on the same state
        u = env.unwrapped
        tables = env.route_scene()[0].tables
        scene = reference_scene(env, tables)
        cav_ids = np.asarray(u.cav_ids)[[env.possible_agents.index(a) for a in live]]
        cav_index = np.array([scene["ids"].tolist().index(vid) for vid in cav_ids.tolist()])
        zone = tables.zone_distance(scene["route"][cav_index], scene["s"][cav_index])
        order = level_rank(cav_ids, first_come_first_served(cav_ids, zone, scene["speed"][cav_index]))
        row_ids = u.observe().row_ids[[env.possible_agents.index(a) for a in live]]
        visible = np.array([[vid in set(seen.tolist()) for vid in scene["ids"].tolist()] for seen in row_ids])
        want = reference_inspect(actions, cav_index, order, scene, tables, env.config, visible)
        assert used == "stand_in"
        np.testing.assert_array_equal(got.rank[order], np.arange(len(live)))
        for key in ("actions", "corrected", "ci_before", "ci_after"):
            np.testing.assert_array_equal(getattr(got, key), want[key], err_msg=f"{key} at step {steps}")
        np.testing.assert_allclose(got.plans, want["plans"], rtol=0, atol=1e-9)
        steps += 1
        corrected += int(got.corrected.sum())
        conflicts += int((got.ci_before > 0).sum())
        env.env.step({a: np.array([got.actions[k]], dtype=np.float32) for k, a in enumerate(live)})
    assert corrected > 10 and conflicts > 20  # the steps exercise the corrections


def test_score_order_equals_level_rank():
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(1, 6))
        ids = rng.permutation(20)[:n]
        score = rng.choice([0.0, 0.25, 0.5, 1.0], n)
        tie_break = rng.choice([0.0, 1.0], n)
        priority = PriorityScore(np.sort(ids), score[np.argsort(ids)])
        np.testing.assert_array_equal(score_order(score), level_rank(ids, priority))
        np.testing.assert_array_equal(score_order(score, tie_break), level_rank(ids, priority, tie_break))


def test_zone_distance_on_python_ints_equals_the_array_lookup(monkeypatch):
    env = make_parallel_env(traffic="heterogeneous", lanes=2, safety=True, safety_inspector=False)
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    compared = 0
    for _ in range(80):
        if not env.agents:
            env.reset()
        scene, _ = env.route_scene()
        for n in range(1, min(scene.n_vehicles, routes_module.ZONE_SCALAR_LIMIT) + 1):
            small = scene.tables.zone_distance(scene.route[:n], scene.s[:n])
            with monkeypatch.context() as patch:
                patch.setattr(routes_module, "ZONE_SCALAR_LIMIT", 0)
                np.testing.assert_array_equal(small, scene.tables.zone_distance(scene.route[:n], scene.s[:n]))
            compared += int(np.isfinite(small).sum())
        env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})
    assert compared > 50
